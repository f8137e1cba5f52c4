"""drilljax/_integrator.py: the imex-euler step against closed forms, its own order, explicit Euler and
the independent dt -> 0 reference of the lab rig (experiments/lab_reference.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import preset_config

from drilljax import _integrator as integrator
from drilljax import simulate, simulate_drop
from experiments.lab_reference import reference_run

SOFT_TOOL = {"rig__tool": "custom", "rig__tool_stiffness_n_m": 150e3, "rig__tool_damping_ns_m": 1500.0,
             "operation__applied_weight_n": 2200.0, "operation__omega_rad_s": 28.0, "operation__bhp_psi": 100.0}


def _scalar_system(c, k):
    """x' = v, v' = -F with F = c v + k x as the 'contact force': the step's stiff part exactly."""
    def rates(s, f):
        return {"x": s["v"], "v": -f[0]}

    def forces(s):
        return (c * s["v"] + k * s["x"],)

    return rates, forces


def test_linear_stiff_damper_step_is_backward_euler():
    # With F linear in the state the linearisation is exact: one step is exactly backward Euler.
    c, k, dt = 5e6, 0.0, 1e-5
    rates, forces = _scalar_system(c, k)
    s = {"x": jnp.asarray(0.0), "v": jnp.asarray(1.0)}
    new, _ = integrator.step("imex-euler", dt, rates, forces, s)
    assert np.isclose(float(new["v"]), 1.0 / (1.0 + dt * c), rtol=1e-13)  # L-stable: |ratio| < 1
    exploded, _ = integrator.step("euler", dt, rates, forces, s)
    assert abs(float(exploded["v"])) > 40  # explicit Euler: 1 - dt c = -49


def test_position_force_step_is_symplectic_euler():
    # F = k x: v+ = v - dt k (x + dt v), x+ = x + dt v, stable for omega dt < 2.
    k, dt = 1e7, 1e-5
    rates, forces = _scalar_system(0.0, k)
    s = {"x": jnp.asarray(1e-3), "v": jnp.asarray(0.0)}
    for _ in range(3):
        x, v = float(s["x"]), float(s["v"])
        s, _ = integrator.step("imex-euler", dt, rates, forces, s)
        assert np.isclose(float(s["x"]), x + dt * v, rtol=1e-13)
        assert np.isclose(float(s["v"]), v - dt * k * (x + dt * v), rtol=1e-12)


def test_nonlinear_step_matches_a_newton_iteration_of_backward_euler():
    # x' = -a sigmoid-like F(x): one linearly implicit step is the first Newton iterate of
    # backward Euler started at x; its tangent follows the same frozen-matrix scheme.
    a, dt = 3e5, 1e-5

    def rates(s, f):
        return {"x": -f[0]}

    def forces(s):
        return (a * jnp.tanh(s["x"]),)

    x0 = 0.3
    new, _ = integrator.step("imex-euler", dt, rates, forces, {"x": jnp.asarray(x0)})
    slope = a / np.cosh(x0) ** 2
    newton = x0 - dt * a * np.tanh(x0) / (1 + dt * slope)
    assert np.isclose(float(new["x"]), newton, rtol=1e-13)
    tangent = jax.jvp(lambda x: integrator.step("imex-euler", dt, rates, forces, {"x": x})[0]["x"],
                      (jnp.asarray(x0),), (jnp.asarray(1.0),))[1]
    assert np.isclose(float(tangent), 1 - dt * slope / (1 + dt * slope), rtol=1e-12)


@pytest.mark.parametrize("method", ["imex-euler", "imex-switch"])
@pytest.mark.parametrize("preset", ["table4.1-sim2", "lab-single-strong", "lab-rigid", "lab-none"])
def test_imex_steady_state_is_exact(preset, method):
    cfg = preset_config(preset, numerics__perturbation=0.0, numerics__duration_s=0.5,
                        numerics__method=method)
    tr = simulate(cfg.params, cfg.settings)
    d = np.asarray(tr.depth_of_cut)
    assert np.max(np.abs(d / d[0] - 1)) < 1e-9
    assert np.max(np.abs(np.asarray(tr.omega) / cfg.params.omega_rad_s - 1)) < 1e-9


def _final(cfg, method, dt):
    cfg = cfg.replace({"numerics.method": method, "numerics.dt_s": dt,
                       "numerics.save_every": round(cfg.duration_s / dt / 4)})
    s = simulate(cfg.params, cfg.settings).summary
    return np.array([float(s.rop_m_s), float(s.wob_n), float(s.tob_nm)])


def test_both_methods_converge_at_first_order_to_the_same_limit():
    # The 150 kN/m tool rings after a 5 % kick: a transient that exercises the tool spring
    # (a steady-leaning case decays so fast that its errors sit at 1e-10, where the orders mix).
    cfg = preset_config("lab-single-strong", numerics__duration_s=1.0, numerics__perturbation=0.05,
                        **SOFT_TOOL)
    ref = _final(cfg, "imex-euler", 3.125e-7)
    for method in ("imex-euler", "euler"):
        errors = [np.max(np.abs(_final(cfg, method, dt) / ref - 1)) for dt in (1e-5, 5e-6, 2.5e-6)]
        ratios = np.array(errors[:-1]) / np.array(errors[1:])
        # measured: imex 1.1e-5 at 1e-5 s, ratios 2.05, 2.13; euler 1.8e-4, ratios 2.38, 2.03
        assert np.all((ratios > 1.6) & (ratios < 2.8)), (method, errors)
    assert errors[0] > 10 * 1.2e-5  # euler's error at 1e-5 s is ~16x imex's


def test_imex_meets_the_dt_to_0_reference_on_a_limit_cycle_where_euler_misses():
    # The 150 kN/m tool settles into blade-locked axial stick-slip (V through 0) by ~3 s.
    cfg = preset_config("lab-single-strong", numerics__duration_s=6.0, analysis__window_start_s=4.0,
                        **SOFT_TOOL)
    ref = reference_run(cfg.params._asdict(), dt_s=2.5e-7, duration_s=6.0, window_start_s=4.0, kick=0.01)
    assert ref["v_min"] < 0 < ref["v_max"]  # the bit stands still in the window: the stiff band is hit
    truth = np.array([ref["rop_m_s"], ref["wob_n"], ref["tob_nm"]])
    imex = _final(cfg, "imex-euler", 1e-5)
    euler = _final(cfg, "euler", 1e-5)
    assert np.max(np.abs(imex / truth - 1)) < 1e-3  # measured on 12 s: ROP -0.009 %
    assert abs(euler[0] / truth[0] - 1) > 3e-3  # measured on 12 s: ROP +0.8 %


def test_imex_is_the_lab_default_and_euler_the_field_default():
    assert preset_config("lab-rigid").settings.method == "imex-switch"
    assert preset_config("table4.1-sim2").settings.method == "euler"


@pytest.mark.parametrize("method", ["imex-euler", "imex-switch"])
def test_imex_tangents_stay_finite_and_match_central_differences_where_smooth(method):
    cfg = preset_config("lab-double-strong", numerics__duration_s=0.6, numerics__method=method)

    def rop(eps):
        return simulate(cfg.params._replace(epsilon_pa=eps), cfg.settings).summary.rop_m_s

    x0 = cfg.params.epsilon_pa
    tangent = float(jax.jit(jax.jacfwd(rop))(jnp.asarray(x0)))
    h = 1e-5 * x0
    f = jax.jit(rop)
    fd = (float(f(x0 + h)) - float(f(x0 - h))) / (2 * h)
    assert np.isfinite(tangent)
    assert np.isclose(tangent, fd, rtol=1e-3)


def test_kinematic_fields_take_the_new_velocities_symplectic_euler():
    # x' = v, v' = -k x with no contact force: explicit Euler, except that a kinematic x
    # is advanced with the new v (symplectic Euler, |eigenvalues| = 1 for omega dt < 2).
    k, dt = 3.5e6, 1e-5

    def rates(s, f):
        return {"x": s["v"], "v": -k * s["x"]}

    s = {"x": jnp.asarray(1e-3), "v": jnp.asarray(0.2)}
    new, _ = integrator.step("imex-euler", dt, rates, lambda m: (), s, kinematic=("x",))
    v_new = 0.2 - dt * k * 1e-3
    assert np.isclose(float(new["v"]), v_new, rtol=1e-14)
    assert np.isclose(float(new["x"]), 1e-3 + dt * v_new, rtol=1e-14)
    plain, _ = integrator.step("euler", dt, rates, lambda m: (), s, kinematic=("x",))
    assert np.isclose(float(plain["x"]), 1e-3 + dt * 0.2, rtol=1e-14)  # euler ignores it


def test_drop_tests_step_through_the_same_integrator_and_imex_is_closer_to_the_limit():
    # A head drop has no kinematic field: both methods take the same explicit Euler step.
    # A string drop rings the tool (3e7 N/m on the rigid tool); imex-euler updates its
    # compression symplectically. The position's error is the fall's own O(dt) (measured
    # 6.5e-7 m against 6.6e-7 m for euler over 20 ms): the update must not add to it.
    p = preset_config("lab-rigid").params
    a = simulate_drop(p, kind="head", dt_s=1e-5, n_steps=2000, save_every=10, method="imex-euler")[1]
    b = simulate_drop(p, kind="head", dt_s=1e-5, n_steps=2000, save_every=10, method="euler")[1]
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    fine = np.asarray(simulate_drop(p, kind="string", dt_s=1e-7, n_steps=200_000, save_every=1000,
                                    method="imex-euler")[1])
    errors = {}
    for method in ("euler", "imex-euler"):
        coarse = np.asarray(simulate_drop(p, kind="string", dt_s=1e-5, n_steps=2000, save_every=10,
                                          method=method)[1])
        errors[method] = np.max(np.abs(coarse - fine))
    assert errors["imex-euler"] < min(1e-6, errors["euler"]), errors
    assert np.max(np.abs(fine)) > 1e-4  # the string did fall
