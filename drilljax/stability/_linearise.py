"""The linearisation of steady drilling (SPEC §9, docs/stability.md).

Both variants are x' = f(x, d) with the bit-rock forces of eq. 3.3-3.11 inside f,
and the depth of cut d = n (U(t) - U(t - tau)) (eq. 3.5-3.7) the only place where
the past enters. About exact steady drilling (SPEC §3: d = d0, V = V0, Omega = Omega_o)
the perturbations obey

    dx' = B dx(t) + g dd(t),                                          B = df/dx, g = df/dd
    dd  = n (dU(t) - dU(t - tau0)) + n V0 dtau,   dtau = -(dtheta(t) - dtheta(t - tau0))/Omega_o
        = h . (dx(t) - dx(t - tau0)),          h = n e_U - n (V0/Omega_o) e_theta,  tau0 = 2 pi/(n Omega_o)

(the state-dependent delay tau(t) solves theta(t) - theta(t - tau) = 2 pi/n; its first-order
change is dtau above). B and g are the exact Jacobians, by forward-mode differentiation, of
the very rates and bit-rock law the simulator integrates, so the switches S(d), S(Omega),
S(V) and F(Omega) enter through their slopes at the steady point. The delayed part is of
rank one, g h^T, which makes the characteristic matrix's determinant a scalar equation
(``drilljax.stability._roots``).

The state is ordered with the motion's own fields first and theta, U last: neither enters a
rate except through d (B's last two columns are zero), so a shift of either alone is no motion,
and ``drilljax.stability._roots`` eliminates them. Tool "none" drops the tool compression,
which is inert there (x' = 0, and x enters nothing).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from drilljax._bit_rock import bit_rock_forces
from drilljax._parameters import Settings
from drilljax._simulation import rig_model


class Linearisation(NamedTuple):
    """The linear DDE dx' = B dx + g h.(dx(t) - dx(t - tau)) about steady drilling.

    Attributes (m = number of state fields, in the order of ``state_fields``: 5 in variant 1,
    7 in variant 2, 6 with tool "none"; theta and U last):
      jacobian: B = df/dx at the steady point [1/s and mixed units], shape (m, m).
      depth_gain: g = df/dd, the rates' response to the depth of cut, shape (m,).
      depth_weights: h, dd = h.(dx(t) - dx(t - tau)), shape (m,).
      delay_s: tau0 = 2 pi/(n Omega_o) [s], the time one blade takes to reach the previous one.
      inertia: the kinetic-energy weight of each field (J on Omega, M on V, M_top on V_top,
        0 elsewhere) that names a mode axial or torsional, shape (m,).
      depth_of_cut_m: d0 [m]; rop_m_s: V0 [m/s].
    """

    jacobian: jax.Array
    depth_gain: jax.Array
    depth_weights: jax.Array
    delay_s: jax.Array
    inertia: jax.Array
    depth_of_cut_m: jax.Array
    rop_m_s: jax.Array


STRUCTURAL_FIELDS = ("theta", "u")  # last in B's order: zero columns of B


def state_fields(settings: Settings) -> tuple:
    """The linearisation's state fields, in B's row order: the motion's own, then theta and U."""
    from drilljax._field_string import FieldStringState
    from drilljax._lab_rig import LabRigState

    fields = (FieldStringState if settings.variant == 1 else LabRigState)._fields
    inert = ("tool_compression",) if settings.variant == 2 and settings.rigid_coupling else ()
    return tuple(f for f in fields if f not in STRUCTURAL_FIELDS + inert) + STRUCTURAL_FIELDS


def _inertia(params, settings: Settings, fields: tuple) -> jax.Array:
    if settings.variant == 1:
        weights = {"omega": params.inertia_kgm2, "v": params.mass_kg}
    elif settings.rigid_coupling:  # one mass; v_top repeats v
        weights = {"omega": params.inertia_kgm2, "v": params.mass_top_kg + params.mass_bottom_kg}
    else:
        weights = {"omega": params.inertia_kgm2, "v": params.mass_bottom_kg, "v_top": params.mass_top_kg}
    zero = jnp.zeros_like(jnp.asarray(params.omega_rad_s, dtype=float))
    return jnp.stack([zero + weights.get(name, 0.0) for name in fields])


def linearise(params, settings: Settings) -> Linearisation:
    """The linearisation of steady drilling of one parameter set (SPEC §9).

    Written for one parameter set; ``jax.vmap`` batches it and every output is
    differentiable with respect to every field of ``params``. Only ``variant``,
    ``blades`` and ``rigid_coupling`` of ``settings`` matter (the numerics do not:
    this is the continuous model).
    """
    model = rig_model(settings)
    steady, d0, v0 = model.initial_state(params._replace(perturbation=0.0 * params.perturbation), "steady")
    fields = state_fields(settings)
    x0 = jnp.stack([getattr(steady, f) for f in fields])

    def rates(x, depth):
        state = steady._replace(**dict(zip(fields, x)))
        wob, tob = bit_rock_forces(params, depth, state.omega, state.v)
        rate = model.rates(params, state, wob, tob)
        return jnp.stack([getattr(rate, f) for f in fields])

    jacobian = jax.jacfwd(rates, 0)(x0, d0)
    depth_gain = jax.jacfwd(rates, 1)(x0, d0)
    n = settings.blades
    omega0 = params.omega_rad_s
    weights = jnp.zeros_like(x0)
    weights = weights.at[fields.index("u")].set(n + 0.0 * omega0)
    weights = weights.at[fields.index("theta")].set(-n * v0 / omega0)
    return Linearisation(
        jacobian=jacobian,
        depth_gain=depth_gain,
        depth_weights=weights,
        delay_s=2.0 * math.pi / (n * omega0),
        inertia=_inertia(params, settings, fields),
        depth_of_cut_m=d0,
        rop_m_s=v0,
    )
