"""imex-switch: the wearflat switch S(V) solved at the step's end (drilljax/_integrator.py).

Oracles: backward Euler in the switch solved by bisection in NumPy, the implicit-function
theorem's derivative, finite differences, the independent dt -> 0 reference, and twin runs
whose window means must move in proportion to the kick (a regular run) where imex-euler's
move by the same amount whatever the kick (integration-induced chaos).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import preset_config
from hypothesis import given, settings
from hypothesis import strategies as st

from drilljax import _integrator as integrator
from drilljax import simulate, simulate_batch

C1, C2 = -2.0e5, -1.5  # the presets' contact constants (Appendix A)
MASS, FRICTION, DT = 8.57, 900.0, 1e-5  # the lab bottom mass [kg], a l sigma [N], the default step [s]


def _friction_system(push):
    """M v' = push - FRICTION S(v): one switched force, split as A = 0, B = FRICTION."""
    def rates(s, f):
        return {"u": s["v"], "v": (push - f[0]) / MASS}

    def forces(s):
        return (FRICTION * jax.nn.sigmoid(-(C1 * s["v"] + C2)),)

    switched = integrator.Switched(split=lambda s: ((jnp.zeros_like(s["v"]),), (FRICTION + 0 * s["v"],)),
                                   argument=lambda s: -(C1 * s["v"] + C2))
    return rates, forces, switched


def _backward_euler_oracle(v, push):
    """Root of g(y) = y - v - DT (push - FRICTION S(y)) / MASS by bisection (NumPy, 200 halvings)."""
    def g(y):
        return y - v - DT * (push - FRICTION / (1 + np.exp(C1 * y + C2))) / MASS

    lo, hi = v + DT * (push - FRICTION) / MASS, v + DT * push / MASS
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("v0", [3.3e-4, 1.0e-4, 2.0e-6, -4.0e-5])
def test_a_step_through_the_band_is_backward_euler_in_the_switch(v0):
    # The band |V| < ~5e-6 m/s is ~20x narrower than what friction takes off V in one step
    # here (DT FRICTION / MASS = 1.05e-3 m/s): imex-euler, linearised outside the band,
    # steps across it; imex-switch lands on backward Euler's root.
    push = 400.0
    rates, forces, switched = _friction_system(push)
    s = {"u": jnp.asarray(0.0), "v": jnp.asarray(v0)}
    new, _ = integrator.step("imex-switch", DT, rates, forces, s, switched=switched)
    oracle = _backward_euler_oracle(v0, push)
    assert abs(float(new["v"]) - oracle) < 1e-12 * max(abs(oracle), 1e-6)
    assert float(new["u"]) == pytest.approx(DT * v0, rel=1e-14)  # positions take the start's velocity
    if v0 == 3.3e-4:
        linear, _ = integrator.step("imex-euler", DT, rates, forces, s)
        assert abs(float(linear["v"]) - oracle) > 1e-4  # explicit in the friction: far off


_STEP = jax.jit(lambda v, push: integrator.step("imex-switch", DT, *_friction_system(push)[:2],
                                                 {"u": jnp.zeros_like(v), "v": v},
                                                 switched=_friction_system(push)[2])[0]["v"])


@settings(max_examples=60, deadline=None)
@given(v0=st.floats(-2e-3, 2e-3), push=st.floats(0.0, 2.0 * FRICTION))
def test_every_step_lands_on_backward_eulers_root(v0, push):
    # Newton's method starts from the start's own argument w(v0) and falls back to the safe
    # path where two steps have not converged: from far outside the band into it, across it,
    # and along it, either way the step's end is the root to round-off.
    # Round-off is relative to the equation's terms (v0 and dt F/m), not to the root: where the root
    # lands near zero from a v0 of 1e-3 a relative bound on the root alone fails at 1e-17 m/s.
    oracle = _backward_euler_oracle(v0, push)
    scale = max(abs(oracle), abs(v0), DT * push / MASS, 1e-6)
    assert abs(float(_STEP(jnp.asarray(v0), jnp.asarray(push))) - oracle) < 1e-12 * scale


def test_the_switch_step_tangent_is_the_implicit_function_theorem_derivative():
    push = 400.0
    rates, forces, switched = _friction_system(push)
    v0 = 3.3e-4

    def end_velocity(v):
        return integrator.step("imex-switch", DT, rates, forces, {"u": jnp.asarray(0.0), "v": v},
                               switched=switched)[0]["v"]

    tangent = float(jax.jacfwd(end_velocity)(jnp.asarray(v0)))
    y = _backward_euler_oracle(v0, push)
    s = 1 / (1 + np.exp(C1 * y + C2))
    slope = DT * FRICTION * (-C1) * s * (1 - s) / MASS  # dg/dy - 1
    assert tangent == pytest.approx(1 / (1 + slope), rel=1e-9)
    assert float(jax.grad(end_velocity)(jnp.asarray(v0))) == pytest.approx(tangent, rel=1e-12)  # reverse mode too
    h = 1e-10
    fd = (_backward_euler_oracle(v0 + h, push) - _backward_euler_oracle(v0 - h, push)) / (2 * h)
    assert tangent == pytest.approx(fd, rel=1e-5)


SOFT_TOOL = {"rig__tool": "custom", "rig__tool_stiffness_n_m": 150e3, "rig__tool_damping_ns_m": 1500.0,
             "operation__omega_rad_s": 31.41, "operation__applied_weight_n": 1500.0}


def _twin_spreads(method):
    """Window-mean ROP, WOB, TOB of kicks 0.01, +1e-9, +1e-7: the largest relative change for each."""
    cfg = preset_config("lab-single-strong", numerics__duration_s=4.0, analysis__window_start_s=3.0,
                        numerics__method=method, numerics__save_every=1000, **SOFT_TOOL)
    members = [cfg.params._replace(perturbation=0.01 + dk) for dk in (0.0, 1e-9, 1e-7)]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs), *members)
    s, _ = simulate_batch(batch, cfg.settings, summary_only=True)
    means = np.array([np.asarray(getattr(s, q)) for q in ("rop_m_s", "wob_n", "tob_nm")])
    return [float(np.max(np.abs(means[:, j] / means[:, 0] - 1))) for j in (1, 2)]


def test_twin_runs_move_with_the_kick_under_imex_switch_and_not_under_imex_euler():
    # The 150 kN/m tool at 1500 N enters axial stick-slip at ~2.2 s (V through 0).
    # Measured (12 s runs, window 8-12 s): imex-euler's means move by 1e-4 for any kick
    # change from 1e-10 to 1e-5; imex-switch's by 4e-14 ... 4e-9, tenfold per decade.
    small, large = _twin_spreads("imex-switch")
    assert large > 30 * small and large < 1e-7, (small, large)
    small, large = _twin_spreads("imex-euler")
    assert large < 10 * small, (small, large)  # the defect imex-switch removes


def test_on_the_limit_cycle_imex_switch_responds_smoothly_where_imex_euler_jitters():
    # Relative sensitivity of the window-mean ROP to epsilon on the axial limit cycle.
    # imex-euler (measured, 4 s, window 3-4 s): tangent -22.7, central differences -0.82,
    # +1.04, -16.4 for h = 1e-3, 1e-4, 1e-5: its map jitters where V passes 0.
    # imex-switch (12 s, window 8-12 s): differences -0.83475, -0.83473; tangent -0.83434.
    # With G~ cut from differentiation (as imex-euler's G) the tangent was 5 % off them
    # (-0.796 against -0.831 over 4 s): it missed the variation of G~ along the trajectory.
    def sensitivity(method, rel, duration_s, window_start_s):
        cfg = preset_config("lab-single-strong", numerics__duration_s=duration_s,
                            analysis__window_start_s=window_start_s,
                            numerics__method=method, numerics__save_every=1000, **SOFT_TOOL)
        f = jax.jit(lambda eps: simulate(cfg.params._replace(epsilon_pa=eps), cfg.settings).summary.rop_m_s)
        x0 = cfg.params.epsilon_pa
        if rel is None:
            return float(jax.jit(jax.jacfwd(f))(jnp.asarray(x0))) * x0 / float(f(x0))
        h = rel * x0
        return (float(f(x0 + h)) - float(f(x0 - h))) / (2 * h) * x0 / float(f(x0))

    coarse, fine = sensitivity("imex-switch", 1e-3, 12.0, 8.0), sensitivity("imex-switch", 1e-4, 12.0, 8.0)
    assert fine == pytest.approx(coarse, rel=1e-4)  # smooth here: the 1e-3 target applies
    assert sensitivity("imex-switch", None, 12.0, 8.0) == pytest.approx(fine, rel=1e-3)
    assert abs(sensitivity("imex-euler", 1e-4, 4.0, 3.0) - sensitivity("imex-euler", 1e-3, 4.0, 3.0)) > 0.1


def test_imex_switch_meets_the_dt_to_0_reference_on_the_limit_cycle():
    from experiments.lab_reference import reference_run

    cfg = preset_config("lab-single-strong", numerics__duration_s=4.0, analysis__window_start_s=3.0,
                        numerics__method="imex-switch", **SOFT_TOOL)
    ref = reference_run(cfg.params._asdict(), dt_s=2.5e-7, duration_s=4.0, window_start_s=3.0, kick=0.01)
    assert ref["v_min"] < 0 < ref["v_max"]  # the band is crossed in the window
    s = simulate(cfg.params, cfg.settings).summary
    ours = np.array([float(s.rop_m_s), float(s.wob_n), float(s.tob_nm)])
    truth = np.array([ref["rop_m_s"], ref["wob_n"], ref["tob_nm"]])
    assert np.max(np.abs(ours / truth - 1)) < 1e-3, ours / truth - 1


def test_imex_switch_under_vmap_matches_a_loop():
    # The steady state and the tangents of imex-switch are tested beside imex-euler's in
    # tests/test_integrator.py (parametrised over the method).
    cfg = preset_config("lab-double-strong", numerics__duration_s=0.6, numerics__method="imex-switch")

    def rop(eps):
        return simulate(cfg.params._replace(epsilon_pa=eps), cfg.settings).summary.rop_m_s

    x0 = cfg.params.epsilon_pa
    f = jax.jit(rop)
    eps = jnp.array([0.9, 1.0, 1.1]) * x0
    together = np.asarray(jax.jit(jax.vmap(rop))(eps))
    np.testing.assert_allclose(together, [float(f(e)) for e in eps], rtol=1e-12)


def test_imex_switch_needs_the_split():
    rates, forces, _ = _friction_system(400.0)
    with pytest.raises(ValueError, match="switched"):
        integrator.step("imex-switch", DT, rates, forces, {"u": jnp.asarray(0.0), "v": jnp.asarray(1e-4)})
