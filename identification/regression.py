"""Closed-form identification of the bit-rock parameters from drill-off averages (thesis §5.2.1).

In full contact the averages of a drill-off test lie on two straight lines in the
depth of cut d (SPEC §1, thesis eq. 3.3-3.4 with every contact function at 1):

    WOB = m1 d + b1,   m1 = ζ ε a,      b1 = a l σ
    TOB = m2 d + b2,   m2 = ε a² / 2,   b2 = a² γμ l σ / 2

Ordinary least squares on each line, then eq. 5.1-5.4:

    σ = b1/(a l)   (5.1)     γμ = 2 b2/(a² l σ) = 2 b2/(a b1)   (5.2)
    ε = 2 m2/a²    (5.3)     ζ = m1/(ε a) = a m1/(2 m2)         (5.4)

and the E-S diagram (eq. 2.9-2.14): E = 2 TOB/(a² d), S = WOB/(a d), friction line
E = E0 + γμ S with E0 = (1 - β) ε, β = γμ ζ = b2 m1/(b1 m2), cutting point (S, E) = (ζε, ε).

Uncertainty: the covariance of each line's (slope, intercept) is the OLS one,
s² (XᵀX)⁻¹ with s² = RSS/(n - 2). The two lines are separate fits on the same d.
By default their residuals are treated as independent (WOB comes from the load
cell, TOB from the torque cell or the motor current: separate sensors), so the
4 x 4 covariance of (m1, b1, m2, b2) is block diagonal. With a common error in d
the residuals correlate; ``cross_covariance="estimated"`` then uses the exact OLS
cross term s12 (XᵀX)⁻¹ (same X for both lines), s12 = Σ r_w r_t/(n - 2). The
residual correlation is reported either way. Standard errors of the parameters
follow by the delta method, Cov(g) = J Cov(θ) Jᵀ with the analytic Jacobian J of
(ε, ζ, σ, γμ, E0, β) with respect to θ = (m1, b1, m2, b2) (:func:`parameter_jacobian`).
"""

from __future__ import annotations

import dataclasses
import math
import types

import numpy as np

from drilljax import StaticLines, friction_line, parameters_from_lines, specific_energy
from identification._estimates import Estimate, _num, parameter_frame

__all__ = [
    "RegressionError",
    "Estimate",
    "LineFit",
    "RegressionResult",
    "PARAMETER_NAMES",
    "DERIVED_NAMES",
    "fit_line",
    "parameter_values",
    "parameter_jacobian",
    "regress",
    "unphysical_parameters",
    "plot_regression",
    "STRENGTH_MAX_PA",
]

PARAMETER_NAMES = ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu")
DERIVED_NAMES = ("E0_pa", "beta")
_ALL_NAMES = PARAMETER_NAMES + DERIVED_NAMES
CROSS_COVARIANCE = ("independent", "estimated")
# Above any rock: the intrinsic specific energy and the contact stress of the hardest rocks are
# below ~1 GPa (their UCS ~0.4 GPa). Beyond this a unit is wrong (time_s in ms gave 8.8e10 Pa).
STRENGTH_MAX_PA = 1e10
# The signs the model needs (SPEC §4's bounds of [rock]: epsilon, zeta > 0; sigma, gamma_mu >= 0).
# E0 = (1 - beta) epsilon may be negative: Table 5.1's lab rock has beta = gamma_mu zeta = 1.54.
_POSITIVE, _NONNEGATIVE = ("epsilon_pa", "zeta"), ("sigma_pa", "gamma_mu")


class RegressionError(ValueError):
    """The regression cannot be done on these data (too few tests, one d, bad columns...)."""


@dataclasses.dataclass(frozen=True)
class LineFit:
    """OLS straight line y = slope·d + intercept over n tests.

    Attributes:
      slope, intercept: the estimates [y-unit/m, y-unit].
      covariance: (2, 2) covariance of (slope, intercept), s² (XᵀX)⁻¹.
      residuals: y - fitted, shape (n,).
      r2: coefficient of determination 1 - RSS/TSS.
      s2: residual variance RSS/(n - 2) (NaN if n = 2).
      d_mean, sxx: mean of d and Σ(d - d̄)², kept for confidence bands.
    """

    slope: float
    intercept: float
    covariance: np.ndarray
    residuals: np.ndarray
    r2: float
    s2: float
    d_mean: float
    sxx: float
    n: int

    @property
    def slope_stderr(self) -> float:
        return float(math.sqrt(self.covariance[0, 0])) if np.isfinite(self.covariance[0, 0]) else math.nan

    @property
    def intercept_stderr(self) -> float:
        return float(math.sqrt(self.covariance[1, 1])) if np.isfinite(self.covariance[1, 1]) else math.nan

    @property
    def dof(self) -> int:
        return self.n - 2

    def predict(self, d) -> np.ndarray:
        return self.slope * np.asarray(d) + self.intercept

    def mean_stderr(self, d) -> np.ndarray:
        """Standard error of the fitted line at d (the confidence band's half-width / t)."""
        d = np.asarray(d, dtype=np.float64)
        return np.sqrt(self.s2 * (1.0 / self.n + (d - self.d_mean) ** 2 / self.sxx))


def fit_line(d, y) -> LineFit:
    """Ordinary least squares y = m d + b (shapes (n,)); centred sums for conditioning."""
    d = np.asarray(d, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = d.size
    d_mean, y_mean = d.mean(), y.mean()
    dc = d - d_mean
    sxx = float(np.dot(dc, dc))
    slope = float(np.dot(dc, y - y_mean) / sxx)
    intercept = float(y_mean - slope * d_mean)
    residuals = y - (slope * d + intercept)
    rss = float(np.dot(residuals, residuals))
    tss = float(np.dot(y - y_mean, y - y_mean))
    s2 = rss / (n - 2) if n > 2 else math.nan
    cov = s2 * _xtx_inv(n, d_mean, sxx)
    r2 = 1.0 - rss / tss if tss > 0 else (1.0 if rss == 0 else math.nan)
    return LineFit(slope, intercept, cov, residuals, r2, s2, float(d_mean), sxx, n)


def _xtx_inv(n, d_mean, sxx) -> np.ndarray:
    """(XᵀX)⁻¹ for X = [d, 1], in the (slope, intercept) order."""
    return np.array([[1.0 / sxx, -d_mean / sxx], [-d_mean / sxx, 1.0 / n + d_mean**2 / sxx]])


def parameter_values(theta, radius_m, wearflat_length_m) -> np.ndarray:
    """(ε, ζ, σ, γμ, E0, β) from θ = (m1, b1, m2, b2), eq. 5.1-5.4 and 2.14; shape (6,)."""
    m1, b1, m2, b2 = (float(x) for x in theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = parameters_from_lines(StaticLines(m1, b1, m2, b2), radius_m, wearflat_length_m)
        e0, beta = friction_line(types.SimpleNamespace(**p))
    return np.array([p[name] for name in PARAMETER_NAMES] + [e0, beta], dtype=np.float64)


def parameter_jacobian(theta, radius_m, wearflat_length_m) -> np.ndarray:
    """Analytic Jacobian ∂(ε, ζ, σ, γμ, E0, β)/∂(m1, b1, m2, b2), shape (6, 4).

    With γμ = 2 b2/(a b1), ζ = a m1/(2 m2), β = b2 m1/(b1 m2) and
    E0 = 2 m2/a² - 2 b2 m1/(a² b1).
    """
    m1, b1, m2, b2 = (float(x) for x in theta)
    a, l = radius_m, wearflat_length_m
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = a * m1 / (2 * m2)
        gamma_mu = 2 * b2 / (a * b1)
        beta = b2 * m1 / (b1 * m2)
        return np.array([
            # m1                    b1                              m2               b2
            [0.0, 0.0, 2 / a**2, 0.0],  # epsilon
            [a / (2 * m2), 0.0, -zeta / m2, 0.0],  # zeta
            [0.0, 1 / (a * l), 0.0, 0.0],  # sigma
            [0.0, -gamma_mu / b1, 0.0, 2 / (a * b1)],  # gamma_mu
            [-2 * b2 / (a**2 * b1), 2 * b2 * m1 / (a**2 * b1**2), 2 / a**2, -2 * m1 / (a**2 * b1)],  # E0
            [b2 / (b1 * m2), -beta / b1, -beta / m2, m1 / (b1 * m2)],  # beta
        ])


@dataclasses.dataclass(frozen=True, eq=False)
class RegressionResult:
    """Result of :func:`regress`.

    Attributes:
      parameters: {"epsilon_pa", "zeta", "sigma_pa", "gamma_mu", "E0_pa", "beta"} -> Estimate (SI).
      covariance: (6, 6) delta-method covariance in :data:`PARAMETER_NAMES` + :data:`DERIVED_NAMES` order.
      theta_covariance: (4, 4) covariance of (m1, b1, m2, b2).
      wob_line: WOB-d fit (m1 [N/m], b1 [N]); tob_line: TOB-d fit (m2 [N m/m], b2 [N m]).
      radius_m, wearflat_length_m: a and l used.
      test_ids, depth_of_cut_m, wob_n, tob_nm: the data, shape (n,).
      specific_energy_pa, drilling_strength_pa: per-test E and S [Pa], shape (n,).
      residual_correlation: correlation of the WOB and TOB residuals.
      cross_covariance: "independent" or "estimated" (module docstring).
      warnings: notes on the data (non-physical signs, n = 2...).
      unphysical: the names among :data:`PARAMETER_NAMES` + :data:`DERIVED_NAMES` whose values
        are non-finite, of a sign the model excludes, or beyond :data:`STRENGTH_MAX_PA`
        (:func:`unphysical_parameters`); each is explained in ``warnings``.
    """

    parameters: dict
    covariance: np.ndarray
    theta_covariance: np.ndarray
    wob_line: LineFit
    tob_line: LineFit
    radius_m: float
    wearflat_length_m: float
    test_ids: tuple
    depth_of_cut_m: np.ndarray
    wob_n: np.ndarray
    tob_nm: np.ndarray
    specific_energy_pa: np.ndarray
    drilling_strength_pa: np.ndarray
    residual_correlation: float
    cross_covariance: str
    warnings: tuple
    unphysical: tuple = ()

    @property
    def n_tests(self) -> int:
        return len(self.test_ids)

    def value(self, name: str) -> float:
        return self.parameters[name].value

    def stderr(self, name: str) -> float:
        return self.parameters[name].stderr

    def to_frame(self):
        """The parameters as a DataFrame: index ``parameter`` (the rock's four, E0_pa, beta), columns value, stderr."""
        return parameter_frame(self.parameters)

    def rock_parameters(self) -> dict:
        """{epsilon_pa, zeta, sigma_pa, gamma_mu} -> value, for ``Config.with_params``."""
        return {name: self.parameters[name].value for name in PARAMETER_NAMES}

    @property
    def cutting_point(self) -> tuple:
        """(S, E) = (ζ ε, ε) [Pa]: the E-S point of pure cutting."""
        eps, zeta = self.value("epsilon_pa"), self.value("zeta")
        return zeta * eps, eps

    def to_json_dict(self) -> dict:
        """The SPEC §6 ``regression.json`` layout (NaN/inf become null when written by drilljax.outputs)."""
        w, t = self.wob_line, self.tob_line
        s_cut, e_cut = self.cutting_point
        return {
            "method": "OLS on WOB-d and TOB-d, thesis eq. 5.1-5.4; delta-method standard errors",
            "parameters": {name: self.parameters[name].to_json() for name in PARAMETER_NAMES},
            "lines": {
                "m1": Estimate(w.slope, w.slope_stderr).to_json(),
                "b1": Estimate(w.intercept, w.intercept_stderr).to_json(),
                "m2": Estimate(t.slope, t.slope_stderr).to_json(),
                "b2": Estimate(t.intercept, t.intercept_stderr).to_json(),
                "cov_m1_b1": _num(w.covariance[0, 1]),
                "cov_m2_b2": _num(t.covariance[0, 1]),
                "r2_wob": _num(w.r2),
                "r2_tob": _num(t.r2),
                "units": {"m1": "N/m", "b1": "N", "m2": "N m/m", "b2": "N m"},
            },
            "es_diagram": {
                "E0_pa": self.parameters["E0_pa"].to_json(),
                "beta": self.parameters["beta"].to_json(),
                "cutting_point": {"S_pa": _num(s_cut), "E_pa": _num(e_cut)},
                "tests": [
                    {"test_id": tid, "S_pa": _num(s), "E_pa": _num(e)}
                    for tid, s, e in zip(self.test_ids, self.drilling_strength_pa, self.specific_energy_pa,
                                         strict=True)
                ],
            },
            "residuals": [
                {"test_id": tid, "depth_of_cut_m": _num(d), "wob_n": _num(rw), "tob_nm": _num(rt)}
                for tid, d, rw, rt in zip(self.test_ids, self.depth_of_cut_m, w.residuals, t.residuals,
                                          strict=True)
            ],
            "residual_correlation": _num(self.residual_correlation),
            "cross_covariance": self.cross_covariance,
            "covariance": {"names": list(_ALL_NAMES),
                           "matrix": [[_num(x) for x in row] for row in self.covariance]},
            "n_tests": self.n_tests,
            "radius_m": self.radius_m,
            "wearflat_length_m": self.wearflat_length_m,
            "warnings": list(self.warnings),
            "unphysical": list(self.unphysical),
        }


def unphysical_parameters(values) -> list:
    """(name, reason) for each of (ε, ζ, σ, γμ, E0, β) = ``values`` that no rock can have.

    Non-finite values; ε or ζ <= 0, σ or γμ < 0 (the bounds SPEC §4 puts on ``[rock]``); ε or σ
    above :data:`STRENGTH_MAX_PA`. A negative E0 (β > 1) is not among them: Table 5.1's rock has one.
    """
    out = []
    for name, value in zip(_ALL_NAMES, values, strict=True):
        unit = " Pa" if name.endswith("_pa") else ""
        if not math.isfinite(value):
            out.append((name, f"{name} = {value} is not finite"))
        elif name in _POSITIVE and not value > 0:
            out.append((name, f"{name} = {value:.6g}{unit} is not positive"))
        elif name in _NONNEGATIVE and value < 0:
            out.append((name, f"{name} = {value:.6g}{unit} is negative"))
        elif name in ("epsilon_pa", "sigma_pa") and value > STRENGTH_MAX_PA:
            out.append((name, f"{name} = {value:.6g} Pa is above {STRENGTH_MAX_PA:g} Pa, beyond any rock (time_s "
                              "in ms, or positions or depths of cut in another unit?)"))
    return out


def _column(frame, name):
    values = np.asarray(frame[name], dtype=np.float64)
    if not np.all(np.isfinite(values)):
        i = int(np.flatnonzero(~np.isfinite(values))[0])
        raise RegressionError(f"column {name!r} row {i} is not finite")
    return values


def regress(summary_frame, radius_m: float, wearflat_length_m: float, *,
            cross_covariance: str = "independent") -> RegressionResult:
    """OLS on WOB-d and TOB-d and the parameters of eq. 5.1-5.4 with delta-method errors.

    Args:
      summary_frame: one row per test with ``wob_n`` [N], ``tob_nm`` [N m] and
        ``depth_of_cut_m`` [m] (or ``depth_of_cut_mm``), optional ``test_id``: the
        frame :func:`identification.data.load_drilloff_summary` or
        ``DrilloffDataset.summary_frame()`` returns.
      radius_m: bit radius a [m].
      wearflat_length_m: total wearflat length l [m] (SPEC §1).
      cross_covariance: "independent" (default) or "estimated" (module docstring).

    Returns:
      :class:`RegressionResult`.

    Raises:
      RegressionError: fewer than 2 tests, a single depth of cut, missing or
        non-finite columns, non-positive a or l.
    """
    if cross_covariance not in CROSS_COVARIANCE:
        raise RegressionError(f"cross_covariance must be one of {CROSS_COVARIANCE}, got {cross_covariance!r}")
    a, l = float(radius_m), float(wearflat_length_m)
    if not (a > 0 and l > 0 and math.isfinite(a) and math.isfinite(l)):
        raise RegressionError(f"radius_m and wearflat_length_m must be positive, got {a!r} and {l!r}")
    for name in ("wob_n", "tob_nm"):
        if name not in summary_frame:
            raise RegressionError(f"the summary has no {name!r} column")
    if "depth_of_cut_m" in summary_frame:
        d = _column(summary_frame, "depth_of_cut_m")
    elif "depth_of_cut_mm" in summary_frame:
        d = _column(summary_frame, "depth_of_cut_mm") * 1e-3
    else:
        raise RegressionError("the summary has no 'depth_of_cut_m' (or 'depth_of_cut_mm') column")
    wob, tob = _column(summary_frame, "wob_n"), _column(summary_frame, "tob_nm")
    n = d.size
    if n < 2:
        raise RegressionError(f"the regression needs at least 2 tests (3 for standard errors), got {n}")
    if np.ptp(d) <= 1e-12 * max(np.abs(d).max(), 1e-300):
        raise RegressionError("every test has the same depth of cut: the lines are undetermined")
    ids = (tuple(str(x) for x in summary_frame["test_id"]) if "test_id" in summary_frame
           else tuple(str(i) for i in range(n)))

    wline, tline = fit_line(d, wob), fit_line(d, tob)
    for line, what in ((wline, "WOB"), (tline, "TOB")):
        # eq. 5.3-5.4 divide by the slopes (epsilon = 2 m2/a^2, zeta = m1/(epsilon a)); a flat line
        # means the data do not show cutting (a constant torque channel, a frozen sensor)
        if not line.slope > 0:
            source = summary_frame.attrs.get("source") if hasattr(summary_frame, "attrs") else None
            raise RegressionError(f"{source + ': ' if source else ''}{what} does not grow with the depth of cut "
                                  f"(slope {line.slope:.4g}); eq. 5.1-5.4 need {what} rising with d: check the "
                                  f"{what} channel")
    theta = np.array([wline.slope, wline.intercept, tline.slope, tline.intercept])
    cov_theta = np.zeros((4, 4))
    cov_theta[:2, :2] = wline.covariance
    cov_theta[2:, 2:] = tline.covariance
    rw, rt = wline.residuals, tline.residuals
    denom = math.sqrt(float(np.dot(rw, rw) * np.dot(rt, rt)))
    rho = float(np.dot(rw, rt) / denom) if denom > 0 else math.nan
    if cross_covariance == "estimated" and n > 2:
        cross = float(np.dot(rw, rt)) / (n - 2) * _xtx_inv(n, wline.d_mean, wline.sxx)
        cov_theta[:2, 2:] = cross
        cov_theta[2:, :2] = cross.T

    values = parameter_values(theta, a, l)
    jac = parameter_jacobian(theta, a, l)
    with np.errstate(invalid="ignore"):
        cov = jac @ cov_theta @ jac.T
    stderr = np.sqrt(np.where(np.diag(cov) >= 0, np.diag(cov), np.nan))
    parameters = {name: Estimate(float(v), float(s))
                  for name, v, s in zip(_ALL_NAMES, values, stderr, strict=True)}

    with np.errstate(divide="ignore", invalid="ignore"):
        e_pa, s_pa = specific_energy(wob, tob, d, a)
    notes = []
    if n == 2:
        notes.append("only 2 tests: the lines pass through both points; standard errors are undefined")
    labels = ("WOB slope", "WOB intercept", "TOB slope", "TOB intercept")
    for name, label, value in zip(("m1", "b1", "m2", "b2"), labels, theta, strict=True):
        if not value > 0:
            notes.append(f"{label} {name} = {value:.6g} is not positive: the full-contact law (eq. 5.1-5.4) "
                         f"gives non-physical parameters; are all tests in full contact?")
    if np.any(d <= 0):
        notes.append("some tests have d <= 0: their E and S are undefined")
    flagged = unphysical_parameters(values)
    if flagged:
        notes.append(f"unphysical result ({', '.join(name for name, _ in flagged)}): "
                     f"{'; '.join(reason for _, reason in flagged)}; these are no rock's parameters: check the data "
                     "and their units before using them")
    return RegressionResult(
        parameters=parameters, covariance=cov, theta_covariance=cov_theta, wob_line=wline, tob_line=tline,
        radius_m=a, wearflat_length_m=l, test_ids=ids, depth_of_cut_m=d, wob_n=wob, tob_nm=tob,
        specific_energy_pa=np.asarray(e_pa, dtype=np.float64),
        drilling_strength_pa=np.asarray(s_pa, dtype=np.float64),
        residual_correlation=rho, cross_covariance=cross_covariance, warnings=tuple(notes),
        unphysical=tuple(name for name, _ in flagged),
    )


# ---------------------------------------------------------------- plot


def _t_quantile(dof: int, level: float = 0.975) -> float:
    from scipy import stats  # a dependency of jax

    return float(stats.t.ppf(level, dof))


def plot_regression(result: RegressionResult, frame=None):
    """Three panels: WOB-d and TOB-d with the fitted lines and their 95 % confidence bands; E-S diagram.

    Args:
      result: from :func:`regress`.
      frame: the summary frame that was regressed (optional; the points are taken
        from ``result``, which holds the same data).

    Returns:
      a matplotlib Figure (close it with ``matplotlib.pyplot.close``).
    """
    import matplotlib.pyplot as plt  # no matplotlib.use(): never switch a notebook's backend

    d = result.depth_of_cut_m
    ids = result.test_ids
    if frame is not None and "test_id" in frame:
        ids = tuple(str(x) for x in frame["test_id"])
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), constrained_layout=True)
    span = max(float(np.ptp(d)), 1e-12)
    grid = np.linspace(max(d.min() - 0.1 * span, 0.0), d.max() + 0.1 * span, 200)
    dof = result.wob_line.dof
    tq = _t_quantile(dof) if dof >= 1 else math.nan
    panels = (
        (axes[0], result.wob_line, result.wob_n, "WOB [N]", "m1", "b1", "N/mm", "N", 1e-3, 1.0),
        (axes[1], result.tob_line, result.tob_nm, "TOB [N·m]", "m2", "b2", "N·m/mm", "N·m", 1e-3, 1.0),
    )
    for ax, line, y, ylabel, m_name, b_name, m_unit, b_unit, m_scale, b_scale in panels:
        fitted = line.predict(grid)
        ax.plot(d * 1e3, y, "o", color="C0", label="tests")
        label = (f"fit: {m_name} = {line.slope * m_scale:.4g} ± {line.slope_stderr * m_scale:.2g} {m_unit}, "
                 f"{b_name} = {line.intercept * b_scale:.4g} ± {line.intercept_stderr * b_scale:.2g} {b_unit}"
                 f"\nR² = {line.r2:.4f}")
        ax.plot(grid * 1e3, fitted, "-", color="C1", label=label)
        if np.isfinite(tq) and np.isfinite(line.s2):
            half = tq * line.mean_stderr(grid)
            ax.fill_between(grid * 1e3, fitted - half, fitted + half, color="C1", alpha=0.25,
                            label="95 % confidence band")
        ax.set_xlabel("depth of cut d [mm]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_title("WOB vs d (eq. 5.1, 5.4)")
    axes[1].set_title("TOB vs d (eq. 5.2, 5.3)")

    ax = axes[2]
    s_mpa, e_mpa = result.drilling_strength_pa * 1e-6, result.specific_energy_pa * 1e-6
    ok = np.isfinite(s_mpa) & np.isfinite(e_mpa)
    s_cut, e_cut = (x * 1e-6 for x in result.cutting_point)
    e0 = result.value("E0_pa") * 1e-6
    gm = result.value("gamma_mu")
    zeta = result.value("zeta")
    s_hi = max(float(s_mpa[ok].max()) if ok.any() else s_cut, s_cut) * 1.08
    s_lo = min(float(s_mpa[ok].min()) if ok.any() else s_cut, s_cut) * 0.92
    ax.plot(s_mpa[ok], e_mpa[ok], "o", color="C0", label="tests")
    sg = np.linspace(s_lo, s_hi, 100)
    ax.plot(sg, e0 + gm * sg, "-", color="C1",
            label=f"friction line E = E0 + γμ S\nE0 = {e0:.4g} ± {result.stderr('E0_pa') * 1e-6:.2g} MPa, "
                  f"γμ = {gm:.4g} ± {result.stderr('gamma_mu'):.2g}")
    if np.isfinite(zeta) and zeta > 0:
        sc = np.linspace(0.0, s_hi, 50)
        ax.plot(sc, sc / zeta, "--", color="0.5", label=f"cutting locus E = S/ζ (ζ = {zeta:.4g})")
    ax.plot([s_cut], [e_cut], "*", color="C3", markersize=14,
            label=f"cutting point (ζε, ε) = ({s_cut:.4g}, {e_cut:.4g}) MPa")
    for tid, s, e in zip(ids, s_mpa, e_mpa, strict=False):
        if np.isfinite(s) and np.isfinite(e) and len(ids) <= 12:
            ax.annotate(str(tid), (s, e), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("drilling strength S = WOB/(a d) [MPa]")
    ax.set_ylabel("specific energy E = 2 TOB/(a² d) [MPa]")
    ax.set_title(f"E-S diagram (eq. 2.9-2.14), β = γμζ = {result.value('beta'):.3g}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig
