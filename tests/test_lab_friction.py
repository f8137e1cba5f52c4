"""A lab user's own files and folders (issue 34): DAQ headers, units rows, dropped samples, pre-triggers,
one output set per folder, and the help that says so."""

from __future__ import annotations

import argparse
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from drilljax import outputs
from drilljax.cli import build_parser, main
from identification.data import (
    GAP_MAX_FRACTION,
    GAP_MAX_SAMPLES,
    DataError,
    DataWarning,
    load_drilloff_series,
    load_drilloff_summary,
    load_drop_tests,
    normalise_column_name,
)

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "data" / "examples"
SERIES = ("time_s", "wob_n", "omega_rad_s", "bit_position_m", "tob_nm")
HYPOTHESIS = settings(max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                              HealthCheck.too_slow])


def _record(n=400, dt=1e-3, seed=0) -> dict:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    return {"time_s": t, "wob_n": 1500.0 + rng.normal(0, 5.0, n), "omega_rad_s": 25.0 + rng.normal(0, 0.1, n),
            "bit_position_m": 0.3 + 2e-3 * t + rng.normal(0, 2e-6, n), "tob_nm": 18.0 + rng.normal(0, 0.2, n)}


def _write(path: Path, columns: dict, *, header=None, before=(), after_header=(), keep=None) -> Path:
    names = list(columns)
    rows = range(len(columns[names[0]])) if keep is None else np.flatnonzero(keep)
    lines = [*before, ",".join(header or names), *after_header]
    lines += [",".join(repr(float(columns[k][i])) for k in names) for i in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _manifest(folder: Path, files) -> Path:
    rows = [f"T{i},{name},{1400 + 300 * i},25.0" for i, name in enumerate(files)]
    path = folder / "manifest.csv"
    path.write_text("test_id,file,applied_weight_n,omega_rad_s\n" + "\n".join(rows) + "\n")
    return path


def _load(manifest):
    return load_drilloff_series(manifest, require_operating_point=False, steady_start_s=0.0)


# ---------------------------------------------------------------- headers as DAQs write them


@pytest.mark.parametrize("daq, name", [
    ("Time (s)", "time_s"), ("WOB [N]", "wob_n"), ("Omega (rad/s)", "omega_rad_s"), ("RPM", "omega_rpm"),
    ("Bit-Position (m)", "bit_position_m"), ("TOB (N·m)", "tob_nm"), ("Current [A]", "motor_current_a"),
    ("time_s", "time_s"), ("Depth of cut (mm)", "depth_of_cut_mm"), ("ROP [mm/s]", "rop_mm_s"),
])
def test_daq_spellings_normalise_to_drilljax_names(daq, name):
    assert normalise_column_name(daq) == name


DAQ_NAMES = {
    "time_s": ["Time (s)", "TIME [s]", "time-s", "Time [sec]"],
    "wob_n": ["WOB [N]", "wob (N)", "WOB(N)"],
    "omega_rad_s": [("Omega (rad/s)", "omega_rad_s"), ("RPM", "omega_rpm"), ("omega [rad/s]", "omega_rad_s")],
    "bit_position_m": ["Bit position (m)", "bit-position [m]"],
    "tob_nm": ["TOB (N m)", "Tob [N·m]", "torque (N m)"],
}


@st.composite
def daq_headers(draw):
    renamed = draw(st.lists(st.sampled_from(SERIES), min_size=1, max_size=len(SERIES), unique=True))
    spelled = {}
    for name in renamed:
        choice = draw(st.sampled_from(DAQ_NAMES[name]))
        spelled[name] = choice if isinstance(choice, tuple) else (choice, name)
    order = draw(st.permutations(SERIES))
    return spelled, list(order)


@HYPOTHESIS
@given(case=daq_headers())
def test_every_missing_column_is_named_at_once_with_its_likely_match(tmp_path, case):
    spelled, order = case
    columns = {name: _record()[name] for name in order}
    header = [spelled[name][0] if name in spelled else name for name in order]
    _write(tmp_path / "r.csv", columns, header=header)
    with pytest.raises(DataError) as info:
        _load(_manifest(tmp_path, ["r.csv"]))
    message = str(info.value)
    missing = [n for n in SERIES if n in spelled]
    assert info.value.line == 1 and info.value.column == missing[0], message
    assert message.count("missing column") == 1, message  # one error for all of them
    for name in missing:
        daq, target = spelled[name]
        assert name in message.split(" (a drill-off")[0], (name, message)
        assert f"{daq!r} → {target}?" in message, (daq, message)
    # the aliases and the either/or requirement are in the message
    assert "omega_rad_s (or omega_rpm)" in message and "tob_nm or motor_current_a" in message


def test_a_suggested_rename_across_units_says_how_to_convert(tmp_path):
    """'Bit pos (mm)' is bit_position_m in mm: renaming alone would put mm into a metre column."""
    columns = _record()
    header = ["Time [ms]", "wob_n", "omega_rad_s", "Bit pos (mm)", "Torque (N m)"]
    _write(tmp_path / "r.csv", columns, header=header)
    with pytest.raises(DataError) as info:
        _load(_manifest(tmp_path, ["r.csv"]))
    message = str(info.value)
    assert "'Bit pos (mm)' → bit_position_m? (in mm: divide by 1000 to get bit_position_m)" in message, message
    assert "'Time [ms]' → time_s? (in ms: divide by 1000 to get time_s)" in message, message
    assert "'Torque (N m)' → tob_nm?:" in message, message  # N m is tob_nm's own unit: nothing to convert
    # renamed once, to a name with the unit as its suffix: the hint still says how to convert (it was lost)
    _write(tmp_path / "r.csv", columns, header=["time_s", "wob_n", "omega_rad_s", "bit_position_mm", "tob_nm"])
    with pytest.raises(DataError) as info:
        _load(_manifest(tmp_path, ["r.csv"]))
    assert "'bit_position_mm' → bit_position_m? (in mm: divide by 1000 to get bit_position_m)" in str(info.value)


def test_a_summary_names_its_missing_columns_and_the_either_or_at_once(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("test_id,WOB (N),TOB [N m],Depth of cut [mm]\nA,1300,18,0.2\nB,1500,19,0.3\n")
    with pytest.raises(DataError) as info:
        load_drilloff_summary(path)
    message = str(info.value)
    assert info.value.column == "wob_n" and "missing columns wob_n, tob_nm, depth_of_cut_mm" in message
    assert "'WOB (N)' → wob_n?, 'TOB [N m]' → tob_nm?, 'Depth of cut [mm]' → depth_of_cut_mm?" in message
    assert "depth_of_cut_mm or both rop_mm_s and omega_rad_s (or omega_rpm)" in message


UNITS = {"time_s": ["s", "[s]", "(s)", "sec"], "wob_n": ["N", "[N]", "n"], "omega_rad_s": ["rad/s", "[rad/s]"],
         "bit_position_m": ["m", "[m]"], "tob_nm": ["N m", "N·m", "Nm", "[N.m]"]}


@HYPOTHESIS
@given(style=st.lists(st.integers(0, 3), min_size=len(SERIES), max_size=len(SERIES)),
       comments=st.integers(0, 2), crlf=st.booleans())
def test_a_units_row_is_named_with_the_prefix_that_makes_it_a_comment(tmp_path, style, comments, crlf):
    columns = _record()
    units = [UNITS[name][k % len(UNITS[name])] for name, k in zip(SERIES, style, strict=True)]
    before = [f"# exported by the DAQ, page {k}" for k in range(comments)]
    path = _write(tmp_path / "r.csv", columns, before=before, after_header=[",".join(units)])
    if crlf:
        path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))
    manifest = _manifest(tmp_path, ["r.csv"])
    with pytest.raises(DataError) as info:
        _load(manifest)
    line = comments + 2
    assert info.value.line == line and "looks like a units row" in str(info.value)
    assert "prefix it with #" in str(info.value) and ", ".join(units) in str(info.value)
    # the fix the message names: the same numbers as the plain file
    text = path.read_bytes().decode()
    newline = "\r\n" if crlf else "\n"
    rows = text.split(newline)
    rows[line - 1] = "# " + rows[line - 1]
    path.write_bytes(newline.join(rows).encode())
    plain = _write(tmp_path / "plain.csv", columns)
    assert np.array_equal(_load(manifest)[0].wob_n, _load(_manifest(tmp_path, [plain.name]))[0].wob_n)


def test_a_units_row_naming_another_unit_than_the_column_is_named_with_the_missing_columns(tmp_path):
    columns = _record()
    columns.pop("tob_nm")
    _write(tmp_path / "r.csv", columns, after_header=["ms,N,rad/s,m"])
    with pytest.raises(DataError) as info:
        _load(_manifest(tmp_path, ["r.csv"]))
    message = str(info.value)
    assert info.value.column == "tob_nm" and "missing column tob_nm or motor_current_a" in message
    assert "line 2 looks like a units row (ms, N, rad/s, m)" in message and "'ms' under 'time_s'" in message


# ---------------------------------------------------------------- dropped samples


@st.composite
def gappy(draw):
    """A record length and the samples kept: up to 1 % of the steps lose 1..GAP_MAX_SAMPLES samples."""
    n = draw(st.integers(400, 1200))
    count = draw(st.integers(1, max(1, int(GAP_MAX_FRACTION * (n - 1) / 2))))
    starts = draw(st.lists(st.integers(2, n - GAP_MAX_SAMPLES - 2), min_size=count, max_size=count, unique=True))
    sizes = draw(st.lists(st.integers(1, GAP_MAX_SAMPLES), min_size=count, max_size=count))
    keep = np.ones(n, bool)
    for start, size in zip(starts, sizes, strict=True):
        keep[start:start + size] = False
    missing = np.flatnonzero(~keep)
    runs = np.split(missing, np.flatnonzero(np.diff(missing) > 1) + 1)
    assume(max(len(r) for r in runs) <= GAP_MAX_SAMPLES)  # two gaps that ran together into a longer one
    return n, keep, draw(st.integers(0, 3)), runs


@HYPOTHESIS
@given(case=gappy())
def test_isolated_gaps_are_filled_on_the_uniform_grid_and_named(tmp_path, case):
    n, keep, seed, runs = case
    columns = _record(n, seed=seed)
    _write(tmp_path / "r.csv", columns, keep=keep)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        test = _load(_manifest(tmp_path, ["r.csv"]))[0]
    notes = [str(w.message) for w in caught if issubclass(w.category, DataWarning)]
    assert len(notes) == 1, notes
    gaps = len(runs)
    assert f"{gaps} gap{'s' if gaps > 1 else ''} in time_s where {int((~keep).sum())} sample" in notes[0]
    first = np.flatnonzero(~keep)[0] - 1
    assert f"after {columns['time_s'][first]:.6g} s (line {first + 2}" in notes[0]
    assert "filled on the uniform 0.001 s grid" in notes[0]
    # the record on its full grid: recorded samples as they were, missing ones between their neighbours
    np.testing.assert_allclose(test.time_s, columns["time_s"], rtol=0, atol=1e-12)
    for name in ("wob_n", "tob_nm", "bit_position_m"):
        values = getattr(test, name)
        assert values.shape == (n,) and np.array_equal(values[keep], columns[name][keep])
        for run in runs:  # each filled sample on the line between the gap's two recorded neighbours
            a, b = values[run[0] - 1], values[run[-1] + 1]
            share = (np.arange(1, len(run) + 1)) / (len(run) + 1)
            np.testing.assert_allclose(values[run], a + share * (b - a), rtol=1e-12, atol=1e-12)
    assert test.dt_s == pytest.approx(1e-3, rel=1e-9)


def test_too_many_or_too_long_gaps_are_refused(tmp_path):
    columns = _record(1000)
    keep = np.ones(1000, bool)
    keep[100:100 + GAP_MAX_SAMPLES + 1] = False  # one sample too many in one gap
    _write(tmp_path / "r.csv", columns, keep=keep)
    with pytest.raises(DataError) as info:
        _load(_manifest(tmp_path, ["r.csv"]))
    assert info.value.line == 102 and f"a gap may miss at most {GAP_MAX_SAMPLES}" in str(info.value)  # after it
    keep = np.ones(1000, bool)
    keep[10::50] = False  # 20 gaps in 979 steps: 2 %
    _write(tmp_path / "r.csv", columns, keep=keep)
    with pytest.raises(DataError) as info:
        _load(_manifest(tmp_path, ["r.csv"]))
    assert "20 gaps" in str(info.value) and f"more than the {GAP_MAX_FRACTION:.0%}" in str(info.value)


def test_one_dropped_sample_gives_the_regression_of_the_whole_record(tmp_path):
    # The shipped 12 s records at 1 kHz; one 2 ms step (a sample dropped) inside test T03's steady window.
    for name in ("whole", "gap"):
        shutil.copytree(EXAMPLES / "drilloff", tmp_path / name / "drilloff")
        shutil.copy(EXAMPLES / "drilloff.csv", tmp_path / name / "drilloff.csv")
    record = tmp_path / "gap" / "drilloff" / "test_03.csv"
    lines = record.read_text().splitlines(keepends=True)
    record.write_text("".join(lines[:8000] + lines[8001:]))
    results = []
    for name in ("whole", "gap"):
        out = tmp_path / f"out-{name}"
        assert main(["regress", str(tmp_path / name / "drilloff.csv"), "--config", str(EXAMPLES / "rig.toml"),
                     "--out", str(out), "--quiet"]) == 0
        results.append(json.loads((out / "regression.json").read_text()))
    whole, gap = results
    for a, b in zip(whole["tests"], gap["tests"], strict=True):
        assert a["steady_start_s"] == b["steady_start_s"]
        for key in ("wob_n", "tob_nm", "rop_m_s", "depth_of_cut_m", "omega_rad_s"):
            assert b[key] == pytest.approx(a[key], rel=1e-5), (a["test_id"], key)
    for name, est in whole["parameters"].items():
        assert gap["parameters"][name]["value"] == pytest.approx(est["value"], rel=1e-5), name


# ---------------------------------------------------------------- drop records


def _drop(tmp_path, t, z, name="d.csv"):
    (tmp_path / name).write_text("time_s,position_m\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(t, z, strict=True)))
    manifest = tmp_path / "drops.csv"
    manifest.write_text(f"test_id,file,kind\nD,{name},head\n")
    return manifest


def test_a_pre_trigger_at_rest_is_left_out_and_named(tmp_path):
    t = np.round(np.arange(-20, 300) * 1e-3, 9)
    z = 4.5 * np.clip(t, 0, None) ** 2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        drop = load_drop_tests(_drop(tmp_path, t.tolist(), z.tolist()))[0]
    assert drop.time_s[0] == 0.0 and len(drop.time_s) == 300 and np.array_equal(drop.position_m, z[20:])
    note = " ".join(str(w.message) for w in caught if issubclass(w.category, DataWarning))
    assert "the 20 samples before the release" in note and "lines 2-21" in note and "not used" in note
    moving = z.copy()
    moving[5] = 0.01  # the bit moves 10 mm before t = 0: the release is not at t = 0
    with pytest.raises(DataError) as info:
        load_drop_tests(_drop(tmp_path, t.tolist(), moving.tolist()))
    assert info.value.line == 7 and info.value.column == "position_m" and "before the release" in str(info.value)


def test_a_drop_gap_is_used_as_recorded(tmp_path):
    t = np.round(np.arange(300) * 1e-3, 9)
    keep = np.ones(300, bool)
    keep[150] = False
    z = 4.5 * t**2
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        drop = load_drop_tests(_drop(tmp_path, t[keep].tolist(), z[keep].tolist()))[0]
    assert np.array_equal(drop.time_s, t[keep])
    assert any("1 gap in time_s" in str(w.message) and "used as recorded" in str(w.message) for w in caught)


# ---------------------------------------------------------------- output folders


def test_a_set_refuses_another_commands_folder_unless_forced_and_replaces_a_set_whole(tmp_path):
    out = tmp_path / "o"
    with outputs.command_scope("alpha"), outputs.output_set(out) as tmp:
        (tmp / "a.txt").write_text("a")
        (tmp / "common.txt").write_text("alpha")
    assert outputs.read_set_marker(out) == {"command": "alpha", "files": ["a.txt", "common.txt"]}
    (out / "notes.txt").write_text("mine")  # a user's own file: never touched
    with pytest.raises(outputs.OutputClash, match="`drilljax alpha`.*--force"), outputs.command_scope("beta"):
        with outputs.output_set(out) as tmp:
            raise AssertionError("refused before the block")  # pragma: no cover
    # forced, but the block fails: the folder is as it was
    with pytest.raises(RuntimeError), outputs.command_scope("beta", force=True), outputs.output_set(out) as tmp:
        (tmp / "b.txt").write_text("b")
        raise RuntimeError("a fault")
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "a.txt", "common.txt", "notes.txt"]
    with outputs.command_scope("beta", force=True), outputs.output_set(out) as tmp:
        (tmp / "b.txt").write_text("b")
        (tmp / "common.txt").write_text("beta")
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "b.txt", "common.txt", "notes.txt"]
    assert (out / "common.txt").read_text() == "beta" and outputs.read_set_marker(out)["command"] == "beta"
    # the same command again: its set is replaced, without --force
    with outputs.command_scope("beta"), outputs.output_set(out) as tmp:
        (tmp / "c.txt").write_text("c")
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "c.txt", "notes.txt"]


SUMMARY = """test_id,wob_n,tob_nm,depth_of_cut_mm
T01,1242.987,17.7714,0.22025
T02,1442.459,19.5988,0.36264
T03,1642.000,21.4395,0.50490
T04,1841.500,23.2777,0.64727
T05,2040.985,25.1064,0.78959
T06,2240.478,26.9418,0.93171
"""


def test_a_command_refuses_a_folder_holding_another_commands_outputs(tmp_path, capsys):
    sieves = EXAMPLES / "cuttings" / "sieves.csv"
    summary = tmp_path / "summary.csv"
    summary.write_text(SUMMARY)
    out = tmp_path / "o"
    assert main(["cuttings", str(sieves), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == 1 and printed[0].startswith(f"wrote {out}/cuttings.csv")  # --quiet: one line
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    regress = ["regress", str(summary), "--config", str(EXAMPLES / "rig.toml"), "--out", str(out), "--quiet"]
    assert main(regress) == 2
    err = capsys.readouterr().err
    assert "holds the output set of `drilljax cuttings`" in err and "--force" in err and "Nothing was computed" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main(regress + ["--force"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [".drilljax-set", "regression.json", "regression.png", "tests.csv"], names
    assert main(["cuttings", str(sieves), "--out", str(out), "--quiet"]) == 2  # and the other way round
    # the demo checks each of its folders before its first run
    (tmp_path / "demo").mkdir()
    shutil.copytree(out, tmp_path / "demo" / "lab")
    assert main(["demo", "--quick", "--out", str(tmp_path / "demo"), "--quiet"]) == 2
    assert "demo/lab holds the output set of `drilljax regress`" in capsys.readouterr().err


def _subcommands():
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_each_command_has_its_own_default_folder_a_description_and_help_for_every_option():
    for name, parser in _subcommands().items():
        defaults = {a.dest: a.default for a in parser._actions}
        assert defaults["out"] == ("synthetic" if name == "synth" else f"out/{name}"), name
        assert "force" in defaults, name
        assert parser.description, name
        for action in parser._actions:
            if not isinstance(action, argparse._HelpAction):
                assert action.help, (name, action.dest)


def test_quiet_means_the_same_in_every_command_we_document():
    mine = ("simulate", "riser", "demo", "map", "cuttings", "synth")
    for name, parser in _subcommands().items():
        quiet = next(a for a in parser._actions if a.dest == "quiet")
        if name in mine:
            assert "no progress bars and no tables" in quiet.help and "one line 'wrote" in quiet.help, name


def test_the_demo_time_is_stated_once():
    # one figure for the full demo's extra work (the fit), the README's, in the help and the docstring
    from importlib.metadata import entry_points

    (demo_stage,) = [ep.load() for ep in entry_points(group="drilljax.demo")]
    demo = _subcommands()["demo"]
    quick = next(a for a in demo._actions if a.dest == "quick").help
    readme = (ROOT / "README.md").read_text()
    assert "about a minute on 2 cores" in readme and "the fit takes about 2.5 minutes on 2 cores" in readme
    assert "about a minute on 2 cores" in quick and "about 2.5 minutes on 2 cores" in quick
    assert "about 2.5 minutes on 2 cores" in " ".join(demo_stage.__doc__.split())
    assert "12 minutes" not in quick and "10 minutes" not in demo_stage.__doc__


def test_map_axes_get_the_same_did_you_mean_as_set(tmp_path, capsys):
    config = tmp_path / "lab.toml"
    config.write_text('variant = 2\npreset = "lab-single-strong"\n')
    code = main(["map", str(config), "--x", "operation.wob_n=1300:2300:3", "--y", "operation.omega_rad_s=20:30:3",
                 "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err
    assert code == 2 and "did you mean operation.applied_weight_n?" in err and "--x operation.wob_n" in err
    assert "sweepable keys" not in err  # the key meant, not a list of 31
    assert main(["simulate", str(config), "--set", "operation.wob_n=1500", "--out", str(tmp_path / "s")]) == 2
    assert "uses operation.applied_weight_n" in capsys.readouterr().err  # as --set names it
    assert not (tmp_path / "m").exists() and not (tmp_path / "s").exists()


def test_a_users_own_file_that_a_set_would_replace_is_refused_unless_forced(tmp_path, capsys):
    # The user's own tests.csv in --out, written by no drilljax set there: a regress would have replaced it.
    summary = tmp_path / "summary.csv"
    summary.write_text(SUMMARY)
    out = tmp_path / "o"
    out.mkdir()
    (out / "tests.csv").write_text("my own notes\n")
    regress = ["regress", str(summary), "--config", str(EXAMPLES / "rig.toml"), "--out", str(out), "--quiet"]
    assert main(regress) == 2
    err = capsys.readouterr().err
    assert "tests.csv, which no drilljax output set there wrote" in err and "--force" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["tests.csv"]
    assert (out / "tests.csv").read_text() == "my own notes\n"
    assert main(regress) == 2  # still there: refused again, not taken for the set's own
    assert main(regress + ["--force"]) == 0
    assert (out / "tests.csv").read_text().startswith("test_id")
    assert main(regress) == 0  # now the set's own: rewritten without --force
