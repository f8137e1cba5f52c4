"""The numerics rules that are not the range of a single key.

- The angular history (SPEC §2) needs at most one cell crossing per step:
  :func:`history_limits`, with the headroom ``_SPEED_FACTOR`` for the bit's
  peak speed during slip.
- A run takes at most :data:`MAX_STEPS` steps.
- The state accumulates without bound, so only float64 is accepted:
  :data:`FLOAT32_REASON` says why, in the refusal and in the reference.
"""

from __future__ import annotations

import math

FLOAT32_REASON = (
    "the simulator accumulates the absolute bit angle theta and the axial position U without "
    "bound: after 60 s of table4.1-sim2, theta is about 1277 rad, where float32's spacing is "
    "1.2e-4 rad, comparable to one step's rotation Omega*dt = 2.1e-4 rad and to the history "
    "cell width 2*pi/(n K) = 1.0e-3 rad, so the increment theta += Omega*dt and the depth of "
    "cut lose most of their digits; use float64"
)

# Headroom of the history check: the bit's peak speed in stick-slip exceeds Omega_o.
_SPEED_FACTOR = 1.5

# history_limits reports K up to this (exact in a float64, far above the schema's 2**20); and it
# corrects a division's round-off by at most this many steps (a few ulps are needed).
_MAX_CELLS = 2**52
_ROUND_OFF_STEPS = 8

# The most steps a run may take (numerics.duration_s / numerics.dt_s): at the simulator's 0.1-0.5 us
# per step, days of compute for one run; more is a unit error in dt_s or duration_s, and the bound
# keeps the step count far from the float64 and int64 limits. (The saved samples' memory is checked
# on its own, after this.)
MAX_STEPS = 10**12


def history_limits(omega_rad_s: float, dt_s: float, blades: int, history_cells: int) -> dict:
    """The "at most one history-cell crossing per step" rule (SPEC §2).

    A step rotates at most about ``1.5 * omega_rad_s * dt_s`` [rad]; one cell is
    ``2 pi/(blades * history_cells)`` [rad] wide. Returns a dict with ``ok`` (the
    rule holds), ``max_history_cells`` (largest K accepted at this dt, 0 if none,
    at most ``_MAX_CELLS``) and ``max_dt_s`` (largest dt accepted at this K, inf
    where no finite dt breaks the rule, 0 where none passes it) [s].

    Bounded in time for any positive finite inputs: the estimates come from one
    division each and are then corrected by a few steps only (the round-off of a
    division is a few ulps), so 1e-300 or 1e300 cost what 21.28 does.
    """
    def ok(dt, k):
        return not (_SPEED_FACTOR * omega_rad_s * dt > 2.0 * math.pi / (blades * k))

    step = _SPEED_FACTOR * omega_rad_s * dt_s  # underflows to 0 for a tiny Omega*dt
    k_est = 2.0 * math.pi / (blades * step) if step > 0.0 else math.inf
    if not k_est < _MAX_CELLS:  # inf or beyond: every K a config can give fits
        k_max = _MAX_CELLS
    else:
        k_max = int(math.floor(k_est))
        for _ in range(_ROUND_OFF_STEPS):  # guard the floor against round-off
            if k_max > 0 and not ok(dt_s, k_max):
                k_max -= 1
            elif ok(dt_s, k_max + 1):
                k_max += 1
    denominator = blades * history_cells * _SPEED_FACTOR * omega_rad_s
    dt_max = (2.0 * math.pi / denominator if math.isfinite(denominator)
              else 2.0 * math.pi / (blades * history_cells * _SPEED_FACTOR) / omega_rad_s)
    if math.isfinite(dt_max):
        for _ in range(_ROUND_OFF_STEPS):
            if ok(dt_max, history_cells):
                break
            dt_max = math.nextafter(dt_max, 0.0)
        else:  # 1.5 * omega overflows (omega > 1.2e308): no positive step passes the check
            dt_max = 0.0
    return {"ok": ok(dt_s, history_cells), "max_history_cells": k_max, "max_dt_s": dt_max}
