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

from typing import Callable

import jax
import jax.numpy as jnp

METHODS = ("euler", "imex-euler")

__all__ = ["METHODS", "step"]


def _dot(a, b):
    """Sum of elementwise products of two matching pytrees (a scalar)."""
    return sum(jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda x, y: x * y, a, b)))


def _axpy(alpha, x, y):
    """y + alpha x for pytrees."""
    return jax.tree_util.tree_map(lambda xi, yi: yi + alpha * xi, x, y)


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
         kinematic: tuple = ()):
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

    Returns:
      (new_state, forces(state)).
    """
    if method == "euler":
        f_value = forces(state)
        return _axpy(dt_s, rates(state, f_value), state), f_value
    if method != "imex-euler":
        raise ValueError(f"integrator method must be one of {METHODS}, got {method!r}")

    f_value = forces(state)
    f_rate = rates(state, f_value)
    m = len(f_value)
    if m == 0:
        return _kinematic_update(dt_s, rates, f_value, state, _axpy(dt_s, f_rate, state), kinematic), f_value
    # G = dF/dx at a state cut from differentiation (stop_gradient), parameters kept:
    # tangents then follow the same scheme applied to the continuous variational
    # equation. Differentiating G along the trajectory instead adds
    # dt^2 U (dG/dx) f, O(dt^2) but scaled by c1^2 inside the bands: 12 s tangents
    # grew to 1e100 on limit cycles that are not chaotic.
    gradients = jax.jacrev(linearised or forces)(jax.lax.stop_gradient(state))
    zero_forces = tuple(jnp.zeros_like(v) for v in f_value)
    base = rates(state, zero_forces)
    columns = []  # U: the rates' response to a unit change of each force (f is linear in F)
    for j in range(m):
        unit = tuple(jnp.ones_like(v) if i == j else jnp.zeros_like(v) for i, v in enumerate(f_value))
        columns.append(jax.tree_util.tree_map(lambda a, b: a - b, rates(state, unit), base))
    g_f = [_dot(g, f_rate) for g in gradients]  # G f
    # (I_m - dt G U) z = G f
    a = [[(1.0 if i == j else 0.0) - dt_s * _dot(gradients[i], columns[j]) for j in range(m)] for i in range(m)]
    z = _solve(a, g_f)
    correction = jax.tree_util.tree_map(lambda *cs: sum(zj * c for zj, c in zip(z, cs)), *columns)
    increment = _axpy(dt_s, correction, f_rate)
    new = _axpy(dt_s, increment, state)
    return _kinematic_update(dt_s, rates, f_value, state, new, kinematic), f_value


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
