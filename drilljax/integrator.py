"""The one time-stepper of every rig model: ``simulate``, batches, maps, drop tests and the fit.

A rig model (``drilljax.field_string.FieldString``, ``drilljax.lab_rig.LabRig``, the
drop models of ``drilljax.drops``) gives its rates as a function of its state
and of the contact forces, x' = f(x, F), with f linear in F; the contact forces
F(x) = (WOB, TOB) of eq. 3.3-3.11 are a closure over the angular history.
``step`` advances x by one step dt:

``"euler"`` (the thesis's scheme, 20-sim, Chapter 4)
    x+ = x + dt f(x, F(x)).

``"imex-euler"`` (linearly implicit in the bit-rock forces)
    The contact and friction switches S(d), S(Omega), S(V) and F(Omega) of eq.
    3.8-3.11 make F stiff: inside the band |V| < ~1/|c1| the wearflat friction
    a l sigma Hv Hd has the slope a l sigma |c1|/4 ~ 4e7 N s/m, a damper that
    explicit Euler integrates unstably on the lab rig's 8.57 kg bottom mass above
    dt ~ 4e-7 s (SPEC §3). The same holds for S(d) (a spring of ~9e7 N/m while the
    bit leaves the rock) and for S(Omega), F(Omega) during a stick. This scheme
    takes the forces at the end of the step, linearised about its start,

        x+ = x + dt f(x, F(x) + G (x+ - x)),      G = dF/dx (exact, by forward mode),

    and the rig's linear springs, masses and dampers explicitly. Because f is
    linear in F, with U = df/dF (one column per force) the step is

        x+ = x + dt (I - dt U G)^{-1} f  =  x + dt [f + dt U (I_m - dt G U)^{-1} G f]

    (Sherman-Morrison-Woodbury): an m x m solve, m = 2 forces, whatever the size
    of the state. It is backward Euler, one Newton iteration, on the stiff part:
    first order, L-stable inside the switching bands, and for a force that depends
    on position (S(d)) it is the symplectic Euler step, stable for omega dt < 2.
    With no forces (a drop test) it is explicit Euler.

    Kinematic fields (``kinematic=``): a rig model may name state fields whose rates
    are sums of velocities only, such as the lab tool's compression x' = V_top - V.
    The scheme advances them with the step's new velocities, x+ = x + dt (V_top+ - V+):
    symplectic Euler in that spring. Explicit Euler there gives the tool's
    oscillator a negative damping of about omega dt / 2 (0.0094 on the rigid tool,
    beside its own 0.078): at 1e-5 s the rigid tool's deflection spread was 3.0 %
    too large; with the kinematic update it is 0.16 % (``experiments/stiff_integration.py``).
    Only the tool compression is named: advancing U and theta the same way moves the
    depth of cut's reference and costs ROP accuracy (-0.3 % at 1e-5 s, measured).

``"imex-switch"`` (imex-euler with the wearflat switch solved at the step's end)
    The same step, except that the friction's velocity switch Hv = S(V) of eq. 3.8
    is taken at the end velocity V+ exactly, not linearised about V. Write the
    forces as F(x) = A(x) + s B(x), s = S(V) (A: the cutting and all other terms,
    B: the friction a l sigma Hd and its torque; ``switched=``). For a given s,
    A and B are linearised as above and the step is the Woodbury solve x+(s); s is
    then the root of

        rho(w) = w - w(x+(sigmoid(w))),       s = sigmoid(w),  w = -(c1 V + c2),

    increasing in w (more friction, smaller V+), bracketed by the ends s = 0 and 1,
    and solved by Newton's method with bisection whenever Newton leaves the bracket,
    to convergence (``lax.while_loop``, at most ``SWITCH_ITERATIONS``).
    Why: the band |V| < ~1/|c1| = 5e-6 m/s is ~60 times narrower than what friction
    changes V by in one step at 1e-5 s (dt a l sigma / M ~ 1e-3 m/s). Linearised at
    a V outside it, S'(V) ~ 0 and imex-euler's step is explicit in the friction: it
    lands beyond the band, and the next step lands back, so each passage of V
    through zero (every axial limit cycle) jitters for a few steps, and where it
    comes out depends on the start to O(1): twin runs whose kicks differ by 1e-10
    and by 1e-6 give window means that differ alike, 1e-5 to 1e-4 (the
    integration-induced chaos of ``experiments/stiff_integration.py``'s twins). A
    fixed number of plain Newton iterations does not cure it (they cycle between
    the two saturated ends); iterated to convergence the step is backward Euler in
    S(V), a smooth function of the start, and the twins' differences scale with
    the kick. Tangents: the converged s is cut from differentiation and one
    differentiable Newton step follows, which gives the implicit-function-theorem
    derivative (jvp, jacfwd and grad all work; the loop itself carries none).
    Cost: ~5x an Euler step on the CPU (docs/integration.md), so imex-euler stays the
    lab default. Still linearised: S(d) (bit bounce) and S(Omega), F(Omega) (a stick);
    and G's theta column, the history's slope, jumps at every cell boundary, so on a
    limit cycle the tangent of a window mean is ~5 % off its central differences.

Why this scheme (measured in ``experiments/stiff_integration.py``): the stiffness
sits only in the two contact forces; the rig's own elements are mild at the
thesis's dt (the rigid tool, 3e7 N/m on 8.57 kg, gives omega dt = 0.019). Treating
just the forces implicitly costs three forward-mode products of the force law and
a 2 x 2 solve per step, where a full Rosenbrock-Euler step needs the state's whole
Jacobian and a 7 x 7 solve.

Steps are pure: ``step(...)`` returns the new state and the forces at the start
of the step; it runs inside the simulator's ``lax.scan`` and is differentiable
(jvp, jacfwd) and vmappable.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

METHODS = ("euler", "imex-euler", "imex-switch")
SWITCH_ITERATIONS = 60  # bound on the switch's Newton-bisection loop; ~52 halvings exhaust a float64 bracket
SWITCH_TOLERANCE = 1e-12  # |Newton step| in w = -(c1 V + c2), the sigmoid's argument (its band is |w| < ~4)

__all__ = ["METHODS", "Switched", "step"]


def _dot(a, b):
    """Sum of elementwise products of two matching pytrees (a scalar)."""
    return sum(jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda x, y: x * y, a, b)))


def _axpy(alpha, x, y):
    """y + alpha x for pytrees."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + alpha * xi, x, y)


class Switched(NamedTuple):
    """The forces split about one sigmoid switch, F(x) = A(x) + sigmoid(w(x)) B(x) (``"imex-switch"``).

    split: ``split(state) -> (A, B)``, two tuples like ``forces(state)``.
    argument: ``argument(state) -> w``, the switch's argument, w = -(c1 V + c2) for
      Hv = S(V) of eq. 3.8, linear in the state; it must increase along the rates'
      response to the forces' decrease (more friction, smaller V, smaller w).
    linearised: the same split with whatever the forces remember of earlier steps
      (the angular history) cut from differentiation, as ``step``'s ``linearised``;
      its gradient at the frozen state gives G_A and G_B. Default ``split``.
    """

    split: Callable
    argument: Callable
    linearised: Callable | None = None


def _fields(state, names):
    return {k: state[k] for k in names} if isinstance(state, dict) else {k: getattr(state, k) for k in names}


def _replace(state, values):
    return {**state, **values} if isinstance(state, dict) else state._replace(**values)


def _kinematic_update(dt_s, rates, f_value, state, new, kinematic):
    """Advance the ``kinematic`` fields of ``new`` with the rates at the new velocities."""
    if not kinematic:
        return new
    others = {k: v for k, v in (new.items() if isinstance(new, dict) else new._asdict().items())
              if k not in kinematic}
    mixed_rates = _fields(rates(_replace(state, others), f_value), kinematic)
    old = _fields(state, kinematic)
    return _replace(new, {k: old[k] + dt_s * mixed_rates[k] for k in kinematic})


def step(method: str, dt_s, rates: Callable, forces: Callable, state, *, linearised: Callable | None = None,
         kinematic: tuple = (), switched: Switched | None = None):
    """One step of ``method``: (state, forces at the step's start).

    Args:
      method: ``"euler"`` or ``"imex-euler"`` (static).
      dt_s: step [s].
      rates: ``rates(state, forces) -> d state/dt`` (same pytree as ``state``),
        linear in ``forces``.
      forces: ``forces(state) -> tuple`` of scalar forces (may be empty).
      state: a pytree of scalars.
      linearised: the same forces with whatever they remember of earlier steps
        (the angular history) cut from differentiation; default ``forces``. Their
        gradient at the frozen state is G (see below).
      kinematic: names of state fields (a NamedTuple's or a dict's) whose rates
        depend on the other fields' values only, not on the forces or on one
        another; ``"imex-euler"`` advances them with the step's new values
        (static; ignored by ``"euler"``).
      switched: the forces' switch (``Switched``), needed by ``"imex-switch"``
        where there are forces.

    Returns:
      (new_state, forces(state)).
    """
    if method == "euler":
        f_value = forces(state)
        return _axpy(dt_s, rates(state, f_value), state), f_value
    if method not in METHODS:
        raise ValueError(f"integrator method must be one of {METHODS}, got {method!r}")

    f_value = forces(state)
    f_rate = rates(state, f_value)
    m = len(f_value)
    if m == 0:
        return _kinematic_update(dt_s, rates, f_value, state, _axpy(dt_s, f_rate, state), kinematic), f_value
    columns = _force_columns(rates, state, f_value)
    if method == "imex-switch":
        if switched is None:
            raise ValueError('integrator method "imex-switch" needs switched=Switched(split, argument)')
        new = _switched_step(dt_s, rates, state, switched, columns)
        return _kinematic_update(dt_s, rates, f_value, state, new, kinematic), f_value
    # G = dF/dx at a state cut from differentiation (stop_gradient), parameters kept:
    # tangents then follow the same scheme applied to the continuous variational
    # equation. Differentiating G along the trajectory instead adds
    # dt^2 U (dG/dx) f, O(dt^2) but scaled by c1^2 inside the bands: 12 s tangents
    # grew to 1e100 on limit cycles that are not chaotic.
    gradients = jax.jacrev(linearised or forces)(jax.lax.stop_gradient(state))
    new = _axpy(1.0, _woodbury(dt_s, gradients, columns, f_rate), state)
    return _kinematic_update(dt_s, rates, f_value, state, new, kinematic), f_value


def _force_columns(rates, state, f_value):
    """U: the rates' response to a unit change of each force (f is linear in F), one pytree per force."""
    zero_forces = tuple(jnp.zeros_like(v) for v in f_value)
    base = rates(state, zero_forces)
    columns = []
    for j in range(len(f_value)):
        unit = tuple(jnp.ones_like(v) if i == j else jnp.zeros_like(v) for i, v in enumerate(f_value))
        columns.append(jax.tree_util.tree_map(lambda a, b: a - b, rates(state, unit), base))
    return columns


def _woodbury(dt_s, gradients, columns, f_rate):
    """x+ - x = dt (I - dt U G)^{-1} f = dt [f + dt U (I_m - dt G U)^{-1} G f] (see the module docstring)."""
    m = len(columns)
    g_f = [_dot(g, f_rate) for g in gradients]  # G f
    a = [[(1.0 if i == j else 0.0) - dt_s * _dot(gradients[i], columns[j]) for j in range(m)] for i in range(m)]
    z = _solve(a, g_f)  # (I_m - dt G U) z = G f
    correction = jax.tree_util.tree_map(lambda *cs: sum(zj * c for zj, c in zip(z, cs)), *columns)
    return jax.tree_util.tree_map(lambda x: dt_s * x, _axpy(dt_s, correction, f_rate))


def _switched_step(dt_s, rates, state, switched: Switched, columns):
    """imex-switch: the Woodbury step with the switch s = sigmoid(w) at the step's end, solved (module docstring).

    For a given s the step is x+(s) - x = dt [f_s + dt U z(s)], z(s) = (I_m - dt G_s U)^{-1} G_s f_s,
    with G_s = G_A + s G_B and f_s = f_A + s U B. Every product of G with U or f is affine
    in s, so the end argument W(s) = w(x) + grad(w) . (x+(s) - x) is a scalar rational
    function of s, built once from m x m and m-vector dot products; the root-finding
    then costs scalar arithmetic only, and the state is updated once, at the root.
    """
    m = len(columns)
    a_forces, b_forces = switched.split(state)
    grad_a, grad_b = jax.jacrev(switched.linearised or switched.split)(jax.lax.stop_gradient(state))
    rate_a = rates(state, a_forces)  # f with s = 0
    zero = tuple(jnp.zeros_like(v) for v in a_forces)
    rate_b = jax.tree_util.tree_map(lambda x, y: x - y, rates(state, b_forces), rates(state, zero))  # U B
    e = jax.grad(switched.argument)(jax.lax.stop_gradient(state))  # w is linear in the state
    coefficients = (
        [[_dot(grad_a[i], columns[j]) for j in range(m)] for i in range(m)],  # G_A U
        [[_dot(grad_b[i], columns[j]) for j in range(m)] for i in range(m)],  # G_B U
        [_dot(grad_a[i], rate_a) for i in range(m)],  # G_A f_A
        [_dot(grad_a[i], rate_b) + _dot(grad_b[i], rate_a) for i in range(m)],
        [_dot(grad_b[i], rate_b) for i in range(m)],  # G_B U B
        _dot(e, rate_a), _dot(e, rate_b), [_dot(e, c) for c in columns], switched.argument(state),
    )

    def z_of(s, c):
        gu_a, gu_b, g0, g1, g2 = c[:5]
        a = [[(1.0 if i == j else 0.0) - dt_s * (gu_a[i][j] + s * gu_b[i][j]) for j in range(m)] for i in range(m)]
        return _solve(a, [g0[i] + s * (g1[i] + s * g2[i]) for i in range(m)])

    def end_argument(s, c):
        ea, eb, ec, w_start = c[5:]
        z = z_of(s, c)
        return w_start + dt_s * (ea + s * eb + dt_s * sum(ecj * zj for ecj, zj in zip(ec, z)))

    def newton(w, c):
        r, slope = jax.jvp(lambda v: v - end_argument(jax.nn.sigmoid(v), c), (w,), (jnp.ones_like(w),))
        return r, w - r / slope

    frozen = jax.lax.stop_gradient(coefficients)
    # The bracket: the end arguments with no friction (s = 0) and with full friction (s = 1).
    w_hi = end_argument(0.0, frozen)
    w_lo = jnp.minimum(end_argument(1.0, frozen), w_hi)
    # Start where the start's own switch value leads (one fixed-point step).
    w = jnp.clip(end_argument(jax.nn.sigmoid(frozen[-1]), frozen), w_lo, w_hi)

    def unfinished(carry):
        k, _, lo, hi, step_size = carry
        return (k < SWITCH_ITERATIONS) & (step_size > SWITCH_TOLERANCE) & (hi - lo > SWITCH_TOLERANCE)

    def iterate(carry):
        k, w, lo, hi, _ = carry
        r, w_newton = newton(w, frozen)
        lo = jnp.where(r <= 0, w, lo)
        hi = jnp.where(r >= 0, w, hi)
        w_next = jnp.where((w_newton > lo) & (w_newton < hi), w_newton, 0.5 * (lo + hi))
        return k + 1, w_next, lo, hi, jnp.abs(w_next - w)

    carry = (jnp.zeros((), jnp.int32), w, w_lo, w_hi, jnp.full_like(w, jnp.inf))
    _, w, _, _, _ = jax.lax.while_loop(unfinished, iterate, carry)
    # One differentiable Newton step from the converged root: the implicit-function-theorem tangent.
    _, w = newton(jax.lax.stop_gradient(w), coefficients)
    s = jax.nn.sigmoid(w)
    z = z_of(s, coefficients)
    increment = _axpy(s, rate_b, rate_a)
    increment = jax.tree_util.tree_map(lambda f, *cs: dt_s * (f + dt_s * sum(zj * c for zj, c in zip(z, cs))),
                                       increment, *columns)
    return _axpy(1.0, increment, state)


def _solve(a, b):
    """Solve a small dense system by Cramer's rule (m = 1 or 2) or elimination; scalars in, scalars out."""
    m = len(b)
    if m == 1:
        return [b[0] / a[0][0]]
    if m == 2:
        det = a[0][0] * a[1][1] - a[0][1] * a[1][0]
        return [(b[0] * a[1][1] - a[0][1] * b[1]) / det, (a[0][0] * b[1] - a[1][0] * b[0]) / det]
    # Gaussian elimination without pivoting: I - dt G U is diagonally dominant
    # for the damping-like couplings this scheme is built for.
    a = [row[:] for row in a]
    b = b[:]
    for k in range(m):
        for i in range(k + 1, m):
            factor = a[i][k] / a[k][k]
            for j in range(k, m):
                a[i][j] = a[i][j] - factor * a[k][j]
            b[i] = b[i] - factor * b[k]
    x = [None] * m
    for i in reversed(range(m)):
        x[i] = (b[i] - sum(a[i][j] * x[j] for j in range(i + 1, m))) / a[i][i]
    return x
