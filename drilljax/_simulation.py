"""The one public simulation entry, ``simulate(params, settings)``.

A run is explicit Euler (thesis Chapter 4, dt = 1e-5 s by default) of a variant's
equations coupled through the bit-rock law, as a jit-compiled ``lax.scan`` whose
carry holds the mechanical state, the angular history (``drilljax._history``) and
running monitors. The monitors give the SPEC §6 summary at full time resolution
(not from the decimated samples) and record the first fault: a non-finite state,
or a step that crossed more than one history cell.

``simulate`` is written for one parameter set; batch it with ``jax.vmap`` and
differentiate it with ``jax.jacfwd``/``jax.jvp`` (forward mode keeps memory
independent of the number of steps). Called eagerly it also checks the monitors
and raises ``SimulationError`` with the time and the state of the first fault.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from drilljax import _field_string, _integrator, _lab_rig
from drilljax._bit_rock import bit_rock_forces, bit_rock_split, contact_argument
from drilljax._faults import CROSSED_CELLS, NO_FAULT, NON_FINITE, Fault, describe_fault
from drilljax._history import History, advance, previous_position, resting_history, steady_history
from drilljax._parameters import Settings, params_problem

STICK_THRESHOLD = 0.05  # stuck when Omega <= 0.05 Omega_o (SPEC §6)
SEVERITY_THRESHOLD = 0.05  # torsional oscillation when severity >= 0.05
# Codes 5 and 6 came later than 0-4 and are appended so that stored codes keep their meaning.
REGIMES = ("steady", "torsional-oscillation", "stick-slip", "bit-bounce", "stick-slip+bit-bounce",
           "axial-stick-slip", "axial-oscillation")
AXIAL_STICK_THRESHOLD = 0.05  # the bit stands still axially when V <= 0.05 V0 (with d > 0)

# Loop iterations fused per compiled loop trip: amortises the while-loop
# overhead of XLA:CPU (measured in experiments/bench_simulate.py).
_UNROLL = 1


class SimulationError(RuntimeError):
    """A run went non-finite or outran its history; the message says when and in which state."""


class State(NamedTuple):
    """Scan carry of the physics: mechanical state and angular history."""

    mech: NamedTuple
    history: History


class StepOutput(NamedTuple):
    """Per-step outputs: depth of cut d [m], WOB [N], TOB [N m], signed cells crossed."""

    depth_of_cut: jax.Array
    wob: jax.Array
    tob: jax.Array
    crossings: jax.Array


class Monitor(NamedTuple):
    """Running sums over the analysis window and the first fault (all evolving arrays)."""

    step: jax.Array
    count: jax.Array
    sum_t: jax.Array
    sum_u: jax.Array
    sum_tt: jax.Array
    sum_tu: jax.Array
    sum_wob: jax.Array
    sum_tob: jax.Array
    omega_min: jax.Array
    omega_max: jax.Array
    n_stick: jax.Array
    n_bounce: jax.Array
    n_backward: jax.Array
    u_ref: jax.Array
    first_stick_step: jax.Array
    v0: jax.Array
    v_min: jax.Array
    v_max: jax.Array
    n_axial_stick: jax.Array
    wob_ref: jax.Array
    sum_dwob2: jax.Array
    sum_dwob: jax.Array
    x_ref: jax.Array
    sum_x: jax.Array
    sum_xx: jax.Array
    sum_tx: jax.Array
    fault_step: jax.Array
    fault_code: jax.Array
    fault_state: NamedTuple


class Summary(NamedTuple):
    """SPEC §6 summary over the analysis window (full resolution).

    rop_m_s: least-squares slope of U; depth_of_cut_m: 2 pi ROP/Omega_o; wob_n,
    tob_nm: means; omega_min_rad_s, omega_max_rad_s; stick_slip_severity:
    (max - min)/(2 Omega_o); stick_fraction: Omega <= 0.05 Omega_o;
    bit_bounce_fraction: d <= 0; backward_rotation_fraction: Omega < 0;
    first_stick_time_s: first time (whole run) with Omega <= 0.05 Omega_o, NaN if
    none; regime_code: index into ``REGIMES``.

    Axial (SPEC §6), with V0 = d0 Omega_o/(2 pi) the configuration's steady-state ROP
    (the steady state of SPEC §3, ``initial_state``): axial_severity: (max V - min V)/(2 V0);
    axial_stick_fraction: V <= 0.05 V0 while d > 0; wob_std_n: standard deviation
    of the WOB [N]; tool_deflection_std_m: variant 2, the standard deviation of the
    tool compression x about its least-squares line in t [m] (NaN in variant 1).
    """

    rop_m_s: jax.Array
    depth_of_cut_m: jax.Array
    wob_n: jax.Array
    tob_nm: jax.Array
    omega_min_rad_s: jax.Array
    omega_max_rad_s: jax.Array
    stick_slip_severity: jax.Array
    stick_fraction: jax.Array
    bit_bounce_fraction: jax.Array
    backward_rotation_fraction: jax.Array
    first_stick_time_s: jax.Array
    regime_code: jax.Array
    axial_severity: jax.Array
    axial_stick_fraction: jax.Array
    wob_std_n: jax.Array
    tool_deflection_std_m: jax.Array


class Trajectory(NamedTuple):
    """Decimated time series (every ``save_every`` steps, from t = 0), summary and fault.

    All series have shape (n_samples,): t [s], theta [rad], omega [rad/s],
    u [m] and v [m/s] of the bit (down positive), depth_of_cut d [m], wob [N],
    tob [N m]. Variant 2 adds v_top [m/s], tool_compression x [m] and
    head_position [m] (U + x: the head's position up to a constant); they are
    None in variant 1.
    """

    t: jax.Array
    theta: jax.Array
    omega: jax.Array
    u: jax.Array
    v: jax.Array
    depth_of_cut: jax.Array
    wob: jax.Array
    tob: jax.Array
    v_top: Optional[jax.Array]
    tool_compression: Optional[jax.Array]
    head_position: Optional[jax.Array]
    summary: Summary
    fault: Fault


def rig_model(settings: Settings):
    """The rig model of ``settings.variant`` that ``drilljax._integrator`` drives."""
    if settings.variant == 1:
        return _field_string.FieldString()
    return _lab_rig.LabRig(rigid_coupling=settings.rigid_coupling)


def initial_state(params, settings: Settings):
    """(State, d0, V0) at t = 0 for the configured start (SPEC §3)."""
    mech, d0, v0 = rig_model(settings).initial_state(params, settings.start)
    if settings.start == "rest":
        history = resting_history(settings.history_cells)
    else:
        history = steady_history(v0, params.omega_rad_s, settings.history_cells, settings.cell_width_rad)
    return State(mech, history), d0, v0


def step(params, state: State, *, settings: Settings, hold_depth_of_cut):
    """One step of ``settings.method`` (``drilljax._integrator``), (params, state) -> (state, output).

    d = n (U - U_prev) with U_prev from the angular history (eq. 3.5-3.7); a rest
    start holds d = d0 while theta < 2 pi/n (Appendix A). Forces from eq. 3.3-3.11
    as a function of the mechanical state (the history is frozen within the
    step), rates from the rig model; the history then records the move.
    """
    model = rig_model(settings)
    mech, history = state

    def depth_of_cut(m, hist=history):
        u_prev = previous_position(hist, m.theta, settings.cell_width_rad)
        depth = settings.blades * (m.u - u_prev)
        if settings.start == "rest":
            depth = jnp.where(m.theta < settings.sector_rad, hold_depth_of_cut, depth)
        return depth

    def forces(m):
        return bit_rock_forces(params, depth_of_cut(m), m.omega, m.v)

    def linearised(m):  # the history is the past state: cut from G's derivative like the state
        return bit_rock_forces(params, depth_of_cut(m, lax.stop_gradient(history)), m.omega, m.v)

    def rates(m, f):
        return model.rates(params, m, *f)

    def split(m):  # F = A + S(V) B: the wearflat friction's velocity switch Hv apart (imex-switch)
        return bit_rock_split(params, depth_of_cut(m), m.omega, m.v)

    switched = _integrator.Switched(split, lambda m: contact_argument(m.v, params.c1, params.c2), fields=("v",))
    new_mech, (wob, tob) = _integrator.step(settings.method, settings.dt_s, rates, forces, mech,
                                            linearised=linearised, kinematic=model.kinematic, switched=switched,
                                            forced=model.forced)
    history, crossings = advance(
        history,
        mech.theta,
        new_mech.theta,
        mech.u,
        new_mech.u,
        settings.cell_width_rad,
        surface=settings.depth_of_cut == "surface",
    )
    return State(new_mech, history), StepOutput(depth_of_cut(mech), wob, tob, crossings)


def _initial_monitor(mech, v0) -> Monitor:
    zero = jnp.zeros_like(mech.u)
    minus_one = jnp.full((), -1, jnp.int32)
    return Monitor(
        step=jnp.zeros((), jnp.int32),
        count=zero,
        sum_t=zero,
        sum_u=zero,
        sum_tt=zero,
        sum_tu=zero,
        sum_wob=zero,
        sum_tob=zero,
        omega_min=zero + jnp.inf,
        omega_max=zero - jnp.inf,
        n_stick=zero,
        n_bounce=zero,
        n_backward=zero,
        u_ref=zero,
        first_stick_step=minus_one,
        v0=zero + v0,
        v_min=zero + jnp.inf,
        v_max=zero - jnp.inf,
        n_axial_stick=zero,
        wob_ref=zero,
        sum_dwob2=zero,
        sum_dwob=zero,
        x_ref=zero,
        sum_x=zero,
        sum_xx=zero,
        sum_tx=zero,
        fault_step=minus_one,
        fault_code=jnp.zeros((), jnp.int32),
        fault_state=mech,
    )


def _update_monitor(mon: Monitor, params, mech, new_mech, out: StepOutput, settings: Settings) -> Monitor:
    """Fold the step that left ``mech`` into the monitors (window sums, stick, faults)."""
    i = mon.step
    window_start = settings.window_start_step
    in_window = i >= window_start
    w = in_window.astype(mech.u.dtype)
    # Time and position relative to the window start keep the least-squares sums
    # well conditioned however long the run.
    t_rel = (i - window_start).astype(mech.u.dtype) * settings.dt_s
    u_ref = jnp.where(i == window_start, mech.u, mon.u_ref)
    u_rel = mech.u - u_ref
    stuck = mech.omega <= STICK_THRESHOLD * params.omega_rad_s
    axially_stuck = (mech.v <= AXIAL_STICK_THRESHOLD * mon.v0) & (out.depth_of_cut > 0)
    # WOB about its first in-window value, so that the variance does not cancel digits.
    wob_ref = jnp.where(i == window_start, out.wob, mon.wob_ref)
    dwob = out.wob - wob_ref
    # The tool compression likewise about its first in-window value (variant 1: no tool, zero).
    x_abs = getattr(mech, "tool_compression", jnp.zeros_like(mech.u))
    x_ref = jnp.where(i == window_start, x_abs, mon.x_ref)
    x = x_abs - x_ref

    # NaN and inf propagate through a sum: one test per step instead of one per state.
    finite = jnp.isfinite(sum(jax.tree_util.tree_leaves(new_mech)))
    crossed = jnp.abs(out.crossings) > 1
    code = jnp.where(~finite, NON_FINITE, jnp.where(crossed, CROSSED_CELLS, NO_FAULT)).astype(jnp.int32)
    new_fault = (mon.fault_step < 0) & (code > 0)
    select = lambda c, a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)  # noqa: E731

    return Monitor(
        step=i + 1,
        count=mon.count + w,
        sum_t=mon.sum_t + w * t_rel,
        sum_u=mon.sum_u + w * u_rel,
        sum_tt=mon.sum_tt + w * t_rel * t_rel,
        sum_tu=mon.sum_tu + w * t_rel * u_rel,
        sum_wob=mon.sum_wob + w * out.wob,
        sum_tob=mon.sum_tob + w * out.tob,
        omega_min=jnp.where(in_window, jnp.minimum(mon.omega_min, mech.omega), mon.omega_min),
        omega_max=jnp.where(in_window, jnp.maximum(mon.omega_max, mech.omega), mon.omega_max),
        n_stick=mon.n_stick + w * stuck,
        n_bounce=mon.n_bounce + w * (out.depth_of_cut <= 0),
        n_backward=mon.n_backward + w * (mech.omega < 0),
        u_ref=u_ref,
        first_stick_step=jnp.where((mon.first_stick_step < 0) & stuck, i, mon.first_stick_step),
        v0=mon.v0,
        v_min=jnp.where(in_window, jnp.minimum(mon.v_min, mech.v), mon.v_min),
        v_max=jnp.where(in_window, jnp.maximum(mon.v_max, mech.v), mon.v_max),
        n_axial_stick=mon.n_axial_stick + w * axially_stuck,
        wob_ref=wob_ref,
        sum_dwob2=mon.sum_dwob2 + w * dwob * dwob,
        sum_dwob=mon.sum_dwob + w * dwob,
        x_ref=x_ref,
        sum_x=mon.sum_x + w * x,
        sum_xx=mon.sum_xx + w * x * x,
        sum_tx=mon.sum_tx + w * t_rel * x,
        fault_step=jnp.where(new_fault, i, mon.fault_step),
        fault_code=jnp.where(new_fault, code, mon.fault_code),
        fault_state=select(new_fault, new_mech, mon.fault_state),
    )


def regime_code(stick_fraction, bit_bounce_fraction, severity, axial_stick_fraction=0.0, axial_severity=0.0):
    """SPEC §6 regime rule as an index into ``REGIMES`` (works under jit/vmap).

    Precedence: stick-slip+bit-bounce, stick-slip, bit-bounce, axial-stick-slip,
    torsional-oscillation (severity >= 0.05), axial-oscillation (axial severity >= 0.05),
    steady.
    """
    stick = stick_fraction > 0
    bounce = bit_bounce_fraction > 0
    quiet = jnp.where(axial_severity >= SEVERITY_THRESHOLD, 6, 0)
    rest = jnp.where(axial_stick_fraction > 0, 5, jnp.where(severity >= SEVERITY_THRESHOLD, 1, quiet))
    return jnp.where(stick & bounce, 4, jnp.where(stick, 2, jnp.where(bounce, 3, rest))).astype(jnp.int32)


def _summary(mon: Monitor, params, settings: Settings) -> Summary:
    n = mon.count
    slope = (n * mon.sum_tu - mon.sum_t * mon.sum_u) / (n * mon.sum_tt - mon.sum_t**2)
    omega0 = params.omega_rad_s
    severity = (mon.omega_max - mon.omega_min) / (2 * omega0)
    stick = mon.n_stick / n
    bounce = mon.n_bounce / n
    first_stick = jnp.where(
        mon.first_stick_step >= 0, mon.first_stick_step.astype(n.dtype) * settings.dt_s, jnp.nan
    )
    axial_severity = (mon.v_max - mon.v_min) / (2 * mon.v0)
    axial_stick = mon.n_axial_stick / n
    mean_dwob = mon.sum_dwob / n
    wob_std = jnp.sqrt(jnp.maximum(mon.sum_dwob2 / n - mean_dwob**2, 0.0))
    # Residual variance of x about its least-squares line in t: var(x) - cov(t, x)^2/var(t).
    var_t = mon.sum_tt / n - (mon.sum_t / n) ** 2
    var_x = mon.sum_xx / n - (mon.sum_x / n) ** 2
    cov_tx = mon.sum_tx / n - mon.sum_t * mon.sum_x / n**2
    deflection_std = jnp.sqrt(jnp.maximum(var_x - cov_tx**2 / var_t, 0.0))
    if settings.variant == 1:
        deflection_std = jnp.full_like(deflection_std, jnp.nan)
    return Summary(
        rop_m_s=slope,
        depth_of_cut_m=2 * jnp.pi * slope / omega0,
        wob_n=mon.sum_wob / n,
        tob_nm=mon.sum_tob / n,
        omega_min_rad_s=mon.omega_min,
        omega_max_rad_s=mon.omega_max,
        stick_slip_severity=severity,
        stick_fraction=stick,
        bit_bounce_fraction=bounce,
        backward_rotation_fraction=mon.n_backward / n,
        first_stick_time_s=first_stick,
        regime_code=regime_code(stick, bounce, severity, axial_stick, axial_severity),
        axial_severity=axial_severity,
        axial_stick_fraction=axial_stick,
        wob_std_n=wob_std,
        tool_deflection_std_m=deflection_std,
    )


def _as_arrays(params):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), params)


def _init(params, settings: Settings, initial: Optional[State] = None):
    state, d0, v0 = initial_state(params, settings)  # v0: the steady-state ROP, SPEC §6's V0
    if initial is not None:
        # A given start (e.g. a lab record's measured state, identification.record_start): the
        # steady state still gives d0 and V0, the scales of the monitors' thresholds (SPEC §6).
        state = jax.tree_util.tree_map(lambda a, b: jnp.asarray(b, a.dtype), state, initial)
    return (state, _initial_monitor(state.mech, v0)), d0


def _run_blocks(params, carry, d0, settings: Settings, n_blocks: int):
    """Run ``n_blocks`` samples of ``save_every`` steps; return (carry, samples)."""
    one_step = functools.partial(step, settings=settings, hold_depth_of_cut=d0)
    model = rig_model(settings)

    def advance_one(carry):
        state, mon = carry
        new_state, out = one_step(params, state)
        mon = _update_monitor(mon, params, state.mech, new_state.mech, out, settings)
        return (new_state, mon), out

    def one_loop(carry):
        """All save_every steps in one loop, the first step's output kept by selects."""
        def body(i, c):
            inner, (first, sum_wob, sum_tob) = c
            inner, o = advance_one(inner)
            first = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, b, a), first, o)
            return inner, (first, sum_wob + o.wob, sum_tob + o.tob)

        zero = jnp.zeros_like(carry[0].mech.u)
        first = StepOutput(zero, zero, zero, jnp.zeros((), jnp.int32))
        return lax.fori_loop(0, settings.save_every, body, (carry, (first, zero, zero)))

    def first_then_loop(carry):
        """The first step, then a loop of the other save_every - 1."""
        carry, out = advance_one(carry)
        unroll = min(_UNROLL, settings.save_every)

        def accumulate(_, c):
            inner, (sum_wob, sum_tob) = c
            inner, o = advance_one(inner)
            return inner, (sum_wob + o.wob, sum_tob + o.tob)

        if settings.interval_mean_forces:
            carry, sums = lax.fori_loop(1, settings.save_every, accumulate, (carry, (out.wob, out.tob)),
                                        unroll=unroll)
        else:
            carry, sums = lax.fori_loop(1, settings.save_every, lambda _, c: advance_one(c)[0], carry,
                                        unroll=unroll), (out.wob, out.tob)
        return carry, (out, *sums)

    def block(carry, _):
        state = carry[0]
        # At save_every = 2 the loop after the first step has one trip, which XLA inlines, and
        # with two steps in one loop body it copied the history ring twice per block (+40 % per
        # step, tests/test_simulation_hlo.py): there both steps go in one loop. Elsewhere the
        # first-then-loop layout stays, for the programs (and roundings) that every result in
        # results/ and every chaotic cell a test pins were computed with.
        carry, (out, sum_wob, sum_tob) = one_loop(carry) if settings.save_every == 2 else first_then_loop(carry)
        if settings.interval_mean_forces:
            wob, tob = sum_wob / settings.save_every, sum_tob / settings.save_every
        else:
            wob, tob = out.wob, out.tob
        mech = state.mech
        sample = {
            "theta": mech.theta,
            "omega": mech.omega,
            "u": mech.u,
            "v": mech.v,
            "depth_of_cut": out.depth_of_cut,
            "wob": wob,
            "tob": tob,
            **model.outputs(params, mech),
        }
        return carry, sample

    return lax.scan(block, carry, None, length=n_blocks)


def _assemble(params, mon, samples, first_sample: int, settings: Settings) -> Trajectory:
    n = next(iter(samples.values())).shape[-1]
    t = (first_sample + jnp.arange(n)) * (settings.save_every * settings.dt_s)
    return Trajectory(
        t=t,
        theta=samples["theta"],
        omega=samples["omega"],
        u=samples["u"],
        v=samples["v"],
        depth_of_cut=samples["depth_of_cut"],
        wob=samples["wob"],
        tob=samples["tob"],
        v_top=samples.get("v_top"),
        tool_compression=samples.get("tool_compression"),
        head_position=samples.get("head_position"),
        summary=_summary(mon, params, settings),
        fault=Fault(mon.fault_step, mon.fault_code, mon.fault_state),
    )


def _simulate_pure(params, settings: Settings, initial: Optional[State] = None) -> Trajectory:
    params = _as_arrays(params)
    carry, d0 = _init(params, settings, initial)
    (_, mon), samples = _run_blocks(params, carry, d0, settings, settings.n_samples)
    return _assemble(params, mon, samples, 0, settings)


_simulate_jit = jax.jit(_simulate_pure, static_argnums=1)
_init_jit = jax.jit(_init, static_argnums=1)
_blocks_jit = jax.jit(_run_blocks, static_argnums=(3, 4))
_assemble_jit = jax.jit(_assemble, static_argnums=(3, 4))


def _is_tracer(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def _is_traced(tree) -> bool:
    return any(_is_tracer(x) for x in jax.tree_util.tree_leaves(tree))


def simulate(params, settings: Settings, *, progress: bool = False, check: bool = True,
             chunk_samples: int = 0, throw: bool = False, initial: Optional[State] = None) -> Trajectory:
    """Simulate one parameter set; the single public entry (cf. diffrax's ``diffeqsolve``).

    Args:
      params: ``FieldStringParams`` (variant 1) or ``LabRigParams`` (variant 2),
        floats or scalar arrays, SI units. Every field is differentiable. Each concrete field
        is checked before anything runs, as ``drilljax.load_config`` checks its key (a real
        finite scalar in the key's range: masses, inertias, stiffnesses and Ω > 0, dampings
        >= 0): ``ValueError`` naming the field. Traced fields (under ``jit``/``vmap``) are
        checked by ``throw=True`` at run time, or left to ``trajectory.fault``.
      settings: static ``Settings`` (sizes, steps, flags). Changing them
        recompiles; changing parameter values does not.
      progress: show a tqdm bar counting simulated seconds (eager calls only);
        the run is then split into chunks. The result is bit-identical: an eager
        call always runs the same three compiled stages (start, blocks of samples,
        summary), in one chunk or in many, and a scan's trip count does not change
        its compiled body. (One fused program instead gave other roundings, which a
        chaotic run amplified to 381 kN in one WOB sample.)
      check: on an eager call, raise ``SimulationError`` at the first fault
        (non-finite state, or more than one history cell crossed in a step),
        naming its time and state. Under ``jit``/``vmap``/``jacfwd`` the caller
        reads ``trajectory.fault`` instead.
      chunk_samples: samples per chunk when ``progress`` (0: about 1 % of the run).
      throw: under ``jit``/``vmap``/``jacfwd`` too, raise at run time if a traced parameter is
        outside its range or the run faulted (a host callback after the run; JAX wraps the
        ``ValueError`` naming the field, or the ``SimulationError``, the fault and its time, in
        its runtime error). Off by default, as maps, batches and fits read
        ``trajectory.fault`` and go on; the eager ``check`` gives the full message with the state.
      initial: the start ``State`` (mechanical state and angular history, same pytree as
        :func:`initial_state`'s, e.g. a lab record's measured state) instead of the configured
        ``numerics.start``; differentiable like the parameters. Needs ``numerics.start = "steady"``
        (a rest start's first-sector hold has no meaning from a given state). d0 and V0, the
        monitors' scales (SPEC §6), are still the configuration's steady values.

    Returns:
      ``Trajectory`` with samples every ``settings.save_every`` steps.
    """
    if type(params).__name__ not in ("FieldStringParams", "LabRigParams"):
        raise TypeError(f"params must be FieldStringParams or LabRigParams, got {type(params).__name__}")
    expected = "FieldStringParams" if settings.variant == 1 else "LabRigParams"
    if type(params).__name__ != expected:
        raise TypeError(f"variant {settings.variant} needs {expected}, got {type(params).__name__}")
    if initial is not None and settings.start != "steady":
        raise ValueError(f'simulate(initial=...) needs numerics.start = "steady", not {settings.start!r}')
    problem = params_problem(params, skip=_is_tracer)  # the concrete fields, traced or not
    if problem is not None:
        raise ValueError(f"simulate: {problem}")
    if _is_traced(params) or _is_traced(initial):
        trajectory = _simulate_pure(params, settings, initial)
        if throw:
            jax.debug.callback(functools.partial(_throw_on_fault, settings), trajectory.fault.step,
                               trajectory.fault.code, _as_arrays(params))
        return trajectory
    params = _as_arrays(params)
    trajectory = _simulate_chunked(params, settings, chunk_samples, progress=progress, initial=initial)
    if check:
        raise_on_fault(trajectory, settings)
    return trajectory


def _simulate_chunked(params, settings: Settings, chunk_samples: int, *, progress: bool = True,
                      initial: Optional[State] = None) -> Trajectory:
    import contextlib

    from tqdm.auto import tqdm

    total = settings.n_samples
    if progress:
        chunk = chunk_samples or max(1, math.ceil(total / 100))
    else:
        chunk = total
    carry, d0 = _init_jit(params, settings, initial)
    pieces = []
    done = 0
    seconds_per_sample = settings.save_every * settings.dt_s
    # unit_scale turns the sample count into simulated seconds on the bar.
    bar_cm = (tqdm(total=total, unit="s", unit_scale=seconds_per_sample, desc="simulate",
                   bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s simulated [{elapsed}<{remaining}]")
              if progress else contextlib.nullcontext(None))
    with bar_cm as bar:
        while done < total:
            n = min(chunk, total - done)
            carry, samples = _blocks_jit(params, carry, d0, settings, n)
            pieces.append(samples)
            done += n
            if bar is not None:
                if done < total:
                    bar.update(n)
                else:  # drawn once, by the bar's close (an update would draw the 100 % line too)
                    bar.n = total
            if int(carry[1].fault_step) >= 0:
                break  # stop at the chunk that faulted; raise_on_fault reports it
    samples = {k: jnp.concatenate([p[k] for p in pieces]) for k in pieces[0]}
    return _assemble_jit(params, carry[1], samples, 0, settings)


def _throw_on_fault(settings: Settings, step, code, params=None) -> None:
    """``simulate(throw=True)``'s host callback: raise ``ValueError`` naming a parameter out of its
    range (with the fault it caused, if any), else ``SimulationError`` if any member faulted."""
    step, code = np.atleast_1d(np.asarray(step)), np.atleast_1d(np.asarray(code))
    faulted = np.flatnonzero(step >= 0)
    fault = member = None
    if faulted.size:
        i = int(faulted[0])
        member = (i, step.size, faulted.size) if step.size > 1 else None
        fault = Fault(step[i], code[i], None)
    if params is not None:
        leaves = [np.asarray(x) for x in params]
        size = max((x.shape[0] for x in leaves if x.ndim), default=0)  # 0: one parameter set
        for k in range(size) if size else (None,):
            problem = params_problem(type(params)(*(x[k] if x.ndim else x for x in leaves)) if size else params)
            if problem is not None:
                where = f" (member {k} of {size})" if size else ""
                caused = "" if fault is None else (
                    " The run faulted from it: " + describe_fault(fault, settings, member=member, hint=False))
                raise ValueError(f"simulate: {problem}{where}.{caused}")
    if fault is not None:
        raise SimulationError(describe_fault(fault, settings, member=member))


def raise_on_fault(trajectory: Trajectory, settings: Settings) -> None:
    """Raise ``SimulationError`` naming the time and state of the first fault, if any."""
    if int(trajectory.fault.step) >= 0:
        raise SimulationError(describe_fault(trajectory.fault, settings, trajectory=trajectory))


def summary_dict(summary: Summary) -> dict:
    """The SPEC §6 ``summary.json`` mapping (Python floats; None for no stick)."""
    out = {}
    for key, value in summary._asdict().items():
        if key == "regime_code":
            continue
        v = float(value)
        if key == "tool_deflection_std_m" and not np.isfinite(v):
            continue  # variant 1 has no tool
        out[key] = None if (key == "first_stick_time_s" and not np.isfinite(v)) else v
    out["regime"] = REGIMES[int(summary.regime_code)]
    return out
