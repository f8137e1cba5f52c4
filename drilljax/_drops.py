"""Drop tests of the lab rig (thesis §5.2.2, Fig. 5.7-5.9; SPEC §5).

A drop starts from rest at t = 0 with the bit off bottom and the pump off (no
hydraulic force, WOB = TOB = 0), the tool holding the bottom weight
(x = -W_bot/k_s). It falls under the rig's own weights, never under the drilling
load: W_top = ``params.weight_top_n`` (config ``rig.weight_top_n``, Table 5.1's
WOB_TOP, 362.47 N; a drop manifest's ``weight_n`` replaces it per drop) and
W_bot = ``params.weight_bottom_n``; ``applied_weight_n`` plays no part. Two kinds:

* ``"head"``: the motor head alone on the rack, M_top V_top' = W_top - R_rp V_top;
  the recorded position is the head's. It identifies R_rp.
* ``"string"``: everything, drill pipe in the cell seal: the variant-2 axial
  equations (``_lab_rig.derivatives``) with WOB = 0, F_hyd = 0 and W_top as above;
  the recorded position is the bit's. It identifies R_seal given R_rp (and sees
  the tool's k_s and R_d).

Each kind is a rig model stepped by ``drilljax._integrator`` (the same step as
``simulate``) inside a ``lax.scan``: differentiable and vmappable like ``simulate``.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jax import lax

from drilljax import _integrator, _lab_rig

DROP_KINDS = ("head", "string")


@dataclasses.dataclass(frozen=True)
class HeadDrop:
    """The motor head alone on the rack: M_top V_top' = W_top - R_rp V_top (a rig model).

    The head's position is carried in the state's ``u`` and its speed in ``v``
    (and ``v_top``), so that every drop records ``u``.
    """

    kinematic = ()

    def initial_state(self, params) -> _lab_rig.LabRigState:
        zero = jnp.zeros_like(jnp.asarray(params.mass_top_kg, jnp.float64))
        return _lab_rig.LabRigState(zero, zero, zero, zero, zero, zero, zero)

    def rates(self, params, state: _lab_rig.LabRigState) -> _lab_rig.LabRigState:
        accel = (params.weight_top_n - params.rack_pinion_ns_m * state.v_top) / params.mass_top_kg
        zero = jnp.zeros_like(accel)
        return _lab_rig.LabRigState(zero, zero, zero, state.v_top, accel, accel, zero)


@dataclasses.dataclass(frozen=True)
class StringDrop:
    """Everything in the cell seal: the variant-2 axial equations with WOB = 0, F_hyd = 0 (a rig model)."""

    rigid_coupling: bool = False
    kinematic = _lab_rig.LabRig.kinematic

    def initial_state(self, params) -> _lab_rig.LabRigState:
        zero = jnp.zeros_like(jnp.asarray(params.mass_top_kg, jnp.float64))
        x0 = zero if self.rigid_coupling else -params.weight_bottom_n / params.tool_stiffness_n_m
        return _lab_rig.LabRigState(zero, zero, zero, zero, zero, zero, x0)

    def rates(self, params, state: _lab_rig.LabRigState) -> _lab_rig.LabRigState:
        zero = jnp.zeros_like(state.v)
        return _lab_rig.derivatives(params, state, zero, zero, self.rigid_coupling, hydraulic_force=0.0,
                                    top_weight=params.weight_top_n)


def drop_model(kind: str, rigid_coupling: bool = False):
    """The rig model of a drop of ``kind`` (``"head"`` or ``"string"``)."""
    if kind not in DROP_KINDS:
        raise ValueError(f"drop kind must be one of {DROP_KINDS}, got {kind!r}")
    return HeadDrop() if kind == "head" else StringDrop(rigid_coupling)


@functools.partial(jax.jit, static_argnames=("kind", "n_steps", "save_every", "rigid_coupling", "method"))
def simulate_drop(params, *, kind: str, dt_s: float, n_steps: int, save_every: int = 1,
                  rigid_coupling: bool = False, method: str = "imex-euler"):
    """Position [m] (down positive, 0 at release) every ``save_every`` steps from t = 0.

    Args:
      params: ``LabRigParams`` (masses, W_top = weight_top_n, W_bot = weight_bottom_n,
        R_rp, R_seal, k_s, R_d are used; applied_weight_n is not). For a drop under
        another weight, ``params._replace(weight_top_n=w)``.
      kind: ``"head"`` or ``"string"``.
      method: the ``drilljax._integrator`` method, as ``simulate``'s. A drop has
        no contact forces: both methods take the explicit Euler step, except that
        imex-euler advances a string drop's tool compression with the new
        velocities, as it does in ``simulate``.

    Returns:
      (t [s], position [m]), each of shape (n_steps // save_every,).
    """
    model = drop_model(kind, rigid_coupling)
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), params)

    def one_step(_, s):
        new, _ = _integrator.step(method, dt_s, lambda m, f: model.rates(params, m), lambda m: (), s,
                                  kinematic=model.kinematic)
        return new

    def block(s, _):
        return lax.fori_loop(0, save_every, one_step, s), s.u

    n = n_steps // save_every
    _, position = lax.scan(block, model.initial_state(params), None, length=n)
    return jnp.arange(n) * (save_every * dt_s), position
