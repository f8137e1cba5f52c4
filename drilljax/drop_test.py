"""Drop tests of the lab rig (thesis §5.2.2, Fig. 5.7-5.9; SPEC §5).

A drop starts from rest at t = 0 with the bit off bottom and the pump off (no
hydraulic force, WOB = TOB = 0), the tool holding the bottom weight
(x = -W_bot/k_s). Two kinds:

* ``"head"``: the motor head alone on the rack, M_top V_top' = W_top - R_rp V_top;
  the recorded position is the head's. It identifies R_rp.
* ``"string"``: everything, drill pipe in the cell seal: the variant-2 axial
  equations (``lab_rig.derivatives``) with WOB = 0; the recorded position is the
  bit's. It identifies R_seal given R_rp (and sees the tool's k_s and R_d).

Explicit Euler with the simulator's dt, as a ``lax.scan``: differentiable and
vmappable like ``simulate``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax

from drilljax import lab_rig

DROP_KINDS = ("head", "string")


def _initial(params, kind: str, rigid_coupling: bool) -> lab_rig.LabRigState:
    zero = jnp.zeros_like(jnp.asarray(params.mass_top_kg, jnp.float64))
    x0 = zero if (rigid_coupling or kind == "head") else -params.weight_bottom_n / params.tool_stiffness_n_m
    return lab_rig.LabRigState(zero, zero, zero, zero, zero, zero, x0)


def _rates(params, state, kind: str, rigid_coupling: bool):
    if kind == "head":
        accel = (lab_rig.top_weight_n(params) - params.rack_pinion_ns_m * state.v_top) / params.mass_top_kg
        zero = jnp.zeros_like(accel)
        # The head's position is carried in ``u`` for a head drop.
        return lab_rig.LabRigState(zero, zero, zero, state.v_top, accel, accel, zero)
    zero = jnp.zeros_like(state.v)
    return lab_rig.derivatives(params, state, zero, zero, rigid_coupling, hydraulic_force=0.0)


@functools.partial(jax.jit, static_argnames=("kind", "n_steps", "save_every", "rigid_coupling"))
def simulate_drop(params, *, kind: str, dt_s: float, n_steps: int, save_every: int = 1,
                  rigid_coupling: bool = False):
    """Position [m] (down positive, 0 at release) every ``save_every`` steps from t = 0.

    Args:
      params: ``LabRigParams`` (masses, W_top via applied_weight_n - weight_bottom_n,
        W_bot, R_rp, R_seal, k_s, R_d are used).
      kind: ``"head"`` or ``"string"``.

    Returns:
      (t [s], position [m]), each of shape (n_steps // save_every,).
    """
    if kind not in DROP_KINDS:
        raise ValueError(f"drop kind must be one of {DROP_KINDS}, got {kind!r}")
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), params)
    state = _initial(params, kind, rigid_coupling)

    def euler(_, s):
        r = _rates(params, s, kind, rigid_coupling)
        return jax.tree_util.tree_map(lambda x, dx: x + dt_s * dx, s, r)

    def block(s, _):
        return lax.fori_loop(0, save_every, euler, s), s.u

    n = n_steps // save_every
    _, position = lax.scan(block, state, None, length=n)
    return jnp.arange(n) * (save_every * dt_s), position
