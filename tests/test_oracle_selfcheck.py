"""Quick self-checks of the plain-NumPy oracle (tests/oracle.py) on its own (float64, < 20 s)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

_spec = importlib.util.spec_from_file_location("drill_oracle", Path(__file__).with_name("oracle.py"))
oracle = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(oracle)

# Table 4.1 simulation 2 (variant 1, 6 blades)
SIM2 = dict(
    epsilon_pa=60e6,
    zeta=1.1,
    sigma_pa=2.67e6,
    gamma_mu=0.25,
    radius_m=0.108,
    wearflat_length_m=0.03,
    c1=-2e5,
    c2=-1.5,
    c3=7e4,
    c4=2.0,
    omega_rad_s=21.28,
    wob_n=76900.0,
    mass_kg=25000.0,
    inertia_kgm2=103.8,
    torsional_stiffness_nm_rad=470.0,
)
# Lab rig, single strong tool (variant 2, 2 blades)
LAB = dict(
    epsilon_pa=116.729e6,
    zeta=0.8269,
    sigma_pa=11.682e6,
    gamma_mu=7.4473 * 0.25,
    radius_m=0.0156,
    wearflat_length_m=0.00488,
    c1=-2e5,
    c2=-1.5,
    c3=7e4,
    c4=2.0,
    omega_rad_s=24.874,
    applied_weight_n=1894.302,
    weight_bottom_n=84.06,
    bhp_psi=120.0,
    flow_gpm=23.95,
    mass_top_kg=36.95,
    mass_bottom_kg=8.57,
    inertia_kgm2=0.0176,
    tool_stiffness_n_m=277984.99,
    tool_damping_ns_m=2500.0,
    rack_pinion_ns_m=170.0,
    seal_ns_m=750.0,
    parasitic_stiffness_nm_rad=1000.0,
    parasitic_damping_nms_rad=8.4,
)
CASES = [(1, SIM2, 6, False), (2, LAB, 2, False), (2, LAB, 2, True)]


def _w_bit(variant, p, v0, tool_none=False):
    if variant == 1:
        return p["wob_n"]
    f_hyd = oracle.oracle_hydraulic_force(p["bhp_psi"], p["flow_gpm"])
    return p["applied_weight_n"] - f_hyd - (p["rack_pinion_ns_m"] + p["seal_ns_m"]) * v0


def test_hydraulic_force_formula():
    f = oracle.oracle_hydraulic_force(120.0, 23.95)
    f_p = 0.001 * math.exp(0.339 * 23.95) * 4.44822
    f_b = 0.001 * (0.7 * 120.0**2 - 7.4 * 120.0 + 93.8) * 4.44822
    assert f == pytest.approx(f_p + f_b, rel=1e-15)
    assert 56.0 < f < 56.5


def test_sigmoid_overflow_free():
    x = np.array([-1.0, -1e-3, 0.0, 1e-3, 1.0])
    s = oracle.oracle_sigmoid(x, -2e5, -1.5)
    assert np.all(np.isfinite(s))
    assert s[0] == 0.0 and s[-1] == 1.0
    assert s[2] == pytest.approx(1.0 / (1.0 + math.exp(-1.5)))


@pytest.mark.parametrize("variant,p,n,none", CASES)
def test_static_identity_wob_equals_w_bit(variant, p, n, none):
    d0, v0 = oracle.oracle_steady_depth_of_cut(variant, p, n, none)
    assert d0 > 0
    assert v0 == pytest.approx(d0 * p["omega_rad_s"] / (2 * math.pi), rel=1e-15)
    wob, tob = oracle.oracle_forces(p, d0, p["omega_rad_s"], v0)
    assert wob == pytest.approx(_w_bit(variant, p, v0, none), rel=1e-12)
    assert tob > 0


def test_static_depth_of_cut_values():
    d0, _ = oracle.oracle_steady_depth_of_cut(2, LAB, 2)
    assert d0 == pytest.approx(0.630e-3, abs=0.005e-3)  # SPEC section 3: 0.630 mm
    d0, _ = oracle.oracle_steady_depth_of_cut(1, SIM2, 6)
    a, l_ = SIM2["radius_m"], SIM2["wearflat_length_m"]
    d_lin = (SIM2["wob_n"] - a * l_ * SIM2["sigma_pa"]) / (SIM2["zeta"] * SIM2["epsilon_pa"] * a)
    assert d0 == pytest.approx(d_lin, rel=1e-12)  # sigmoids are 1 to round-off at this d0
    assert oracle.oracle_steady_depth_of_cut(1, dict(SIM2, wob_n=5000.0), 6) == (0.0, 0.0)


@pytest.mark.parametrize("semantics", ["delay", "surface"])
@pytest.mark.parametrize("variant,p,n,none", CASES)
def test_steady_start_is_exact(variant, p, n, none, semantics):
    d0, v0 = oracle.oracle_steady_depth_of_cut(variant, p, n, none)
    r = oracle.oracle_simulate(
        variant, p, dt=1e-5, n_steps=10_000, perturbation=0.0, blades=n, semantics=semantics, tool_none=none
    )
    assert r["t"].shape == (10_000,)
    assert np.max(np.abs(r["depth_of_cut"] / d0 - 1)) < 1e-9
    assert np.max(np.abs(r["v"] / v0 - 1)) < 1e-9
    assert np.max(np.abs(r["omega"] / p["omega_rad_s"] - 1)) < 1e-9
    assert np.max(np.abs(r["wob"] / _w_bit(variant, p, v0, none) - 1)) < 1e-9
    assert np.max(np.abs(r["u"] - v0 * r["t"])) < 1e-9 * v0 * r["t"][-1] + 1e-15
    if variant == 2:
        assert np.max(np.abs(r["v_top"] / v0 - 1)) < 1e-9
        if none:
            assert np.all(r["tool_compression"] == 0.0)


def test_sampling_contract():
    r1 = oracle.oracle_simulate(1, SIM2, dt=1e-5, n_steps=3000, blades=6)
    r5 = oracle.oracle_simulate(1, SIM2, dt=1e-5, n_steps=3003, blades=6, save_every=5)
    assert r5["t"].shape == (600,)
    for key in ("theta", "omega", "u", "v", "depth_of_cut", "wob", "tob"):
        np.testing.assert_array_equal(r5[key], r1[key][::5])
    np.testing.assert_allclose(r5["t"], np.arange(600) * 5e-5, rtol=1e-14, atol=0)
    assert r1["omega"][0] == pytest.approx(1.01 * SIM2["omega_rad_s"])
    r2 = oracle.oracle_simulate(2, LAB, dt=1e-5, n_steps=100, blades=2)
    d0, v0 = oracle.oracle_steady_depth_of_cut(2, LAB, 2)
    assert r2["v"][0] == pytest.approx(1.01 * v0) and r2["v_top"][0] == pytest.approx(v0)
    assert set(r2) == {
        "t",
        "theta",
        "omega",
        "u",
        "v",
        "depth_of_cut",
        "wob",
        "tob",
        "v_top",
        "tool_compression",
    }


def test_rest_start_holds_d0_for_first_sector():
    d0, _ = oracle.oracle_steady_depth_of_cut(2, LAB, 2)
    r = oracle.oracle_simulate(2, LAB, dt=1e-5, n_steps=4000, blades=2, start="rest")
    assert r["theta"][0] == 0 and r["omega"][0] == 0 and r["u"][0] == 0 and r["v"][0] == 0
    assert r["tool_compression"][0] == 0 and r["v_top"][0] == 0
    hold = r["theta"] < math.pi
    assert hold.all()  # the first half turn takes longer than 0.04 s
    np.testing.assert_array_equal(r["depth_of_cut"][hold], d0)


# ------------------------------------------------------------------------------------------------
# brute-force re-derivation of the depth of cut from the oracle's own full-resolution output
# ------------------------------------------------------------------------------------------------
def _brute_depth(r, p, n, semantics, backward, dt):
    """Recompute d from (theta_k, U_k), by O(N) searches over the whole history every step."""
    s = 2 * math.pi / n
    om0 = p["omega_rad_s"]
    d0, v0 = oracle.oracle_steady_depth_of_cut(1, p, n)
    n_pre = int(math.ceil(s / (om0 * dt))) + 2
    tp = np.arange(-n_pre, 0) * dt
    th = np.concatenate([om0 * tp, r["theta"]])
    u = np.concatenate([v0 * tp, r["u"]])
    surf = u.copy()
    val = surf if semantics == "surface" else u
    out = np.empty(r["theta"].size)
    for k in range(r["theta"].size):
        h = n_pre + k
        t_h = th[h]
        a, b = th[:h], th[1 : h + 1]
        if backward == "angle":
            beta = t_h - s
            idx = np.flatnonzero(th[: h + 1] <= beta)
            if idx.size == 0:
                uprev = v0 / om0 * beta
            else:
                j = idx[-1]
                w = (beta - th[j]) / (th[j + 1] - th[j])
                uprev = val[j] + w * (val[j + 1] - val[j])
        else:
            m = np.ceil((a - t_h) / s)
            bm = t_h + m * s
            ok = (bm >= a) & (bm < b)
            idx = np.flatnonzero(ok)
            if idx.size == 0:
                uprev = v0 / om0 * (t_h - s)
            else:
                j = idx[-1]
                w = (bm[j] - th[j]) / (th[j + 1] - th[j])
                uprev = val[j] + w * (val[j + 1] - val[j])
        out[k] = n * (u[h] - uprev)
        surf[h] = max(u[h], uprev)
    return out


# Light, stiff bits (variant 1) whose angle is far from monotone within 4000 steps:
#   "spin": Omega(0) = 6 Omega_o with k_t = 5000: violent torsional swings, backward rotation,
#           bit-bounce (d < 0), theta beyond one sector for backward="angle";
#   "reverse": Omega(0) = -Omega_o: the bit turns backwards from t = 0 and chatters around zero speed.
BACKWARD_CASES = {
    "spin": (dict(inertia_kgm2=0.02, mass_kg=50.0, torsional_stiffness_nm_rad=5000.0, omega_rad_s=10.0), 5.0),
    "reverse": (dict(inertia_kgm2=0.2, mass_kg=50.0, omega_rad_s=10.0), -2.0),
}


@pytest.mark.parametrize("case", sorted(BACKWARD_CASES))
@pytest.mark.parametrize("semantics", ["delay", "surface"])
@pytest.mark.parametrize("backward", ["angle", "any-pass"])
def test_history_lookup_matches_brute_force_with_backward_rotation(case, semantics, backward):
    over, pert = BACKWARD_CASES[case]
    p = dict(SIM2, **over)
    dt = 1e-5
    r = oracle.oracle_simulate(
        1, p, dt=dt, n_steps=4000, blades=6, perturbation=pert, semantics=semantics, backward=backward
    )
    th = r["theta"]
    dth = np.diff(th)
    assert (dth < 0).sum() > 500 and (np.diff(np.sign(dth)) != 0).sum() > 500
    assert (th[1:] < np.maximum.accumulate(th)[:-1]).sum() > 1000  # steps behind the front
    ref = _brute_depth(r, p, 6, semantics, backward, dt)
    np.testing.assert_allclose(r["depth_of_cut"], ref, rtol=0, atol=1e-12)


def test_backward_rules_agree_at_the_front_and_differ_behind_it():
    over, pert = BACKWARD_CASES["spin"]
    kw = dict(dt=1e-5, n_steps=4000, blades=6, perturbation=pert)
    a = oracle.oracle_simulate(1, dict(SIM2, **over), backward="angle", **kw)
    b = oracle.oracle_simulate(1, dict(SIM2, **over), backward="any-pass", **kw)
    behind = a["theta"][1:] < np.maximum.accumulate(a["theta"])[:-1]
    k = int(np.argmax(behind)) + 1  # first step behind the front
    assert k > 100
    for key in a:  # identical trajectories until the bit first backs off
        np.testing.assert_array_equal(a[key][:k], b[key][:k])
    assert np.abs(a["depth_of_cut"] - b["depth_of_cut"]).max() > 1e-3
    # a monotone run is identical under both rules
    a = oracle.oracle_simulate(1, SIM2, dt=1e-5, n_steps=3000, blades=6, backward="angle")
    b = oracle.oracle_simulate(1, SIM2, dt=1e-5, n_steps=3000, blades=6, backward="any-pass")
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("variant,p,n,n_steps", [(1, SIM2, 6, 8000), (2, LAB, 2, 16000)])
def test_monotone_run_matches_thesis_interp1(variant, p, n, n_steps):
    """Forward drilling: d equals the thesis's interp1(PHI,time,.) then interp1(time,U,.)."""
    dt = 1e-5
    r = oracle.oracle_simulate(variant, p, dt=dt, n_steps=n_steps, blades=n)
    assert np.all(np.diff(r["theta"]) > 0)
    s = 2 * math.pi / n
    om0 = p["omega_rad_s"]
    _, v0 = oracle.oracle_steady_depth_of_cut(variant, p, n)
    n_pre = int(math.ceil(s / (om0 * dt))) + 2
    tp = np.arange(-n_pre, 0) * dt
    t_hist = np.concatenate([tp, r["t"]])
    th_hist = np.concatenate([om0 * tp, r["theta"]])
    u_hist = np.concatenate([v0 * tp, r["u"]])
    t_delayed = np.interp(r["theta"] - s, th_hist, t_hist)
    u_delayed = np.interp(t_delayed, t_hist, u_hist)
    np.testing.assert_allclose(r["depth_of_cut"], n * (r["u"] - u_delayed), rtol=0, atol=1e-12)
    assert r["t"][-1] - t_delayed[-1] == pytest.approx(s / om0, rel=0.05)  # delay ~ one sector
