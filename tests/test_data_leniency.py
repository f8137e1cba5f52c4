"""What lab files commonly hold (SPEC §5): comments, CRLF, a BOM, ; or tab delimiters, extra
columns, omega_rpm, DAQ jitter, and manifests without the columns a command does not use.

Property tests render one valid record in random dialects and check that it loads to the
same numbers as the plain file; broken variants must be refused at the right line and column.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from helpers import preset_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drilljax import simulate_drop
from identification import load_summary_or_manifest
from identification.data import DataError, DataWarning, load_drilloff_series, load_drop_tests
from identification.fitting import FitOptions, fit

TWO_PI = 2 * math.pi
PROPERTY = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
MANIFEST = ("test_id", "file", "applied_weight_n", "omega_rad_s", "bhp_psi", "flow_gpm", "tool")


def _record(n=400, dt=1e-3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    return {"time_s": t, "wob_n": 1500.0 + rng.normal(0, 5.0, n), "omega_rad_s": 25.0 + rng.normal(0, 0.1, n),
            "bit_position_m": 0.3 + 2e-3 * t + rng.normal(0, 2e-6, n), "tob_nm": 18.0 + rng.normal(0, 0.2, n)}


@st.composite
def dialects(draw):
    return {
        "delimiter": draw(st.sampled_from([",", ";", "\t"])),
        "newline": draw(st.sampled_from(["\n", "\r\n"])),
        "bom": draw(st.booleans()),
        "comments": draw(st.lists(st.integers(0, 400), max_size=4)),  # before these data rows
        "extra": draw(st.lists(st.sampled_from(["operator", "temp_c", "note", "rpm_setpoint"]),
                               unique=True, max_size=2)),
        "rpm": draw(st.booleans()),
        "jitter": draw(st.floats(0.0, 0.09)),
        "seed": draw(st.integers(0, 2**16)),
    }


def _render(path: Path, columns: dict, d: dict, *, bad=None) -> dict:
    """Write ``columns`` in dialect ``d``; returns {data row index: editor line}.

    ``bad`` = (row, column, text) puts ``text`` in one cell.
    """
    names = list(columns)
    shown = ["omega_rpm" if (d["rpm"] and n == "omega_rad_s") else n for n in names] + d["extra"]
    sep = d["delimiter"]
    lines = ["# rig: UT lab, operator A. Smith", sep.join(shown)]
    where = {}
    n = len(next(iter(columns.values())))
    for i in range(n):
        if i in d["comments"]:
            lines.append("# note: valve check")
        cells = []
        for name in names:
            value = columns[name][i] * (60 / TWO_PI if (d["rpm"] and name == "omega_rad_s") else 1.0)
            cells.append(repr(float(value)))
        cells += ["x y" if e == "note" else "A" for e in d["extra"]]
        if bad is not None and bad[0] == i:
            cells[names.index(bad[1])] = bad[2]
        lines.append(sep.join(cells))
        where[i] = len(lines)
    text = d["newline"].join(lines) + d["newline"]
    path.write_bytes((b"\xef\xbb\xbf" if d["bom"] else b"") + text.encode())
    return where


def _jittered(columns: dict, d: dict) -> dict:
    rng = np.random.default_rng(d["seed"])
    dt = columns["time_s"][1] - columns["time_s"][0]
    t = columns["time_s"] + rng.uniform(-0.5, 0.5, len(columns["time_s"])) * d["jitter"] * dt
    return {**columns, "time_s": t}


def _dataset(folder: Path, d: dict, columns: dict, *, manifest_dialect=None, **kwargs):
    _render(folder / "test0.csv", columns, d)
    md = manifest_dialect or {**d, "extra": [], "rpm": False, "comments": [0]}
    table = {"test_id": ["T0"], "file": ["test0.csv"], "applied_weight_n": [1600.0], "omega_rad_s": [25.0],
             "bhp_psi": [120.0], "flow_gpm": [23.95], "tool": ["rigid"]}
    names = list(table)
    sep = md["delimiter"]
    lines = ["# manifest", sep.join(names), sep.join(str(table[k][0]) for k in names)]
    (folder / "manifest.csv").write_bytes(((b"\xef\xbb\xbf" if md["bom"] else b"")
                                           + (md["newline"].join(lines) + md["newline"]).encode()))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = load_drilloff_series(folder / "manifest.csv", **kwargs)
    return data, [w for w in caught if issubclass(w.category, DataWarning)]


@PROPERTY
@given(d=dialects())
def test_a_record_in_any_common_dialect_loads_to_the_plain_records_numbers(d):
    columns = _jittered(_record(seed=d["seed"]), d)
    plain = {**d, "delimiter": ",", "newline": "\n", "bom": False, "comments": [], "extra": [], "rpm": False}
    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
        got, notes = _dataset(Path(a), d, columns)
        want, _ = _dataset(Path(b), plain, columns)
    g, w = got.tests[0], want.tests[0]
    np.testing.assert_array_equal(g.time_s, columns["time_s"])  # jittered stamps used as recorded
    for name in ("wob_n", "bit_position_m", "tob_nm"):
        np.testing.assert_array_equal(getattr(g, name), getattr(w, name))
    np.testing.assert_allclose(g.omega_rad_s, w.omega_rad_s, rtol=1e-14)  # rpm converted
    assert g.steady.start_index == w.steady.start_index
    assert math.isclose(g.averages.rop_m_s, w.averages.rop_m_s, rel_tol=1e-12)
    if d["extra"]:
        assert len(notes) == 1  # one warning per file, naming every ignored column
        for name in d["extra"]:
            assert repr(name) in str(notes[0].message)
    else:
        assert not notes


@PROPERTY
@given(d=dialects(), row=st.integers(0, 399), column=st.sampled_from(["wob_n", "omega_rad_s", "tob_nm"]),
       text=st.sampled_from(["abc", "", "nan", "1,5", "1_567.0"]))
def test_a_bad_cell_is_located_in_any_dialect(d, row, column, text):
    if d["delimiter"] == "," and text == "1,5":
        text = "1;5"  # a decimal comma in a comma file splits the row: another refusal
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        lines = _render(folder / "test0.csv", _record(), d, bad=(row, column, text))
        (folder / "m.csv").write_text(",".join(MANIFEST) + "\nT0,test0.csv,1600,25,120,23.95,rigid\n")
        with pytest.raises(DataError) as info, warnings.catch_warnings():
            warnings.simplefilter("ignore", DataWarning)
            load_drilloff_series(folder / "m.csv")
    err = info.value
    assert err.file.name == "test0.csv" and err.line == lines[row], str(err)
    assert err.column == ("omega_rpm" if (d["rpm"] and column == "omega_rad_s") else column), str(err)
    if text == "1,5":
        assert "decimal comma" in str(err)
    if text == "1_567.0":  # float() would read 1567: refused, not guessed
        assert "'_'" in str(err)


@pytest.mark.parametrize("jitter, accepted", [(0.09, True), (0.12, False)])
def test_jitter_up_to_ten_percent_of_the_step_is_accepted(tmp_path, jitter, accepted):
    columns = _record()
    columns["time_s"] = columns["time_s"].copy()
    columns["time_s"][200] += jitter * 1e-3
    d = {"delimiter": ",", "newline": "\n", "bom": False, "comments": [], "extra": [], "rpm": False}
    if accepted:
        data, _ = _dataset(tmp_path, d, columns)
        assert data.tests[0].time_s[200] == columns["time_s"][200]
        assert abs(data.tests[0].dt_s - 1e-3) < 1e-9
    else:
        with pytest.raises(DataError) as info:
            _dataset(tmp_path, d, columns)
        assert info.value.column == "time_s" and "10%" in str(info.value)


def test_omega_rpm_and_omega_rad_s_together_are_refused(tmp_path):
    columns = _record()
    columns["omega_rpm"] = columns["omega_rad_s"] * 60 / TWO_PI
    d = {"delimiter": ",", "newline": "\n", "bom": False, "comments": [], "extra": [], "rpm": False}
    with pytest.raises(DataError) as info:
        _dataset(tmp_path, d, columns)
    assert info.value.column == "omega_rpm" and "alias" in str(info.value)


def test_regress_needs_no_operating_columns_but_the_fit_does(tmp_path):
    (tmp_path / "t.csv").write_text("time_s,wob_n,omega_rad_s,bit_position_m,tob_nm\n"
                                    + "".join(f"{i * 1e-3!r},1500,25,{0.3 + 2e-6 * i!r},18\n" for i in range(400)))
    (tmp_path / "m.csv").write_text("test_id,file,applied_weight_n,omega_rad_s\nT0,t.csv,1600,25\n")
    frame = load_summary_or_manifest(tmp_path / "m.csv")
    assert frame.loc[0, "wob_n"] == 1500.0 and math.isclose(frame.loc[0, "rop_m_s"], 2e-3, rel_tol=1e-9)
    with pytest.raises(DataError) as info:
        load_drilloff_series(tmp_path / "m.csv")
    assert info.value.column == "bhp_psi" and info.value.line == 1


def test_a_known_column_in_other_case_is_refused_not_ignored(tmp_path):
    (tmp_path / "d0.csv").write_text("time_s,position_m\n" + "".join(f"{i * 1e-3!r},0\n" for i in range(20)))
    (tmp_path / "m.csv").write_text("test_id,file,kind,Weight_N\nA,d0.csv,head,600\n")
    with pytest.raises(DataError) as info:
        load_drop_tests(tmp_path / "m.csv")
    assert info.value.column == "Weight_N" and "'weight_n'" in str(info.value)


def test_a_drop_with_jittered_time_stamps_is_fitted_at_its_recorded_times(tmp_path):
    # The record: a head drop simulated at a 100x finer step, read at jittered stamps by
    # interpolation. The fit simulates on its own grid and reads it at the same stamps.
    cfg = preset_config("lab-single-strong")
    truth = cfg.params._replace(rack_pinion_ns_m=cfg.params.rack_pinion_ns_m * 1.3)
    t_fine, x_fine = simulate_drop(jax.tree_util.tree_map(jnp.asarray, truth), kind="head", dt_s=1e-7,
                                   n_steps=3_000_000, save_every=100)
    rng = np.random.default_rng(3)
    t = np.arange(300) * 1e-3 + np.r_[0.0, rng.uniform(-4e-5, 4e-5, 299)]
    x = np.interp(t, np.asarray(t_fine), np.asarray(x_fine))
    rows = "".join(f"{float(a)!r};{float(b)!r}\r\n" for a, b in zip(t, x))
    (tmp_path / "d0.csv").write_text("time_s;position_m\r\n" + rows)
    (tmp_path / "m.csv").write_text("# drops\ntest_id;file;kind\nH;d0.csv;head\n")
    drops = load_drop_tests(tmp_path / "m.csv")
    result = fit(cfg, None, drops, free=("rack_pinion_ns_m",), options=FitOptions(max_iterations=20),
                 progress=False)
    fitted = result.parameters["rack_pinion_ns_m"]["value"]
    assert abs(fitted / truth.rack_pinion_ns_m - 1) < 2e-3, fitted


def test_the_configs_calibration_turns_motor_current_into_torque(tmp_path):
    # [calibration] (SPEC §4): regress reads the motor current through the config's eq. B.4.
    from drilljax.config import load_config
    from identification import run_regression

    rows = "".join(f"{i * 1e-3!r},{1500 + 100 * k},25,{0.3 + (1.5 + 0.4 * k) * 1e-6 * i!r},{1.5 + 0.1 * k}\n"
                   for k in range(3) for i in range(400))
    lines = rows.splitlines()
    for k in range(3):
        (tmp_path / f"t{k}.csv").write_text("time_s,wob_n,omega_rad_s,bit_position_m,motor_current_a\n"
                                            + "\n".join(lines[400 * k:400 * (k + 1)]) + "\n")
    (tmp_path / "m.csv").write_text("test_id,file,applied_weight_n,omega_rad_s\n"
                                    + "".join(f"T{k},t{k}.csv,{1600 + 100 * k},25\n" for k in range(3)))
    rpm = 25 * 60 / TWO_PI
    for per_amp, intercept in ((26.48, 59.985), (30.0, 50.0)):
        cfg = load_config({"preset": "lab-rigid", "calibration": {"per_amp_nm": per_amp, "intercept_nm": intercept}})
        run_regression(tmp_path / "m.csv", cfg, tmp_path / f"out{per_amp}", figure=False)
        tests = pd.read_csv(tmp_path / f"out{per_amp}" / "tests.csv")
        current = 1.5 + 0.1 * np.arange(3)
        # tests.csv holds 10 digits
        np.testing.assert_allclose(tests["tob_nm"], intercept - 0.295 * rpm + per_amp * current, rtol=1e-9)


# --------------------------------------------------------------------------- evident faults (issue: odd input)


def _plain(tmp_path, columns, name="test0.csv"):
    d = {"delimiter": ",", "newline": "\n", "bom": False, "comments": [], "extra": [], "rpm": False}
    _render(tmp_path / name, columns, d)


def _manifest(tmp_path, files):
    (tmp_path / "m.csv").write_text(",".join(MANIFEST) + "\n" + "".join(
        f"T{k},{f},{1600 + 100 * k},25,120,23.95,rigid\n" for k, f in enumerate(files)))
    return tmp_path / "m.csv"


def test_the_same_file_for_two_tests_is_refused(tmp_path):
    _plain(tmp_path, _record())
    with pytest.raises(DataError) as info:
        load_drilloff_series(_manifest(tmp_path, ["test0.csv", "./test0.csv"]))
    assert info.value.line == 3 and info.value.column == "file" and "line 2" in str(info.value)


@pytest.mark.parametrize("column, value, fragment", [("bit_position_m", 0.3, "frozen channel"),
                                                     ("wob_n", 0.0, "dead load cell")])
def test_a_frozen_position_or_a_dead_load_cell_is_refused(tmp_path, column, value, fragment):
    columns = _record()
    columns[column] = np.full(400, value)
    _plain(tmp_path, columns)
    with pytest.raises(DataError) as info:
        load_drilloff_series(_manifest(tmp_path, ["test0.csv"]))
    assert info.value.column == column and fragment in str(info.value)


def test_time_in_milliseconds_is_refused(tmp_path):
    for k in range(3):
        columns = _record(seed=k)
        columns["time_s"] = columns["time_s"] * 1e3  # a DAQ's ms stamps under time_s
        _plain(tmp_path, columns, name=f"t{k}.csv")
    with pytest.raises(DataError) as info:
        load_drilloff_series(_manifest(tmp_path, [f"t{k}.csv" for k in range(3)]))
    assert info.value.column == "time_s" and "in ms" in str(info.value)


def test_an_upward_drop_is_refused(tmp_path):
    t = np.arange(300) * 1e-3
    rows = "".join(f"{float(a)!r},{-4.9 * float(a) ** 2!r}\n" for a in t)
    (tmp_path / "d0.csv").write_text("time_s,position_m\n" + rows)
    (tmp_path / "m.csv").write_text("test_id,file,kind\nS,d0.csv,string\n")
    with pytest.raises(DataError) as info:
        load_drop_tests(tmp_path / "m.csv")
    assert info.value.column == "position_m" and "upward" in str(info.value)


def test_an_unreadable_file_is_a_data_error(tmp_path, monkeypatch):
    _plain(tmp_path, _record())
    manifest = _manifest(tmp_path, ["test0.csv"])
    real_open = Path.open

    def guarded(self, *args, **kwargs):
        if self.name == "test0.csv":
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(Path, "open", guarded)
    with pytest.raises(DataError) as info:
        load_drilloff_series(manifest)
    assert info.value.file.name == "test0.csv" and "Permission denied" in str(info.value)


@pytest.mark.parametrize("where", ["header", "row"])
def test_a_byte_that_is_not_utf8_is_refused_with_its_line(tmp_path, where):
    # A DAQ's Latin-1 export: "°C" in the header, or "µm" in a units cell. The refusal names the line.
    _plain(tmp_path, _record())
    path = tmp_path / "test0.csv"
    lines = path.read_bytes().split(b"\n")
    at = 0 if where == "header" else 5
    lines[at] = lines[at] + (b",temp \xb0C" if where == "header" else b"\xb5")
    path.write_bytes(b"\n".join(lines))
    with pytest.raises(DataError) as info:
        load_drilloff_series(_manifest(tmp_path, ["test0.csv"]))
    assert info.value.line == at + 1 and "0xb" in str(info.value) and "UTF-8" in str(info.value)


def test_a_drop_in_milliseconds_is_refused_and_the_same_drop_in_seconds_loads(tmp_path):
    # A damped fall under the rig's weight (~1 m/s after ~0.1 s), once with time_s in s, once in ms.
    t = np.arange(400) * 1e-3
    fall = 1.2 * (t - 0.1 * (1 - np.exp(-t / 0.1)))
    for name, stamps in (("s", t), ("ms", t * 1e3)):
        rows = "".join(f"{float(a)!r},{float(x)!r}\n" for a, x in zip(stamps, fall, strict=True))
        (tmp_path / f"{name}.csv").write_text("time_s,position_m\n" + rows)
        (tmp_path / f"m_{name}.csv").write_text(f"test_id,file,kind\nS,{name}.csv,string\n")
    (drop,) = load_drop_tests(tmp_path / "m_s.csv")
    assert drop.time_s[-1] == pytest.approx(0.399)
    with pytest.raises(DataError) as info:
        load_drop_tests(tmp_path / "m_ms.csv")
    assert info.value.column == "time_s" and "in ms" in str(info.value)


def test_weights_in_kn_are_refused_in_records_manifests_and_summaries(tmp_path):
    # A kN column regressed to zeta 0.0008 and gamma*mu 1900 without a word (a new user's trial).
    columns = _record()
    kn = dict(columns, wob_n=columns["wob_n"] / 1e3)
    _plain(tmp_path, kn)
    with pytest.raises(DataError) as info:
        load_drilloff_series(_manifest(tmp_path, ["test0.csv"]))
    assert info.value.column == "wob_n" and "kN" in str(info.value)
    _plain(tmp_path, columns)
    manifest = _manifest(tmp_path, ["test0.csv"])
    text = manifest.read_text().splitlines()
    header = text[0].split(",")
    at = header.index("applied_weight_n")
    row = text[1].split(",")
    row[at] = str(float(row[at]) / 1e3)
    manifest.write_text("\n".join([text[0], ",".join(row)]) + "\n")
    with pytest.raises(DataError) as info:
        load_drilloff_series(manifest)
    assert info.value.column == "applied_weight_n" and "kN" in str(info.value)
    summary = tmp_path / "summary.csv"
    summary.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\nA,1.24,17.7,0.22\nB,1.44,19.6,0.36\nC,1.64,21.4,0.50\n")
    with pytest.raises(DataError) as info:
        load_summary_or_manifest(summary)
    assert info.value.column == "wob_n" and info.value.line == 4 and "kN" in str(info.value)


def test_a_manifest_speed_the_record_does_not_hold_is_warned_of(tmp_path):
    _plain(tmp_path, _record())
    manifest = _manifest(tmp_path, ["test0.csv"])
    text = manifest.read_text().splitlines()
    at = text[0].split(",").index("omega_rad_s")
    row = text[1].split(",")
    row[at] = str(1.2 * float(row[at]))
    manifest.write_text("\n".join([text[0], ",".join(row)]) + "\n")
    with pytest.warns(DataWarning, match=r"the manifest's omega_rad_s = .* differs from the record's mean speed"):
        load_drilloff_series(manifest)


def test_a_short_steady_record_is_not_called_unsteady(tmp_path):
    # Too few blocks to judge its end (a NaN spread) once gave "the end of the record does not look steady:
    # the block ROPs over its last 25% do not advance the bit" on a record drilling steadily.
    from identification.data import SteadyStateWarning

    _plain(tmp_path, _record())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_drilloff_series(_manifest(tmp_path, ["test0.csv"]))
    assert not [w for w in caught if issubclass(w.category, SteadyStateWarning)], [str(w.message) for w in caught]
