"""Standard errors of the fit: Gauss-Newton's, and the leave-one-record-out jackknife's.

Gauss-Newton, cov(z) = s^2 (J^T J)^-1, takes every residual as independent noise of the sigma
it was given. A record's residuals are not independent: a drop test's 1e5 samples share one
model error, and a drill-off test's six window statistics share its beat phase. What the fit
absorbs of such a per-record error shows in how the estimate moves when that record is left
out: the jackknife (:func:`jackknife_covariance`). ``fit`` reports the larger of the two.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["JACKKNIFE_MIN_RECORDS", "jackknife_covariance", "StandardErrors", "standard_errors"]


JACKKNIFE_MIN_RECORDS = 3  # fewer records give a jackknife of too few degrees of freedom to use


def jackknife_covariance(jac, r, clusters):
    """Leave-one-record-out (delete-one-cluster jackknife) covariance of a least-squares estimate, linearised.

    With J (n x p) and r (n) the scaled Jacobian and residuals at the estimate (r = (model -
    data)/sigma, J = dr/dz) and each residual's record ``clusters`` (n labels), the
    Gauss-Newton estimate from there is z + Delta, Delta = -(J^T J)^-1 J^T r, and without
    record g's rows it is z - (J^T J - J_g^T J_g)^-1 (J^T r - J_g^T r_g): one Gauss-Newton
    step, exact for a linear model. Their difference delta_g gives

        V = (G - 1)/G sum_g (delta_g - mean delta)(delta_g - mean delta)^T

    over the G records. (At an exact optimum J^T r = 0 and delta_g = (J^T J - J_g^T J_g)^-1
    J_g^T r_g; the general form also holds where the fit's sigmas were widened after it
    converged, or it stopped short of J^T r = 0.)

    Why: the Gauss-Newton covariance s^2 (J^T J)^-1 takes every residual as independent with
    the sigma it was given. A record's residuals are not: a drop test's 1e5 samples share one
    model error, and a drill-off test's six window statistics share its beat phase and
    whatever the model leaves out. What the fit absorbs of such a per-record error shows in
    how the estimate moves when that record is left out.

    Returns (p, p): NaN throughout with fewer than ``JACKKNIFE_MIN_RECORDS`` records (the
    jackknife cannot say); a parameter that some record alone determines (leaving it out
    leaves J^T J - J_g^T J_g singular along that parameter) has infinite variance, the
    others their jackknife variance.
    """
    jac = np.asarray(jac, float)
    r = np.asarray(r, float)
    clusters = np.asarray(clusters)
    labels = np.unique(clusters)
    p = jac.shape[1]
    if labels.size < JACKKNIFE_MIN_RECORDS:
        return np.full((p, p), np.nan)
    jtj = jac.T @ jac
    gradient = jac.T @ r
    full_step = -np.linalg.solve(jtj, gradient)
    deltas = []
    undetermined = np.zeros(p, bool)
    scale = np.outer(np.sqrt(np.diag(jtj)), np.sqrt(np.diag(jtj)))
    for g in labels:
        rows = clusters == g
        jg = jac[rows]
        reduced = jtj - jg.T @ jg
        # The reduced matrix's null space, relative to the full one's scale: the parameter
        # combinations that nothing but record g informs.
        w, v = np.linalg.eigh(reduced / scale)
        null = w <= 1e-12 * w.max()
        if null.any():
            undetermined |= np.abs(v[:, null]).max(axis=1) > 1e-6
            step = -np.linalg.pinv(reduced) @ (gradient - jg.T @ r[rows])
        else:
            step = -np.linalg.solve(reduced, gradient - jg.T @ r[rows])
        deltas.append(step - full_step)
    deltas = np.asarray(deltas)
    centred = deltas - deltas.mean(axis=0)
    cov = (labels.size - 1) / labels.size * centred.T @ centred
    cov[undetermined, :] = np.inf
    cov[:, undetermined] = np.inf
    return cov


class StandardErrors(NamedTuple):
    """Variances of z = log(p / start) (shape (p,) each), the correlation matrix (p, p), and the warnings."""

    gauss_newton: np.ndarray
    jackknife: np.ndarray
    correlation: np.ndarray
    warnings: list


def standard_errors(jac, r, clusters, free: tuple, s2_floor: float = 0.0) -> StandardErrors:
    """Gauss-Newton's and the jackknife's variances at the optimum (J, r scaled by the sigmas).

    s^2 = max(r^T r / (n - p), ``s2_floor``): a floor of 1 where the sigmas already model an
    error the residuals may not shrink (the roughness). A rank-deficient J^T J gives infinite
    variances and a warning naming it; the warnings also name parameters that one record
    alone determines, a jackknife that says more than twice the Gauss-Newton error, and too
    few records for a jackknife.
    """
    warnings = []
    p = len(free)
    jtj = jac.T @ jac
    dof = max(r.size - p, 1)
    s2 = max(float(r @ r) / dof, s2_floor)
    rank = np.linalg.matrix_rank(jtj)
    if rank < p:
        warnings.append(f"J^T J has rank {rank} < {p} free parameters: some combination is not "
                        "identifiable from these data; its standard errors are infinite")
        cov = np.full((p, p), np.inf)
        var = np.diag(cov)
        return StandardErrors(var, var, np.full((p, p), np.nan), warnings)
    cov = s2 * np.linalg.inv(jtj)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    var_gn = np.diag(cov)
    var_jk = np.diag(jackknife_covariance(jac, r, clusters))
    alone = [name for i, name in enumerate(free) if np.isinf(var_jk[i])]
    optimistic = [name for i, name in enumerate(free) if np.isfinite(var_jk[i]) and var_jk[i] > 4 * var_gn[i]]
    if np.isnan(var_jk).all():
        warnings.append(f"fewer than {JACKKNIFE_MIN_RECORDS} records: the standard errors are Gauss-Newton's "
                        "alone, which take every residual as independent")
    if alone:
        warnings.append(f"{', '.join(alone)}: one record alone determines it (leaving that record out leaves it "
                        "undetermined), so its jackknife standard error is infinite: add records that inform it")
    if optimistic:
        warnings.append("the records disagree with one another more than their residual sigmas say: for "
                        + ", ".join(optimistic) + " the leave-one-record-out (jackknife) standard error is "
                        "more than twice the Gauss-Newton one, and is the one reported")
    return StandardErrors(var_gn, var_jk, corr, warnings)
