"""Variant 1: field string after Richard et al., torsionally compliant, axially rigid.

Equations (thesis §3.1, Fig. 3.3, Appendix A.1; SPEC §3):

    J Omega' = k_t phi - TOB,   phi' = Omega_o - Omega,   theta' = Omega
    M V'     = WOB_o - WOB,     U' = V
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from drilljax._bit_rock import bit_rock_forces, steady_depth_of_cut


class FieldStringState(NamedTuple):
    """Mechanical state (scalars): theta [rad], omega [rad/s], twist phi [rad], u [m], v [m/s]."""

    theta: jax.Array
    omega: jax.Array
    twist: jax.Array
    u: jax.Array
    v: jax.Array


def steady_state(params):
    """Exact steady drilling: (state, d0, V0). The spring carries the steady torque."""
    p = params
    d0, v0 = steady_depth_of_cut(p, p.wob_n)
    _, tob0 = bit_rock_forces(p, d0, p.omega_rad_s, v0)
    zero = jnp.zeros_like(d0)
    state = FieldStringState(zero, p.omega_rad_s + zero, tob0 / p.torsional_stiffness_nm_rad, zero, v0)
    return state, d0, v0


def initial_state(params, start: str):
    """Start state (SPEC §3): steady with Omega(0) = (1 + p) Omega_o, or all at rest.

    Returns (state, d0, V0); d0 is what a rest start holds for its first sector.
    """
    state, d0, v0 = steady_state(params)
    if start == "rest":
        state = jax.tree_util.tree_map(jnp.zeros_like, state)
    else:
        state = state._replace(omega=(1 + params.perturbation) * params.omega_rad_s + 0 * d0)
    return state, d0, v0


def derivatives(params, state: FieldStringState, wob, tob) -> FieldStringState:
    """Right-hand side of the variant-1 equations (SPEC §3), same pytree as the state."""
    p = params
    return FieldStringState(
        theta=state.omega,
        omega=(p.torsional_stiffness_nm_rad * state.twist - tob) / p.inertia_kgm2,
        twist=p.omega_rad_s - state.omega,
        u=state.v,
        v=(p.wob_n - wob) / p.mass_kg,
    )


def extra_outputs(params, state: FieldStringState) -> dict:
    """Variant-specific sampled quantities: none for the field string."""
    return {}


@dataclasses.dataclass(frozen=True)
class FieldString:
    """Variant 1 as a rig model driven by ``drilljax._integrator`` (no static options).

    ``kinematic`` is empty: the field string's default is explicit Euler, and its
    imex-euler step is left as measured in ``experiments/stiff_integration.py``.
    """

    kinematic = ()
    forced = (("v",), ("omega",))  # the fields whose rates WOB and TOB enter

    def initial_state(self, params, start: str):
        return initial_state(params, start)

    def rates(self, params, state: FieldStringState, wob, tob) -> FieldStringState:
        return derivatives(params, state, wob, tob)

    def outputs(self, params, state: FieldStringState) -> dict:
        return extra_outputs(params, state)
