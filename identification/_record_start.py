"""Each test's simulation started from its record's own measured state (SPEC §5, issue 30).

A lab record sits on the settled motion its history chose, and where cycles coexist (axial
stick-slip at lower speeds) drilljax's steady start plus a kick may settle on another. So the
fit simulates each test from the record's state at a time ``lead_s`` before its steady window:

* Omega, the bit's axial velocity V, the tool deflection's departure from its window mean and its
  rate, from local quadratic (Savitzky-Golay) fits over ``half_width`` samples either side;
* the bit position with the 1x-3x rotor unbalance (thesis Fig. 5.18-5.19) fitted out over the
  whole record beside a linear trend, as the estimators do for the head: at 30 um it would be a
  tenth of the depth of cut in the history;
* the rock surface under each angle (the angular history, ``drilljax.history_from_path``) from
  that bit position against the measured angle over the last three blade passes before the start.

What the record cannot give, the parameters do, so the start moves with them (and is differentiated
with them): the tool's mean compression over the cycle, x = (W_top - R_rp ROP)/k_s (the top mass's
force balance averaged over a cycle, with the measured ROP), to which the measured departure is
added; the parasitic twist TOB0/k_p of steady drilling (the torsion settles in ~10 ms); the head's
speed V + x'. ``params.perturbation`` scales V(0) by (1 + p): the fit's twin runs kick the record's
state as they kicked the steady one. Positions carry any offset; the start is in the frame
theta = 0, U = 0.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from drilljax import History, LabRigState, history_from_path, lab_steady_state
from identification import estimators

__all__ = ["RecordStart", "record_start", "record_state", "start_index_bounds"]

UNBALANCE_HARMONICS = 3
PASSES = 3  # blade passes of record behind the start that the surface is taken over


class RecordStart(NamedTuple):
    """One test's measured start (arrays; a batch has a leading axis).

    omega [rad/s], v [m/s] (bit, down positive), deflection_departure [m] (x minus its window
    mean), deflection_rate [m/s] (x'), rop [m/s] (the window's measured ROP), history: the
    ``drilljax.History`` at the start.
    """

    omega: jax.Array
    v: jax.Array
    deflection_departure: jax.Array
    deflection_rate: jax.Array
    rop: jax.Array
    history: History


def _derivative_and_value(time_s, y, index: int, half_width: int):
    """Value and slope at ``index`` of a least-squares quadratic over index +- half_width."""
    lo, hi = max(0, index - half_width), min(len(y), index + half_width + 1)
    t = time_s[lo:hi] - time_s[index]
    coef = np.polyfit(t, y[lo:hi], 2)
    return float(coef[2]), float(coef[1])


def _deflection(test):
    """The tool deflection series: measured, else head - bit position (the same x), else None."""
    if test.tool_deflection_m is not None:
        return test.tool_deflection_m
    if test.head_position_m is not None:
        return test.head_position_m - test.bit_position_m
    return None


def start_index_bounds(test, blades: int) -> int:
    """The first sample a start can be taken at: the record behind it spans ``PASSES`` blade passes
    (one at least; fewer passes where the record is short)."""
    theta = estimators.rotation_angle(test.time_s, test.omega_rad_s)
    sector = 2 * np.pi / blades
    need = min(PASSES * sector, max(theta[-1] - sector, sector))
    return int(np.searchsorted(np.maximum.accumulate(theta), need * (1 + 1e-6) + 1e-9)) + 1


def record_start(test, index: int, window: slice, *, blades: int, history_cells: int, surface: bool,
                 half_width: int = 10) -> RecordStart:
    """The measured state of ``test`` at sample ``index`` (see the module docstring).

    ``window``: the samples whose means set the ROP and the deflection's mean (the steady window).
    """
    t = test.time_s - test.time_s[0]
    theta = estimators.rotation_angle(t, test.omega_rad_s)
    # The rotor unbalance, locked to the angle, fitted out of the bit position over the whole record.
    weight = np.ones(len(t))
    design = estimators._design(t, theta, weight, UNBALANCE_HARMONICS, np)
    coef, _ = estimators._trend_fit(t, theta, test.bit_position_m, weight, UNBALANCE_HARMONICS, np)
    u = test.bit_position_m - design[:, 2:] @ coef[2:]
    omega, _ = _derivative_and_value(t, test.omega_rad_s, index, half_width)
    _, v = _derivative_and_value(t, u, index, half_width)
    x = _deflection(test)
    if x is None:
        departure, rate = 0.0, 0.0
    else:
        level, rate = _derivative_and_value(t, x, index, half_width)
        departure = level - float(np.mean(x[window]))
    wt = np.ones(window.stop - window.start)
    rop = float(estimators.rop_slope(t[window], theta[window], u[window], wt, 0))
    history = history_from_path(theta[:index + 1], u[:index + 1], history_cells, blades, surface=surface,
                                passes=PASSES)
    f = lambda value: jnp.asarray(value, jnp.float64)  # noqa: E731
    return RecordStart(f(omega), f(v), f(departure), f(rate), f(rop), history)


def record_state(params, start: RecordStart, rigid_coupling: bool):
    """The drilljax ``State`` pieces (mechanical state, history) of ``start`` under ``params``; traced."""
    steady, _, _ = lab_steady_state(params, rigid_coupling)
    v = start.v * (1 + params.perturbation)
    if rigid_coupling:
        x, v_top = jnp.zeros_like(v), v
    else:
        w_top = params.applied_weight_n - params.weight_bottom_n
        x = (w_top - params.rack_pinion_ns_m * start.rop) / params.tool_stiffness_n_m + start.deflection_departure
        v_top = v + start.deflection_rate
    mech = LabRigState(theta=jnp.zeros_like(v), omega=start.omega, twist=steady.twist, u=jnp.zeros_like(v), v=v,
                       v_top=v_top, tool_compression=x)
    return mech, start.history
