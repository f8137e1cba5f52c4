"""The command line: outputs, overrides, refusals, and nothing written on failure."""

import json
import re
import tomllib

import pandas as pd
import pytest

from drilljax.cli import main

SUMMARY_KEYS = {
    "rop_m_s", "depth_of_cut_m", "wob_n", "tob_nm", "omega_min_rad_s", "omega_max_rad_s",
    "stick_slip_severity", "stick_fraction", "bit_bounce_fraction", "backward_rotation_fraction",
    "first_stick_time_s", "regime",
}


def _write(tmp_path, text, name="run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_simulate_writes_timeseries_summary_and_plot(tmp_path, capsys):
    cfg = _write(tmp_path, 'variant = 2\npreset = "lab-double-strong"\n[numerics]\nduration_s = 0.2\n')
    out = tmp_path / "out"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["regime"] == "steady" and summary["first_stick_time_s"] is None
    frame = pd.read_csv(out / "timeseries.csv")
    assert list(frame.columns) == ["time_s", "theta_rad", "omega_rad_s", "u_m", "v_m_s", "depth_of_cut_m", "wob_n",
                                   "tob_nm", "v_top_m_s", "tool_compression_m", "head_position_m"]
    assert len(frame) == 200 and frame["time_s"].iloc[1] == 1e-3
    assert (out / "plot.png").stat().st_size > 10_000
    # --quiet: the one line naming the files, no summary table (SPEC §6: the same in every command)
    assert capsys.readouterr().out.splitlines() == [f"wrote {out}/timeseries.csv, summary.json, plot.png"]
    # no temporary files left; the set's label (drilljax.outputs.SET_MARKER) is the one hidden file
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".drilljax-set"]


def test_set_overrides_the_file(tmp_path):
    cfg = _write(tmp_path, 'preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.2\n')
    out = tmp_path / "o"
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet", "--set", "operation.wob_n=50000",
                 "--set", "numerics.duration_s=0.3"]) == 0
    frame = pd.read_csv(out / "timeseries.csv")
    assert len(frame) == 300
    assert abs(frame["wob_n"].iloc[0] - 50_000) < 1e-6


def test_config_error_names_the_key_and_writes_nothing(tmp_path, capsys):
    cfg = _write(tmp_path, 'preset = "table4.1-sim2"\n[numerics]\ndt = 1e-5\n')
    out = tmp_path / "never"
    assert main(["simulate", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "numerics.dt" in err and "numerics.dt_s" in err and "run.toml" in err
    assert not out.exists()


def test_bad_override_is_refused(tmp_path, capsys):
    cfg = _write(tmp_path, 'preset = "table4.1-sim2"\n')
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "x"), "--set", "numerics.dtype=float32"]) == 2
    assert "float32" in capsys.readouterr().err


def test_fault_at_run_time_writes_nothing(tmp_path, capsys):
    # Cells as narrow as the config allows at Omega_o = 10 rad/s; stick-slip then swings
    # Omega to ~29 rad/s and a step crosses two cells: the run stops, nothing is written.
    cfg = _write(tmp_path, 'preset = "table4.1-sim2"\n[operation]\nomega_rad_s = 10.0\n'
                           '[numerics]\nduration_s = 10.0\nhistory_cells = 6900\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("old")
    assert main(["simulate", str(cfg), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "crossed more than one history cell" in err and "Nothing was written" in err
    assert (out / "summary.json").read_text() == "old"
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_quick_demo_runs_the_whole_pipeline(tmp_path, capsys):
    assert main(["demo", "--quick", "--out", str(tmp_path / "demo")]) == 0  # --quiet would hide the tables
    out = capsys.readouterr().out
    assert "epsilon_pa" in out and "rack_pinion_ns_m" in out and "demo finished" in out
    assert "stick-slip" in out and "regime" in out
    for case in ("field", "field-stick-slip", "lab"):
        assert (tmp_path / "demo" / case / "plot.png").exists()
    for name in ("regress/regression.json", "fit/fit.json", "map/map.csv", "lab/summary.json"):
        assert (tmp_path / "demo" / name).exists(), name


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.startswith("drilljax ")


def test_synth_regress_fit_and_the_fitted_config_simulates(tmp_path, capsys):
    rig = _write(tmp_path, 'variant = 2\npreset = "lab-double-strong"\n')
    data = tmp_path / "data"
    assert main(["synth", "--config", str(rig), "--weights", "1400:2200:3", "--duration", "1.0",
                 "--out", str(data)]) == 0
    assert main(["regress", str(data / "drilloff.csv"), "--config", str(rig), "--out", str(tmp_path / "r")]) == 0
    reg = json.loads((tmp_path / "r" / "regression.json").read_text())
    assert set(reg["parameters"]) >= {"epsilon_pa", "zeta", "sigma_pa", "gamma_mu"}
    # the recorded reductions: each test's steady window and averages (SPEC §6)
    assert len(reg["tests"]) == 3
    assert all(0 <= t["steady_start_s"] < t["steady_end_s"] <= 1.0 and t["rop_m_s"] > 0 for t in reg["tests"])
    out = tmp_path / "f"
    assert main(["fit", "--drilloff", str(data / "drilloff.csv"), "--drop", str(data / "drops.csv"),
                 "--config", str(rig), "--free", "epsilon_pa,sigma_pa,rack_pinion_ns_m", "--out", str(out),
                 "--max-iterations", "3",
                 # 1 s records simulated from drilljax's own start: compare at their own times
                 "--settle-s", "0", "--quiet"]) == 0
    fit = json.loads((out / "fit.json").read_text())
    assert set(fit["parameters"]) == {"epsilon_pa", "sigma_pa", "rack_pinion_ns_m"}
    assert all(v["stderr"] > 0 for v in fit["parameters"].values())
    assert (out / "fit.png").stat().st_size > 10_000
    rows = fit["tests"]
    assert len(rows) == 3 and all(r["excluded"] is False for r in rows)
    assert all(r["steady_start_s"] < r["steady_end_s"] and r["simulated_rop_m_s"] > 0 for r in rows)
    assert (out / "tests.csv").read_text().splitlines()[0].startswith("test_id,")
    # fitted.toml: the preset, the fitted values and the median test's operating point, nothing derived
    fitted = tomllib.loads((out / "fitted.toml").read_text())
    assert fitted["preset"] == "lab-double-strong" and "analysis" not in fitted
    refined = [w for w in fit["warnings"] if "FitOptions.step_refinements" in w]
    # numerics only where the fit went on at a smaller step, which it then carries
    assert set(fitted.get("numerics", {})) == ({"dt_s"} if refined else set()), (fitted, refined)
    if refined:
        assert f"the fit goes on at dt = {fitted['numerics']['dt_s']:g} s" in refined[-1]
    assert set(fitted["rock"]) == {"epsilon_pa", "sigma_pa"} and set(fitted["rig"]) == {"rack_pinion_ns_m"}
    assert fitted["operation"]["applied_weight_n"] == 1800.0  # of 1400, 1800, 2200 N
    assert "median" in (out / "fitted.toml").read_text()
    capsys.readouterr()
    assert main(["simulate", str(out / "fitted.toml"), "--out", str(tmp_path / "s"), "--quiet",
                 "--set", "numerics.duration_s=0.2"]) == 0  # the window follows the duration


def test_fit_refuses_a_negative_settle_time_before_compute(tmp_path, capsys):
    rig = _write(tmp_path, 'variant = 2\npreset = "lab-double-strong"\n')
    drops = tmp_path / "drops.csv"
    drops.write_text("test_id,file,kind\n")
    with pytest.raises(SystemExit) as exit_:
        main(["fit", "--drop", str(drops), "--config", str(rig), "--settle-s", "-1"])
    assert exit_.value.code == 2
    assert "--settle-s" in capsys.readouterr().err


def test_fit_refuses_bad_free_names(tmp_path, capsys):
    rig = _write(tmp_path, 'variant = 2\npreset = "lab-double-strong"\n')
    drops = tmp_path / "drops.csv"
    drops.write_text("test_id,file,kind\n")
    assert main(["fit", "--drop", str(drops), "--config", str(rig), "--free", "nope"]) == 2
    assert "drilljax fit:" in capsys.readouterr().err
    # a near miss is named with the parameter it probably is, before any data are read
    assert main(["fit", "--drop", str(tmp_path / "absent.csv"), "--config", str(rig), "--free", "rack_pinion"]) == 2
    assert "unknown parameter 'rack_pinion' (did you mean rack_pinion_ns_m?)" in capsys.readouterr().err


@pytest.mark.parametrize("command", [
    ["simulate", "examples/lab_single_strong.toml"],
    ["regress", "data/examples/drilloff.csv", "--config", "data/examples/rig.toml"],
    ["fit", "--drop", "data/examples/drops.csv", "--config", "data/examples/rig.toml"],
])
def test_an_unwritable_out_is_refused_before_compute(tmp_path, capsys, command):
    import os
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    command = [str(root / a) if "/" in a else a for a in command]
    afile = tmp_path / "afile"
    afile.write_text("x")
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    cases = [(afile / "out", "is not a folder"), (afile, "is not a folder"), ("", "empty")]
    if os.geteuid() != 0:  # root writes anywhere
        cases.append((locked / "out", "not writable"))
    for out, why in cases:
        assert main([*command, "--out", str(out)]) == 2, out
        err = capsys.readouterr().err
        assert "--out" in err and why in err and "Nothing was computed" in err
    assert not (locked / "out").exists()


def test_warnings_print_as_one_line(tmp_path, capsys):
    import warnings

    from drilljax.cli import _one_line_warning

    _one_line_warning(UserWarning("a\n  two-line   note"), UserWarning, "x.py", 1)
    assert capsys.readouterr().err == "warning: a two-line note\n"
    _one_line_warning(UserWarning("a note"), UserWarning, "x.py", 1, command="fit")
    assert capsys.readouterr().err == "drilljax fit: warning: a note\n"  # as the commands' own lines
    shown = warnings.showwarning
    assert main(["simulate", "nope.toml"]) == 2  # a usage error
    assert warnings.showwarning is shown  # restored


def test_the_simulate_plot_title_gives_the_operating_point_not_the_path(tmp_path):
    from drilljax.cli import operating_point_title
    from drilljax.config import load_config

    cfg = load_config({"preset": "lab-single-strong"}, overrides=["operation.applied_weight_n=1600"])
    title = operating_point_title(cfg)
    assert "1600 N" in title and "single-strong" in title and "rad/s" in title
    field = operating_point_title(load_config({"preset": "table4.1-sim2"}))
    assert "76.9 kN" in field and "variant 1" in field


def test_simulate_names_the_preset_a_minimal_config_inherits_from(tmp_path, capsys):
    rig = _write(tmp_path, "variant = 2\n[operation]\napplied_weight_n = 1700.0\n")
    assert main(["simulate", str(rig), "--set", "numerics.duration_s=0.05", "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert re.search(r"2 of (\d+) keys set from run.toml; the other (\d+) come from the preset 'lab-single-strong'",
                     out) and "default base" in out
    rig = _write(tmp_path, 'preset = "lab-rigid"\n', name="named.toml")
    assert main(["simulate", str(rig), "--set", "numerics.duration_s=0.05", "--out", str(tmp_path / "p")]) == 0
    out = capsys.readouterr().out
    assert "come from the preset 'lab-rigid'" in out and "default base" not in out


def test_every_command_takes_the_shared_options():
    # SPEC §6: --out and --quiet everywhere, --set wherever a config is read.
    import argparse

    from drilljax.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    reads_config = {"simulate", "regress", "fit", "map", "stability", "synth", "riser"}
    for name, parser in sub.choices.items():
        options = {o for a in parser._actions for o in a.option_strings}
        assert {"--out", "--quiet"} <= options, name
        assert ("--set" in options) == (name in reads_config), name
        # one way that works on every command that reads a config (simulate, map and riser also
        # take it positionally, as SPEC §6 writes them)
        assert ("--config" in options) == (name in reads_config), name


@pytest.mark.parametrize("how, code, fragment", [
    (["--config", "{cfg}"], 0, ""),
    (["{cfg}", "--config", "{cfg}"], 0, ""),
    (["{cfg}", "--config", "{other}"], 2, "two configs given"),
    ([], 2, "the config is required"),
])
def test_simulate_takes_its_config_positionally_or_as_config(tmp_path, capsys, how, code, fragment):
    cfg = _write(tmp_path, 'preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.05\n')
    other = _write(tmp_path, 'preset = "table4.1-sim2"\n', "other.toml")
    argv = [a.format(cfg=cfg, other=other) for a in how]
    assert main(["simulate", *argv, "--out", str(tmp_path / "o"), "--quiet"]) == code
    assert fragment in capsys.readouterr().err
    assert (tmp_path / "o" / "summary.json").exists() == (code == 0)


@pytest.mark.parametrize("error, fragment", [(RuntimeError("boom"), "internal error: RuntimeError: boom"),
                                             (OSError(28, "No space left on device", "x.csv"),
                                              "No space left on device: x.csv")])
def test_an_unexpected_error_is_one_line_and_exit_1(tmp_path, capsys, monkeypatch, error, fragment):
    import drilljax.cli as cli

    def failing_writer(*args, **kwargs):
        raise error

    monkeypatch.setattr(cli, "run_simulation", failing_writer)
    rig = _write(tmp_path, 'preset = "lab-rigid"\n')
    assert main(["simulate", str(rig), "--quiet", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    with pytest.raises(type(error)):
        main(["simulate", str(rig), "--quiet", "--out", str(tmp_path / "o"), "--debug"])


@pytest.mark.parametrize("extra, fragment", [(["--weights", "1300:2300:0"], "N >= 1"),
                                             (["--duration", "0.005"], "too short")])
def test_synth_refuses_what_it_cannot_make(tmp_path, capsys, extra, fragment):
    rig = _write(tmp_path, 'preset = "lab-double-strong"\n')
    assert main(["synth", "--config", str(rig), "--out", str(tmp_path / "d"), *extra]) == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def test_a_killed_writers_debris_is_removed_and_simulate_writes_a_set(tmp_path, capsys):
    # SIGKILL during a write left a hidden .timeseries.csv.*.csv (31 MB) in the folder and a
    # temporary set folder beside it, never cleaned up.
    from drilljax.outputs import TEMP_MARK

    path = _write(tmp_path, 'preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.05\n')
    out = tmp_path / "out"
    out.mkdir()
    stale_file = out / f".timeseries.csv.{TEMP_MARK}x1.csv"
    stale_file.write_text("half a file")
    stale_set = tmp_path / f".out.{TEMP_MARK}x2"
    stale_set.mkdir()
    (stale_set / "summary.json").write_text("{")
    mine = out / "notes.txt"  # a user's own file stays
    mine.write_text("mine")
    assert main(["simulate", str(path), "--out", str(out), "--quiet"]) == 0
    assert not stale_file.exists() and not stale_set.exists() and mine.exists()
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "notes.txt", "plot.png", "summary.json",
                                                     "timeseries.csv"]
    assert not list(tmp_path.glob(f".*{TEMP_MARK}*"))


def test_simulate_into_a_folder_another_writer_holds_is_refused_before_compute(tmp_path, capsys):
    import os

    path = _write(tmp_path, 'preset = "table4.1-sim2"\n[numerics]\nduration_s = 0.05\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / ".drilljax.lock").write_text(str(os.getppid()))  # a live process
    assert main(["simulate", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"pid {os.getppid()}" in err and "Nothing was computed" in err
    assert sorted(p.name for p in out.iterdir()) == [".drilljax.lock"]
