"""Every thesis-reproduction script (experiments/fig4_*, fig5_*, table4_3, rigid_tool_dt, fit_window_roughness,
stiff_integration_gradients, appendix_d_cuttings) runs with --quick.

Each is imported and its ``main(["--quick", "--out", tmp])`` called in-process (the compiled
simulators are shared between scripts of one worker). A script passes if it returns 0, writes
the CSV and PNG files it documents (non-empty, readable) and records its runtime.
"""

import importlib
import json
import sys
from pathlib import Path

import matplotlib
import pandas as pd
import pytest

matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCRIPTS = {
    "fig4_2_omega_effect": ["fig4_2_summary.csv", "fig4_2_timeseries.csv", "fig4_2_omega_effect.png",
                            "fig4_2_rest_start.png"],
    "fig4_3_stick_phase": ["fig4_3_summary.csv", "fig4_3_zoom.csv", "fig4_3_stick_phase.png"],
    "fig4_4_wob_effect": ["fig4_4_summary.csv", "fig4_4_timeseries.csv", "fig4_4_wob_effect.png"],
    "fig4_5_6_table42": ["fig4_5_6_summary.csv", "fig4_5_6_timeseries.csv", "fig4_5_table42.png",
                         "fig4_6_table42.png"],
    "table4_3": ["table4_3.csv", "table4_3_candidates.csv", "fig4_7_wearflat.png"],
    "fig4_8_zeta_beta": ["fig4_8_summary.csv", "fig4_8_timeseries.csv", "fig4_8_zeta_beta.png"],
    "fig4_9_10_velocity_weakening": ["fig4_9_10_sweep.csv", "fig4_9_10_by_speed.csv", "fig4_10_timeseries.csv",
                                     "fig4_9_tob.png", "fig4_10_depth_of_cut.png"],
    "fig5_5_drilloff_regression": ["fig5_5_regression.csv", "fig5_5_tests.csv", "fig5_5_drilloff_regression.png"],
    "fig5_8_9_drop_tests": ["fig5_8_9_summary.csv", "fig5_8_9_drops.csv", "fig5_8_9_drop_tests.png"],
    "fig5_11_14_performance": ["table5_6.csv", "table5_7.csv", "fig5_11_14_rows.csv", "fig5_11_14_sweep.csv",
                               "fig5_11_14_rigid_bounce.csv", "fig5_11_14_sensitivity.csv",
                               "fig5_11_14_duration.csv", "fig5_11_14_duration_summary.csv", "table5_6_7_summary.csv",
                               "fig5_11_rigid.png",
                               "fig5_12_single_strong.png", "fig5_13_double_strong.png", "fig5_14_comparison.png",
                               "fig5_11_14_rigid_bounce.png"],
    "fig5_15_20_frequency": ["fig5_15_20_summary.csv", "fig5_15_16_displacement.csv", "fig5_17_20_spectra.csv",
                             "fig5_15_16_axial_displacement.png", "fig5_17_fft_simulated.png",
                             "fig5_18_20_unbalance.png"],
    "rigid_tool_dt": ["rigid_tool_dt.csv", "rigid_tool_roughness.csv", "rigid_tool_dt.png"],
    "fit_window_roughness": ["fit_window_roughness.csv", "fit_window_roughness.png"],
    "stiff_integration_gradients": ["stiff_integration_gradients.csv", "stiff_integration_gradients_presets.csv"],
    "appendix_d_cuttings": ["appendix_d_table1.csv", "appendix_d_summary.csv", "appendix_d_section.csv",
                            "appendix_d_threshold.csv", "appendix_d_table1.png", "appendix_d_bar_psd.png"],
}


def _check_table_5_7(out: Path):
    # The thesis's inputs are carried through unchanged and the static d0 of the 1894.302 N
    # row is the thesis's simulated 0.630 mm within 0.5 % (README, SPEC §3).
    tab = pd.read_csv(out / "table5_7.csv")
    thesis = pd.read_csv(ROOT / "data" / "thesis" / "table_5_7.csv", comment="#")
    assert set(tab.total_applied_weight_n) == set(thesis.total_applied_weight_n)
    row = tab[(tab.total_applied_weight_n == 1894.302)].iloc[0]
    assert abs(row.pct_static_d0_vs_thesis_sim) < 0.5


def _check_spectra(out: Path):
    # §5.4.2: 3.92 Hz fundamental for the 24.602 rad/s row; the spectrum's resolution is 1/record.
    s = pd.read_csv(out / "fig5_15_20_summary.csv")
    sim = s[(s.case == "simulated") & (s.total_applied_weight_n == 2127.37)]
    assert (sim.one_x_hz.round(2) == 3.92).all()
    assert ((sim.resolution_hz - 1 / sim.record_s).abs() < 1e-9).all()


def _check_table_1(out: Path):
    # Appendix D Table 1: sample #36's coarseness index as printed, every cumulative % to the digit.
    summary = pd.read_csv(out / "appendix_d_summary.csv").set_index("quantity")
    assert abs(summary.loc["coarseness_index", "ours"] - 335.15) < 5e-3
    assert (pd.read_csv(out / "appendix_d_table1.csv").cumulative_diff_pct_points.abs() < 5e-3).all()


EXTRA_CHECKS = {"fig5_11_14_performance": _check_table_5_7, "fig5_15_20_frequency": _check_spectra,
                "appendix_d_cuttings": _check_table_1}


def test_every_script_is_listed():
    patterns = ("fig4_*.py", "fig5_*.py", "table4_3.py", "rigid_tool_dt.py", "fit_window_roughness.py",
                "stiff_integration_gradients.py", "appendix_d_cuttings.py")
    found = {p.stem for pattern in patterns for p in (ROOT / "experiments").glob(pattern)}
    assert found == set(SCRIPTS)


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_script_runs_quick(script, tmp_path):
    module = importlib.import_module(f"experiments.{script}")
    assert module.main(["--quick", "--out", str(tmp_path)]) == 0
    for name in SCRIPTS[script]:
        path = tmp_path / name
        assert path.is_file() and path.stat().st_size > 0, name
        if name.endswith(".csv"):
            frame = pd.read_csv(path)
            assert len(frame) > 0 and len(frame.columns) > 1, name
        else:
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    runtimes = pd.read_csv(tmp_path / "runtimes.csv")
    assert ((runtimes.script == script) & (runtimes["mode"] == "quick")).sum() == 1
    if script in EXTRA_CHECKS:
        EXTRA_CHECKS[script](tmp_path)




def test_identification_study_runs_quick(tmp_path):
    # The study behind the README's identification table, at CI size (numbers not meaningful):
    # one compliant tool, two noise seeds, the per-seed CSV with a row per free parameter.
    from experiments import identification_study

    identification_study.main(["--quick", "--tools", "double-strong", "--seeds", "1,2", "--out", str(tmp_path)])
    frame = pd.read_csv(tmp_path / "identification_study_seeds.csv")
    assert set(frame.seed) == {1, 2}
    assert {"epsilon_pa", "zeta", "sigma_pa", "gamma_mu"} <= set(frame.parameter)
    assert frame.fit.notna().all() and (frame.fit_stderr > 0).all()


def test_identification_study_fits_with_another_method(tmp_path, monkeypatch):
    # --method fits every draw under that numerics.method instead of the preset's, and the summary says so
    # (results/identification_study_imex_euler.md). The fit itself is replaced by a probe of its config.
    import identification.fitting as fitting
    from experiments import identification_study

    seen = []

    def probe(config, *args, **kwargs):
        seen.append(config.settings.method)
        raise ValueError("probe: not fitted")

    monkeypatch.setattr(fitting, "fit", probe)
    identification_study.main(["--quick", "--tools", "double-strong", "--seeds", "1", "--out", str(tmp_path),
                               "--method", "imex-euler"])
    assert seen == ["imex-euler"]  # not the preset's imex-switch
    assert 'with numerics.method = "imex-euler"' in (tmp_path / "identification_study.md").read_text()


def test_make_example_data_help_writes_nothing(capsys):
    # It ignored its arguments: --help regenerated data/examples.
    mod = importlib.import_module("experiments.make_example_data")
    with pytest.raises(SystemExit) as err:
        mod.main(["--help"])
    assert err.value.code == 0 and "--out" in capsys.readouterr().out


def test_the_shipped_example_truth_is_what_make_example_data_writes(tmp_path):
    # data/examples/truth.json lagged the five hydraulics parameters the script writes. (The
    # record's simulated statistics are compared loosely: another CPU may round differently.)
    import json

    mod = importlib.import_module("experiments.make_example_data")
    assert mod.main(["--out", str(tmp_path)]) == 0
    made = json.loads((tmp_path / "truth.json").read_text())
    shipped = json.loads((ROOT / "data" / "examples" / "truth.json").read_text())
    assert made.keys() == shipped.keys()
    assert made["parameters"] == shipped["parameters"]
    for a, b in zip(made["tests"], shipped["tests"], strict=True):
        assert a.keys() == b.keys()
        for k, v in a.items():
            assert v == (b[k] if isinstance(v, str) else pytest.approx(b[k], rel=1e-6)), k


def test_lab_datasets_study_and_holdout_are_drawn_apart(tmp_path):
    """experiments/lab_datasets.py: SPEC §5 files with per-test speeds and pressures, the nominal rig (not the
    truth) as the user's config, and the study's and the holdout's draws from separate seed streams."""
    from drilljax.config import load_config
    from experiments import lab_datasets
    from identification.data import load_drilloff_series, load_drop_tests

    study = lab_datasets.draw_design("study", "single-300kN/m", 1)
    holdout = lab_datasets.draw_design("holdout", "single-300kN/m", 1)
    assert study == lab_datasets.draw_design("study", "single-300kN/m", 1)  # reproducible
    assert study["truth"] != holdout["truth"] and study["tests"] != holdout["tests"]
    speeds = [t["omega_rad_s"] for t in study["tests"]]
    assert min(speeds) < 26.5 < 28.5 < max(speeds)  # a low and a high speed in every draw
    assert all(-0.5 <= t["kick"] <= 0.3 for t in study["tests"])
    assert lab_datasets.main(["--set", "study", "--quick", "--tools", "single-300kN/m", "--draws", "1",
                              "--out", str(tmp_path)]) == 0
    folder = lab_datasets.dataset_folder(tmp_path, "single-300kN/m", 1)
    manifest = pd.read_csv(folder / "drilloff.csv")
    assert len(manifest) == 2 and manifest.omega_rad_s.nunique() == 2
    with pytest.warns(Warning):
        load_drilloff_series(folder / "drilloff.csv")  # 1 s records: the loader warns they may not be steady
    assert len(load_drop_tests(folder / "drops.csv")) == 4
    truth = json.loads((folder / "truth.json").read_text())
    rig = load_config(folder / "rig.toml")
    assert rig.params.tool_stiffness_n_m != truth["parameters"]["tool_stiffness_n_m"]  # nominal, not the truth


def test_summary_fit_thesis_runs_quick(tmp_path):
    # experiments/summary_fit_thesis.py at CI size (numbers not meaningful): Table 5.7's tests carried
    # through, the thesis's own misses beside drilljax's, a leave-one-out prediction per fitted test.
    from experiments import summary_fit_thesis

    assert summary_fit_thesis.main(["--quick", "--out", str(tmp_path)]) == 0
    rows = pd.read_csv(tmp_path / "summary_fit_thesis.csv")
    thesis = pd.read_csv(ROOT / "data" / "thesis" / "table_5_7.csv", comment="#")
    assert list(rows.measured_rop_mm_s) == list(thesis.measured_rop_mm_s)
    assert rows.fit_rop_mm_s.notna().all() and rows.leave_one_out_rop_mm_s.notna().sum() == 2
    text = (tmp_path / "summary_fit_thesis.md").read_text()
    assert "10.24" in text and "46.72" in text and "leave-one-test-out" in text
    assert (tmp_path / "summary_fit_thesis.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
