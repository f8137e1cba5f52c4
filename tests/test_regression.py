"""Tests of identification.regression (thesis eq. 5.1-5.4) and the ``regress`` command."""

from __future__ import annotations

import json
import math
import sys
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drilljax import bit_rock_forces, cli, static_lines
from drilljax.config import load_config
from identification import run_regression
from identification.regression import (
    DERIVED_NAMES,
    PARAMETER_NAMES,
    RegressionError,
    parameter_jacobian,
    parameter_values,
    plot_regression,
    regress,
)

NAMES = PARAMETER_NAMES + DERIVED_NAMES
A, L = 0.0156, 0.00488
LAB = {"epsilon_pa": 116.729e6, "zeta": 0.8269, "sigma_pa": 11.682e6, "gamma_mu": 7.4473 * 0.25}
OMEGA = 25.0


def truth(p=LAB):
    beta = p["gamma_mu"] * p["zeta"]
    return {**p, "beta": beta, "E0_pa": (1 - beta) * p["epsilon_pa"]}


def lab_params():
    return load_config({"preset": "lab-rigid"}).params


def law_frame(d, params=None):
    """Averages from the full bit-rock law (saturated sigmoids: d >= 0.1 mm, Ω = 25 rad/s, V = dΩ/2π)."""
    params = params or lab_params()
    wob, tob = bit_rock_forces(params, np.asarray(d), OMEGA, np.asarray(d) * OMEGA / (2 * np.pi))
    return pd.DataFrame(
        {
            "test_id": [f"t{i}" for i in range(len(d))],
            "wob_n": np.asarray(wob),
            "tob_nm": np.asarray(tob),
            "depth_of_cut_m": np.asarray(d),
        }
    )


def noisy_frame(seed=0, n=20, sd_wob=40.0, sd_tob=0.5):
    rng = np.random.default_rng(seed)
    frame = law_frame(np.linspace(0.3e-3, 0.9e-3, n))
    frame["wob_n"] += rng.normal(0, sd_wob, n)
    frame["tob_nm"] += rng.normal(0, sd_tob, n)
    return frame


# --------------------------------------------------------------------------- exact recovery


def test_noise_free_full_contact_law_is_inverted():
    frame = law_frame(np.linspace(0.2e-3, 1.0e-3, 8))
    result = regress(frame, A, L)
    for name, value in truth().items():
        assert math.isclose(result.value(name), value, rel_tol=1e-9), name
    assert result.wob_line.r2 == pytest.approx(1.0, abs=1e-12) and result.tob_line.r2 == pytest.approx(
        1.0, abs=1e-12
    )
    # Every test sits on the friction line E = E0 + γμ S (eq. 2.14).
    e, s = result.specific_energy_pa, result.drilling_strength_pa
    assert np.allclose(e, result.value("E0_pa") + result.value("gamma_mu") * s, rtol=1e-9)
    assert result.cutting_point == pytest.approx(
        (LAB["zeta"] * LAB["epsilon_pa"], LAB["epsilon_pa"]), rel=1e-9
    )
    assert np.all(np.abs(result.wob_line.residuals) < 1e-9 * frame["wob_n"].max())


def test_depth_in_mm_column_is_accepted():
    frame = law_frame(np.linspace(0.2e-3, 1.0e-3, 5))
    frame["depth_of_cut_mm"] = frame.pop("depth_of_cut_m") * 1e3
    assert math.isclose(regress(frame, A, L).value("zeta"), LAB["zeta"], rel_tol=1e-9)


rock = st.fixed_dictionaries(
    {
        "epsilon_pa": st.floats(1e6, 1e9),
        "zeta": st.floats(0.1, 3.0),
        "sigma_pa": st.floats(1e5, 1e8),
        "gamma_mu": st.floats(0.01, 5.0),
        "radius_m": st.floats(0.005, 0.3),
        "wearflat_length_m": st.floats(1e-4, 0.05),
    }
)


@settings(max_examples=60, deadline=None)
@given(rock, st.lists(st.floats(1e-4, 3e-3), min_size=2, max_size=12, unique=True))
def test_regression_inverts_any_positive_parameters(p, depths):
    d = np.array(depths)
    if np.ptp(d) < 1e-6:
        return
    lines = static_lines(types.SimpleNamespace(**p))
    frame = pd.DataFrame(
        {"wob_n": lines.m1 * d + lines.b1, "tob_nm": lines.m2 * d + lines.b2, "depth_of_cut_m": d}
    )
    result = regress(frame, p["radius_m"], p["wearflat_length_m"])
    for name in PARAMETER_NAMES:
        assert math.isclose(result.value(name), p[name], rel_tol=1e-6), name


# --------------------------------------------------------------------------- uncertainty


def test_jacobian_matches_finite_differences():
    theta = np.array(static_lines(lab_params()))
    jac = parameter_jacobian(theta, A, L)
    for j in range(4):
        h = 1e-6 * abs(theta[j])
        up, dn = theta.copy(), theta.copy()
        up[j] += h
        dn[j] -= h
        fd = (parameter_values(up, A, L) - parameter_values(dn, A, L)) / (2 * h)
        assert np.allclose(jac[:, j], fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max()), j


def test_noisy_data_true_values_within_three_standard_errors():
    for seed in range(3):
        result = regress(noisy_frame(seed), A, L)
        for name, value in truth().items():
            z = (result.value(name) - value) / result.stderr(name)
            assert abs(z) < 3.0, (seed, name, z)


def _batch_parameters(d, wob, tob):
    """(B, 6) parameters of B data sets (rows of d, wob, tob), vectorised eq. 5.1-5.4."""

    def line(y):
        dm, ym = d.mean(1, keepdims=True), y.mean(1, keepdims=True)
        m = ((d - dm) * (y - ym)).sum(1) / ((d - dm) ** 2).sum(1)
        return m, ym[:, 0] - m * dm[:, 0]

    (m1, b1), (m2, b2) = line(wob), line(tob)
    eps, zeta, sigma = 2 * m2 / A**2, A * m1 / (2 * m2), b1 / (A * L)
    gm, beta = 2 * b2 / (A * b1), b2 * m1 / (b1 * m2)
    return np.stack([eps, zeta, sigma, gm, (1 - beta) * eps, beta], axis=1)


def test_delta_method_agrees_with_bootstrap(capsys):
    frame = noisy_frame(seed=0)
    result = regress(frame, A, L)
    delta = np.array([result.stderr(k) for k in NAMES])
    d, wob, tob = (frame[k].to_numpy() for k in ("depth_of_cut_m", "wob_n", "tob_nm"))
    n, b = len(d), 2000
    rng = np.random.default_rng(1)
    # Parametric: new Gaussian residuals around the fitted lines with the fitted variances.
    dd = np.broadcast_to(d, (b, n))
    par = _batch_parameters(
        dd,
        result.wob_line.predict(dd) + rng.normal(0, math.sqrt(result.wob_line.s2), (b, n)),
        result.tob_line.predict(dd) + rng.normal(0, math.sqrt(result.tob_line.s2), (b, n)),
    )
    # Nonparametric: resample the tests (pairs bootstrap).
    idx = rng.integers(0, n, (b, n))
    pairs = _batch_parameters(d[idx], wob[idx], tob[idx])
    ratio_par = par.std(axis=0, ddof=1) / delta
    ratio_pairs = pairs.std(axis=0, ddof=1) / delta
    with capsys.disabled():
        sys.stdout.write(
            "\nbootstrap SD / delta-method SE (" + ", ".join(NAMES) + ")\n"
            f"  parametric: {np.round(ratio_par, 3)}\n  pairs:      {np.round(ratio_pairs, 3)}\n"
        )
    assert np.all(np.abs(ratio_par - 1) < 0.10), ratio_par
    assert np.all(np.abs(ratio_pairs - 1) < 0.25), ratio_pairs


def test_estimated_cross_covariance_tracks_correlated_residuals():
    """A common error source (ρ = 0.9 between WOB and TOB noise): only the estimated cross term sees it."""
    base = law_frame(np.linspace(0.3e-3, 0.9e-3, 20))
    d, w0, t0 = (base[k].to_numpy() for k in ("depth_of_cut_m", "wob_n", "tob_nm"))
    rng = np.random.default_rng(3)
    rho, b, n = 0.9, 4000, d.size
    z1 = rng.standard_normal((b + 1, n))
    z2 = rho * z1 + math.sqrt(1 - rho**2) * rng.standard_normal((b + 1, n))
    wob, tob = w0 + 40.0 * z1, t0 + 0.5 * z2
    monte_carlo = _batch_parameters(np.broadcast_to(d, (b, n)), wob[1:], tob[1:]).std(axis=0, ddof=1)
    frame = pd.DataFrame({"wob_n": wob[0], "tob_nm": tob[0], "depth_of_cut_m": d})
    est = regress(frame, A, L, cross_covariance="estimated")
    ind = regress(frame, A, L)
    assert (
        est.residual_correlation == pytest.approx(ind.residual_correlation) and est.residual_correlation > 0.6
    )
    k = NAMES.index("zeta")  # ζ = a m1/(2 m2): positively correlated m1, m2 shrink its error
    assert abs(est.stderr("zeta") / monte_carlo[k] - 1) < 0.3
    assert ind.stderr("zeta") > 1.5 * monte_carlo[k]
    # Parameters of one line only are unaffected by the cross term.
    for name in ("epsilon_pa", "sigma_pa"):
        assert est.stderr(name) == pytest.approx(ind.stderr(name))


# --------------------------------------------------------------------------- edge cases and outputs


def test_refusals_and_degenerate_inputs():
    frame = law_frame(np.array([0.3e-3, 0.6e-3]))
    two = regress(frame, A, L)
    assert all(math.isnan(two.stderr(k)) for k in NAMES) and "only 2 tests" in two.warnings[0]
    with pytest.raises(RegressionError, match="at least 2"):
        regress(frame.iloc[:1], A, L)
    with pytest.raises(RegressionError, match="same depth"):
        regress(law_frame(np.array([0.5e-3] * 3)), A, L)
    with pytest.raises(RegressionError, match="wob_n"):
        regress(frame.drop(columns="wob_n"), A, L)
    with pytest.raises(RegressionError, match="positive"):
        regress(frame, 0.0, L)
    bad = frame.copy()
    bad.loc[0, "tob_nm"] = np.nan
    with pytest.raises(RegressionError, match="not finite"):
        regress(bad, A, L)
    neg = law_frame(np.linspace(0.2e-3, 1e-3, 4))
    neg["wob_n"] -= 2000.0  # intercept b1 < 0
    assert any("b1" in w for w in regress(neg, A, L).warnings)


def test_json_layout_is_strict_json():
    result = regress(noisy_frame(), A, L)
    out = result.to_json_dict()
    text = json.dumps(out, allow_nan=False)
    back = json.loads(text)
    assert set(back["parameters"]) == set(PARAMETER_NAMES)
    for name in PARAMETER_NAMES:
        assert set(back["parameters"][name]) == {"value", "stderr"}
        assert back["parameters"][name]["value"] == result.value(name)
    for key in ("m1", "b1", "m2", "b2"):
        assert set(back["lines"][key]) == {"value", "stderr"}
    assert 0.9 < back["lines"]["r2_wob"] <= 1 and 0.9 < back["lines"]["r2_tob"] <= 1
    assert set(back["es_diagram"]["E0_pa"]) == {"value", "stderr"} and "beta" in back["es_diagram"]
    assert back["n_tests"] == 20 and len(back["residuals"]) == 20 and len(back["es_diagram"]["tests"]) == 20
    assert np.allclose([r["wob_n"] for r in back["residuals"]], result.wob_line.residuals)
    two = regress(law_frame(np.array([0.3e-3, 0.6e-3])), A, L).to_json_dict()
    assert two["parameters"]["zeta"]["stderr"] is None
    json.dumps(two, allow_nan=False)


def test_plot_has_three_labelled_panels():
    import matplotlib.pyplot as plt

    frame = noisy_frame()
    fig = plot_regression(regress(frame, A, L), frame)
    axes = fig.get_axes()
    assert len(axes) == 3
    assert "d [mm]" in axes[0].get_xlabel() and "[N]" in axes[0].get_ylabel()
    assert "[N·m]" in axes[1].get_ylabel()
    assert "[MPa]" in axes[2].get_xlabel() and "[MPa]" in axes[2].get_ylabel()
    assert len(axes[0].collections) >= 1  # the confidence band
    plt.close(fig)


# --------------------------------------------------------------------------- command


def _run(argv):
    return cli.main(argv)


@pytest.fixture
def rig_toml(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text('variant = 2\npreset = "lab-rigid"\n')
    return path


def _write_summary_csv(path: Path, frame):
    out = pd.DataFrame(
        {
            "test_id": frame["test_id"],
            "wob_n": frame["wob_n"],
            "tob_nm": frame["tob_nm"],
            "depth_of_cut_mm": frame["depth_of_cut_m"] * 1e3,
        }
    )
    out.to_csv(path, index=False, float_format="%.17g")
    return path


def test_regress_command_on_a_summary(tmp_path, rig_toml, capsys):
    summary = _write_summary_csv(tmp_path / "summary.csv", noisy_frame())
    out = tmp_path / "out"
    assert _run(["regress", str(summary), "--config", str(rig_toml), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "epsilon_pa" in printed and "gamma_mu" in printed and "R²" in printed
    data = json.loads((out / "regression.json").read_text())
    direct = regress(noisy_frame(), A, L)
    assert data["parameters"]["zeta"]["value"] == pytest.approx(direct.value("zeta"), rel=1e-12)
    assert (out / "regression.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # no temporaries; the set's label (drilljax.outputs.SET_MARKER) beside it
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "regression.json", "regression.png", "tests.csv"]
    tests = json.loads((out / "regression.json").read_text())["tests"]
    assert [t["test_id"] for t in tests] == list(pd.read_csv(out / "tests.csv")["test_id"].astype(str))


def test_regress_command_on_a_manifest(tmp_path, rig_toml):
    """A time-series manifest is reduced to its averages first (synthetic steady records on the law)."""
    frame = law_frame(np.linspace(0.3e-3, 0.9e-3, 4))
    rows = []
    (tmp_path / "series").mkdir()
    t = np.arange(2000) * 1e-3
    for i, rec in frame.iterrows():
        rop = rec["depth_of_cut_m"] * OMEGA / (2 * np.pi)
        cols = pd.DataFrame(
            {
                "time_s": t,
                "wob_n": rec["wob_n"],
                "omega_rad_s": OMEGA,
                "bit_position_m": 0.01 + rop * t,
                "tob_nm": rec["tob_nm"],
            }
        )
        cols.to_csv(tmp_path / "series" / f"s{i}.csv", index=False, float_format="%.17g")
        rows.append(
            {
                "test_id": rec["test_id"],
                "file": f"series/s{i}.csv",
                "applied_weight_n": 1500.0,
                "omega_rad_s": OMEGA,
                "bhp_psi": 0.0,
                "flow_gpm": 0.0,
                "tool": "rigid",
            }
        )
    manifest = tmp_path / "manifest.csv"
    pd.DataFrame(rows).to_csv(manifest, index=False)
    result = run_regression(manifest, load_config(rig_toml), tmp_path / "out")
    for name, value in truth().items():
        assert math.isclose(result.value(name), value, rel_tol=1e-6), name
    assert (tmp_path / "out" / "regression.json").exists()


def test_regress_command_errors_write_nothing(tmp_path, rig_toml, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\na,1000,12,0.4\nb,1200,x,0.5\n")
    out = tmp_path / "out"
    assert _run(["regress", str(bad), "--config", str(rig_toml), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "line 3" in err and "'tob_nm'" in err
    assert not out.exists()
    good = _write_summary_csv(tmp_path / "s.csv", noisy_frame())
    broken = tmp_path / "broken.toml"
    broken.write_text("variant = 2\n[bit]\nradius_m = -1.0\n")
    assert _run(["regress", str(good), "--config", str(broken), "--out", str(out)]) == 2
    assert "bit.radius_m" in capsys.readouterr().err and not out.exists()
    one = tmp_path / "one.csv"
    one.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\na,1000,12,0.4\n")
    assert _run(["regress", str(one), "--config", str(rig_toml), "--out", str(out)]) == 2
    assert "at least 2" in capsys.readouterr().err and not out.exists()


def test_a_flat_torque_line_is_refused_not_divided_by():
    # A constant TOB channel once raised ZeroDivisionError in eq. 5.4 (zeta = m1/(epsilon a)).
    frame = pd.DataFrame({"test_id": ["a", "b", "c"], "wob_n": [1200.0, 1500.0, 1800.0],
                          "tob_nm": [18.0, 18.0, 18.0], "depth_of_cut_m": [3e-4, 4.5e-4, 6e-4]})
    with pytest.raises(RegressionError, match="TOB does not grow with the depth of cut"):
        regress(frame, 0.0156, 0.00488)


def test_regression_and_fit_results_read_alike_through_the_package_api():
    # identification's public names; both results' parameters are Estimates (.value and ["value"]).
    import identification

    assert {"regress", "fit", "FitResult", "RegressionResult", "Estimate", "load_drilloff_series",
            "load_drop_tests", "jackknife_covariance"} <= set(identification.__all__)
    result = identification.regress(noisy_frame(seed=4), A, L)
    est = result.parameters["epsilon_pa"]
    assert isinstance(est, identification.Estimate)
    assert est.value == est["value"] == result.value("epsilon_pa") and est.stderr == est["stderr"] > 0
    frame = result.to_frame()
    assert list(frame.columns) == ["value", "stderr"] and frame.index.name == "parameter"
    assert frame.loc["zeta", "value"] == result.parameters["zeta"].value
    assert set(frame.index) == set(NAMES)
    with pytest.raises(KeyError):
        est["start"]  # the regression has no start
    fitted = identification.Estimate(1.0, 0.1, start=2.0, stderr_gauss_newton=0.05, stderr_jackknife=0.1)
    assert fitted.to_json() == {"value": 1.0, "stderr": 0.1, "stderr_gauss_newton": 0.05, "stderr_jackknife": 0.1}
    assert fitted.get("start") == 2.0 and "start" in fitted and est.get("start") is None
    assert dict(est) == {"value": est.value, "stderr": est.stderr} == est  # a read-only mapping too
    with pytest.raises(AttributeError):
        _ = identification.no_such_name
