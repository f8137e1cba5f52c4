"""experiments/lab_reference.py: the independent numba reference of the lab rig (SPEC §3, §5).

Steady start exact to round-off, the head drop against its closed form, window
statistics against NumPy on every-step samples, the "lab" start, and a short run
against drilljax's own explicit Euler (two independent codes, same dt).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba")

from experiments import lab_reference as ref  # noqa: E402

P = ref.CASES["lab-single-strong-2000"]


@pytest.mark.parametrize("rigid", [False, True])
def test_steady_start_stays_steady(rigid):
    r = ref.reference_run(P, dt_s=1e-6, duration_s=0.3, window_start_s=0.1, kick=0.0, rigid_coupling=rigid)
    v0 = r["v0_m_s"]
    assert v0 > 0
    assert r["rop_m_s"] == pytest.approx(v0, rel=1e-9)
    assert r["v_min"] == pytest.approx(v0, rel=1e-8) and r["v_max"] == pytest.approx(v0, rel=1e-8)
    state, _, _, _, _ = ref.initial_state(P, kick=0.0, rigid_coupling=rigid)
    assert r["final_state"]["x"] == pytest.approx(state[6], rel=1e-10, abs=1e-18)
    assert r["tool_deflection_std_m"] < 1e-13
    assert r["final_state"]["omega"] == pytest.approx(P["omega_rad_s"], rel=1e-10)
    # the steady WOB balances the load net of the rig friction (SPEC §3)
    load = P["applied_weight_n"] - ref.hydraulic_force_n(P) - (P["rack_pinion_ns_m"] + P["seal_ns_m"]) * v0
    assert r["wob_n"] == pytest.approx(load, rel=1e-9)


def test_head_drop_closed_form():
    w, m, res = 362.47, P["mass_top_kg"], P["rack_pinion_ns_m"]
    t, x = ref.reference_drop(P, "head", dt_s=1e-6, duration_s=1.0, weight_top_n=w, sample_every_s=1e-3)
    tau = m / res
    exact = (w / res) * (t - tau * (1.0 - np.exp(-t / tau)))  # integral of V = (W/R)(1 - exp(-R t/M))
    assert t[0] == 0 and x[0] == 0
    assert np.max(np.abs(x - exact)) < 2e-5 * np.max(exact)


def test_string_drop_holds_the_bottom_weight_and_reaches_terminal_speed():
    w = 362.47
    t, x = ref.reference_drop(P, "string", dt_s=1e-6, duration_s=0.6, weight_top_n=w, sample_every_s=1e-3)
    # the bit starts at rest under the tool's pull W_bot: it lags the head at first
    assert abs(x[1]) < 1e-6
    terminal = (w + P["weight_bottom_n"]) / (P["rack_pinion_ns_m"] + P["seal_ns_m"])
    slope = np.polyfit(t[-100:], x[-100:], 1)[0]
    assert slope == pytest.approx(terminal, rel=2e-3)


def test_window_statistics_match_numpy_on_every_step_samples():
    dt = 1e-6
    r = ref.reference_run(P, dt_s=dt, duration_s=0.05, window_start_s=0.02, kick=0.3, sample_every_s=dt)
    s = r["samples"]
    w = s["time_s"] >= 0.02 - dt / 2
    t, u, x = s["time_s"][w], s["bit_position_m"][w], s["tool_deflection_m"][w]
    assert r["rop_m_s"] == pytest.approx(np.polyfit(t - t[0], u - u[0], 1)[0], rel=1e-9)
    coef = np.polyfit(t - t[0], x - x[0], 1)
    resid = (x - x[0]) - np.polyval(coef, t - t[0])
    assert r["tool_deflection_std_m"] == pytest.approx(resid.std(), rel=1e-6)
    assert r["wob_n"] == pytest.approx(s["wob_n"][w].mean(), rel=1e-12)
    assert r["wob_std_n"] == pytest.approx(s["wob_n"][w].std(), rel=1e-6)
    assert r["tob_nm"] == pytest.approx(s["tob_nm"][w].mean(), rel=1e-12)
    assert r["tool_deflection_std_m"] > 0


def test_lab_start_differs_and_is_seeded():
    a = ref.reference_run(P, dt_s=1e-6, duration_s=0.01, window_start_s=0.005, start="lab", seed=3)
    b = ref.reference_run(P, dt_s=1e-6, duration_s=0.01, window_start_s=0.005, start="lab", seed=3)
    c = ref.reference_run(P, dt_s=1e-6, duration_s=0.01, window_start_s=0.005, start="steady")
    assert a["kick"] == b["kick"] and 0.005 <= abs(a["kick"]) <= 0.03
    assert a["rop_m_s"] == b["rop_m_s"]
    # without the rig friction the start cuts deeper than the steady state
    load = P["applied_weight_n"] - ref.hydraulic_force_n(P)
    wob, _ = ref.bit_rock(P, a["d0_m"], P["omega_rad_s"], a["v0_m_s"])
    assert wob == pytest.approx(load, rel=1e-12)
    assert a["d0_m"] > c["d0_m"]
    state, *_ = ref.initial_state(P, start="lab", seed=3)
    assert state[1] == pytest.approx((1 + a["kick"] / 2) * P["omega_rad_s"], rel=1e-15)


def test_agrees_with_drilljax_euler():
    """Two independent codes, same explicit Euler and dt: agreement to round-off."""
    drilljax = pytest.importorskip("drilljax")
    from drilljax import simulate

    cfg = drilljax.load_config("examples/lab_single_strong.toml", overrides=[
        "numerics.dt_s=1e-6", "numerics.duration_s=0.2", "analysis.window_start_s=0.1",
        "numerics.save_every=1000", "numerics.method=euler", "operation.applied_weight_n=2000"])
    tr = simulate(cfg.params, cfg.settings.replace(interval_mean_forces=True))
    r = ref.reference_run(cfg.params._asdict(), dt_s=1e-6, duration_s=0.2, window_start_s=0.1,
                          kick=cfg.params.perturbation, sample_every_s=1e-3)
    for key in ("rop_m_s", "wob_n", "tob_nm"):
        assert r[key] == pytest.approx(float(getattr(tr.summary, key)), rel=1e-10), key
    s = r["samples"]
    assert np.allclose(s["bit_position_m"], np.asarray(tr.u), rtol=0, atol=1e-15)
    assert np.allclose(s["omega_rad_s"], np.asarray(tr.omega), rtol=1e-12, atol=0)
    assert np.allclose(s["tool_deflection_m"], np.asarray(tr.tool_compression), rtol=1e-12, atol=0)
    assert np.allclose(s["head_position_m"], np.asarray(tr.head_position), rtol=0, atol=1e-15)
    assert np.allclose(s["wob_n"], np.asarray(tr.wob), rtol=1e-11, atol=0)
    assert np.allclose(s["tob_nm"], np.asarray(tr.tob), rtol=1e-11, atol=0)
    assert math.isclose(s["time_s"][-1], float(tr.t[-1]), rel_tol=1e-12)


def test_the_configs_hydraulics_reach_both_implementations():
    # [hydraulics] (SPEC §4): doubling F_bhp's terms moves drilljax's exact steady state, and the
    # independent reference, reading the same coefficients, agrees on the steady WOB.
    import drilljax

    cfg = drilljax.load_config({"preset": "lab-single-strong",
                                "hydraulics": {"bhp_quadratic_n_per_psi2": 0.006227508,
                                               "bhp_constant_n": 0.834486072}},
                               overrides={"numerics.perturbation": 0.0, "numerics.duration_s": 0.2})
    base = drilljax.load_config({"preset": "lab-single-strong"},
                                overrides={"numerics.perturbation": 0.0, "numerics.duration_s": 0.2})
    f_new = float(drilljax.hydraulic_force_n(cfg.params.bhp_psi, cfg.params.flow_gpm, cfg.params))
    f_old = float(drilljax.hydraulic_force_n(base.params.bhp_psi, base.params.flow_gpm))
    assert f_new - f_old == pytest.approx(0.003113754 * cfg.params.bhp_psi**2 + 0.417243036, rel=1e-12)
    ours = drilljax.simulate(cfg.params, cfg.settings).summary
    theirs = ref.reference_run(cfg.params._asdict(), dt_s=1e-6, duration_s=0.2, window_start_s=0.1, kick=0.0)
    assert float(ours.wob_n) == pytest.approx(theirs["wob_n"], rel=1e-9)
    before = float(drilljax.simulate(base.params, base.settings).summary.wob_n)
    assert float(ours.wob_n) < before - 0.9 * (f_new - f_old)
