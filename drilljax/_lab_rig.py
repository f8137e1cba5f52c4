"""Variant 2: the lab rig, torsionally rigid with an axially compliant tool.

Equations (thesis §3.1, Fig. 3.4b, Appendix A.2; SPEC §3):

    J Omega'     = k_p phi + r_p (Omega_o - Omega) - TOB,  phi' = Omega_o - Omega   (parasitic C, R)
    M_top V_top' = W_top - F_tool - R_rp V_top
    M_bot V'     = W_bot + F_tool - F_hyd - WOB - R_seal V
    F_tool = k_s x + R_d (V_top - V),   x' = V_top - V,   U' = V

W_top = applied weight - W_bot (the config gives Table 5.7's total applied weight).
Tool "none" (``rigid_coupling``): top and bottom move as one mass, no C or R
element (Table 5.6):  (M_top + M_bot) V' = W_top + W_bot - F_hyd - WOB - (R_rp + R_seal) V.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from drilljax._bit_rock import bit_rock_forces, steady_depth_of_cut
from drilljax._presets import hydraulic_force_n


class LabRigState(NamedTuple):
    """Mechanical state (scalars).

    theta [rad], omega [rad/s], twist phi of the parasitic spring [rad], u [m] and
    v [m/s] of the bit (bottom mass), v_top [m/s] of the motor head (top mass),
    tool_compression x [m] (compression positive).
    """

    theta: jax.Array
    omega: jax.Array
    twist: jax.Array
    u: jax.Array
    v: jax.Array
    v_top: jax.Array
    tool_compression: jax.Array


def top_weight_n(params):
    """W_top = total applied weight - W_bot [N]."""
    return params.applied_weight_n - params.weight_bottom_n


def steady_state(params, rigid_coupling: bool = False):
    """Exact steady drilling: (state, d0, V0) with the tool preloaded at equilibrium."""
    p = params
    load = p.applied_weight_n - hydraulic_force_n(p.bhp_psi, p.flow_gpm, p)
    d0, v0 = steady_depth_of_cut(p, load, p.rack_pinion_ns_m + p.seal_ns_m)
    _, tob0 = bit_rock_forces(p, d0, p.omega_rad_s, v0)
    zero = jnp.zeros_like(d0)
    if rigid_coupling:
        x0 = zero
    else:
        x0 = (top_weight_n(p) - p.rack_pinion_ns_m * v0) / p.tool_stiffness_n_m
    state = LabRigState(
        theta=zero,
        omega=p.omega_rad_s + zero,
        twist=tob0 / p.parasitic_stiffness_nm_rad,
        u=zero,
        v=v0,
        v_top=v0,
        tool_compression=x0,
    )
    return state, d0, v0


def initial_state(params, start: str, rigid_coupling: bool = False):
    """Start state (SPEC §3): steady with V(0) = (1 + p) V0, or all at rest. Returns (state, d0, V0)."""
    state, d0, v0 = steady_state(params, rigid_coupling)
    if start == "rest":
        return jax.tree_util.tree_map(jnp.zeros_like, state), d0, v0
    v = (1 + params.perturbation) * v0
    # One rigid mass: the head moves with the bit.
    return state._replace(v=v, v_top=v if rigid_coupling else state.v_top), d0, v0


def derivatives(params, state: LabRigState, wob, tob, rigid_coupling: bool = False,
                hydraulic_force=None, top_weight=None) -> LabRigState:
    """Right-hand side of the variant-2 equations (SPEC §3), same pytree as the state.

    ``hydraulic_force`` [N] overrides F_hyd(P, Q); drop tests run with the pump off (0).
    ``top_weight`` [N] overrides W_top = applied_weight_n - weight_bottom_n; drop tests
    fall under the rig's own weight, ``params.weight_top_n`` (SPEC §5).
    """
    p = params
    f_hyd = hydraulic_force_n(p.bhp_psi, p.flow_gpm, p) if hydraulic_force is None else hydraulic_force
    w_top = top_weight_n(p) if top_weight is None else top_weight
    omega_rate = (
        p.parasitic_stiffness_nm_rad * state.twist
        + p.parasitic_damping_nms_rad * (p.omega_rad_s - state.omega)
        - tob
    ) / p.inertia_kgm2
    if rigid_coupling:
        accel = (
            w_top + p.weight_bottom_n - f_hyd - wob - (p.rack_pinion_ns_m + p.seal_ns_m) * state.v
        ) / (p.mass_top_kg + p.mass_bottom_kg)
        v_rate, v_top_rate, x_rate = accel, accel, jnp.zeros_like(accel)
    else:
        f_tool = p.tool_stiffness_n_m * state.tool_compression + p.tool_damping_ns_m * (state.v_top - state.v)
        v_top_rate = (w_top - f_tool - p.rack_pinion_ns_m * state.v_top) / p.mass_top_kg
        v_rate = (p.weight_bottom_n + f_tool - f_hyd - wob - p.seal_ns_m * state.v) / p.mass_bottom_kg
        x_rate = state.v_top - state.v
    return LabRigState(
        theta=state.omega,
        omega=omega_rate,
        twist=p.omega_rad_s - state.omega,
        u=state.v,
        v=v_rate,
        v_top=v_top_rate,
        tool_compression=x_rate,
    )


def extra_outputs(params, state: LabRigState) -> dict:
    """Sampled head speed, tool compression and head position (U + x, any constant offset)."""
    return {
        "v_top": state.v_top,
        "tool_compression": state.tool_compression,
        "head_position": state.u + state.tool_compression,
    }


def friction_band_dt_limit_s(params, rigid_coupling: bool) -> float:
    """Largest explicit-Euler step [s] that is stable inside the friction contact band.

    The friction force a l σ Hv Hd switches on over |V| ~ 1/|c1| (eq. 3.8-3.10): its
    slope there, a l σ |c1|/4 at the band's centre, is a damping of ~1e7-1e8 N s/m on
    the lab rig. Explicit Euler on M V' = -c V is stable only for dt c / M < 2, so
    with dt above 8 M / (a l σ |c1|) every passage of V through zero (a vibrating or
    bouncing bit) is integrated unstably: the run turns chaotic and its averages
    depend on dt. M is the bottom mass (the whole string for tool "none").
    """
    p = params
    mass = p.mass_bottom_kg + (p.mass_top_kg if rigid_coupling else 0.0)
    return float(8.0 * mass / (p.radius_m * p.wearflat_length_m * p.sigma_pa * abs(p.c1)))


@dataclasses.dataclass(frozen=True)
class LabRig:
    """Variant 2 as a rig model driven by ``drilljax._integrator``.

    ``rigid_coupling`` (static): tool "none", top and bottom move as one mass.
    ``kinematic``: the tool compression, x' = V_top - V, which imex-euler advances
    with the step's new velocities (symplectic Euler in the tool spring; see
    ``drilljax._integrator``).
    """

    kinematic = ("tool_compression",)

    rigid_coupling: bool = False

    @property
    def forced(self):
        """The fields whose rates WOB and TOB enter (``drilljax._integrator.step``'s ``forced``)."""
        return (("v", "v_top") if self.rigid_coupling else ("v",)), ("omega",)

    def initial_state(self, params, start: str):
        return initial_state(params, start, self.rigid_coupling)

    def rates(self, params, state: LabRigState, wob, tob) -> LabRigState:
        return derivatives(params, state, wob, tob, self.rigid_coupling)

    def outputs(self, params, state: LabRigState) -> dict:
        return extra_outputs(params, state)
