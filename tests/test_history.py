"""The angle-indexed ring history against a brute-force record of every crossing (SPEC §2)."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import drilljax  # noqa: F401
from drilljax._history import advance, previous_position, resting_history, steady_history

K = 8
H = 0.1  # cell width [rad]


class Crossings:
    """Brute force: remember every forward crossing (boundary g, value) in order."""

    def __init__(self, initial):  # initial: {g: value} for boundaries crossed before t = 0
        self.log = sorted(initial.items())
        self.kb = 0
        self.behind = dict(initial)[-K]

    def latest(self, slot, before=None):
        entries = self.log if before is None else self.log[:before]
        vals = [v for g, v in entries if g % K == slot % K]
        return vals[-1]

    def move(self, kb_new, value, surface):
        if kb_new == self.kb + 1:
            prior = self.latest(kb_new)
            cut = max(prior, value) if surface else value
            self.behind = prior
            self.log.append((kb_new, cut))
        elif kb_new == self.kb - 1:
            self.behind = self.latest(kb_new)
        self.kb = kb_new

    def u_prev(self, theta):
        ahead = self.latest(self.kb + 1)
        frac = theta / H - self.kb
        return self.behind + (ahead - self.behind) * frac


steps = st.lists(st.tuples(st.floats(-0.6 * H, 0.6 * H), st.floats(-1.0, 1.0)), min_size=1, max_size=60)


@given(steps, st.booleans())
@settings(max_examples=40, deadline=None)
def test_ring_matches_brute_force_for_any_path(path, surface):
    # Forward-biased random walk (|step| < 0.9 h): sticks (zero steps), backward rotation and re-crossings all occur.
    v0, omega0 = 0.3, 1.0
    hist = steady_history(v0, omega0, K, H)
    initial = {g: v0 * g * H / omega0 for g in range(-K, 1)}
    model = Crossings(initial)
    theta, u = 0.0, 0.0
    adv = jax.jit(lambda h, a, b, c, d: advance(h, a, b, c, d, H, surface=surface))
    for dtheta, du in path:
        dtheta = dtheta + 0.3 * H  # drift forward
        theta_new, u_new = theta + dtheta, u + du
        hist, crossings = adv(hist, jnp.float64(theta), jnp.float64(theta_new), jnp.float64(u), jnp.float64(u_new))
        kb_new = int(np.floor(theta_new / H))
        assert int(crossings) == kb_new - model.kb
        w = ((model.kb + 1) * H - theta) / dtheta if kb_new > model.kb else 0.0
        model.move(kb_new, u + w * du, surface)
        theta, u = theta_new, u_new
        assert int(hist.index) == model.kb
        assert np.isclose(float(previous_position(hist, jnp.float64(theta), H)), model.u_prev(theta), atol=1e-12)
        # Invariants of the layout: R and W mirror the buffer.
        cells = np.asarray(hist.cells)
        assert float(hist.ahead) == cells[(model.kb + 1) % K]
        assert float(hist.written) == cells[model.kb % K]
        assert cells.shape == (K,)  # fixed memory whatever the path (sticks included)


def test_backward_rotation_uses_last_forward_pass():
    # Forward over three boundaries writing 1, 2, 3; back across two; U_prev then interpolates
    # what those forward passes left, not the previous blade's older values.
    hist = resting_history(K)
    adv = jax.jit(lambda h, a, b, c, d: advance(h, a, b, c, d, H, surface=False))
    pos = [(0.05, 0.0), (0.15, 1.0), (0.25, 2.0), (0.35, 3.0)]
    for (t0, u0), (t1, u1) in zip(pos, pos[1:]):
        hist, _ = adv(hist, jnp.float64(t0), jnp.float64(t1), jnp.float64(u0), jnp.float64(u1))
    # Crossings at 0.1, 0.2, 0.3 wrote the interpolated 0.5, 1.5, 2.5.
    assert np.allclose(np.asarray(hist.cells)[1:4], [0.5, 1.5, 2.5])
    hist, _ = adv(hist, jnp.float64(0.35), jnp.float64(0.25), jnp.float64(3.0), jnp.float64(3.0))
    hist, _ = adv(hist, jnp.float64(0.25), jnp.float64(0.15), jnp.float64(3.0), jnp.float64(3.0))
    # In cell [0.1, 0.2): L = value left at 0.1 (0.5), R = value left at 0.2 (1.5).
    assert np.isclose(float(previous_position(hist, jnp.float64(0.15), H)), 1.0)


def test_stick_costs_nothing():
    hist = steady_history(0.1, 1.0, K, H)
    adv = jax.jit(lambda h: advance(h, jnp.float64(0.05), jnp.float64(0.05), jnp.float64(0.0),
                                    jnp.float64(0.0), H, surface=True)[0])
    before = jax.tree_util.tree_map(np.asarray, hist)
    for _ in range(1000):
        hist = adv(hist)
    for a, b in zip(jax.tree_util.tree_leaves(before), jax.tree_util.tree_leaves(hist)):
        np.testing.assert_array_equal(a, np.asarray(b))
