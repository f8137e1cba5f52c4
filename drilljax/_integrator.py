"""The one time-stepper of every rig model: ``simulate``, batches, maps, drop tests and the fit.

A rig model (``drilljax._field_string.FieldString``, ``drilljax._lab_rig.LabRig``, the
drop models of ``drilljax._drops``) gives its rates as a function of its state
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
    The same step, except that the friction's velocity switch Hv = S(V) of eq. 3.8 is
    taken at the end velocity V+ exactly, not linearised about V. With the forces split
    about it, F = A + s B, s = S(V) (A: the cutting terms, B: the friction a l sigma Hd
    and its torque; ``switched=``), the end forces are

        F+ = F(x) + G~ (x+ - x) + (s+ - s) B,        G~ = G - S'(V) B dV/dx,

    imex-euler's linearisation with the switch's own slope taken out of G and the switch
    itself taken at the end. The step matrix then does not depend on s+, so the end
    argument w+ = -(c1 V+ + c2) is affine in s+, W(s+) = W0 - kappa s+, and s+ =
    sigmoid(w+) is the root of the scalar w + kappa sigmoid(w) = W0, increasing in w,
    solved by Newton's method to round-off (``_switched_step``).
    Why: the band |V| < ~1/|c1| = 5e-6 m/s is ~200 times narrower than what friction
    changes V by in one step at 1e-5 s (dt a l sigma / M ~ 1e-3 m/s). Linearised at a V
    outside it, S'(V) ~ 0 and imex-euler's step is explicit in the friction: it lands
    beyond the band, the next step lands back, and each passage of V through zero (every
    axial limit cycle) jitters for a few steps, coming out O(1)-dependent on the start:
    twin runs whose kicks differ by 1e-10 and by 1e-6 give window means that differ alike,
    1e-5 to 1e-4 (``experiments/stiff_integration.py``'s twins). A fixed number of plain
    Newton iterations does not cure it (they cycle between the two saturated ends); solved
    to round-off the step is a smooth function of the start and the twins' differences
    scale with the kick. Tangents: the root is cut from differentiation and one
    differentiable Newton step follows, the implicit-function-theorem derivative (jvp,
    jacfwd and grad all work). G~ (G with the switch frozen) is differentiated along the
    trajectory, unlike imex-euler's G: on a limit cycle the tangent of a 12 s window mean
    then matches converged central differences to 1e-3 for ROP (it was 5 % off with G~
    cut), 1.4e-2 for the smaller TOB sensitivity (docs/integration.md).
    The lab presets' default: the one scheme here whose lab runs are neither chaotic
    where the continuous model is regular nor differentiated into meaningless tangents.
    Cost: 2.0x an Euler step on the CPU in steady drilling, 2.4x on an axial limit cycle
    (a float64 tanh costs ~10x more inside the band), against 1.3x for imex-euler
    (docs/integration.md). Still linearised: S(d) (bit bounce) and S(Omega), F(Omega)
    (a stick).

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
SWITCH_FAST_ITERATIONS = 2  # Newton steps from the start's argument before the convergence test (_switched_step)
SWITCH_ITERATIONS = 10  # Newton steps of the safe path
SWITCH_TOLERANCE = 1e-7  # the fast path's last step, relative to 1 + |w|, below which it has converged

__all__ = ["METHODS", "Switched", "step"]


def _dot(a, b):
    """Sum of elementwise products of two matching pytrees (a scalar)."""
    return sum(jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda x, y: x * y, a, b)))


def _axpy(alpha, x, y):
    """y + alpha x for pytrees."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + alpha * xi, x, y)


class Switched(NamedTuple):
    """The forces split about one sigmoid switch, F(x) = A(x) + sigmoid(w(x)) B(x) (``"imex-switch"``).

    split: ``split(state) -> (A, B)``, two tuples like ``forces(state)``, whose
      A + sigmoid(argument(state)) B are the forces.
    argument: ``argument(state) -> w``, the switch's argument, w = -(c1 V + c2) for
      Hv = S(V) of eq. 3.8, linear in the state; it must decrease along the rates'
      response to more of the switched force (more friction, smaller V, smaller w).
    fields: the state fields ``argument`` depends on (static, optional): its gradient is
      then kept sparse.
    """

    split: Callable
    argument: Callable
    fields: tuple | None = None


class _Sparse(dict):
    """A state-shaped vector that is zero outside its keys (a column of U with ``forced``)."""


def _sparse(column, names):
    return _Sparse(_fields(column, names))


def _field_items(x):
    return x.items() if isinstance(x, dict) else x._asdict().items()


def _sdot(a, b):
    """_dot where either side may be _Sparse (only its keys are summed, in its order)."""
    if isinstance(b, _Sparse):
        a, b = b, a
    if isinstance(a, _Sparse):
        full = dict(_field_items(b)) if not isinstance(b, _Sparse) else b
        return sum(v * full[k] for k, v in a.items() if k in full)
    return _dot(a, b)


def _sadd(dense, terms):
    """dense + sum of (coefficient, vector) terms, where each vector may be _Sparse; dense's pytree."""
    values = dict(_field_items(dense))
    for coefficient, vector in terms:
        for k, v in _field_items(vector):
            values[k] = values[k] + coefficient * v
    return _replace(dense, values)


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
         kinematic: tuple = (), switched: Switched | None = None, forced: tuple | None = None):
    """One step of ``method``: (state, forces at the step's start).

    Args:
      method: one of ``METHODS`` (static).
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
      forced: for each force, the names of the state fields whose rates it enters
        (static; a rig model's ``forced``). Both imex methods then take U as sparse:
        each of its dot products touches one or two fields instead of the whole state
        (the same sums: the fields left out added exact zeros).

    Returns:
      (new_state, forces(state)).
    """
    if method == "euler":
        f_value = forces(state)
        return _axpy(dt_s, rates(state, f_value), state), f_value
    if method not in METHODS:
        raise ValueError(f"integrator method must be one of {METHODS}, got {method!r}")

    if method == "imex-switch" and switched is not None:
        # The forces from their split, F = A + S(V) B: one evaluation of the law, not two.
        a_forces, b_forces = switched.split(state)
        s_start = jax.nn.sigmoid(switched.argument(state))
        f_value = tuple(a + s_start * b for a, b in zip(a_forces, b_forces))
    else:
        f_value = forces(state)
    f_rate = rates(state, f_value)
    m = len(f_value)
    if m == 0:
        return _kinematic_update(dt_s, rates, f_value, state, _axpy(dt_s, f_rate, state), kinematic), f_value
    base, columns = _force_columns(rates, state, f_value)
    if forced is not None:
        columns = [_sparse(c, names) for c, names in zip(columns, forced)]
    if method == "imex-switch":
        if switched is None:
            raise ValueError('integrator method "imex-switch" needs switched=Switched(split, argument)')
        # G~ = d(A + s B)/dx with the switch s frozen (it is solved at the step's end instead), taken
        # along the trajectory: the step's tangent then includes G~'s own variation, dt^2 U (dG~/dx) f
        # per step. Cut from differentiation (as imex-euler's G), that term was missing, and on the
        # 150 kN/m tool's limit cycle the tangent of the window-mean ROP was 5 % off its central
        # differences (tests/test_switch.py). Without the switch's slope, G~ has no c1^2 term on a
        # limit cycle of the axial vibration.
        s_frozen = jax.lax.stop_gradient(s_start)

        def frozen_switch(x):
            a_x, b_x = switched.split(x)
            return tuple(a + s_frozen * b for a, b in zip(a_x, b_x))

        g_u, g_f = _products(frozen_switch, state, base, columns, f_value, forced)
        new = _switched_step(dt_s, state, switched, (a_forces, b_forces), columns, g_u, g_f, f_rate)
        return _kinematic_update(dt_s, rates, f_value, state, new, kinematic), f_value
    # G = dF/dx at a state cut from differentiation (stop_gradient), parameters kept:
    # tangents then follow the same scheme applied to the continuous variational
    # equation. Differentiating G along the trajectory instead adds
    # dt^2 U (dG/dx) f, O(dt^2) but scaled by c1^2 inside the bands: 12 s tangents
    # grew to 1e100 on limit cycles that are not chaotic.
    g_u, g_f = _products(linearised or forces, jax.lax.stop_gradient(state), base, columns, f_value, forced)
    new = _axpy(1.0, _woodbury(dt_s, g_u, g_f, columns, f_rate), state)
    return _kinematic_update(dt_s, rates, f_value, state, new, kinematic), f_value


def _products(forces, state, base, columns, f_value, forced):
    """(G U, G f) by forward mode, G = d forces/dx at ``state``: g_u[i][j] = G_i . U_j, g_f[i] = G_i . f.

    Only these products enter either step, so G itself (m reverse passes over the whole state) is
    never formed: G f = G f(x, 0) + sum_j F_j G U_j, because f is linear in F, is one jvp along the
    rates without forces, and G U_j, where the model names the fields its force enters
    (``forced``), is a jvp in each of those fields alone (one or two scalars; the law's other
    inputs then carry no tangent at all).
    """
    m = len(f_value)
    g_base = jax.jvp(forces, (state,), (base,))[1]
    g_columns = []
    for j, column in enumerate(columns):
        if forced is None:
            g_columns.append(jax.jvp(forces, (state,), (column,))[1])
            continue
        total = [0.0] * m
        for k in forced[j]:
            def along(value, k=k):
                return forces(_replace(state, {k: value}))

            partial = jax.jvp(along, (_fields(state, (k,))[k],), (column[k],))[1]
            total = [t + p for t, p in zip(total, partial)]
        g_columns.append(total)
    g_u = [[g_columns[j][i] for j in range(m)] for i in range(m)]
    g_f = [g_base[i] + sum(f_value[j] * g_u[i][j] for j in range(m)) for i in range(m)]
    return g_u, g_f


def _force_columns(rates, state, f_value):
    """(f(x, 0), U): the rates without forces, and their response to a unit change of each force.

    f is linear in F, so f(x, F) = f(x, 0) + U F; U has one state-shaped column per force.
    """
    zero_forces = tuple(jnp.zeros_like(v) for v in f_value)
    base = rates(state, zero_forces)
    columns = []
    for j in range(len(f_value)):
        unit = tuple(jnp.ones_like(v) if i == j else jnp.zeros_like(v) for i, v in enumerate(f_value))
        columns.append(jax.tree_util.tree_map(lambda a, b: a - b, rates(state, unit), base))
    return base, columns


def _woodbury(dt_s, g_u, g_f, columns, f_rate):
    """x+ - x = dt (I - dt U G)^{-1} f = dt [f + dt U (I_m - dt G U)^{-1} G f] (see the module docstring).

    g_u, g_f: G U and G f (``_products``).
    """
    m = len(columns)
    a = [[(1.0 if i == j else 0.0) - dt_s * g_u[i][j] for j in range(m)] for i in range(m)]
    z = _solve(a, g_f)  # (I_m - dt G U) z = G f
    # U z field by field, summed in the columns' order; a _Sparse column (``forced``) adds
    # nothing outside its fields, which is what its exact zeros added: the same numbers.
    values = dict(_field_items(f_rate))
    columns = [c if isinstance(c, _Sparse) else dict(_field_items(c)) for c in columns]
    correction = {}
    for k in values:
        terms = [zj * c[k] for zj, c in zip(z, columns) if k in c]
        correction[k] = sum(terms) if terms else None
    rate = {k: v if correction[k] is None else v + dt_s * correction[k] for k, v in values.items()}
    return jax.tree_util.tree_map(lambda x: dt_s * x, _replace(f_rate, rate))


def _switched_step(dt_s, state, switched: Switched, split, columns, g_u, g_f, f_rate):
    """imex-switch: imex-euler with the switch s = sigmoid(w) taken at the step's end, solved.

    ``g_u``, ``g_f``: G~ U and G~ f (``_products``), with G~ the forces' gradient with the switch frozen.

    With F = A + s B, the step's end forces are those of imex-euler with the switch's own
    slope taken out of G and the switch itself taken at the end,

        F+ = F(x) + G~ (x+ - x) + (s+ - s) B,    G~ = G - sigmoid'(w) B grad(w),

    so that (I - dt U G~) (x+ - x) = dt [f + (s+ - s) U B]: the matrix does not depend on
    s+, the step is affine in s+, and so is the end argument, W(s+) = W0 - kappa s+. The
    root of w + kappa sigmoid(w) = W0 (increasing in w: more friction, smaller V+) lies in
    [W0 - kappa, W0] and is found by Newton's method (below). The cost over imex-euler is a
    second right-hand side of the m x m solve, a few dot products (sparse where the model
    names the fields its forces enter, ``forced``) and the sigmoids of the root: two, and
    eleven more on the safe path (a passage through the band that two steps do not converge).
    """
    m = len(columns)
    _, b_forces = split
    w_start = switched.argument(state)
    s_start = jax.nn.sigmoid(w_start)
    e = jax.grad(switched.argument)(jax.lax.stop_gradient(state))  # w is linear in the state
    if switched.fields is not None:
        e = _sparse(e, switched.fields)
    u_b = [(bj, c) for bj, c in zip(b_forces, columns)]  # U B, as its terms
    f_base = _sadd(f_rate, [(-s_start * bj, c) for bj, c in u_b])  # f at s = 0

    def dot_u_b(x):
        return sum(bj * _sdot(x, c) for bj, c in u_b)

    a = [[(1.0 if i == j else 0.0) - dt_s * g_u[i][j] for j in range(m)] for i in range(m)]
    g_u_b = [sum(bj * g_u[i][j] for j, bj in enumerate(b_forces)) for i in range(m)]  # G~ U B
    z_base = _solve(a, [g_f[i] - s_start * g_u_b[i] for i in range(m)])  # G~ f_base, f_base = f - s U B
    z_b = _solve(a, g_u_b)
    e_c = [_sdot(e, c) for c in columns]
    # W(s) = W0 - kappa s: the end argument, affine in the end switch value s.
    w0 = w_start + dt_s * (_sdot(e, f_base) + dt_s * sum(ec * zj for ec, zj in zip(e_c, z_base)))
    kappa = -dt_s * (dot_u_b(e) + dt_s * sum(ec * zj for ec, zj in zip(e_c, z_b)))

    def newton(w, w0, kappa):
        s = _sigmoid(w)
        return w + _newton_step(w, s, w0, kappa), s

    # Newton's method from the start's own argument w(x), the previous step's root: wherever
    # the switch moves little over the step it is close to this step's root, and from it
    # SWITCH_FAST_ITERATIONS = 2 unconditional steps reach round-off on 99.8 % of the steps of
    # the lab limit cycles at 1e-5 s (95-99 % at 6e-5 s; recorded roots, docs/integration.md).
    # Outside the band (S'(w) ~ 0) the first step lands on the fixed-point guess
    # W0 - kappa S(w(x)), which is then converged. A step shorter than SWITCH_TOLERANCE
    # (relative) leaves an error of its square: round-off. Otherwise (a passage through the
    # band) a lax.cond takes the safe path: Newton on g(w) = w + kappa sigmoid(w) - W0
    # converges monotonically from a start between the root and the inflection w = 0 (g is
    # convex left of 0 and concave right of it): min(0, W0) where g(0) > 0, else
    # max(0, W0 - kappa); SWITCH_ITERATIONS steps reach round-off (measured over 2e6 random
    # (W0, kappa), kappa up to 1e4: 10). Both paths give the root to round-off, so the choice
    # leaves the step a smooth function of the start. On the CPU a lax.cond costs tens of ns
    # and a lax.while_loop in the scan body ~450 ns per step, hence unrolled steps and one cond.
    # (Started from the fixed-point guess instead, Newton needed the safe path on 1.6 % of
    # those steps at 1e-5 s and on 25 % of the rigid tool's, and a second cond on 92 %.)
    w0_f, kappa_f = jax.lax.stop_gradient((w0, jnp.maximum(kappa, 0.0)))

    def converged(w, s):  # Newton's next step from w (with s = sigmoid(w)) is below the tolerance
        return jnp.abs(_newton_step(w, s, w0_f, kappa_f)) <= SWITCH_TOLERANCE * (1.0 + jnp.abs(w))

    def safe_path(_):
        start = jnp.where(jnp.zeros_like(w0_f) + 0.5 * kappa_f - w0_f > 0,
                          jnp.minimum(0.0, w0_f), jnp.maximum(0.0, w0_f - kappa_f))
        for _ in range(SWITCH_ITERATIONS):
            start, _ = newton(start, w0_f, kappa_f)
        return start, _sigmoid(start)

    w, s = jax.lax.stop_gradient((w_start, s_start))
    for _ in range(SWITCH_FAST_ITERATIONS):
        w = w + _newton_step(w, s, w0_f, kappa_f)
        s = _sigmoid(w)
    w, s_root = jax.lax.stop_gradient(jax.lax.cond(converged(w, s), lambda root: root, safe_path, (w, s)))
    # One differentiable Newton step from the root: the implicit-function-theorem tangent, and
    # the value to round-off (the step is below SWITCH_TOLERANCE, its error below its square).
    # s at the stepped w to first order (the step is round-off in value, exact in tangent).
    dw = _newton_step(w, s_root, w0, kappa)
    s = s_root + s_root * (1 - s_root) * dw
    z = [zb + s * zs for zb, zs in zip(z_base, z_b)]
    rate = _sadd(f_base, [(s * bj, c) for bj, c in u_b] + [(dt_s * zj, c) for zj, c in zip(z, columns)])
    return _axpy(dt_s, rate, state)


def _newton_step(w, s, w0, kappa):
    """Newton's step for g(w) = w + kappa sigmoid(w) - W0 at w, given s = sigmoid(w)."""
    return -(w + kappa * s - w0) / (1 + kappa * s * (1 - s))


def _sigmoid(w):
    """sigmoid(w) as 0.5 + 0.5 tanh(w/2): the same function to round-off, ~25 % cheaper on the CPU."""
    return 0.5 + 0.5 * jnp.tanh(0.5 * w)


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
