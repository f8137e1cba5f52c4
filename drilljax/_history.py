"""Angle-indexed circular history of the bit's axial position (SPEC §2).

The depth of cut needs U_prev, the axial position of the previous blade at the
bit's current angle (eq. 3.6-3.7). While the bit sticks, the time delay t_n grows
without bound, so a time-indexed window cannot hold it. This history is indexed
by angle instead: one blade sector 2 pi/n is split into K cells of width
h = 2 pi/(n K); ``cells[k % K]`` holds the axial position at which a blade last
crossed boundary k (angle k h) going forward. A stick of any length therefore
costs no memory, and a step costs one write and one read whatever K is.

Layout (the one SPEC §2 measured at 24-34 ns/step):

* ``index`` kb = floor(theta/h): the boundary just behind the bit.
* ``behind`` L: the previous blade's value at boundary kb, i.e. what ``cells``
  held there before the current blade overwrote it.
* ``ahead`` R: the value at boundary kb + 1, always equal to ``cells[(kb+1) % K]``.
* ``written`` W: the value the current blade last wrote, ``cells[kb % K]``.

U_prev is the linear interpolation in angle between L and R. Each step writes
exactly once, at boundary kb + 1 (the new cut on a forward crossing; R, i.e. no
change, otherwise), then reads exactly once from the *updated* buffer (kb + 2
after a forward crossing, kb - 1 after a backward one). Reading after writing
matters: a read of the carried buffer before its in-place update makes XLA copy
the whole buffer every iteration (SPEC §2: 3.6-10 us/step instead of ~30 ns).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax


class History(NamedTuple):
    """Circular angular history (one blade sector), all fields evolving arrays.

    Attributes:
      cells: (K,) axial position [m] at the last forward crossing of each boundary
        ("delay"), or the rock surface there, the deepest position any blade
        reached ("surface").
      index: () int32, kb = floor(theta/h).
      behind: () L [m]. ahead: () R [m]. written: () W [m].
    """

    cells: jax.Array
    index: jax.Array
    behind: jax.Array
    ahead: jax.Array
    written: jax.Array


def steady_history(v0, omega0, history_cells: int, cell_width_rad: float, dtype=jnp.float64) -> History:
    """History of exact steady drilling one sector back: theta = Omega_o t, U = V0 t, t <= 0.

    Boundary k = j - K (j = 1..K-1) was crossed at t = (j - K) h/Omega_o, so
    ``cells[j] = V0 (j - K) h/Omega_o``; ``cells[0]`` = U(0) = 0 is the current
    blade's cut at theta = 0, and L = -V0 t_n is the previous blade's value there.
    With it d(0) = n (U(0) - L) = 2 pi V0/Omega_o = d0 exactly.
    """
    k = history_cells
    j = jnp.arange(k, dtype=dtype)
    seconds_per_cell = cell_width_rad / omega0
    cells = jnp.where(j == 0, 0.0, v0 * (j - k) * seconds_per_cell).astype(dtype)
    behind = -v0 * k * seconds_per_cell
    return History(
        cells=cells,
        index=jnp.zeros((), jnp.int32),
        behind=jnp.asarray(behind, dtype),
        ahead=cells[1 % k],
        written=cells[0],
    )


def resting_history(history_cells: int, dtype=jnp.float64) -> History:
    """Empty history of a rest start (every cell at U = 0)."""
    zero = jnp.zeros((), dtype)
    return History(jnp.zeros(history_cells, dtype), jnp.zeros((), jnp.int32), zero, zero, zero)


def previous_position(history: History, theta, cell_width_rad):
    """U_prev at the bit angle theta [m]: linear in angle between L and R (eq. 3.6-3.7)."""
    frac = theta / cell_width_rad - history.index.astype(theta.dtype)
    return history.behind + (history.ahead - history.behind) * frac


def advance(history: History, theta_old, theta_new, u_old, u_new, cell_width_rad, *, surface: bool):
    """Record the bit's move from (theta_old, u_old) to (theta_new, u_new).

    A forward crossing of boundary kb + 1 writes the cut there: U at the crossing
    angle, interpolated linearly within the step ("delay"), or the deeper of
    that and the surface already there ("surface": the rock only moves down).
    A backward crossing writes nothing: afterwards U_prev comes from the values
    the most recent forward passes left (SPEC §2).

    Returns:
      (history, crossings): ``crossings`` is the signed number of boundaries the
      step crossed. The layout handles |crossings| <= 1; more is a fault that
      the caller reports (the config refuses dt too large for the cells).
    """
    k = history.cells.shape[0]
    kb = history.index
    new_index = jnp.floor(theta_new / cell_width_rad).astype(jnp.int32)
    crossings = new_index - kb
    forward = crossings >= 1
    backward = crossings <= -1

    boundary = (kb + 1).astype(theta_old.dtype) * cell_width_rad
    dtheta = theta_new - theta_old
    weight = jnp.where(forward, (boundary - theta_old) / jnp.where(forward, dtheta, 1.0), 0.0)
    u_cross = u_old + weight * (u_new - u_old)
    cut = jnp.maximum(history.ahead, u_cross) if surface else u_cross

    # One write, then one read of the updated buffer (see module docstring).
    cells = lax.dynamic_update_slice(
        history.cells, jnp.where(forward, cut, history.ahead)[None], (jnp.mod(kb + 1, k),)
    )
    read_at = jnp.mod(jnp.where(forward, kb + 2, kb - 1), k)
    read = lax.dynamic_index_in_dim(cells, read_at, keepdims=False)
    # Materialise the read before anything downstream: fused into the next step's
    # write, a read at another index would force XLA to copy the buffer.
    cells, read = lax.optimization_barrier((cells, read))

    behind = jnp.where(forward, history.ahead, jnp.where(backward, read, history.behind))
    ahead = jnp.where(forward, read, jnp.where(backward, history.written, history.ahead))
    written = jnp.where(forward, cut, jnp.where(backward, read, history.written))
    index = kb + jnp.clip(crossings, -1, 1)
    return History(cells, index, behind, ahead, written), crossings


def history_from_path(theta, u, history_cells: int, blades: int, *, surface: bool, passes: int = 3) -> History:
    """The history at the end of a recorded path, in the frame where the path ends at theta = 0, U = 0.

    ``theta`` [rad] and ``u`` [m] (down positive), shape (m,), are the bit's angle and axial position
    sampled up to the start (the last sample is the start). Boundary k (angle k h, h = 2 pi/(n K),
    k = -K..0 relative to the end) holds U at the bit's last forward crossing of that angle,
    interpolated linearly in angle between samples; with ``surface`` the deepest U of the crossings
    of that angle modulo the sector over the last ``passes`` sectors (the rock surface, SPEC §2).
    The layout is :func:`steady_history`'s: ``cells[j]`` holds boundary j - K (j >= 1),
    ``cells[0]`` the current blade's cut at 0, L the previous blade's value at boundary 0 and
    R = ``cells[1]``; so d(0) = n (0 - L). For the path theta = Omega t, U = V t it equals
    :func:`steady_history` to round-off.

    NumPy, on the host (a record is data, not a parameter). The path must span at least one
    sector forward (``ValueError`` otherwise). Backward motion is handled as the forward
    envelope: an angle is taken where the running maximum of theta first reached it.
    """
    theta = np.asarray(theta, np.float64)
    u = np.asarray(u, np.float64)
    theta = theta - theta[-1]
    u = u - u[-1]
    forward = np.maximum.accumulate(theta)
    reached = np.flatnonzero(np.diff(forward, prepend=-np.inf) > 0)  # where the envelope rises
    sector = 2.0 * np.pi / blades
    h = sector / history_cells
    available = -(forward[reached][0])  # how far back the path reaches [rad]
    if available < sector * (1 + 1e-9) - 1e-12:
        raise ValueError(f"the path spans {available:.3g} rad forward, less than one blade sector "
                         f"({sector:.3g} rad): too short to fill the history")
    angles = (np.arange(history_cells + 1) - history_cells) * h  # boundaries -K..0
    value = np.interp(angles, forward[reached], u[reached])
    if surface:
        for m in range(1, passes):
            earlier = angles - m * sector
            ok = earlier >= -available
            value = np.where(ok, np.maximum(value, np.interp(earlier, forward[reached], u[reached])), value)
    cells = np.concatenate([value[-1:], value[1:history_cells]])  # boundary 0: U(0) = 0, or the surface there
    return History(
        cells=jnp.asarray(cells),
        index=jnp.zeros((), jnp.int32),
        behind=jnp.asarray(value[0]),
        ahead=jnp.asarray(cells[1 % history_cells]),
        written=jnp.asarray(cells[0]),
    )
