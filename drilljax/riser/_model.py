"""Lumped-segment model of a deep-water marine riser (thesis Appendix C, eq. 1-12).

The riser, of water depth d, is cut into n rigid segments of equal length l = d/n.
Segment i (1 = top, n = bottom) has its centre of mass G at (x_G, y_G) and the angle
θ of its axis from the vertical; x is the depth (down positive, 0 at the still water
level), y the horizontal offset from the riser's base. Its end points are (eq. 7)

    A = G - (l/2)(cos θ, sin θ)   (top end)      B = G + (l/2)(cos θ, sin θ)   (bottom end)

B of segment i and A of segment i+1 are joined by an axial spring C_x = EA_p/l, a shear
spring C_y = κGA_p/l (both act along the inertial x and y axes, as in the thesis's
bond graph) and a bending spring C_bend = EI/l on θ_{i+1} - θ_i (eq. 1-3; the thesis
calls them compliances but gives their stiffnesses).

The equations of motion are Lagrange's for these rigid bodies: M q'' = -∂V/∂q - C q' + F,
with V the elastic energy of every spring, the potential of gravity and buoyancy and the
work of the constant top tension; jax.grad gives the spring forces and the MTF torques of
eq. 7 from V, so the two cannot disagree. M is diagonal in (x_G, y_G, θ).

Decisions where Appendix C is ambiguous (also in docs/riser.md):

* Eq. 4-5 are labelled the other way round: the text says the hydrodynamic added mass
  belongs to the *horizontal* inertia and eq. 11 says "the second term has already been
  included in the inertial horizontal mass (see equation 4)". So the lateral mass is
  m_y = (π l/4)[ρ_p(D_o² - D_i²) + ρ_m D_i² + C_m ρ_w D_o²] and the axial mass m_x the
  same without the added mass.
* Rotary inertia: eq. 6 is the cross-section's own (Timoshenko) rotary inertia. A rigid
  segment of length l turning about G also moves its mass sideways, which eq. 6 leaves
  out; we add m_y l²/12 (for a string this makes the chain's mass matrix the consistent
  mass matrix of linear finite elements, so ω_n1 converges as O(1/n²)).
* W_f and W_b of eq. 8-9 are per segment, but T_top = (W_f - W_b) k_tension (eq. 10) is
  meant for the whole riser: T_top = k_tension · n (W_f - W_b), so that
  T(x) = T_top - (W_f - W_b)_total x/d.
* Boundary conditions. Bottom: point B of the bottom segment is tied to the seabed point
  (d, 0) by an axial and a shear spring of the same stiffness as the joints between
  segments (the Karnopp-Margolis parasitic compliance the thesis mentions for the zero
  flow sources), and θ_n by the rotary joint k_joint. Top: the constant tension acts on
  point A of the top segment along -x; its lateral velocity is held at zero by a shear
  spring to y = 0 of the same stiffness; θ_1 has a rotary joint k_joint like the bottom.
  Table 1's "Rotary joints stiffness 50,000 rad/N-m" is read as 50,000 N·m/rad.
* Damping (1-3 % of critical): Rayleigh damping C = a M + b K about the static state,
  with a and b chosen so that the first lateral mode (ω_n1) and the first axial mode
  both have the ratio ``damping_ratio``; modes in between have a little less.
* Drag (eq. 11, third term only, as the thesis does): per segment
  F_y = ½ ρ_w C_D D_o l (u - ẏ_G)|u - ẏ_G| at G, with u = u(x_G, t) of eq. 12 plus the
  current u_c(x) = s (d - x). The wave ratio cosh(k(d-x))/sinh(kd) is evaluated in the
  overflow-free form (e^{-kx} + e^{-k(2d-x)})/(1 - e^{-2kd}).
* Start: the static axial equilibrium (vertical, at rest); wave and current act from t = 0,
  as in the thesis's Fig. 9, where the current sets off initial lateral oscillations.
* Stresses: the joint forces are resolved into the joint's local frame (the mean angle of
  the two segments it joins) and the axial force N, transverse shear V and bending moment
  M are interpolated linearly along each rigid segment between its two joints. Normal
  stress σ = N/A_p ± M D_o/(2I), tension positive (the thesis plots tension as negative);
  shear stress τ = V/A_p (the mean over the section).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

GRAVITY_M_S2 = 9.81  # the thesis's g (eq. 8)


class RiserParams(NamedTuple):
    """Physical parameters (a pytree of floats: differentiable and vmappable). SI units."""

    water_depth_m: float
    wave_height_m: float
    wave_period_s: float
    wave_length_m: float
    water_density_kg_m3: float
    drag_coefficient: float
    inertia_coefficient: float
    current_slope_1_s: float
    outer_diameter_m: float
    inner_diameter_m: float
    pipe_density_kg_m3: float
    mud_density_kg_m3: float
    youngs_modulus_pa: float
    shear_modulus_pa: float
    shear_coefficient: float
    top_tension_factor: float
    joint_stiffness_nm_rad: float
    damping_ratio: float


class Derived(NamedTuple):
    """Per-segment constants of eq. 1-10 (jnp scalars)."""

    length_m: jax.Array          # l = d / n
    area_pipe_m2: jax.Array      # A_p
    second_moment_m4: jax.Array  # I
    mass_axial_kg: jax.Array     # m_x: pipe and mud
    mass_lateral_kg: jax.Array   # m_y: pipe, mud and added mass
    rotary_inertia_kgm2: jax.Array  # eq. 6 plus m_y l^2 / 12
    k_axial_n_m: jax.Array       # EA/l
    k_shear_n_m: jax.Array       # kappa G A/l
    k_bend_nm_rad: jax.Array     # EI/l
    weight_n: jax.Array          # W_f per segment (eq. 8)
    buoyancy_n: jax.Array        # W_b per segment (eq. 9)
    top_tension_n: jax.Array     # T_top (eq. 10, whole riser)


def derive(p: RiserParams, n: int) -> Derived:
    d_o, d_i = p.outer_diameter_m, p.inner_diameter_m
    l = p.water_depth_m / n
    a_p = math.pi / 4 * (d_o**2 - d_i**2)
    i_area = math.pi / 64 * (d_o**4 - d_i**4)
    pipe_mud = math.pi * l / 4 * (p.pipe_density_kg_m3 * (d_o**2 - d_i**2) + p.mud_density_kg_m3 * d_i**2)
    added = math.pi * l / 4 * p.inertia_coefficient * p.water_density_kg_m3 * d_o**2
    m_y = pipe_mud + added
    rot_section = math.pi * l / 64 * (p.pipe_density_kg_m3 * (d_o**4 - d_i**4) + p.mud_density_kg_m3 * d_i**4
                                      + p.inertia_coefficient * p.water_density_kg_m3 * d_o**4)
    w_f = GRAVITY_M_S2 * pipe_mud
    w_b = GRAVITY_M_S2 * math.pi * l / 4 * p.water_density_kg_m3 * d_o**2
    return Derived(
        length_m=jnp.asarray(l), area_pipe_m2=jnp.asarray(a_p), second_moment_m4=jnp.asarray(i_area),
        mass_axial_kg=jnp.asarray(pipe_mud), mass_lateral_kg=jnp.asarray(m_y),
        rotary_inertia_kgm2=jnp.asarray(rot_section + m_y * l**2 / 12),
        k_axial_n_m=p.youngs_modulus_pa * a_p / l, k_shear_n_m=p.shear_coefficient * p.shear_modulus_pa * a_p / l,
        k_bend_nm_rad=p.youngs_modulus_pa * i_area / l, weight_n=jnp.asarray(w_f), buoyancy_n=jnp.asarray(w_b),
        top_tension_n=p.top_tension_factor * n * (w_f - w_b),
    )


def mass_diagonal(p: RiserParams, n: int) -> jax.Array:
    """Diagonal of M in the coordinates q = (x_G[n], y_G[n], θ[n])."""
    c = derive(p, n)
    ones = jnp.ones(n)
    return jnp.concatenate([c.mass_axial_kg * ones, c.mass_lateral_kg * ones, c.rotary_inertia_kgm2 * ones])


def split(q: jax.Array, n: int):
    return q[:n], q[n:2 * n], q[2 * n:]


def end_points(q: jax.Array, p: RiserParams, n: int):
    """(x_A, y_A, x_B, y_B) of every segment (eq. 7 integrated)."""
    x, y, th = split(q, n)
    half = p.water_depth_m / n / 2
    c, s = jnp.cos(th), jnp.sin(th)
    return x - half * c, y - half * s, x + half * c, y + half * s


class Deformation(NamedTuple):
    """Spring deformations: axial gaps e_x[n] (joint i below segment i; the last one is the
    seabed), shear gaps e_y[n+1] (0 = top pin, then the joints, n = seabed) and the angle
    differences at the n+1 rotary springs (0 = top joint, then bending, n = bottom joint)."""

    axial_m: jax.Array
    shear_m: jax.Array
    bend_rad: jax.Array


def deformation(q: jax.Array, p: RiserParams, n: int) -> Deformation:
    xa, ya, xb, yb = end_points(q, p, n)
    _, _, th = split(q, n)
    ex = jnp.concatenate([xa[1:] - xb[:-1], p.water_depth_m - xb[-1:]])
    ey = jnp.concatenate([ya[:1], ya[1:] - yb[:-1], -yb[-1:]])
    eb = jnp.concatenate([th[:1], th[1:] - th[:-1], th[-1:]])
    return Deformation(ex, ey, eb)


def _rotary_stiffness(p: RiserParams, n: int) -> jax.Array:
    c = derive(p, n)
    kb = c.k_bend_nm_rad * jnp.ones(n + 1)
    return kb.at[0].set(p.joint_stiffness_nm_rad).at[n].set(p.joint_stiffness_nm_rad)


def potential_energy(q: jax.Array, p: RiserParams, n: int) -> jax.Array:
    """Springs + gravity and buoyancy + the work of the constant top tension [J]."""
    c = derive(p, n)
    e = deformation(q, p, n)
    xa, _, _, _ = end_points(q, p, n)
    x, _, _ = split(q, n)
    elastic = (0.5 * c.k_axial_n_m * jnp.sum(e.axial_m**2) + 0.5 * c.k_shear_n_m * jnp.sum(e.shear_m**2)
               + 0.5 * jnp.sum(_rotary_stiffness(p, n) * e.bend_rad**2))
    return elastic - (c.weight_n - c.buoyancy_n) * jnp.sum(x) + c.top_tension_n * xa[0]


def static_state(p: RiserParams, n: int) -> jax.Array:
    """Static equilibrium under gravity, buoyancy and top tension: straight, vertical.

    Spring j (below segment j) carries T_j = T_top - j (W_f - W_b): the segments above it
    are in equilibrium. Its gap is T_j / C_x; stacking segments up from the seabed gives x_G.
    """
    c = derive(p, n)
    j = jnp.arange(1, n + 1)
    gaps = (c.top_tension_n - j * (c.weight_n - c.buoyancy_n)) / c.k_axial_n_m
    below = jnp.cumsum(gaps[::-1])[::-1]  # sum of the gaps from spring i down to the seabed
    x = p.water_depth_m - c.length_m * (n - j + 0.5) - below
    return jnp.concatenate([x, jnp.zeros(n), jnp.zeros(n)])


def water_velocity(x: jax.Array, t: jax.Array, p: RiserParams) -> jax.Array:
    """u(x, t) of eq. 12: the wave term plus the current u_c(x) = s (d - x) [m/s]."""
    k = 2 * math.pi / p.wave_length_m
    d = p.water_depth_m
    ratio = (jnp.exp(-k * x) + jnp.exp(-k * (2 * d - x))) / (1 - jnp.exp(-2 * k * d))
    wave = math.pi * p.wave_height_m / p.wave_period_s * ratio * jnp.cos(2 * math.pi * t / p.wave_period_s)
    return wave + p.current_slope_1_s * (d - x)


def drag_force(x_g: jax.Array, vy_g: jax.Array, t: jax.Array, p: RiserParams, n: int) -> jax.Array:
    """Morison drag on each segment (eq. 11, third term) at G [N]: ½ ρ_w C_D D_o l (u - ẏ)|u - ẏ|."""
    rel = water_velocity(x_g, t, p) - vy_g
    l = p.water_depth_m / n
    return 0.5 * p.water_density_kg_m3 * p.drag_coefficient * p.outer_diameter_m * l * rel * jnp.abs(rel)


def stiffness_matrix(p: RiserParams, n: int) -> jax.Array:
    """Hessian of V at the static state (elastic plus the geometric stiffness of the tension)."""
    return jax.hessian(potential_energy)(static_state(p, n), p, n)


class Modes(NamedTuple):
    omega_lateral_rad_s: jax.Array  # ascending, 2n values (NaN where the eigenvalue is < 0)
    omega_axial_rad_s: jax.Array    # ascending, n values
    lowest_lateral_eigenvalue: jax.Array  # ω² of the first lateral mode (< 0: buckled)


@functools.partial(jax.jit, static_argnums=1)
def linear_modes(p: RiserParams, n: int) -> Modes:
    """Natural frequencies of the model linearised about its static state: K v = ω² M v.

    About the straight static state the axial block (x_G) and the lateral block (y_G, θ)
    of K decouple; each is solved as a symmetric eigenproblem M^-1/2 K M^-1/2.
    """
    k = stiffness_matrix(p, n)
    m = mass_diagonal(p, n)
    s = 1 / jnp.sqrt(m)
    a = k * s[:, None] * s[None, :]
    lam_x = jnp.linalg.eigvalsh(a[:n, :n])
    lam_y = jnp.linalg.eigvalsh(a[n:, n:])
    root = lambda lam: jnp.where(lam > 0, jnp.sqrt(jnp.where(lam > 0, lam, 1.0)), jnp.nan)  # noqa: E731
    return Modes(root(lam_y), root(lam_x), lam_y[0])


@functools.partial(jax.jit, static_argnums=1)
def lateral_mode_shapes(p: RiserParams, n: int):
    """The lateral modes of K v = ω² M v about the static state: (ω [rad/s], ascending, shape (2n,), NaN
    where the eigenvalue is < 0; y_G of every segment in each mode, shape (2n, n), each scaled to a largest
    |y_G| of 1, that value positive). The vectors are M^-1/2 u of the symmetric problem's u, as ω is
    :func:`linear_modes`'."""
    k = stiffness_matrix(p, n)[n:, n:]
    s = 1 / jnp.sqrt(mass_diagonal(p, n)[n:])
    lam, u = jnp.linalg.eigh(k * s[:, None] * s[None, :])
    y = (s[:, None] * u)[:n].T  # (modes, segments)
    peak = jnp.take_along_axis(y, jnp.argmax(jnp.abs(y), axis=1)[:, None], axis=1)
    omega = jnp.where(lam > 0, jnp.sqrt(jnp.where(lam > 0, lam, 1.0)), jnp.nan)
    return omega, y / peak


def rayleigh_coefficients(p: RiserParams, n: int):
    """(a, b) of C = a M + b K with the ratio p.damping_ratio at ω_n1 and at the first axial mode."""
    modes = linear_modes(p, n)
    w1 = jnp.nan_to_num(modes.omega_lateral_rad_s[0], nan=1e-3)
    w2 = modes.omega_axial_rad_s[0]
    zeta = p.damping_ratio
    return 2 * zeta * w1 * w2 / (w1 + w2), 2 * zeta / (w1 + w2)


class InternalForces(NamedTuple):
    """At the n+1 joints (0 = top, n = seabed), in the joint's local frame."""

    axial_n: jax.Array    # N, tension positive
    shear_n: jax.Array    # V, transverse
    moment_nm: jax.Array  # M


def joint_forces(q: jax.Array, p: RiserParams, n: int) -> InternalForces:
    c = derive(p, n)
    e = deformation(q, p, n)
    _, _, th = split(q, n)
    fx = jnp.concatenate([jnp.reshape(jnp.asarray(c.top_tension_n, float), (1,)), c.k_axial_n_m * e.axial_m])
    fy = c.k_shear_n_m * e.shear_m
    phi = jnp.concatenate([th[:1], 0.5 * (th[1:] + th[:-1]), th[-1:]])
    cs, sn = jnp.cos(phi), jnp.sin(phi)
    moment = _rotary_stiffness(p, n) * e.bend_rad
    return InternalForces(fx * cs + fy * sn, -fx * sn + fy * cs, moment)


def interpolate_along(values_at_joints: jax.Array, depth_m, p: RiserParams, n: int) -> jax.Array:
    """Linear interpolation, in the reference depth, of a joint quantity (n+1 values) at depth_m."""
    joints = jnp.linspace(0.0, 1.0, n + 1) * p.water_depth_m
    return jnp.interp(depth_m, joints, values_at_joints)


def lateral_at(q: jax.Array, depth_m, p: RiserParams, n: int) -> jax.Array:
    """Lateral displacement y at reference depth depth_m: along the rigid segment holding it."""
    _, y, th = split(q, n)
    l = p.water_depth_m / n
    i = jnp.clip(jnp.floor(depth_m / l).astype(int), 0, n - 1)
    offset = depth_m - (i + 0.5) * l
    return y[i] + offset * jnp.sin(th[i])


def stresses_at(q: jax.Array, depth_m, p: RiserParams, n: int):
    """(axial stress N/A_p, max fibre normal stress, min fibre normal stress, shear V/A_p) [Pa]."""
    c = derive(p, n)
    f = joint_forces(q, p, n)
    axial = interpolate_along(f.axial_n, depth_m, p, n) / c.area_pipe_m2
    bending = jnp.abs(interpolate_along(f.moment_nm, depth_m, p, n)) * (p.outer_diameter_m / 2) / c.second_moment_m4
    shear = interpolate_along(f.shear_n, depth_m, p, n) / c.area_pipe_m2
    return axial, axial + bending, axial - bending, shear
