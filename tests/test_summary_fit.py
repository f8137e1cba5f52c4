"""The fit from drill-off averages (``drilljax fit --summary``, SPEC §5): the loader's fit form, recovery of
a parameter from drilljax's own means, the refusals (too few tests, a direction the means cannot inform), and
the command's output set."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import drilljax
from identification import FitError, SummaryOptions, fit_summary, load_drilloff_summary, simulated_means
from identification.data import DataError

ROOT = Path(__file__).resolve().parents[1]
SHORT = SummaryOptions(settle_s=0.5, window_s=0.5, grid_points=5, grid_span=2.0)


def _write(path: Path, rows: list, columns: list) -> Path:
    pd.DataFrame(rows, columns=columns).to_csv(path, index=False)
    return path


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.floats(800, 2500), st.floats(5, 40), st.floats(0.2, 5.0)), min_size=1, max_size=8))
def test_summary_for_fit_reads_operating_points_and_rop(tmp_path_factory, rows):
    # wob_n and tob_nm may be absent; ROP comes back in m/s, Omega and the weight as written.
    path = _write(tmp_path_factory.mktemp("s") / "s.csv",
                  [(f"T{i}", w, o, r) for i, (w, o, r) in enumerate(rows)],
                  ["test_id", "applied_weight_n", "omega_rad_s", "rop_mm_s"])
    frame = load_drilloff_summary(path, for_fit=True)
    np.testing.assert_allclose(frame["rop_m_s"], [r * 1e-3 for _, _, r in rows], rtol=1e-12)
    np.testing.assert_allclose(frame["applied_weight_n"], [w for w, _, _ in rows], rtol=1e-12)
    assert "wob_n" not in frame and "tob_nm" not in frame


def test_summary_for_fit_reads_d_as_rop(tmp_path):
    path = _write(tmp_path / "s.csv", [("A", 1500.0, 25.0, 0.5)], ["test_id", "applied_weight_n", "omega_rad_s",
                                                                   "depth_of_cut_mm"])
    frame = load_drilloff_summary(path, for_fit=True)
    assert frame["rop_m_s"].iloc[0] == pytest.approx(0.5e-3 * 25.0 / (2 * math.pi), rel=1e-12)


@pytest.mark.parametrize("missing", ["applied_weight_n", "omega_rad_s"])
def test_summary_for_fit_names_a_missing_operating_point(tmp_path, missing):
    columns = [c for c in ["test_id", "applied_weight_n", "omega_rad_s", "rop_mm_s"] if c != missing]
    path = _write(tmp_path / "s.csv", [("A", 1500.0, 2.0)], columns)
    with pytest.raises(DataError, match=missing):
        load_drilloff_summary(path, for_fit=True)


def test_the_regression_still_needs_wob_and_tob(tmp_path):
    path = _write(tmp_path / "s.csv", [("A", 1500.0, 25.0, 2.0)], ["test_id", "applied_weight_n", "omega_rad_s",
                                                                   "rop_mm_s"])
    with pytest.raises(DataError, match="wob_n"):
        load_drilloff_summary(path)


def test_the_thesis_table_is_table_5_7_as_printed():
    # data/thesis/table5_6_5_7.csv is the summary form of table_5_7.csv's measured columns.
    frame = load_drilloff_summary(ROOT / "data" / "thesis" / "table5_6_5_7.csv", for_fit=True)
    table = pd.read_csv(ROOT / "data" / "thesis" / "table_5_7.csv", comment="#")
    np.testing.assert_array_equal(frame["applied_weight_n"], table["total_applied_weight_n"])
    np.testing.assert_array_equal(frame["omega_rad_s"], table["omega_rad_s"])
    np.testing.assert_allclose(frame["rop_m_s"] * 1e3, table["measured_rop_mm_s"], rtol=1e-12)
    np.testing.assert_allclose(frame["depth_of_cut_m"] * 1e3, table["measured_d_mm"], rtol=1e-12)


@pytest.fixture(scope="module")
def own_means(tmp_path_factory):
    """A summary of drilljax's own ROP, WOB and TOB means at a known rock (the single-strong rig, epsilon
    +8 %, gamma_mu -5 %), at SHORT's settle and window, and the nominal config."""
    nominal = drilljax.load_config({"variant": 2, "preset": "lab-single-strong"})
    truth = {"epsilon_pa": 1.08 * nominal.params.epsilon_pa, "gamma_mu": 0.95 * nominal.params.gamma_mu}
    frame = pd.DataFrame({"test_id": ["A", "B", "C", "D"], "applied_weight_n": [1400.0, 1650.0, 1900.0, 2150.0],
                          "omega_rad_s": [24.0, 26.0, 25.0, 28.0], "bhp_psi": [100.0, 120.0, 120.0, 135.0]})
    means = simulated_means(nominal.with_params(truth), frame, SHORT)
    frame["rop_mm_s"], frame["wob_n"], frame["tob_nm"] = means["rop_m_s"] * 1e3, means["wob_n"], means["tob_nm"]
    path = tmp_path_factory.mktemp("own") / "summary.csv"
    frame.to_csv(path, index=False)
    return nominal, path, truth


def test_fit_summary_recovers_the_rock_of_its_own_means(own_means):
    nominal, path, truth = own_means
    frame = load_drilloff_summary(path, for_fit=True)
    result = fit_summary(nominal, frame, free=("epsilon_pa", "gamma_mu"), options=SHORT, progress=False)
    assert result.converged
    for name, value in truth.items():
        assert result.parameters[name].value == pytest.approx(value, rel=1e-3), name
    assert result.grid is not None and len(result.grid["loss"]) == SHORT.grid_points**2
    row = result.tests[0]
    assert {"measured_rop_m_s", "simulated_rop_m_s", "measured_wob_n", "simulated_tob_nm",
            "simulated_regime"} <= set(row)


def test_fit_summary_refuses_a_stiffness_that_steady_drilling_does_not_show(own_means):
    # Over SHORT's 1 s the single-strong rig drills steadily: its mean ROP, WOB and TOB change by ~1e-8
    # under a 10 % change of k_s. The fit says so from the Jacobian instead of returning a number.
    nominal, path, _ = own_means
    frame = load_drilloff_summary(path, for_fit=True)
    with pytest.raises(FitError, match="do not inform tool_stiffness_n_m"):
        fit_summary(nominal, frame, free=("tool_stiffness_n_m",), options=SHORT, progress=False)


def test_fit_summary_refuses_more_parameters_than_tests(own_means):
    nominal, path, _ = own_means
    frame = load_drilloff_summary(path, for_fit=True).iloc[:1]
    frame = frame[["test_id", "applied_weight_n", "omega_rad_s", "rop_m_s"]]
    with pytest.raises(FitError, match="cannot determine 2 free parameters"):
        fit_summary(nominal, frame, free=("tool_stiffness_n_m", "tool_damping_ns_m"), options=SHORT, progress=False)


def test_fit_summary_refuses_what_the_means_cannot_separate(tmp_path):
    # With one rigid mass (tool "none") the rack-and-pinion and the seal damp one velocity, the ROP's:
    # (R_rp + R_seal) V ~ 1.5 N against a WOB of 1400 N, so the mean ROP moves by < 0.1 % per e-fold of
    # either, and by the sum only.
    config = drilljax.load_config({"variant": 2, "preset": "lab-none"})
    path = _write(tmp_path / "s.csv", [(f"T{i}", w, 25.0, r) for i, (w, r) in
                                       enumerate([(1400.0, 1.5), (1700.0, 2.0), (2000.0, 2.6)])],
                  ["test_id", "applied_weight_n", "omega_rad_s", "rop_mm_s"])
    frame = load_drilloff_summary(path, for_fit=True)
    with pytest.raises(FitError, match="do not inform") as err:
        fit_summary(config, frame, free=("rack_pinion_ns_m", "seal_ns_m"), options=SHORT, progress=False)
    assert "rack_pinion_ns_m" in str(err.value) and "seal_ns_m" in str(err.value)


def test_fit_summary_command_writes_its_output_set(own_means, tmp_path):
    nominal, path, truth = own_means
    (tmp_path / "rig.toml").write_text('variant = 2\npreset = "lab-single-strong"\n')
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "drilljax", "fit", "--summary", str(path), "--config",
                          str(tmp_path / "rig.toml"), "--free", "epsilon_pa", "--settle-s", "0.5",
                          "--window-s", "0.5", "--out", str(out), "--quiet"], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr
    payload = json.loads((out / "fit.json").read_text())
    # gamma_mu held at the nominal -5 %: epsilon absorbs part of it, so only near the truth
    assert payload["parameters"]["epsilon_pa"]["value"] == pytest.approx(truth["epsilon_pa"], rel=0.05)
    assert {"fit.json", "fitted.toml", "fit.png", "tests.csv"} <= {p.name for p in out.iterdir()}
    assert drilljax.load_config(out / "fitted.toml").params.epsilon_pa == pytest.approx(
        payload["parameters"]["epsilon_pa"]["value"])


@pytest.mark.parametrize("argv, message", [
    (["--free", "tool_stiffness_n_m", "--drilloff", "x.csv"], "cannot go with --summary"),
    ([], "--summary needs --free"),
    (["--free", ""], "none empty"),
    (["--free", "zeta,,sigma_pa"], "none empty"),
    (["--free", "zeta,zeta"], "zeta given more than once"),
])
def test_fit_summary_command_refuses_before_compute(own_means, tmp_path, argv, message):
    _, path, _ = own_means
    run = subprocess.run([sys.executable, "-m", "drilljax", "fit", "--summary", str(path), "--config",
                          str(ROOT / "data" / "examples" / "rig.toml"), "--out", str(tmp_path / "o"), *argv],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and message in run.stderr, run.stderr
    assert not (tmp_path / "o").exists()


def test_a_tests_means_do_not_depend_on_the_batch_it_ran_in(own_means):
    # The fit simulates each (point, test) once and reads a repeat from the first run, in batches of one
    # size: that changes no number only if a member's means are the same alone as among the others.
    nominal, path, truth = own_means
    frame = load_drilloff_summary(path, for_fit=True)
    together = simulated_means(nominal.with_params(truth), frame, SHORT)
    for i in range(len(frame)):
        alone = simulated_means(nominal.with_params(truth), frame.iloc[[i]].reset_index(drop=True), SHORT)
        for name in ("rop_m_s", "wob_n", "tob_nm"):
            assert alone[name][0] == together[name][i], (i, name)


def test_fit_summary_skips_a_second_pass_that_would_only_rescale_the_first(own_means):
    # ROP alone, scattered by +-4 %: the second pass's one sigma (from the residuals, above the first
    # pass's 1 %) multiplies every residual by one factor, so the first pass's converged end is the second's.
    nominal, path, _ = own_means
    frame = load_drilloff_summary(path, for_fit=True)[["test_id", "applied_weight_n", "omega_rad_s", "bhp_psi",
                                                       "rop_m_s"]]
    frame["rop_m_s"] *= 1 + 0.04 * np.array([1.0, -1.0, -1.0, 1.0])
    result = fit_summary(nominal, frame, free=("epsilon_pa",), options=SHORT, progress=False)
    assert result.converged and result.stopping[0]["converged"]
    assert result.stopping[1]["steps"] == 0 and result.stopping[1]["reason"].startswith("skipped")
    assert result.relative_sigma["rop_m_s"] > 0.01
    # the loss at the residuals' own dof-corrected sigma: (n - p) / 2
    assert result.loss_history[-1] == pytest.approx((len(frame) - 1) / 2, rel=1e-9)
    assert result.parameters["epsilon_pa"].stderr > 0
