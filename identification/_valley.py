"""The valley search: a grid over the tool's stiffness and damping, the other free parameters conditioned
on each point, that takes the fit out of a local minimum of the k_s-R_d-epsilon valley (issue 30).

Where axial cycles coexist, the loss over (k_s, R_d) is a landscape of basins with cliffs between them
(a cycle ends, a test jumps to another), and the rock's epsilon moves with them: a stiffer or less
damped tool vibrates more, which lowers the mean ROP, which a softer rock makes up. A local search
(Levenberg-Marquardt) stays in the basin it started in. The search lays a grid of offsets in
z = ln(p / p_ref) of the two tool parameters about the end point and, at each, conditions the others:

    delta_o = -(J_o^T J_o)^-1 J_o^T r(z_end + delta_t)

one Gauss-Newton step in the other free parameters, from the point's own residuals, with the end's
Jacobian J_o (their columns). It keeps, per point, the better of the plain and the conditioned point.
Two batched evaluations of every grid point, no new Jacobian: the rock responds smoothly (the bit-rock
law is linear in epsilon and sigma), the tool does not.

Why conditioned: on the 600 kN/m holdout3 draw 2 (experiments/lab_datasets.py) the fit ended at
k_s -14 %, R_d +56 % with 1/2 chi^2 1014; the truth's is 996. On a plain (k_s, R_d) grid with the rock
held at the end's, no point was below 1014 (1087 at the truth's k_s and R_d); with the rock conditioned,
the point k_s x1.2, R_d x0.6 was at 1002 and the truth's at 998. A probe along the weakest eigenvector
of J^T J found nothing either: the truth lay along the second and third.

The grid also measures how well the data decide: every point within ``width_loss`` of the lowest 1/2 chi^2
is a parameter set the data do not reject at ~2 sigma, and half the largest offset of each parameter
over those points is its valley standard error, which the fit reports where it exceeds the local ones.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

__all__ = ["ValleySearch", "valley_search", "valley_stderr"]


class ValleySearch(NamedTuple):
    """A valley search's grid about the end point z_end.

    deltas: (G, p) offsets in z from z_end of every grid point as evaluated (plain or conditioned,
      the better); losses: (G,) 1/2 chi^2 there (inf where a run failed); loss_end: at z_end;
      best: index of the lowest point, or -1 where none is below ``loss_end - margin``;
      conditioned: (G,) whether the conditioned point was the better.
    """

    deltas: np.ndarray
    losses: np.ndarray
    loss_end: float
    best: int
    conditioned: np.ndarray


def _losses(residuals: np.ndarray) -> np.ndarray:
    finite = np.all(np.isfinite(residuals), axis=1)
    return np.where(finite, 0.5 * np.sum(np.where(np.isfinite(residuals), residuals, 0.0) ** 2, axis=1), np.inf)


def valley_search(residuals_at: Callable, r: np.ndarray, jac: np.ndarray, columns: tuple, steps: tuple,
                  margin: float, stop: Callable[[], bool] = lambda: False) -> ValleySearch:
    """The grid over two parameters about an end point, the others conditioned on each point.

    Args:
      residuals_at: ``deltas (G, p) -> residuals (G, n)`` at z_end + each row (one batch).
      r, jac: residuals (n,) and Jacobian (n, p) at z_end, in units of their sigmas.
      columns: the indices (i, j) in z of the two valley parameters.
      steps: (offsets along i, offsets along j) in z (ln of the factor); the point (0, 0) is left out.
      margin: a point is a candidate where its 1/2 chi^2 is below the end's by more than this.
      stop: asked after the plain batch; True skips the conditioned one (a time limit).
    """
    i, j = columns
    p = jac.shape[1]
    grid = [(a, b) for a in steps[0] for b in steps[1] if (a, b) != (0.0, 0.0)]
    plain = np.zeros((len(grid), p))
    plain[:, i] = [a for a, _ in grid]
    plain[:, j] = [b for _, b in grid]
    r_plain = np.asarray(residuals_at(plain))
    loss_plain = _losses(r_plain)
    others = [k for k in range(p) if k not in (i, j)]
    conditioned = plain.copy()
    if others and not stop():
        rows = np.isfinite(r_plain).all(axis=1)
        solution, *_ = np.linalg.lstsq(jac[:, others], np.where(rows[:, None], r_plain, 0.0).T, rcond=None)
        conditioned[:, others] = -solution.T
        loss_conditioned = _losses(np.asarray(residuals_at(conditioned)))
    else:
        loss_conditioned = np.full(len(grid), np.inf)
    better = loss_conditioned < loss_plain
    deltas = np.where(better[:, None], conditioned, plain)
    losses = np.where(better, loss_conditioned, loss_plain)
    loss_end = 0.5 * float(r @ r)
    lowest = int(np.argmin(losses)) if len(losses) else -1
    best = lowest if lowest >= 0 and losses[lowest] < loss_end - margin else -1
    return ValleySearch(deltas=deltas, losses=losses, loss_end=loss_end, best=best, conditioned=better)


def valley_stderr(offsets: np.ndarray, losses: np.ndarray, loss_final: float, width_loss: float) -> np.ndarray:
    """Each parameter's valley standard error in z: half the largest offset from the final point over the
    points whose 1/2 chi^2 is within ``width_loss`` of the final point's ``loss_final``; NaN where none is
    (the grid's spacing is then no bound: the local errors stand).

    Args:
      offsets: (G, p) the points' offsets in z from the final point; losses: (G,) their 1/2 chi^2 at the
        final point's sigmas.
    """
    offsets = np.atleast_2d(np.asarray(offsets, np.float64))
    close = np.asarray(losses) <= loss_final + width_loss
    if not close.any():
        return np.full(offsets.shape[1], np.nan)
    return 0.5 * np.max(np.abs(offsets[close]), axis=0)
