"""Gradient-based identification through the simulator (``drilljax fit``).

Every drill-off test is simulated with the variant-2 rig model at its own applied
weight, speed, pressure and flow (one compiled function for the whole dataset,
sharded over devices), and every drop test with the same equations
(``drilljax.simulate_drop``). One joint weighted least-squares loss

    L(z) = 1/2 sum_i r_i(z)^2,   r_i = (simulated_i - measured_i) / sigma_i

is minimised over the free parameters, mapped to stay positive as
p = p_start exp(z), by Levenberg-Marquardt steps written as an optax gradient
transformation (``scale_by_levenberg_marquardt``).

Residuals: per drill-off test its WOB, TOB and ROP and, where the files carry the tool
deflection, that deflection's detrended standard deviation over the window (the axial
vibration's spread on its limit cycle; the spread's growth, which measures the unknown
start rather than the rig, is not compared) and, where they carry the head position, the
head's vibration about its trend and 1x-3x unbalance harmonics (the top mass moves by ~
k_s/(M_top w^2) times the deflection, which the spreads alone leave on a valley of k_s
against R_d; offsets cancel); per drop test the position curve, simulated under the
rig's own weights (SPEC §5: W_top the drop's manifest ``weight_n`` if given, else
``rig.weight_top_n``; never the drilling load ``operation.applied_weight_n``). The
simulated features come from the simulated series sampled like the data (the same
sampling step, WOB and current averaged over each sample interval as a DAQ does; each
test's data are compared over their own steady window. Each test is simulated from its
record's own measured state ``FitOptions.lead_s`` before that window
(``FitOptions.start = "record"``, :mod:`identification._record_start`), so that it runs on the
cycle the record is on where several coexist, and its window lines up with the record's in time;
with ``start = "steady"`` it starts from drilljax's steady state, settles for
``FitOptions.settle_s`` and is averaged over ``FitOptions.phase_windows`` shifted windows. Both
sides are Hann-weighted (``FitOptions.window_taper``; the "measured" values in the report are
these weighted averages, not the loader's flat ones) and reduced by the loaders' own estimators
(``identification.estimators``: ROP with the 1x-6x angle harmonics fitted out, TOB by eq. B.4
from the RMS current where the data give current), so every estimator bias is the same on both
sides and cancels.

Passes: Levenberg-Marquardt (:func:`levenberg_marquardt`), which rejects a step whose residuals
jump off the Gauss-Newton prediction (``FitOptions.consistency``: the loss has cliffs where a
coexisting cycle ends). The first pass runs twice from the start (``FitOptions.jacobian =
"both"``): with forward-mode tangents (``jax.jacfwd``, memory independent of the simulated time;
a secant where the tangent is non-finite or disagrees with the secant) and with robust secants
(``FitOptions.secant = "robust"``: both one-sided slopes over ``secant_step``, the gentler at a
jump); the fit goes on from the end with the lower 1/2 chi^2, with secants. Which test used which
Jacobian is reported; nothing is silent. The second pass weighs each residual group by the sigma
of its residuals at the first pass's end; the sigmas are estimated again at each pass's end and
the pass repeated while some group's shrinks below half (``FitOptions.reweight_rounds``).

Valley: after the second pass, where k_s and R_d are both free, a grid of their products by
``FitOptions.valley_*_factors`` about the end, the other free parameters conditioned on each point by
one Gauss-Newton step (:func:`valley_search`); where its lowest point beats the end by more than
``valley_margin`` in 1/2 chi^2, a pass from there, and the lower end is kept.

Chaos: twin runs (from the record's state) with the start kick changed by 1e-6 and by 1e-7 measure how much
each test's features depend on the start. That spread is added to the residual
sigmas; a test whose spread exceeds ``chaos_limit`` and does not shrink with the
kick is chaotic and excluded, at the start or at the optimum (then the fit is repeated
once without it); the fit refuses if too few remain or if that recurs. Where that
happens above ``friction_band_dt_limit_s`` the message says the chaos may be an
integration artifact (it is on the rigid tool).

Standard errors: the largest of two or three, per parameter (each is reported).
- Gauss-Newton: J^T J at the optimum, with each residual group's sigma re-estimated from
  its own residuals (and no less than each drill-off residual's beat-phase scatter, the
  part of the data's error that the sensor noise does not show), so cov(z) = s^2 (J^T J)^-1
  and stderr(p) = p stderr(z).
- The leave-one-record-out jackknife (:func:`jackknife_covariance`): how far the estimate
  moves when one drill-off or drop test is left out. Gauss-Newton takes every residual as
  independent; a record's residuals share its model error (a drop's 1e5 samples, a test's
  beat phase and what the integrator and the model leave out), which the fit absorbs into
  the parameters, most into those the data pin weakly (k_s, R_d).
- After a valley search, half the largest offset of each parameter over the grid points whose
  1/2 chi^2, evaluated again at the final sigmas, is within ``valley_width_loss`` of the final
  point's (:func:`valley_stderr`): the other basins the data do not reject, which no local
  curvature sees.

At the end every test is also run from drilljax's steady start, and a test whose ROP or axial
features differ by more than ``COEXISTING_LIMIT`` is reported ``coexisting``
(:func:`_settled_motion_rows`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Optional

import jax.numpy as jnp
import numpy as np

from drilljax import friction_band_dt_limit_s
from identification._estimates import Estimate
from identification._features import FEATURES
from identification._lm import LMState, levenberg_marquardt, scale_by_levenberg_marquardt
from identification._operating_point import FitError, drop_weight_n, fitted_config, median_test
from identification._options import FitOptions
from identification._problem import Chaos, FitProblem
from identification._record_start import RecordStart, record_start, record_state, start_index_bounds
from identification._report import FitResult, record_rows
from identification._standard_errors import JACKKNIFE_MIN_RECORDS, jackknife_covariance, standard_errors
from identification._valley import ValleySearch, valley_search, valley_stderr

__all__ = ["FIT_PARAMETERS", "ROCK_PARAMETERS", "FEATURES", "FitError", "FitOptions", "FitProblem", "FitResult",
           "Chaos", "JACKKNIFE_MIN_RECORDS", "LMState", "default_free", "drop_weight_n", "fit",
           "jackknife_covariance", "levenberg_marquardt", "median_test", "scale_by_levenberg_marquardt",
           "RecordStart", "record_start", "record_state", "start_index_bounds", "ValleySearch", "valley_search",
           "valley_stderr"]

FIT_PARAMETERS = ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu", "tool_stiffness_n_m", "tool_damping_ns_m",
                  "rack_pinion_ns_m", "seal_ns_m")
ROCK_PARAMETERS = FIT_PARAMETERS[:4]


def _chaotic(spread, shrink, options: FitOptions):
    """Chaotic: moved beyond ``chaos_limit`` by the kick, and by no less than a third of that by a ten times
    smaller kick (a smooth response would move ten times less)."""
    return (spread > options.chaos_limit) & (shrink > 0.3)


def _friction_band_advice(config) -> str:
    limit = friction_band_dt_limit_s(config.params, config.settings.rigid_coupling)
    if config.settings.method == "euler" and config.dt_s > limit:
        return (f" Note: numerics.method = \"euler\" at numerics.dt_s = {config.dt_s:g} s is above {limit:.2g} s, "
                "the explicit-Euler stability limit inside the friction contact band "
                "(drilljax.friction_band_dt_limit_s); where the bit vibrates through V = 0 this chaos may be "
                "an integration artifact (on the rigid tool it is): use numerics.method = \"imex-switch\" "
                "(the lab default).")
    return (" Such chaos can be the rig's own: the rigid tool at 1900 N, 31.41 rad/s is chaotic in the "
            "continuous model (docs/integration.md); fit tests from a regular range of weights.")


def default_free(dataset, drops, config) -> tuple:
    """What the data can inform: the rock with drill-off tests; R_rp/R_seal with head/string drops; the tool
    constants where the files carry the tool deflection or the head position and the tool is compliant.

    Not for tool "none" (no spring) nor "rigid": Table 5.2's 3e7 N/m is a stand-in for a
    stiff connection, not a property to identify. Its deflection is the 300 Hz chatter, which
    informs those constants barely (on the identification study's rigid data, with the flat
    windows from 0 s of an earlier version, they came out -10 % and +180 % at 0.6-1.5 standard
    errors) while their freedom widens every rock parameter's error; give ``free`` explicitly to
    fit them anyway.
    """
    free = list(ROCK_PARAMETERS) if dataset else []
    kinds = {d.kind for d in (drops or [])}
    compliant = not config.settings.rigid_coupling and config.tool != "rigid"
    axial = any(t.tool_deflection_m is not None or t.head_position_m is not None for t in dataset or [])
    if dataset is not None and compliant and axial:
        free += ["tool_stiffness_n_m", "tool_damping_ns_m"]
    if "head" in kinds:
        free.append("rack_pinion_ns_m")
    if "string" in kinds:
        free.append("seal_ns_m")
    return tuple(free)


def _check_request(config, dataset, drops, free) -> tuple:
    """The free parameters, refused before any compute where the data cannot inform them."""
    if config.variant != 2:
        raise FitError("fitting uses the lab-rig model: the config must be variant 2")
    if dataset is None and not drops:
        raise FitError("nothing to fit: give drill-off tests, drop tests or both")
    free = tuple(free) if free else default_free(dataset, drops, config)
    unknown = [f for f in free if f not in FIT_PARAMETERS]
    if unknown:
        raise FitError(f"cannot fit {', '.join(unknown)}; choose among {', '.join(FIT_PARAMETERS)}")
    if config.settings.rigid_coupling and any(f.startswith("tool_") for f in free):
        raise FitError('rig.tool = "none" has no tool spring or damper: do not free tool_stiffness_n_m/'
                       "tool_damping_ns_m")
    if not dataset and any(f in ROCK_PARAMETERS for f in free):
        raise FitError("the rock parameters need drill-off tests: give --drilloff or leave them fixed")
    kinds = {d.kind for d in (drops or [])}
    if "rack_pinion_ns_m" in free and "head" not in kinds and not dataset:
        raise FitError("rack_pinion_ns_m needs head drop tests")
    return free


def _starting_point(problem: FitProblem, config, values: dict, say) -> tuple:
    """z of the start, and its warnings. Two candidates where they differ: the given start (e.g. the
    regression, which assumes full contact and can be far off where the bit vibrates) and the config's
    values; the one that fits the data better."""
    free = problem.free
    z = jnp.zeros(len(free), jnp.float64)
    configured = {name: float(getattr(config.params, name)) for name in free}
    if not any(configured[name] != values[name] for name in free):
        say("start: the config's values")
        return z, []
    z_config = jnp.asarray([math.log(configured[n] / values[n]) for n in free], jnp.float64)
    losses = []
    for candidate in (z, z_config):
        r0, _, _ = problem.residuals(candidate, jacobian=False)
        losses.append(0.5 * float(r0 @ r0) if np.all(np.isfinite(r0)) else math.inf)
    warnings = []
    if losses[1] < losses[0]:
        z = z_config
        warnings.append(f"started from the config's values (loss {losses[1]:.4g}), which fit the data better "
                        f"than the given start (loss {losses[0]:.4g})")
    if losses[1] < losses[0]:
        say(f"start: the config's values (loss {losses[1]:.6g}), which fit the data better than the given "
            f"start, e.g. the regression's (loss {losses[0]:.6g})")
    else:
        say(f"start: the given start, e.g. the regression's (loss {losses[0]:.6g}), which fits the data better "
            f"than the config's values (loss {losses[1]:.6g})")
    return z, warnings


def _exclude_chaotic_at_start(problem: FitProblem, z, options: FitOptions) -> tuple:
    """Twin runs at the start: their spread and the beat's scatter enter every drill-off sigma; chaotic tests
    leave the mask. Returns (excluded test ids, warnings); refuses if too few tests remain."""
    measure = problem.measure_chaos(z)
    if measure is None:
        return [], []
    problem.chaos, problem.phase = measure.absolute, measure.phase
    problem.start_spread = problem.start_scatter(z)
    problem.sigma = {**problem.sigma, "drilloff": np.sqrt(problem.sigma["drilloff"] ** 2 + measure.absolute**2
                                                          + measure.phase**2 + problem.start_spread**2)}
    spread = measure.relative[:, :3].max(axis=1)
    chaotic = _chaotic(spread, measure.shrink, options)
    noisy = [(t.test_id, float(spread[i])) for i, t in enumerate(problem.tests) if 1e-4 < spread[i]]
    excluded = [t.test_id for i, t in enumerate(problem.tests) if chaotic[i]]
    warnings = _start_spread_warnings(problem)
    if noisy:
        warnings.append("sensitive response (a 1e-6 change of the start kick moves the window means by "
                        + ", ".join(f"{tid}: {c:.1e}" for tid, c in noisy)
                        + "); that spread is added to those tests' residual sigmas and to the errors")
    if excluded:
        problem.mask[chaotic] = False
        warnings.append(f"tests {', '.join(excluded)} excluded: chaotic (window means move by more than "
                        f"{options.chaos_limit:g} under a 1e-6 change of the start kick, and no less under "
                        "a ten times smaller one: they are not a function of the parameters)"
                        + _friction_band_advice(problem.config))
        kept = len(problem.tests) - len(excluded)
        if any(f in ROCK_PARAMETERS for f in problem.free) and kept < 3:
            raise FitError(
                f"{len(excluded)} of {len(problem.tests)} drill-off tests are chaotic (window means move "
                f"by up to {spread.max():.1e} under a 1e-6 change of the start kick), leaving {kept}: too "
                "few to fit the rock parameters. Use longer records, other weights or tool, or the "
                "regression (drilljax regress)." + _friction_band_advice(problem.config))
    return excluded, warnings


START_SPREAD_NOTE = 0.005  # a feature's spread over the record starts named in a warning above this (relative)


def _start_spread_warnings(problem: FitProblem) -> list:
    """The warning naming the tests whose features scatter over the record starts
    (``FitOptions.start_leads_s``) by more than :data:`START_SPREAD_NOTE` relative."""
    if problem.start_spread is None:
        return []
    relative = np.where(problem.mask, problem.start_spread, 0.0) / np.maximum(np.abs(problem.measured), 1e-300)
    named = [(t.test_id, FEATURES[int(np.argmax(relative[i]))], float(relative[i].max()))
             for i, t in enumerate(problem.tests) if relative[i].max() > START_SPREAD_NOTE]
    if not named:
        return []
    return ["start-sensitive windows (the features differ between record starts "
            f"{', '.join(f'{v:g}' for v in (problem.options.lead_s, *problem.options.start_leads_s))} s before the "
            "window, FitOptions.start_leads_s): " + ", ".join(f"{tid} ({feat} {v:.1%})" for tid, feat, v in named)
            + "; that spread is added to their sigmas and to the errors. A window that still holds the growth "
            "to a limit cycle does this: a later steady_start_s in the manifest makes it settled"]


def _chaotic_at_optimum(problem: FitProblem, z, options: FitOptions, final: bool) -> tuple:
    """Tests chaotic at the optimum although not at the start: (their ids, their mask row, the largest
    spread). Refuses where that recurs (``final``) or leaves too few tests."""
    kept = problem.mask[:, 0].copy()
    measure = problem.measure_chaos(z)
    problem.chaos, problem.phase = measure.absolute, measure.phase
    spread = measure.relative[:, :3].max(axis=1)
    chaotic = _chaotic(spread, measure.shrink, options) & kept
    late = [t.test_id for i, t in enumerate(problem.tests) if chaotic[i]]
    if late and (final or (any(f in ROCK_PARAMETERS for f in problem.free) and int(kept.sum()) - len(late) < 3)):
        raise FitError(
            f"the fit moved into a chaotic regime: at its optimum tests {', '.join(late)} have window means "
            f"that move by up to {spread[chaotic].max():.1e} under a 1e-6 change of the start kick, so that "
            "optimum is not a reliable estimate. Use longer records, other weights or tool, or the regression."
            + _friction_band_advice(problem.config))
    return late, chaotic, float(spread[chaotic].max()) if late else 0.0


def _roughness_into_sigmas(problem: FitProblem, z, r, jac, info, options: FitOptions) -> tuple:
    """Wiggles at two scales, 0.1 % and 1 % in the parameters (the secant spans 2 %), measured and added
    to the drill-off sigmas, with r and J rescaled to them.

    Returns (roughness or None, r, jac, the floor of s^2, the rough tests, warnings)."""
    rough = problem.roughness(z, info["drilloff_jacobian"]) if problem.tests else None
    if rough is None or not np.any(rough > 0):
        return rough, r, jac, 0.0, [], []
    old = problem.sigma["drilloff"]
    new = np.sqrt(old**2 + rough**2)
    factor = (old / new)[problem.mask]
    r, jac = r.copy(), jac.copy()
    r[:factor.size] *= factor
    jac[:factor.size] *= factor[:, None]
    problem.sigma = {**problem.sigma, "drilloff": new}
    # Rough: a finite pathwise derivative that disagrees with the secant (the first
    # Jacobian's check). Then wiggles, not the data, decide where the optimum lands.
    # (Tests on the secant because their tangents overflowed in the friction band can
    # still have smooth means: the double-strong and soft tools' fits are accurate.)
    ratio = rough[:, :3] / old[:, :3]
    worst = [(problem.tests[i].test_id, float(ratio[i].max())) for i in range(len(problem.tests))
             if problem.mask[i, 0] and problem.secant_reason.get(i, "").startswith("rough")
             and float(ratio[i].max()) > options.rough_limit]
    warnings = []
    if worst:
        warnings.append("NOT RELIABLE: rough response (the forward-mode derivative disagrees with the secant; "
                        "under 0.1-1 % parameter changes the window means wiggle by "
                        + ", ".join(f"{tid}: {v:.1f}" for tid, v in worst)
                        + " residual sigmas); the optimum is one of many local minima and its errors can exceed "
                        "the standard errors, although the measured wiggles are added to those tests' "
                        "sigmas. Check the steady windows (a transient to a limit cycle inside them makes the "
                        "means rough: experiments/fit_window_roughness.py), or use the regression where "
                        "contact is kept")
    # The sigmas now model the roughness: the residuals may not shrink them (s^2 >= 1).
    return rough, r, jac, 1.0, [tid for tid, _ in worst], warnings


VALLEY = ("tool_stiffness_n_m", "tool_damping_ns_m")


def _valley_applies(problem: FitProblem, options: FitOptions) -> bool:
    return (bool(problem.tests) and bool(options.valley_stiffness_factors) and bool(options.valley_damping_factors)
            and set(VALLEY) <= set(problem.free))


def _valley_stage(problem: FitProblem, end, options: FitOptions, say, lm, first: int, out_of_time) -> tuple:
    """The valley search about a pass's end (:func:`valley_search`, ``FitOptions.valley_*``) and, where
    it finds a lower point, a pass from there; the lower end is kept.

    Returns (the end to go on from, the search, its centre z, the steps the extra pass took, its
    ``stopping`` entries, warnings)."""
    free = problem.free
    columns = tuple(free.index(name) for name in VALLEY)
    factors = (options.valley_stiffness_factors, options.valley_damping_factors)
    centre = np.asarray(end.z, np.float64)
    search = valley_search(lambda deltas: problem.residuals_at(centre, deltas), np.asarray(end.r),
                           np.asarray(end.jac), columns, tuple(tuple(math.log(f) for f in fs) for fs in factors),
                           options.valley_margin, stop=out_of_time)
    lowest = int(np.argmin(search.losses))
    say(f"valley search: {len(search.losses)} points over k_s x{min(factors[0]):g}-{max(factors[0]):g} and R_d "
        f"x{min(factors[1]):g}-{max(factors[1]):g} about the end, the other free parameters conditioned on each: "
        f"lowest 1/2 chi^2 {search.losses[lowest]:.6g} (k_s x{math.exp(search.deltas[lowest, columns[0]]):.3g}, "
        f"R_d x{math.exp(search.deltas[lowest, columns[1]]):.3g}) against {search.loss_end:.6g} at the end"
        + ("" if search.best >= 0 else ": none lower by more than FitOptions.valley_margin, the end kept"))
    taken, more, notes = [], 0, []
    if search.best >= 0 and not out_of_time():
        delta = search.deltas[search.best]
        other = lm(centre + delta, label=f"pass from the valley search's lowest point (k_s "
                   f"x{math.exp(delta[columns[0]]):.3g}, R_d x{math.exp(delta[columns[1]]):.3g})", first=first)
        more = other.steps
        loss_other = 0.5 * float(other.r @ other.r)
        moved = loss_other < search.loss_end
        taken.append({"pass": "from the valley search", "converged": other.converged, "steps": other.steps,
                      "reason": other.reason, "taken": moved})
        say(f"valley search: that pass ended at 1/2 chi^2 {loss_other:.6g} against {search.loss_end:.6g}: going "
            f"on from {'its end' if moved else 'the earlier end'}")
        if moved:
            notes.append("the valley search (FitOptions.valley_*) found a lower minimum of the k_s-R_d valley than "
                         f"the passes' end: 1/2 chi^2 {loss_other:.6g} against {search.loss_end:.6g}, at k_s "
                         f"x{math.exp(float(other.z[columns[0]] - centre[columns[0]])):.3g}, R_d "
                         f"x{math.exp(float(other.z[columns[1]] - centre[columns[1]])):.3g} of it; the fit went on "
                         "from there")
            end = other
    return end, search, centre, more, taken, notes


def _valley_width(problem: FitProblem, search, centre, moved: bool, z, r, options: FitOptions) -> tuple:
    """The valley standard errors in z at the final point z (residuals r), and the grid record for fit.json.

    The grid's 1/2 chi^2 were taken at the stage's sigmas and mask; later passes re-estimate both. So the
    points the stage found within ten widths of its lowest loss (and the stage's centre, where the valley
    pass ``moved`` the fit off it: another minimum) are evaluated again at the final point's sigmas, in one
    batch, and those within ``valley_width_loss`` of the final 1/2 chi^2 give :func:`valley_stderr`.
    (Without a move the centre is the same minimum as the end, a few reweighted passes off it.) Returns
    (errors in z, NaN where no point is close; whether a close point lies on the grid's edge; the record)."""
    z = np.asarray(z, np.float64)
    points = np.vstack([centre + search.deltas, centre])
    stage_losses = np.append(search.losses, search.loss_end)
    near = stage_losses <= np.min(stage_losses) + 10 * options.valley_width_loss
    near[-1] = moved
    near &= np.any(np.abs(points - z) > 1e-12, axis=1)  # not the final point itself
    loss_final = 0.5 * float(r @ r)
    final_losses = np.full(len(points), np.inf)
    if near.any():
        res = problem.residuals_at(z, points[near] - z)
        finite = np.all(np.isfinite(res), axis=1)
        final_losses[near] = np.where(finite, 0.5 * np.sum(np.where(np.isfinite(res), res, 0.0) ** 2, axis=1),
                                      np.inf)
    stderr_z = valley_stderr(points - z, final_losses, loss_final, options.valley_width_loss)
    close = final_losses <= loss_final + options.valley_width_loss
    columns = [problem.free.index(name) for name in VALLEY]
    offsets = points[:, columns] - centre[columns]
    bounds = [(math.log(min(f)), math.log(max(f))) for f in (options.valley_stiffness_factors,
                                                              options.valley_damping_factors)]
    edge = bool(np.any(close[:, None] & np.isclose(offsets, [[b[0] for b in bounds]])
                       | close[:, None] & np.isclose(offsets, [[b[1] for b in bounds]])))
    record = {"names": list(problem.free), "stage": "valley search",
              "values": [[float(problem.reference[k] * math.exp(v)) for k, v in enumerate(pt)]
                         for pt in centre + search.deltas],
              "loss": [float(v) if math.isfinite(v) else None for v in search.losses],
              "conditioned": [bool(c) for c in search.conditioned],
              "loss_at_centre": search.loss_end, "moved": moved,
              "loss_final_sigmas": [float(v) if math.isfinite(v) else None for v in final_losses[:-1]],
              "loss_final": loss_final}
    return stderr_z, edge, record


def _unresolved_by_step(problem, relative, limit: float) -> str:
    """The tests (and their worst feature) whose relative step error exceeds ``limit`` in a compared axial
    feature or ``limit`` / 10 in WOB, TOB or ROP, as text; "" if none."""
    bounds = np.where(np.arange(len(FEATURES)) < 3, 0.1 * limit, limit)
    over = problem.mask & (relative > bounds)
    rows = np.flatnonzero(over.any(axis=1))
    return ", ".join(f"{problem.tests[i].test_id} ({FEATURES[int(np.argmax(np.where(over[i], relative[i], 0)))]} "
                     f"{float(np.max(np.where(over[i], relative[i], 0))):.1%})" for i in rows)


def _drop_unresolved(problem, relative, limit: float) -> list:
    """Stop comparing the axial features whose relative step error exceeds ``limit``
    (``FitOptions.unresolved_limit``); the warning names them, per feature."""
    unresolved = problem.mask & (relative > limit)
    unresolved[:, :3] = False  # WOB, TOB and ROP are resolved to ~1e-4 wherever the fit runs at all
    if not unresolved.any():
        return []
    problem.mask = problem.mask & ~unresolved
    parts = []
    for j in np.flatnonzero(unresolved.any(axis=0)):
        rows = np.flatnonzero(unresolved[:, j])
        tests = ", ".join(f"{problem.tests[i].test_id} ({relative[i, j]:.0%})" for i in rows)
        parts.append(f"{FEATURES[j]} of {tests}")
    dt = problem.config.dt_s
    return [f"not compared from the second pass on, the step changing them by more than {limit:.0%} between "
            f"dt and dt/2 (FitOptions.unresolved_limit): " + "; ".join(parts)
            + f". To compare them, fit at a smaller step (--set numerics.dt_s={dt / 4:g}, slower), or check those "
            "records' columns (a feature near zero in the data, e.g. a flat head_position_m, changes by more "
            "than itself)"]


def _sigma_shrink(old: dict, new: dict, mask) -> tuple:
    """The smallest ratio new/old of a residual group's sigma (RMS over the compared tests for each
    drill-off feature; one value per drop kind), and that group's name."""
    ratios = []
    for j, name in enumerate(FEATURES if mask is not None else ()):
        m = mask[:, j]
        if m.any():
            ratios.append((math.sqrt(np.mean(new["drilloff"][m, j] ** 2) / np.mean(old["drilloff"][m, j] ** 2)), name))
    ratios += [(new[kind] / old[kind], f"{kind} drops") for kind in ("head", "string")
               if kind in old and kind in new and old[kind] > 0]
    return min(ratios) if ratios else (1.0, "")


COEXISTING_LIMIT = 0.02  # the steady start's window features this far (relative) from the record start's


def _settled_motion_rows(problem: FitProblem, z, info, rows: list, options: FitOptions) -> list:
    """Which settled motion each test's simulation is on, written into its report row.

    At the optimum every test is also simulated from drilljax's steady start (settled for
    ``settle_s``, windows over the beat) and its ROP and axial features compared with those of the
    run from the record's state: ``steady_start_difference`` (the largest relative difference) and
    ``settled_motion``: "unique" where they agree within :data:`COEXISTING_LIMIT`, else
    "coexisting" (the record's cycle is not the one the steady start reaches: another coexists).
    Returns the warnings (one naming the coexisting tests)."""
    if not problem.tests or options.start != "record":
        return []
    start = {name: float(v) for name, v in zip(problem.free, np.asarray(problem.reference), strict=True)}
    steady = FitProblem(problem.config, problem.tests, None, problem.free,
                        dataclasses.replace(options, start="steady"), start)
    steady.mask = problem.mask
    other, _, _, _ = steady.drilloff(np.asarray(z), jacobian=False)
    problem.simulations += steady.simulations
    here = np.asarray(info["value"]) + problem.step_bias  # the runs' own features (no step correction)
    compared = problem.mask.copy()
    compared[:, :2] = False  # WOB and TOB: set by the weights, the same on every cycle
    relative = np.where(compared, np.abs(other - here) / np.maximum(np.abs(here), 1e-300), 0.0)
    coexisting = []
    for i, row in enumerate(rows):
        difference = float(np.max(relative[i]))
        row["steady_start_difference"] = difference
        row["settled_motion"] = "coexisting" if difference > COEXISTING_LIMIT else "unique"
        if difference > COEXISTING_LIMIT and row.get("test_id") is not None:
            coexisting.append(f"{row['test_id']} ({difference:.1%})")
    if not coexisting:
        return []
    return ["coexisting cycles: from drilljax's steady start the settled motion of "
            + ", ".join(coexisting) + " differs from the record's (ROP or axial features); each test was "
            "simulated from its record's measured state, on the record's cycle (FitOptions.start)"]


def fit(config, dataset=None, drops=None, *, free: Optional[tuple] = None, start: Optional[dict] = None,
        options: FitOptions = FitOptions(), progress: bool = True) -> FitResult:
    """Fit the free parameters of a variant-2 config to drill-off and drop-test data.

    The stages: the start (of two candidates, the better fit); twin runs for chaos and the beat's
    scatter; Levenberg-Marquardt with the initial sigmas (twice, with tangents and with secants,
    the better end kept: ``FitOptions.jacobian``); the integrator's step error taken out; a second
    pass with each residual group's sigma from its residuals; the valley search over k_s and R_d
    (``FitOptions.valley_*``: a pass from its lowest point where that is lower); a chaos check at the optimum (tests
    chaotic there are left out and the pass repeated, once, with a fresh step error); the sigmas
    re-estimated at the end and the pass repeated while they shrink (``FitOptions.reweight_rounds``);
    the roughness into the sigmas; the
    Gauss-Newton and jackknife standard errors; each test's settled motion against the steady
    start; the report.

    Args:
      config: the rig ``Config`` (variant 2): known constants and the starting values
        of everything not in ``start``.
      dataset: ``identification.data.DrilloffDataset`` (or a list of its tests), or None.
      drops: list of ``identification.data.DropTest``, or None.
      free: names from ``FIT_PARAMETERS`` (default: :func:`default_free`).
      start: starting values by name (e.g. the regression estimate); others from the config.
      options: :class:`FitOptions`.
      progress: print the iteration log.

    Returns:
      ``FitResult``.

    Raises:
      FitError: the data cannot identify what was asked.
      KeyboardInterrupt: Ctrl-C or SIGTERM during the passes, re-raised with ``partial_fit`` set to a
        ``FitResult`` of the best point so far (``converged`` False, no standard errors, no rows),
        which ``run_fit`` writes before the command exits.
    """
    free = _check_request(config, dataset, drops, free)
    values = {name: float(getattr(config.params, name)) for name in FIT_PARAMETERS}
    values.update({k: float(v) for k, v in (start or {}).items()})
    problem = FitProblem(config, dataset, drops, free, options, values)
    best = _BestPoint()
    try:
        return _fit(problem, config, values, options, progress, best)
    except KeyboardInterrupt as err:
        if best.z is not None:
            err.partial_fit = best.result(best.problem or problem, config, values)
        raise


class _BestPoint:
    """The fit's best point so far: the lowest loss at the current sigmas (a re-estimate starts a new
    epoch, whose first point replaces the last); what an interrupted fit reports."""

    def __init__(self):
        self.z, self.loss, self.epoch, self.at = None, math.inf, -1, ""
        self.current_epoch, self.label, self.history, self.stopping = 0, "", [], []
        self.problem = None  # the fit's problem, once refined to a smaller step (FitOptions.step_refinements)
        self.live, self.z_start = [], None

    def accept(self, z, loss):
        self.live.append(float(loss))  # this pass's accepted points (its losses reach history at its end)
        if self.current_epoch > self.epoch or loss < self.loss:
            self.z, self.loss, self.epoch, self.at = np.asarray(z).copy(), float(loss), self.current_epoch, self.label

    def result(self, problem, config, values) -> FitResult:
        free = problem.free
        fitted = {name: float(problem.reference[i] * np.exp(float(self.z[i]))) for i, name in enumerate(free)}
        start = values if self.z_start is None else {
            name: values[name] * math.exp(float(self.z_start[i])) for i, name in enumerate(free)}
        parameters = {name: Estimate(value=fitted[name], stderr=math.nan, start=start[name]) for name in free}
        history = list(self.history) + self.live
        note = (f"interrupted: the parameters are the best point so far ({self.at}, 1/2 chi^2 {self.loss:.6g}), "
                "not an optimum; no standard errors or per-test rows. Rerun to finish, or give --time-limit "
                "for a fit that stops by itself with its errors")
        return FitResult(parameters=parameters, fixed={n: values[n] for n in FIT_PARAMETERS if n not in free},
                         correlation=np.full((len(free), len(free)), np.nan), free=free,
                         loss_history=history, converged=False, iterations=max(len(history) - 1, 0),
                         tests=[], drops=[], warnings=[note],
                         fitted_config=fitted_config(problem.config, fitted, problem.tests),
                         simulations=problem.simulations,
                         stopping=[*self.stopping, {"pass": self.label, "converged": False, "steps": 0,
                                                    "reason": "interrupted"}],
                         simulation_start=problem.options.start)


def _fit(problem: FitProblem, config, values: dict, options: FitOptions, progress: bool,
         best: _BestPoint) -> FitResult:
    """fit()'s stages (its docstring), recording the best point in ``best``."""
    free = problem.free
    say = functools.partial(print, flush=True) if progress else (lambda text: None)
    deadline = time.monotonic() + options.time_limit_s if options.time_limit_s is not None else None

    def out_of_time() -> bool:
        return deadline is not None and time.monotonic() > deadline

    def lm(z, label, first=1):
        best.label = label.split(" (")[0]
        end = levenberg_marquardt(lambda zz, jacobian: problem.residuals(zz, jacobian=jacobian), z,
                                  max_iterations=options.max_iterations, tolerance=options.tolerance,
                                  loss_resolution=options.loss_resolution, initial_damping=options.initial_damping,
                                  max_step=options.max_step, broyden=options.broyden,
                                  consistency=options.consistency, say=say, label=label, first=first,
                                  deadline=deadline, on_accept=best.accept)
        best.history += end.losses
        best.live = []
        return end

    z, warnings = _starting_point(problem, config, values, say)
    z_start = best.z_start = np.asarray(z)
    excluded, notes = _exclude_chaotic_at_start(problem, z, options)
    warnings += notes
    # Why each excluded test is out (fit.json's ``exclusions``): chaotic records cannot be matched by
    # one simulated window, so they are left out rather than compared with an ensemble.
    reasons = {tid: "chaotic at the start: its window means from the record's state move under a 1e-6 and a "
                    "1e-7 change of the kick alike" for tid in excluded}
    both = options.jacobian == "both" and bool(problem.tests)
    stopping = best.stopping = []

    def first_passes(tag=""):
        """Pass 1 from the start, and with ``both`` again with secants, the better end kept: (end, its loss
        history, converged, steps)."""
        end = lm(z_start, label=f"pass 1{tag} (initial residual sigmas" + (", forward-mode tangents)" if both else ")"),
                 first=steps_before() + 1)
        stopping.append({"pass": f"pass 1{tag}", "converged": end.converged, "steps": end.steps, "reason": end.reason})
        history, converged, steps = list(end.losses), end.converged, end.steps
        if both and not out_of_time():
            # A second local search from the same start with the other derivative model, and the better end
            # by the same loss: where cycles coexist, forward mode's local tangents keep to the record's
            # cycle, while the secant follows the statistics' trend (FitOptions.jacobian).
            problem.use_secants("the robust secant, the better of the two first passes (FitOptions.jacobian)")
            other = lm(z_start, label=f"pass 1{tag}, again with secants", first=steps_before() + 1)
            stopping.append({"pass": f"pass 1{tag} with secants", "converged": other.converged,
                             "steps": other.steps, "reason": other.reason})
            losses = [0.5 * float(e.r @ e.r) for e in (end, other)]
            say(f"first passes: 1/2 chi^2 {losses[0]:.6g} with forward-mode tangents, {losses[1]:.6g} with "
                f"secants: going on from the {'secants' if losses[1] <= losses[0] else 'tangents'}' end, with secants")
            steps += other.steps
            if losses[1] <= losses[0]:
                history, converged = history + list(other.losses), other.converged
                end = other
            stopping[-2]["taken"], stopping[-1]["taken"] = losses[0] < losses[1], losses[1] <= losses[0]
        return end, history, converged, steps

    def steps_before():
        return sum(entry["steps"] for entry in stopping)

    end, history, converged, steps = first_passes()
    if options.step_correction and problem.tests and not out_of_time():
        # The data are the dt -> 0 limit: take the integrator's step error out of the simulated
        # features (near the optimum, where it is evaluated once) before the second pass.
        problem.step_bias = problem.step_error(end.z)
        relative = np.abs(problem.step_bias) / np.maximum(np.abs(problem.measured), 1e-300)
        for _ in range(options.step_refinements):
            # A step that does not resolve a test at the first passes' end can put its simulation on
            # another cycle than dt -> 0 does, and those passes followed the integrator's cycles there:
            # start them again at half the step.
            unresolved = _unresolved_by_step(problem, relative, options.unresolved_limit)
            if not unresolved or out_of_time():
                break
            coarse = problem.config.dt_s
            problem = best.problem = problem.refined(keep_methods=False)
            best.current_epoch += 1  # losses at another step: not comparable
            warnings.append(f"the step numerics.dt_s = {coarse:g} s does not resolve {unresolved} at the first "
                            f"passes' end (their features change by more than the step limits between dt and "
                            f"dt/2): the fit started again at dt = {problem.config.dt_s:g} s "
                            "(FitOptions.step_refinements), and fitted.toml carries it")
            end, history, converged, more = first_passes(f" at dt = {problem.config.dt_s:g} s")
            steps += more
            problem.step_bias = problem.step_error(end.z)
            relative = np.abs(problem.step_bias) / np.maximum(np.abs(problem.measured), 1e-300)
        problem.start_spread = problem.start_scatter(end.z)  # where the first pass ended, as the step error
        warnings.append(f"step-error correction (features at dt = {problem.config.dt_s:g} s and dt/2, Richardson): "
                        f"up to {relative[:, :3].max():.1e} relative in WOB, TOB and ROP"
                        + (f", {relative[:, 3:].max():.1e} in the axial features" if problem.mask[:, 3:].any()
                           else ""))
        warnings += _drop_unresolved(problem, relative, options.unresolved_limit)
    second_pass = len(history)  # the loss is not comparable across the re-estimate
    if not out_of_time():
        problem.sigma, problem.phase = problem.sigma_from_residuals(end.z, len(free))
        best.current_epoch += 1
        end = lm(end.z, label="pass 2 (each residual group's sigma from its residuals; the loss is on another "
                 "scale)", first=steps + 1)
        stopping.append({"pass": "pass 2", "converged": end.converged, "steps": end.steps, "reason": end.reason})
        history += end.losses
        # Each pass goes on from the last one's end, so the reported point is converged where the
        # last pass converged: a first pass that stopped at its step cap is a stage, not the end.
        converged, steps = end.converged, steps + end.steps
    valley = None
    if _valley_applies(problem, options) and not out_of_time():
        end, search, centre, more, taken, note = _valley_stage(problem, end, options, say, lm, steps + 1,
                                                               out_of_time)
        valley = (search, centre, bool(taken and taken[0]["taken"]))
        stopping += taken
        if taken and taken[0]["taken"]:
            history += end.losses
            converged = end.converged
        steps += more
        warnings += note
    for attempt in range(2 if problem.tests and not out_of_time() else 0):
        # The optimum may sit where the response of some tests is chaotic although the start
        # did not. Exclude those and fit again from there, once; refuse if that recurs or
        # leaves too few tests.
        late, chaotic, worst = _chaotic_at_optimum(problem, end.z, options, final=attempt == 1)
        if not late:
            break
        problem.mask[chaotic] = False
        excluded += late
        reasons.update({tid: "chaotic at the optimum (twin runs from the record's state)" for tid in late})
        warnings.append(f"tests {', '.join(late)} excluded at the optimum and the fit repeated without them: "
                        f"chaotic there (window means move by up to {worst:.1e} under a 1e-6 "
                        "change of the start kick)" + _friction_band_advice(config))
        if options.step_correction:
            problem.step_bias = problem.step_error(end.z)  # the old one was taken with those tests' pull
        problem.sigma, problem.phase = problem.sigma_from_residuals(end.z, len(free))
        best.current_epoch += 1
        end = lm(end.z, label=f"pass again without {', '.join(late)}", first=steps + 1)
        stopping.append({"pass": f"again without {', '.join(late)}", "converged": end.converged, "steps": end.steps,
                         "reason": end.reason})
        history += end.losses
        converged, steps = end.converged, steps + end.steps
    for _ in range(options.reweight_rounds):
        # Iteratively reweighted: the pass's sigmas came from an earlier end point. Where the
        # residuals here are much smaller than the sigmas they were weighted with, the stopping
        # rule fired too early (FitOptions.reweight_rounds); weigh again and repeat the pass.
        if out_of_time():
            break
        sigma, phase = problem.sigma_from_residuals(end.z, len(free))
        ratio, group = _sigma_shrink(problem.sigma, sigma, problem.mask if problem.tests else None)
        if ratio >= options.reweight_limit:
            break
        if options.step_correction and problem.tests:
            problem.step_bias = problem.step_error(end.z)  # taken afresh where the pass ended
            sigma, phase = problem.sigma_from_residuals(end.z, len(free))
        problem.sigma, problem.phase = sigma, phase
        best.current_epoch += 1
        end = lm(end.z, label=f"pass again, the sigmas re-estimated ({group}'s shrank to {ratio:.2f} of the "
                 "pass's)", first=steps + 1)
        stopping.append({"pass": f"again with re-estimated sigmas ({group} x{ratio:.2f})",
                         "converged": end.converged, "steps": end.steps, "reason": end.reason})
        history += end.losses
        converged, steps = end.converged, steps + end.steps
    z = end.z
    valley_z, valley_edge, grid = None, False, None
    timed_out = out_of_time()
    if timed_out:
        converged = False
        warnings.append(f"stopped at the time limit ({options.time_limit_s:g} s, --time-limit) in "
                        f"{stopping[-1]['pass']}: the parameters are the point reached, not an optimum, and the "
                        "stages after the passes (the chaos check at the optimum, the roughness, each test's "
                        "settled motion) were skipped; the standard errors are from its last Jacobian. Give "
                        "more time, or fix parameters (--free) to make each step cheaper")
        rough, r, jac, s2_floor, rough_tests = None, end.r, end.jac, 0.0, []
    else:
        if valley is not None:
            valley_z, valley_edge, grid = _valley_width(problem, *valley, z, end.r, options)
        rough, r, jac, s2_floor, rough_tests, notes = _roughness_into_sigmas(problem, z, end.r, end.jac, end.info,
                                                                              options)
        warnings += notes
    errors = standard_errors(jac, r, end.info["clusters"], free, s2_floor)
    warnings += errors.warnings
    fitted = {name: float(problem.reference[i] * np.exp(float(z[i]))) for i, name in enumerate(free)}
    var_gn, var_jk = errors.gauss_newton, errors.jackknife
    var_valley = np.full(len(free), np.nan) if valley_z is None else np.asarray(valley_z) ** 2
    parameters = {
        name: Estimate(value=fitted[name],
                       stderr=fitted[name] * math.sqrt(np.nanmax([var_gn[i], var_jk[i], var_valley[i]])),
                       start=values[name] * math.exp(float(z_start[i])),
                       stderr_gauss_newton=fitted[name] * math.sqrt(var_gn[i]),
                       stderr_jackknife=fitted[name] * math.sqrt(var_jk[i]),
                       stderr_valley=fitted[name] * math.sqrt(var_valley[i]))
        for i, name in enumerate(free)
    }
    if valley_z is not None:
        wide = [name for i, name in enumerate(free)
                if var_valley[i] > np.nanmax([var_gn[i], var_jk[i]]) and var_valley[i] > 0]
        if wide:
            warnings.append("the valley search found other points the data do not reject (within "
                            f"{options.valley_width_loss:g} in 1/2 chi^2 of the end's): for {', '.join(wide)} the "
                            "valley standard error (half the largest offset over them) exceeds the local ones "
                            "and is the one reported (fit.json's grid)"
                            + ("; one of them is on the grid's edge, so the valley may reach further and the "
                               "error is a lower bound (widen FitOptions.valley_*_factors)" if valley_edge else ""))
    tests, drop_rows, drop_curves, notes = record_rows(problem, end.info, rough, config.params, options.secant,
                                                       options.secant_step)
    warnings += notes
    if not timed_out:
        warnings += _settled_motion_rows(problem, z, end.info, tests, options)
    if not converged:
        last = [entry for entry in stopping if entry.get("taken", True)][-1]  # the pass the result comes from
        warnings.append(f"not converged: the last pass ({last['pass']}) stopped at {last['reason']}")
    return FitResult(parameters=parameters, fixed={name: values[name] for name in FIT_PARAMETERS if name not in free},
                     correlation=errors.correlation, free=free, loss_history=history, converged=converged,
                     iterations=steps, tests=tests, drops=drop_rows, warnings=warnings,
                     fitted_config=fitted_config(problem.config, fitted, problem.tests), drop_curves=drop_curves,
                     excluded=excluded, rough_tests=rough_tests, second_pass_start=second_pass,
                     simulations=problem.simulations, stopping=stopping, exclusions=reasons,
                     simulation_start=options.start, grid=grid)
