"""Characteristic roots of the linearised delay model (SPEC §9, docs/stability.md).

The linear DDE of ``drilljax.stability._linearise``,

    dx' = A0 dx(t) + A1 dx(t - tau),    A0 = B + g h^T,  A1 = -g h^T,

has the characteristic matrix Delta(lam) = lam I - B - E(lam) g h^T with E(lam) = 1 - exp(-lam tau).
Its delayed part is of rank one, so by the matrix determinant lemma

    det Delta(lam) = det(lam I - B) (1 - E(lam) G(lam)),     G(lam) = h^T (lam I - B)^{-1} g,

the regenerative-chatter form of machining (Tobias; Insperger & Stepan 2002): G is the
transfer function from the depth of cut to the cut it leaves behind. The roots are the zeros
of the scalar

    q(lam) = 1 - E(lam) G(lam)                                                       (1)

and the eigenvalues of B that d cannot reach (zero residue in G). The two structural zeros of
det Delta (a shift of U or theta alone; the linearisation drops tool "none"'s inert tool state)
are removed exactly by eliminating theta and U (``_Triangular``).

Two ways to the roots:

* ``spectral_roots``: the Chebyshev collocation of the DDE's infinitesimal generator (Breda,
  Maset & Vermiglio 2005), an (N+1) m square eigenproblem whose eigenvalues converge
  spectrally to every root with |Im lam| tau << N. The reference: exhaustive, not fast.
* ``rightmost_root``: Newton's method on the entire function det Delta/lam^2 (``_newton_step``)
  from seeds (B's eigenvalues, the peaks of the chains' envelope, the imaginary axis every pi/tau
  up to where |G| has fallen below 1/4, a few real points), with G by back substitution in the
  complex Schur form of B's motion block (``_Triangular``). Its derivative is the implicit
  function theorem's, d lam = -(dq/dp)/(dq/dlam), through one differentiable Newton step from
  the converged root. Checked against ``spectral_roots`` in
  tests/test_stability.py.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from drilljax.stability._linearise import STRUCTURAL_FIELDS, Linearisation

MODES = ("axial", "torsional", "coupled")
TORSIONAL_SHARE_LIMITS = (0.1, 0.9)  # kinetic-energy share of the rotation: axial below, torsional above
FREQUENCY_SEEDS = 24  # seeds on the imaginary axis (static)
ENVELOPE_GRID = 513  # frequencies where the chains' envelope is evaluated
ENVELOPE_PEAKS = 4  # its highest local maxima seeded
ENVELOPE_SPAN = 7  # seeds pi/tau apart about each
NEWTON_ITERATIONS = 16
STEP_TOLERANCE = 1e-9  # relative size of the last Newton step of a converged root


class Root(NamedTuple):
    """The rightmost characteristic root of one parameter set and what it means.

    growth_rate_1_s: Re lam [1/s]; frequency_rad_s: |Im lam| [rad/s]; margin_1_s: -Re lam
    (positive: steady drilling is stable); torsional_share: the rotation's share of the
    mode's kinetic energy, J |dOmega|^2 / (J |dOmega|^2 + M |dV|^2 (+ M_top |dV_top|^2));
    mode_code: index into ``MODES``; residual: |q(lam)| of (1) (not small for a mode of B
    that the depth of cut cannot reach); roots_found: distinct converged roots among the seeds'.
    """

    growth_rate_1_s: jax.Array
    frequency_rad_s: jax.Array
    margin_1_s: jax.Array
    torsional_share: jax.Array
    mode_code: jax.Array
    residual: jax.Array
    roots_found: jax.Array


def _resolvent_gain(lin: Linearisation, lam):
    """G(lam) = h^T (lam I - B)^{-1} g by a dense solve, and the solution v (the mode shape)."""
    m = lin.depth_gain.shape[0]
    matrix = lam * jnp.eye(m, dtype=complex) - lin.jacobian.astype(complex)
    v = jnp.linalg.solve(matrix, lin.depth_gain.astype(complex))
    return jnp.dot(lin.depth_weights.astype(complex), v), v


def _delay_factor(lin: Linearisation, lam):
    """E(lam) = 1 - exp(-lam tau)."""
    return -jnp.expm1(-lam * lin.delay_s)


def characteristic_function(lin: Linearisation, lam):
    """q(lam) = 1 - E(lam) G(lam), eq. (1) of this module: zero at every coupled root [-]."""
    gain, _ = _resolvent_gain(lin, lam)
    return 1.0 - _delay_factor(lin, lam) * gain


class _Triangular(NamedTuple):
    """G in the reduced form of the motion's own fields R (theta and U, last, eliminated).

    Rows theta' = Omega, U' = V of lam z = B z + g give z_S = (g_S + B_SR z_R)/lam, so

        G(lam) = (l0 + l1/lam) . z_R + c/lam,    (lam I - B_RR) z_R = g_R,
        l0 = h_R, l1 = h_S B_SR, c = h_S . g_S,

    with B_RR in complex Schur form Q T Q^H (backward stable where an eigendecomposition is
    not: the field string's B_RR has V' = -WOB/M, a zero eigenvalue, beside the torsion).
    """

    diagonal: jax.Array  # eigenvalues of B_RR, shape (r,)
    upper: jax.Array  # T, shape (r, r)
    right: jax.Array  # Q^H g_R
    left: jax.Array  # l0 Q
    left_over_lam: jax.Array  # l1 Q
    constant: jax.Array  # c


def _triangular(lin: Linearisation) -> _Triangular:
    r = lin.depth_gain.shape[0] - len(STRUCTURAL_FIELDS)
    jac = lax.stop_gradient(lin.jacobian)
    gain = lax.stop_gradient(lin.depth_gain).astype(complex)
    weights = lax.stop_gradient(lin.depth_weights).astype(complex)
    upper, unitary = jax.scipy.linalg.schur(jac[:r, :r].astype(complex), output="complex")
    right = unitary.conj().T @ gain[:r]
    left = weights[:r] @ unitary
    left_over_lam = (weights[r:] @ jac[r:, :r].astype(complex)) @ unitary
    return _Triangular(jnp.diagonal(upper), upper, right, left, left_over_lam, weights[r:] @ gain[r:])


def _gain_and_slope(tri: _Triangular, lam):
    """G(lam) and G'(lam) by back substitution in T, for ``lam`` of any shape."""
    m = tri.right.shape[0]
    z = [None] * m  # (lam I - T) z = Q^H g_R
    y = [None] * m  # (lam I - T) y = z, so z' = -y
    for i in reversed(range(m)):
        pivot = lam - tri.diagonal[i]
        pivot = jnp.where(jnp.abs(pivot) < 1e-300, 1e-300, pivot)
        acc_z = tri.right[i] + 0 * lam
        for j in range(i + 1, m):
            acc_z = acc_z + tri.upper[i, j] * z[j]
        z[i] = acc_z / pivot
        acc_y = z[i]
        for j in range(i + 1, m):
            acc_y = acc_y + tri.upper[i, j] * y[j]
        y[i] = acc_y / pivot
    lam_safe = jnp.where(lam == 0, 1e-300, lam)
    near = sum(tri.left[i] * z[i] for i in range(m))
    far = sum(tri.left_over_lam[i] * z[i] for i in range(m)) + tri.constant
    dnear = -sum(tri.left[i] * y[i] for i in range(m))
    dfar = -sum(tri.left_over_lam[i] * y[i] for i in range(m))
    gain = near + far / lam_safe
    slope = dnear + dfar / lam_safe - far / lam_safe**2
    return gain, slope


def _newton_step(tri: _Triangular, tau, lam, max_step):
    """One Newton step on the entire function F(lam) = det Delta(lam)/lam^2, its length capped.

    F = det(lam I - B_RR) q(lam): no poles (q's poles are B_RR's eigenvalues, and the pole at 0
    that eliminating theta and U leaves is cancelled by E(0) = 0), and not the two structural
    zeros. The step F/F' is taken from the logarithmic derivative F'/F = sum 1/(lam - mu_i) + q'/q.
    """
    gain, dgain = _gain_and_slope(tri, lam)
    decay = jnp.exp(-lam * tau)
    value = 1.0 - (1.0 - decay) * gain
    slope = -(tau * decay) * gain - (1.0 - decay) * dgain
    diff = lam[..., None] - tri.diagonal
    poles = jnp.sum(1.0 / jnp.where(diff == 0, 1e-300, diff), axis=-1)
    log_slope = poles + slope / jnp.where(value == 0, 1e-300, value)
    delta = 1.0 / jnp.where(log_slope == 0, 1e-300, log_slope)
    size = jnp.abs(delta)
    delta = jnp.where(size > max_step, delta * (max_step / jnp.where(size > 0, size, 1.0)), delta)
    return jnp.where(jnp.isfinite(delta), lam - delta, jnp.nan + 0j), size


def _frequency_reach(tri: _Triangular, tau) -> jax.Array:
    """The highest frequency [rad/s] where |G(i w)| >= 1/4, over a log grid (at least 4 pi/tau).

    A root lam = s + i w with s >= -ln(3)/tau has |E| <= 4, so |G(lam)| >= 1/4 there: above
    this frequency (and its margin of 1.5) no root that close to the axis is left.
    """
    grid = jnp.logspace(-2, 5, 400) / tau
    gain, _ = _gain_and_slope(tri, 1j * grid)
    reach = jnp.max(jnp.where(jnp.abs(gain) >= 0.25, grid, 0.0))
    return jnp.maximum(1.5 * reach, 4 * math.pi / tau)


def _envelope_seeds(tri: _Triangular, tau, reach) -> jax.Array:
    """Seeds beside the highest points of the chains' envelope.

    With lam = s + i w, q = 0 reads exp(-lam tau) = 1 - 1/G(lam): where G varies little over
    the chain's spacing 2 pi/tau, the roots near frequency w have s ~ -ln|1 - 1/G(i w)|/tau,
    and they sit at that height every 2 pi/tau. Seeds: ENVELOPE_PEAKS highest local maxima of
    that envelope on a grid up to ``reach``, each with ENVELOPE_SPAN seeds pi/tau apart.
    """
    grid = jnp.linspace(0.0, 1.0, ENVELOPE_GRID)[1:] * reach
    gain, _ = _gain_and_slope(tri, 1j * grid)
    height = -jnp.log(jnp.abs(1.0 - 1.0 / jnp.where(gain == 0, 1e-300, gain))) / tau
    height = jnp.where(jnp.isfinite(height), height, -1e300)
    left = jnp.concatenate([height[:1] - 1.0, height[:-1]])
    right = jnp.concatenate([height[1:], height[-1:] - 1.0])
    peaks = jnp.where((height >= left) & (height >= right), height, -jnp.inf)
    top, where = lax.top_k(peaks, ENVELOPE_PEAKS)
    offsets = (jnp.arange(ENVELOPE_SPAN) - ENVELOPE_SPAN // 2) * (math.pi / tau)
    freq = jnp.abs(grid[where][:, None] + offsets[None, :])
    real = jnp.where(jnp.isfinite(top), jnp.clip(top, -10.0 / tau, 10.0 / tau), 0.0)
    return (real[:, None] + 1j * freq).ravel()


def _seeds(tri: _Triangular, tau) -> jax.Array:
    """B_RR's eigenvalues (a weakly coupled mode's root lies beside its eigenvalue), the chains'
    envelope peaks, the imaginary axis every pi/tau (or sparser, up to ``_frequency_reach``),
    a few real points."""
    reach = _frequency_reach(tri, tau)
    spacing = jnp.maximum(math.pi / tau, reach / FREQUENCY_SEEDS)
    axis = 1j * spacing * jnp.arange(1, FREQUENCY_SEEDS + 1)
    mu = tri.diagonal
    beside = mu + 1e-6 * (jnp.abs(mu) + 1.0 / tau) * (1 + 1j)
    moved = jnp.where(jnp.abs(mu) * tau > 1e-12, beside, 0.5j / tau)
    real = jnp.array([-4.0, -1.0, -0.25, 0.25, 1.0]) / tau
    return jnp.concatenate([moved + 0j, _envelope_seeds(tri, tau, reach), axis + 0j, real + 0j])


def _mode(lin: Linearisation, vector):
    energy = lin.inertia * jnp.abs(vector) ** 2
    share = energy[0] / jnp.maximum(jnp.sum(energy), 1e-300)  # Omega is the first field
    lo, hi = TORSIONAL_SHARE_LIMITS
    code = jnp.where(share <= lo, 0, jnp.where(share >= hi, 1, 2))
    return share, code


def candidate_roots(lin: Linearisation):
    """Every root Newton's method reached from the seeds, and whether it converged.

    Returns (roots, converged) of shape (S,), S = r + FREQUENCY_SEEDS + 5 seeds; duplicates
    are kept. Not differentiated (see ``rightmost_root``).
    """
    lin = jax.tree_util.tree_map(lax.stop_gradient, lin)
    tau = lin.delay_s
    tri = _triangular(lin)
    seeds = _seeds(tri, tau)
    max_step = 0.5 * math.pi / tau

    def newton(_, carry):
        lam, _ = carry
        return _newton_step(tri, tau, lam, max_step)

    lam, last = lax.fori_loop(0, NEWTON_ITERATIONS, newton, (seeds, jnp.full(seeds.shape, jnp.inf)))
    converged = jnp.isfinite(lam) & (last <= STEP_TOLERANCE * (jnp.abs(lam) + 1.0 / tau))
    return lam, converged


@jax.jit
def rightmost_root(lin: Linearisation) -> Root:
    """The rightmost characteristic root of one linearisation (vmap to batch).

    Differentiable: the growth rate's and frequency's derivatives are the implicit function
    theorem's, d lam/dp = -(dq/dp)/(dq/dlam) at the root (exact where the root is simple).
    """
    roots, accepted = candidate_roots(lin)
    real = jnp.where(accepted, roots.real, -jnp.inf)
    best = jnp.argmax(real)
    lam0 = lax.stop_gradient(roots[best])
    # distinct roots: count accepted ones not within 1e-6 |lam| of an earlier accepted one
    close = jnp.abs(roots[:, None] - roots[None, :]) <= 1e-6 * (1.0 + jnp.abs(roots[:, None]))
    earlier = jnp.tril(close & accepted[None, :] & accepted[:, None], k=-1).any(axis=1)
    found = jnp.sum(accepted & ~earlier)
    # one differentiable Newton step from the converged root: the implicit-function derivative
    slope = lax.stop_gradient(jax.grad(lambda s: characteristic_function(lin, s), holomorphic=True)(lam0))
    value = characteristic_function(lin, lam0)
    # a mode d cannot reach is an eigenvalue of B, where q has a pole, not a zero: no step there
    coupled = jnp.abs(lax.stop_gradient(value)) < 1e-6
    lam = jnp.where(coupled, lam0 - value / slope, lam0)
    _, vector = _resolvent_gain(lin, lam0)
    share, code = _mode(lin, vector)
    return Root(
        growth_rate_1_s=lam.real,
        frequency_rad_s=jnp.abs(lam.imag),
        margin_1_s=-lam.real,
        torsional_share=lax.stop_gradient(share),
        mode_code=code,
        residual=jnp.abs(lax.stop_gradient(value)),
        roots_found=found,
    )


def _chebyshev(order: int):
    """Chebyshev points x_k = cos(pi k/N) on [-1, 1] and the differentiation matrix (Trefethen 2000)."""
    k = np.arange(order + 1)
    x = np.cos(np.pi * k / order)
    c = np.where((k == 0) | (k == order), 2.0, 1.0) * (-1.0) ** k
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1.0 / c) / (dx + np.eye(order + 1))
    return x, d - np.diag(d.sum(axis=1))


def generator_matrix(lin: Linearisation, order: int) -> jax.Array:
    """The Chebyshev collocation of the DDE's generator (Breda, Maset & Vermiglio 2005).

    The state is the history dx(s), s in [-tau, 0], at the N+1 Chebyshev points
    s_k = tau (x_k - 1)/2 (s_0 = 0, s_N = -tau). Rows 1..N differentiate the collocation
    polynomial; row 0 is the DDE itself, dx'(0) = A0 dx(0) + A1 dx(-tau). Shape ((N+1) m,)*2.
    """
    m = lin.depth_gain.shape[0]
    _, diff = _chebyshev(order)
    diff = jnp.asarray(diff) * (2.0 / lin.delay_s)
    coupling = jnp.outer(lin.depth_gain, lin.depth_weights)
    big = jnp.kron(diff, jnp.eye(m))
    big = big.at[:m, :].set(0.0)
    big = big.at[:m, :m].set(lin.jacobian + coupling)
    return big.at[:m, order * m:].set(-coupling)


@functools.partial(jax.jit, static_argnums=1)
def spectral_roots(lin: Linearisation, order: int = 80) -> jax.Array:
    """The characteristic roots by spectral collocation, rightmost first (the reference method).

    Removes the two structural zeros (a shift of U or theta alone): the two eigenvalues
    nearest to 0. Accurate for roots with
    |Im lam| tau well below ``order``; ``order`` is static.
    """
    values = jnp.linalg.eigvals(generator_matrix(lin, order))
    zeros = len(STRUCTURAL_FIELDS)
    by_size = jnp.argsort(jnp.abs(values))
    rank = jnp.empty_like(by_size).at[by_size].set(jnp.arange(values.shape[0]))
    kept = jnp.where(rank < zeros, -jnp.inf, values.real)
    order_idx = jnp.argsort(-kept)
    return jnp.where(jnp.isfinite(kept[order_idx]), values[order_idx], jnp.nan)
