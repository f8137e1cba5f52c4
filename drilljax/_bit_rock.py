"""Bit-rock interaction law (thesis eq. 3.3-3.11, SPEC §1) and its static relations.

All functions are written for one parameter set and broadcast elementwise over
``d``, ``omega`` and ``v``; batch them with ``jax.vmap``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


def contact_argument(x, c1, c2):
    """w = -(c1 x + c2), the argument of S(x) = sigmoid(w) [-]."""
    return -(c1 * x + c2)


def contact_sigmoid(x, c1, c2):
    """S(x) = 1 / (1 + exp(c1 x + c2)), eq. 3.8-3.10 [-].

    Written as ``sigmoid(-(c1 x + c2))`` so that it never overflows: with
    c1 = -2e5 the exponent reaches 1e3 for a depth of cut of a few mm.
    """
    return jax.nn.sigmoid(contact_argument(x, c1, c2))


def backward_rotation_factor(omega, c3, c4):
    """F(Omega) = tanh(c3 Omega + c4), eq. 3.11 [-]: flips friction torque when the bit turns back."""
    return jnp.tanh(c3 * omega + c4)


def bit_rock_forces(params, depth_of_cut, omega, v):
    """Weight and torque on bit, eq. 3.3-3.4 with the contact cases eq. 3.8-3.11.

        Hd = S(d), Hw = S(Omega), Hv = S(V), Hw2 = F(Omega)
        WOB = zeta eps a d Hd Hw + a l sigma Hv Hd                        [N]
        TOB = eps a^2 d / 2 Hd Hw + a^2 gamma_mu l sigma / 2 Hv Hd Hw2    [N m]

    Args:
      params: any pytree with fields epsilon_pa, zeta, sigma_pa, gamma_mu,
        radius_m, wearflat_length_m (total l), c1..c4.
      depth_of_cut: d per revolution [m] (n times the depth per blade).
      omega: bit angular velocity [rad/s].
      v: bit axial velocity [m/s], down positive.

    Returns:
      (wob_n, tob_nm), each with the broadcast shape of the inputs.
    """
    p = params
    a, l = p.radius_m, p.wearflat_length_m
    hd = contact_sigmoid(depth_of_cut, p.c1, p.c2)
    hw = contact_sigmoid(omega, p.c1, p.c2)
    hv = contact_sigmoid(v, p.c1, p.c2)
    hw2 = backward_rotation_factor(omega, p.c3, p.c4)
    cutting = p.epsilon_pa * a * depth_of_cut * hd * hw  # eps a d Hd Hw
    friction = a * l * p.sigma_pa * hv * hd  # a l sigma Hv Hd
    wob = p.zeta * cutting + friction
    tob = 0.5 * a * cutting + 0.5 * a * p.gamma_mu * friction * hw2
    return wob, tob


def bit_rock_split(params, depth_of_cut, omega, v):
    """The forces of ``bit_rock_forces`` split about the velocity switch Hv = S(V).

    Returns ((WOB, TOB) with Hv = 0, (WOB, TOB) per unit Hv): bit_rock_forces equals
    A + S(v) B to round-off. The ``imex-switch`` integrator takes S(v) at the step's end.
    """
    p = params
    a, l = p.radius_m, p.wearflat_length_m
    hd = contact_sigmoid(depth_of_cut, p.c1, p.c2)
    hw = contact_sigmoid(omega, p.c1, p.c2)
    hw2 = backward_rotation_factor(omega, p.c3, p.c4)
    cutting = p.epsilon_pa * a * depth_of_cut * hd * hw
    friction = a * l * p.sigma_pa * hd
    return (p.zeta * cutting, 0.5 * a * cutting), (friction, 0.5 * a * p.gamma_mu * friction * hw2)


class StaticLines(NamedTuple):
    """Full-contact straight lines WOB = m1 d + b1, TOB = m2 d + b2 (eq. 5.1-5.4).

    m1 = zeta eps a [N/m], b1 = a l sigma [N], m2 = eps a^2 / 2 [N m/m],
    b2 = a^2 gamma_mu l sigma / 2 [N m].
    """

    m1: float
    b1: float
    m2: float
    b2: float


def static_lines(params) -> StaticLines:
    """Slopes and intercepts of the full-contact law (thesis §5.2.1)."""
    p = params
    a, l = p.radius_m, p.wearflat_length_m
    return StaticLines(
        m1=p.zeta * p.epsilon_pa * a,
        b1=a * l * p.sigma_pa,
        m2=p.epsilon_pa * a**2 / 2,
        b2=a**2 * p.gamma_mu * l * p.sigma_pa / 2,
    )


def parameters_from_lines(lines: StaticLines, radius_m, wearflat_length_m) -> dict:
    """Invert the static lines, eq. 5.1-5.4.

    sigma = b1/(a l), gamma_mu = 2 b2/(a^2 l sigma), eps = 2 m2/a^2, zeta = m1/(eps a).
    """
    a, l = radius_m, wearflat_length_m
    sigma = lines.b1 / (a * l)
    gamma_mu = 2 * lines.b2 / (a**2 * l * sigma)
    epsilon = 2 * lines.m2 / a**2
    zeta = lines.m1 / (epsilon * a)
    return {"epsilon_pa": epsilon, "zeta": zeta, "sigma_pa": sigma, "gamma_mu": gamma_mu}


def specific_energy(wob_n, tob_nm, depth_of_cut, radius_m):
    """E-S diagram coordinates (eq. 2.9-2.14): E = 2 TOB/(a^2 d), S = WOB/(a d) [Pa]."""
    return 2 * tob_nm / (radius_m**2 * depth_of_cut), wob_n / (radius_m * depth_of_cut)


def friction_line(params):
    """E = E0 + gamma_mu S with E0 = (1 - beta) eps and beta = gamma_mu zeta (eq. 2.14).

    Returns (E0 [Pa], beta [-]).
    """
    beta = params.gamma_mu * params.zeta
    return (1 - beta) * params.epsilon_pa, beta


def steady_depth_of_cut(params, load_n, axial_resistance_ns_m=0.0, newton_iterations: int = 12):
    """Depth of cut d0 of exact steady drilling at the imposed speed Omega_o [m].

    Solves WOB(d0, Omega_o, V0) + c V0 = W with V0 = d0 Omega_o/(2 pi) (SPEC §3):
    W = WOB_o, c = 0 in variant 1; W = W_top + W_bot - F_hyd, c = R_rp + R_seal in
    variant 2. Newton starts from the full-contact solution
    d_lin = (W - a l sigma)/(zeta eps a + c Omega_o/2 pi) and keeps the sigmoids of
    the law, so steady drilling is a fixed point of the simulator to round-off even
    where they are not saturated; where they are (all thesis cases) d0 = d_lin.
    d0 = 0 when d_lin <= 0 (the weight cannot overcome the wearflat contact).
    The fixed iteration count keeps it jit- and jvp-friendly.

    Returns:
      (d0 [m], V0 [m/s]).
    """
    p = params
    omega0 = p.omega_rad_s
    lines = static_lines(p)
    feed = omega0 / (2 * jnp.pi)  # V0 per unit depth of cut
    d_lin = (load_n - lines.b1) / (lines.m1 + axial_resistance_ns_m * feed)

    def residual(d):
        wob, _ = bit_rock_forces(p, d, omega0, d * feed)
        return wob + axial_resistance_ns_m * d * feed - load_n

    def newton(_, d):
        r, slope = jax.jvp(residual, (d,), (jnp.ones_like(d),))
        # Guard the slope and keep the iterate positive: far below saturation the
        # sigmoids flatten the residual.
        d_next = d - r / jnp.where(slope > 0, slope, lines.m1)
        return jnp.clip(d_next, 0.5 * d, 2.0 * d)

    positive = d_lin > 0
    d_start = jnp.where(positive, d_lin, 1.0)
    d0 = jax.lax.fori_loop(0, newton_iterations, newton, d_start)
    d0 = jnp.where(positive, d0, 0.0)
    return d0, d0 * feed
