"""Time integration of the riser.

Two implicit integrators, both pure JAX (``jax.grad`` and ``jax.vmap`` go through them):

* ``kvaerno5`` (default; also ``kvaerno3``, ``kvaerno4``): diffrax's adaptive ESDIRK
  with a PID step-size controller on ``rtol``/``atol``, the counterpart of the thesis's
  BDF at tolerance 1e-6. diffrax compiles slowly (tens of seconds on two busy cores;
  reverse mode more).
* ``sdirk3``: a fixed-step, three-stage, L-stable SDIRK of order 3 (Alexander 1977),
  written here in ``lax.scan``: simplified Newton with the Jacobian at the step start
  (one LU per step), ``newton_iterations`` iterations per stage, and a convergence check
  (the last Newton update, scaled by atol + rtol |z|, must be below 1, else ``ok`` is
  False). It compiles in seconds, which is what the tests and parameter sweeps use.

The state is the deviation from the static state, z = (q - q_s, q'), so the tolerances
act on displacements of millimetres rather than on depths of hundreds of metres. The
static residual ∇V(q_s) (round-off only) is subtracted, so the static state is an exact
equilibrium of the integrated equations.

``solve`` is a pure JAX function of the parameters: ``jax.grad`` and ``jax.vmap`` go
through it (diffrax's recursive-checkpoint adjoint), e.g. over ``top_tension_factor``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import diffrax
import jax
import jax.numpy as jnp

from drilljax.riser._model import (
    RiserParams,
    drag_force,
    mass_diagonal,
    potential_energy,
    rayleigh_coefficients,
    static_state,
    stiffness_matrix,
)

DIFFRAX_SOLVERS = {"kvaerno5": diffrax.Kvaerno5, "kvaerno3": diffrax.Kvaerno3, "kvaerno4": diffrax.Kvaerno4}
SOLVERS = (*DIFFRAX_SOLVERS, "sdirk3")


class SolverSettings(NamedTuple):
    """Static settings of one solve (hashable: a jit key)."""

    duration_s: float = 200.0
    save_dt_s: float = 0.1
    rtol: float = 1e-6
    atol: float = 1e-8
    max_steps: int = 200_000
    solver: str = "kvaerno5"
    first_step_s: float = 1e-3
    step_s: float = 0.02          # sdirk3 only: the fixed step
    newton_iterations: int = 4    # sdirk3 only

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s / self.save_dt_s)) + 1


class Solution(NamedTuple):
    t: jax.Array    # [k]
    q: jax.Array    # [k, 3n] absolute coordinates (x_G, y_G, θ)
    v: jax.Array    # [k, 3n] velocities
    steps: jax.Array
    accepted: jax.Array
    rejected: jax.Array
    ok: jax.Array   # bool: the solver reached duration_s


def vector_field_parts(p: RiserParams, n: int):
    """(q_s, grad V, static residual, M diagonal, Rayleigh (a, b), K) of the model."""
    q_s = static_state(p, n)
    grad_v = jax.grad(potential_energy)
    residual = grad_v(q_s, p, n)
    m = mass_diagonal(p, n)
    a, b = rayleigh_coefficients(p, n)
    k = stiffness_matrix(p, n)
    return q_s, grad_v, residual, m, (a, b), k


def make_vector_field(p: RiserParams, n: int):
    """f(t, z) of the deviation state z = (q - q_s, q')."""
    q_s, grad_v, residual, m, (a, b), k = vector_field_parts(p, n)

    def field(t, z, args):
        dq, v = z[: 3 * n], z[3 * n:]
        q = q_s + dq
        force = -(grad_v(q, p, n) - residual) - a * m * v - b * (k @ v)
        drag = drag_force(q[:n], v[n: 2 * n], t, p, n)
        force = force.at[n: 2 * n].add(drag)
        return jnp.concatenate([v, force / m])

    return field, q_s


@functools.partial(jax.jit, static_argnames=("n", "settings", "progress"))
def solve(p: RiserParams, n: int, settings: SolverSettings, initial=None, progress: bool = False,
          t0=0.0) -> Solution:
    """Integrate the riser for settings.duration_s from the static state (plus ``initial``,
    a deviation (dq, q') of length 6n, if given), from time ``t0`` [s] (the waves' phase).
    Never raises inside: check ``ok``."""
    field, q_s = make_vector_field(p, n)
    z0 = jnp.zeros(6 * n) if initial is None else jnp.asarray(initial, float)
    t0 = jnp.asarray(t0, float)
    ts = t0 + jnp.linspace(0.0, settings.duration_s, settings.n_samples)
    if settings.solver == "sdirk3":
        z, ok, steps = _sdirk3(field, z0, settings, t0)
        zero = jnp.zeros((), int)
        return Solution(ts, q_s[None, :] + z[:, : 3 * n], z[:, 3 * n:], steps, steps, zero, ok)
    controller = diffrax.PIDController(rtol=settings.rtol, atol=settings.atol, pcoeff=0.3, icoeff=0.4)
    meter = diffrax.TqdmProgressMeter(refresh_steps=200) if progress else diffrax.NoProgressMeter()
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), DIFFRAX_SOLVERS[settings.solver](), t0, t0 + settings.duration_s,
        settings.first_step_s, z0, saveat=diffrax.SaveAt(ts=ts), stepsize_controller=controller,
        max_steps=settings.max_steps, throw=False, progress_meter=meter,
    )
    z = sol.ys
    ok = sol.result == diffrax.RESULTS.successful
    return Solution(ts, q_s[None, :] + z[:, : 3 * n], z[:, 3 * n:], sol.stats["num_steps"],
                    sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"], ok)


# Alexander's three-stage, L-stable, stiffly accurate SDIRK of order 3.
_G = 0.435866521508459
_B1 = -(6 * _G**2 - 16 * _G + 1) / 4
_B2 = (6 * _G**2 - 20 * _G + 5) / 4
_A = ((_G, 0.0, 0.0), ((1 - _G) / 2, _G, 0.0), (_B1, _B2, _G))
_C = (_G, (1 + _G) / 2, 1.0)


def solve_in_chunks(p: RiserParams, n: int, settings: SolverSettings, initial=None, chunk_s: float = 10.0,
                    on_chunk=None) -> Solution:
    """:func:`solve` over [0, duration_s] in chunks of ``chunk_s`` simulated seconds (each the same compiled
    solve from the last chunk's end state), so that Python regains control between chunks: Ctrl-C and
    SIGTERM then stop a run within one chunk's compute, cleanly, instead of waiting for (or tearing down)
    one long XLA call. The samples are those of one solve; the adaptive steps restart at each chunk
    boundary, a difference within the tolerances. ``on_chunk(t_end)`` is called after each chunk (a
    progress bar). The last chunk runs whole and is cut at duration_s.
    """
    import numpy as np

    per_chunk = max(1, int(round(min(chunk_s, settings.duration_s) / settings.save_dt_s)))
    span = per_chunk * settings.save_dt_s
    chunk = settings._replace(duration_s=span)
    z = jnp.zeros(6 * n) if initial is None else jnp.asarray(initial, float)
    ts, qs, vs, steps, accepted, rejected, ok = [], [], [], 0, 0, 0, True
    t0 = 0.0
    total = settings.n_samples - 1  # intervals
    done = 0
    while done < total:
        sol = solve(p, n, chunk, z, t0=t0)
        jax.block_until_ready(sol.q)
        keep = slice(0 if done == 0 else 1, None)
        ts.append(np.asarray(sol.t)[keep])
        qs.append(np.asarray(sol.q)[keep])
        vs.append(np.asarray(sol.v)[keep])
        steps, accepted, rejected = steps + int(sol.steps), accepted + int(sol.accepted), rejected + int(sol.rejected)
        ok = ok and bool(sol.ok)
        q_s = np.asarray(sol.q)[0] - np.asarray(z[: 3 * n])  # the static state, recovered from the first sample
        z = jnp.concatenate([jnp.asarray(np.asarray(sol.q)[-1] - q_s), sol.v[-1]])
        done += per_chunk
        t0 = done * settings.save_dt_s
        if on_chunk is not None:
            on_chunk(min(t0, settings.duration_s))
        if not ok:
            break
    t, q, v = (np.concatenate(x) for x in (ts, qs, vs))
    k = settings.n_samples
    if len(t) < k:  # stopped early (not ok): pad with NaN so shapes stay those of one solve
        pad = k - len(t)
        t = np.concatenate([t, t[-1] + settings.save_dt_s * np.arange(1, pad + 1)])
        q = np.concatenate([q, np.full((pad, q.shape[1]), np.nan)])
        v = np.concatenate([v, np.full((pad, v.shape[1]), np.nan)])
    return Solution(jnp.asarray(t[:k]), jnp.asarray(q[:k]), jnp.asarray(v[:k]), jnp.asarray(steps),
                    jnp.asarray(accepted), jnp.asarray(rejected), jnp.asarray(ok))


def _sdirk3(field, z0, settings: SolverSettings, t0=0.0):
    """Fixed-step SDIRK3 from t0 over duration_s, sampled every save_dt_s (a multiple of step_s)."""
    per_sample = max(1, int(round(settings.save_dt_s / settings.step_s)))
    h = settings.save_dt_s / per_sample
    n_dim = z0.shape[0]
    eye = jnp.eye(n_dim)

    a_mat = jnp.asarray(_A)
    c_vec = jnp.asarray(_C)

    @jax.checkpoint
    def step(carry, i):
        z, worst = carry
        t = t0 + i * h
        # The Newton matrix only steers the iteration: its converged answer does not depend on
        # it, nor (to the same tolerance) does the answer's derivative. Stopping its gradient
        # spares reverse and forward mode the third derivatives of V.
        jac = jax.lax.stop_gradient(jax.jacfwd(lambda y: field(t, y, None))(z))
        lu = jax.scipy.linalg.lu_factor(eye - h * _G * jac)

        def stage(s, state):
            ks, worst = state
            base = z + h * (a_mat[s] @ ks)  # rows of ks not yet computed are zero; a[s, s] k_s is added below
            base = base - h * _G * ks[s]
            tc = t + c_vec[s] * h
            k0 = jnp.where(s == 0, field(t, z, None), ks[jnp.maximum(s - 1, 0)])

            def newton(_, kv):
                k, _update = kv
                residual = k - field(tc, base + h * _G * k, None)
                update = jax.scipy.linalg.lu_solve(lu, -residual)
                return k + update, update

            k, update = jax.lax.fori_loop(0, settings.newton_iterations, newton, (k0, jnp.zeros_like(z)))
            scale = settings.atol + settings.rtol * jnp.abs(base + h * _G * k)
            worst = jnp.maximum(worst, jnp.max(jnp.abs(h * _G * update) / scale))
            return ks.at[s].set(k), worst

        ks, worst = jax.lax.fori_loop(0, 3, stage, (jnp.zeros((3, n_dim)), worst))
        z_new = z + h * (a_mat[-1] @ ks)
        return (z_new, worst), None

    def sample(carry, j):
        carry, _ = jax.lax.scan(step, carry, j * per_sample + jnp.arange(per_sample))
        return carry, carry[0]

    (_, worst), zs = jax.lax.scan(sample, (z0, jnp.zeros(())), jnp.arange(settings.n_samples - 1))
    zs = jnp.concatenate([z0[None, :], zs])
    ok = jnp.all(jnp.isfinite(zs)) & (worst < 1.0)
    return zs, ok, jnp.asarray((settings.n_samples - 1) * per_sample)


def total_energy(q: jax.Array, v: jax.Array, p: RiserParams, n: int) -> jax.Array:
    """Kinetic + potential energy [J] (conserved without drag and damping)."""
    return 0.5 * jnp.sum(mass_diagonal(p, n) * v**2) + potential_energy(q, p, n)
