"""Levenberg-Marquardt for the fit: the optax step, and the pass that owns its state and rules.

The loss is L(z) = 1/2 r(z)^T r(z), residuals in units of their sigmas. A pass repeats

    step  = -(J^T J + lambda diag(J^T J))^-1 J^T r,  scaled down as a whole to |step|_inf <= max_step
    z_try = z + step;  accept if L(z_try) < L(z), else reject

with Nielsen's damping schedule (Nielsen 1999; Madsen, Nielsen & Tingleff 2004, eq. 2.21): on an
accepted step of gain ratio rho (achieved over predicted decrease) lambda x max(1/3, 1 - (2 rho - 1)^3)
and nu = 2; on a rejected one lambda x nu and nu x 2, so a run of rejections climbs 2, 8, 64, ...
instead of 4, 16, 64, ...; lambda never below ``DAMPING_FLOOR``.

and stops on the first of its rules (:func:`levenberg_marquardt`), each a statistical statement
where the sigmas are honest: a predicted or an achieved gain in 1/2 chi^2 below what moves the
parameters by a small fraction of a standard error is nothing to go on.

The model is the caller's: ``evaluate(z, jacobian) -> (r, J or None, info)``. A pass returns
its end as an :class:`LMPass` and changes nothing else.
"""

from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

__all__ = ["LMState", "LMPass", "scale_by_levenberg_marquardt", "levenberg_marquardt"]


# Marquardt's damping is relative to diag(J^T J); below 1e-9 it changes no step (the fit's J^T J spans
# ~1e6 in its eigenvalues), while a damping left at 1e-14 after many good steps took ten rejections
# in a row to climb back (issue 34).
DAMPING_FLOOR = 1e-9


class LMState(NamedTuple):
    damping: jax.Array
    nu: jax.Array  # Nielsen's factor for the next rejection: 2 after an accepted step, doubled per rejection


def scale_by_levenberg_marquardt(initial_damping: float = 1e-3,
                                 max_step: float = math.inf) -> optax.GradientTransformationExtraArgs:
    """Levenberg-Marquardt as an optax transformation.

    ``update(grads, state, params, *, hessian, improved, gain_ratio=None)`` turns the loss gradient
    g = J^T r into the step -(J^T J + lambda diag(J^T J))^-1 g, scaled down as a whole
    (its direction kept) where its largest component exceeds ``max_step``. ``improved``
    (did the last step lower the loss?) and ``gain_ratio`` (its achieved over its predicted
    decrease; None: 1/3 as the factor) adapt lambda by Nielsen's schedule (the module's
    docstring), never below ``DAMPING_FLOOR``.
    """

    def init(params):
        del params
        return LMState(jnp.asarray(initial_damping, jnp.float64), jnp.asarray(2.0, jnp.float64))

    def update(grads, state, params=None, *, hessian, improved=True, gain_ratio=None, **_):
        del params
        shrink = (jnp.asarray(1.0 / 3.0) if gain_ratio is None
                  else jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * jnp.asarray(gain_ratio, jnp.float64) - 1.0) ** 3))
        damping = jnp.maximum(jnp.where(improved, state.damping * shrink, state.damping * state.nu), DAMPING_FLOOR)
        nu = jnp.where(improved, 2.0, state.nu * 2.0)
        diag = jnp.diag(hessian)
        system = hessian + damping * jnp.diag(jnp.where(diag > 0, diag, 1.0))
        step = -jnp.linalg.solve(system, grads)
        largest = jnp.max(jnp.abs(step))
        step = step * jnp.minimum(1.0, max_step / jnp.maximum(largest, 1e-300))
        return step, LMState(damping, nu)

    return optax.GradientTransformationExtraArgs(init, update)


class LMPass(NamedTuple):
    """The end of one pass: the point, its residuals and Jacobian, the model's ``info`` there, and how it ended.

    ``losses``: 1/2 chi^2 at every point where a Jacobian was taken, in order (the start first).
    ``steps``: the steps tried (accepted or rejected).
    """

    z: jax.Array
    r: np.ndarray
    jac: np.ndarray
    info: dict
    converged: bool
    steps: int
    reason: str
    losses: list


def levenberg_marquardt(evaluate: Callable, z, *, max_iterations: int, tolerance: float, loss_resolution: float,
                        initial_damping: float, max_step: float, broyden: bool = False,
                        consistency: float = float("inf"),
                        say: Callable[[str], None] = lambda text: None, label: str = "", first: int = 1,
                        deadline: Optional[float] = None,
                        on_accept: Optional[Callable] = None) -> LMPass:
    """One Levenberg-Marquardt pass from z.

    Args:
      evaluate: ``(z, jacobian: bool) -> (r, J, info)``, residuals shape (n,), J shape (n, p)
        (None unless asked), ``info`` the model's own record of the point (returned for the last).
      z: start, shape (p,).
      max_iterations: steps at most.
      tolerance: stop where Gauss-Newton's predicted decrease is below ``tolerance`` x loss (and
        1e-3), or where both the relative decrease and the largest step component are below it.
      loss_resolution: stop at an accepted step that gains less than this in 1/2 chi^2, or a
        rejected one that changes it by less: a statistically insignificant change either way.
      initial_damping, max_step: of :func:`scale_by_levenberg_marquardt`.
      broyden: trial points are evaluated with ``jacobian="cheap"``: the model returns the rows
        it can afford (forward mode) and NaN for the rest (its secant rows, p simulations each).
        At an accepted point those rows come from Broyden's rank-one update of the last
        Jacobian; a true Jacobian is evaluated again where a step is rejected on an updated
        one, where a rule would stop on one, and at the end of the pass.
      consistency: reject a step whose residuals move away from the Gauss-Newton model's prediction by
        more than ``consistency`` x |J s| + 2 (in sigmas), |r(z + s) - r(z) - J s|, as though the loss
        had risen: the response jumped (a test's simulation switched to another of the cycles that
        coexist at its operating point, a cliff in the loss), and a step across a jump is no
        descent on the branch the pass is on. inf: no such check.
      say: where the log goes, a line at a time; ``label`` heads it, and its steps are
        numbered from ``first`` (the passes of one fit continue one count). Each step's line ends
        with the time so far and a bound on the pass's remaining time (its steps left at the
        mean time per step).
      deadline: ``time.monotonic()`` after which no further step is tried: the pass ends, not
        converged, with reason "the time limit" (``FitOptions.time_limit_s``).
      on_accept: called as ``on_accept(z, loss)`` at the start and at every accepted point: the
        caller's record of the best point so far (what an interrupted fit writes).

    The rules, in the order they are checked:

    1. the predicted gain is below the tolerance: nothing left to gain (on chaotic tests the
       loss is noisy at that level; with unit sigmas a gain of 1e-3 moves the parameters by
       ~0.05 standard errors);
    2. an accepted step gains less than ``loss_resolution``: on a rough response the
       Gauss-Newton model keeps promising more than the wiggles let it take, and creeping on
       costs a Jacobian per step;
    3. the relative decrease and the step are below the tolerance;
    4. a rejected step within ``loss_resolution`` of the loss: flat (or rough) at this scale;
    5. with ``broyden``, a rejected step on a true Jacobian that promised less than
       ``loss_resolution``: the loss is rough at that scale;
    6. the damping passes 1e6: no direction lowers the loss, the minimum within round-off.
    """
    opt = scale_by_levenberg_marquardt(initial_damping, max_step)
    state = opt.init(z)
    r, jac, info = evaluate(z, True)
    fresh = True  # J was evaluated at z, not updated (broyden)
    loss = 0.5 * float(r @ r)
    losses = [loss]
    improved, gain_ratio = True, None
    converged = False
    tried = 0
    reason = f"{max_iterations} steps"
    say(f"{label}: loss {loss:.6g} (1/2 chi^2)")
    started = time.monotonic()
    if on_accept is not None:
        on_accept(z, loss)

    def timing() -> str:
        spent = time.monotonic() - started
        left = (max_iterations - tried) * spent / max(tried, 1)
        return f"  [{_clock(spent)} in this pass; at most ~{_clock(left)} more]"

    def refresh():
        # A rule that would stop, or a rejected step, on an updated Jacobian is no verdict on the
        # point: evaluate the Jacobian there, and step again at the same damping.
        nonlocal r, jac, info, fresh, state, improved, gain_ratio
        r, jac, info = evaluate(z, True)
        fresh = True
        say("    (Jacobian evaluated afresh)")
        improved, gain_ratio = True, None  # the next update divides the damping by 3: multiply it by 3 first
        state = state._replace(damping=state.damping * 3.0)

    for _ in range(max_iterations):
        if deadline is not None and time.monotonic() > deadline:
            reason = "the time limit (FitOptions.time_limit_s, --time-limit)"
            break
        grad = jnp.asarray(jac.T @ r)
        hess = jnp.asarray(jac.T @ jac)
        step, state = opt.update(grad, state, z, hessian=hess, improved=improved, gain_ratio=gain_ratio)
        predicted = -float(grad @ step) - 0.5 * float(step @ (hess @ step))
        if improved and predicted < max(tolerance * loss, 1e-3):
            if not fresh:
                refresh()
                continue
            converged, reason = True, "the predicted gain is below the tolerance"
            break
        z_try = optax.apply_updates(z, step)
        tried += 1
        r_try, jac_try, info_try = evaluate(z_try, "cheap" if broyden else False)
        loss_try = 0.5 * float(r_try @ r_try)
        improved = bool(np.isfinite(loss_try) and loss_try < loss)
        why = "the loss would rise"
        if improved and math.isfinite(consistency):
            linear = np.asarray(jac @ np.asarray(step))
            jump = float(np.linalg.norm(r_try - r - linear))
            if jump > consistency * float(np.linalg.norm(linear)) + 2.0:
                improved = False
                why = (f"the residuals jumped {jump:.3g} sigmas from the linear model's prediction "
                       f"(|J s| = {float(np.linalg.norm(linear)):.3g})")
        say(f"  step {first + tried - 1}: loss {loss:.6g} -> {loss_try:.6g}, "
            + ("accepted" if improved else f"rejected ({why}), damping now {float(state.damping):.2g}")
            + timing())
        gain_ratio = (loss - loss_try) / predicted if improved and predicted > 0 else None
        if improved:
            decrease = (loss - loss_try) / max(loss, 1e-300)
            significant = loss - loss_try >= loss_resolution
            small = decrease < tolerance and float(jnp.max(jnp.abs(step))) < 1e3 * tolerance
            z = z_try
            if on_accept is not None:  # before the Jacobian there, which an interrupt may cut short
                on_accept(z, loss_try)
            if broyden and significant and not small:
                # The rows the model could not afford (NaN: its secant rows) by Broyden's rank-one
                # update, J+ = J + (r+ - r - J s) s^T / (s^T s): exact along the step just taken.
                stale = ~np.all(np.isfinite(jac_try), axis=1)
                update = jac + np.outer(r_try - r - jac @ np.asarray(step), np.asarray(step)) / float(step @ step)
                jac = np.where(stale[:, None], update, jac_try)
                r, info, fresh = r_try, info_try, not stale.any()
            else:
                r, jac, info = evaluate(z, True)
                fresh = True
            if not significant:
                losses.append(0.5 * float(r @ r))
                converged, reason = True, f"a gain below {loss_resolution:g} in 1/2 chi^2"
                break
            loss = 0.5 * float(r @ r)
            losses.append(loss)
            if small:
                converged, reason = True, "the relative decrease and the step are below the tolerance"
                break
        elif not fresh:
            refresh()
        elif abs(loss_try - loss) < loss_resolution:
            converged, reason = True, f"a rejected step within {loss_resolution:g} of the loss: flat there"
            break
        elif broyden and predicted < loss_resolution:
            # Rejected on a true Jacobian that promised less than a significant gain: the loss is
            # rough at that scale (the study's compliant tools: wiggles of 0.1-0.5 in 1/2 chi^2),
            # and raising the damping further only shortens the step.
            converged, reason = True, f"a rejected step that promised less than {loss_resolution:g}: rough there"
            break
        elif float(state.damping) > 1e6:
            converged, reason = True, "no direction lowers the loss (damping above 1e6)"
            break
    if not fresh:  # the pass ends where its Jacobian is the model's, for the errors computed from it
        r, jac, info = evaluate(z, True)
    say(f"  {'converged' if converged else 'NOT converged'} at loss {0.5 * float(r @ r):.6g} after {tried} "
        f"step{'s' if tried != 1 else ''}: {reason}")
    return LMPass(z, r, jac, info, converged, tried, reason, losses)


def _clock(seconds: float) -> str:
    """m:ss (or h:mm:ss) of a duration."""
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"
