"""The numerics rules that are not the range of a single key.

- The angular history (SPEC §2) needs at most one cell crossing per step:
  :func:`history_limits`, with the headroom ``_SPEED_FACTOR`` for the bit's
  peak speed during slip.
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


def history_limits(omega_rad_s: float, dt_s: float, blades: int, history_cells: int) -> dict:
    """The "at most one history-cell crossing per step" rule (SPEC §2).

    A step rotates at most about ``1.5 * omega_rad_s * dt_s`` [rad]; one cell is
    ``2 pi/(blades * history_cells)`` [rad] wide. Returns a dict with ``ok`` (the
    rule holds), ``max_history_cells`` (largest K accepted at this dt, 0 if none)
    and ``max_dt_s`` (largest dt accepted at this K) [s].
    """
    def ok(dt, k):
        return not (_SPEED_FACTOR * omega_rad_s * dt > 2.0 * math.pi / (blades * k))

    k_max = int(math.floor(2.0 * math.pi / (blades * _SPEED_FACTOR * omega_rad_s * dt_s)))
    while k_max > 0 and not ok(dt_s, k_max):  # guard the floor against round-off
        k_max -= 1
    while ok(dt_s, k_max + 1):
        k_max += 1
    dt_max = 2.0 * math.pi / (blades * history_cells * _SPEED_FACTOR * omega_rad_s)
    while not ok(dt_max, history_cells):
        dt_max = math.nextafter(dt_max, 0.0)
    return {"ok": ok(dt_s, history_cells), "max_history_cells": k_max, "max_dt_s": dt_max}
