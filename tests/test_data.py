"""Tests of identification.data: round trips of the SPEC §5 formats, every refusal, steady-state detection."""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drilljax import TOOLS
from drilljax.config import load_config
from identification.data import (
    DataError,
    SteadyDetection,
    SteadyStateWarning,
    TorqueCalibration,
    detect_steady_start,
    is_series_manifest,
    load_drilloff_series,
    load_drilloff_summary,
    load_drop_tests,
    steady_state_check,
)

TWO_PI = 2 * math.pi
FAST = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- helpers


def write_rows(path: Path, header, rows, *, blank_after=()) -> Path:
    """Write a CSV by hand (repr floats: exact round trip); blank lines after the given data rows."""
    lines = [",".join(header)]
    for i, row in enumerate(rows):
        lines.append(",".join(v if isinstance(v, str) else repr(float(v)) for v in row))
        if i in blank_after:
            lines.append("")
    path.write_text("\n".join(lines) + "\n")
    return path


def refused(load, *args, file=None, line=None, column=None, fragments=(), **kwargs) -> DataError:
    with pytest.raises(DataError) as info:
        load(*args, **kwargs)
    err = info.value
    message = str(err)
    if file is not None:
        assert Path(err.file) == Path(file) and str(file) in message, message
    if line is not None:
        assert err.line == line and f"line {line}" in message, message
    if column is not None:
        assert err.column == column and repr(column) in message, message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return err


SUMMARY_HEADER = (
    "test_id",
    "wob_n",
    "tob_nm",
    "depth_of_cut_mm",
    "applied_weight_n",
    "bhp_psi",
    "flow_gpm",
    "tool",
)


def summary_rows():
    return [
        ("t1", 1200.0, 14.0, 0.35, 1433.254, 100.0, 23.95, "rigid"),
        ("t2", 1500.0, 17.5, 0.49, 1505.702, 120.0, 23.95, "rigid"),
        ("t3", 1800.0, 20.1, 0.62, 1894.302, 120.0, 23.95, "rigid"),
    ]


def write_summary(tmp_path, rows=None, header=SUMMARY_HEADER, name="summary.csv"):
    return write_rows(tmp_path / name, header, summary_rows() if rows is None else rows)


def series_columns(n=400, dt=1e-3, omega=25.0, rop=2.0e-3, wob=1500.0, torque="tob_nm", seed=0):
    """A steady, noisy record: columns dict (name -> array)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    cols = {
        "time_s": t,
        "wob_n": wob + rng.normal(0, 5.0, n),
        "omega_rad_s": omega + rng.normal(0, 0.1, n),
        "bit_position_m": 0.3 + rop * t + rng.normal(0, 2e-6, n),
    }
    if torque == "tob_nm":
        cols["tob_nm"] = 18.0 + rng.normal(0, 0.2, n)
    else:
        cols["motor_current_a"] = 1.6 + rng.normal(0, 0.02, n)
    return cols


def write_series(path: Path, cols: dict) -> Path:
    names = list(cols)
    rows = list(zip(*(cols[k] for k in names), strict=True))
    return write_rows(path, names, rows)


MANIFEST_HEADER = ("test_id", "file", "applied_weight_n", "omega_rad_s", "bhp_psi", "flow_gpm", "tool")


def write_manifest(tmp_path, n_tests=2, series=None, extra=None, rows=None, name="manifest.csv"):
    """A valid manifest with ``n_tests`` files under tmp_path/series/."""
    (tmp_path / "series").mkdir(exist_ok=True)
    header = list(MANIFEST_HEADER) + ([extra[0]] if extra else [])
    out = []
    for i in range(n_tests):
        cols = series[i] if series else series_columns(seed=i, wob=1200.0 + 300 * i)
        write_series(tmp_path / "series" / f"test{i}.csv", cols)
        row = [f"T{i}", f"series/test{i}.csv", 1400.0 + 300 * i, 25.0, 120.0, 23.95, "rigid"]
        if extra:
            row.append(extra[1][i])
        out.append(tuple(row))
    return write_rows(tmp_path / name, header, rows if rows is not None else out)


# --------------------------------------------------------------------------- summary: round trip

finite_pos = st.floats(0.0, 5000.0, allow_nan=False, allow_infinity=False)


@st.composite
def summaries(draw):
    n = draw(st.integers(1, 8))
    use_depth = draw(st.booleans())
    optional = draw(st.sets(st.sampled_from(["applied_weight_n", "bhp_psi", "flow_gpm", "tool"])))
    rows = []
    for i in range(n):
        row = {
            "test_id": f"id-{i}-{draw(st.integers(0, 999))}",
            "wob_n": draw(st.floats(100.0, 5000.0)),
            "tob_nm": draw(st.floats(0.0, 100.0)),
        }
        if use_depth:
            row["depth_of_cut_mm"] = draw(st.floats(0.02, 5.0))
        else:
            row["rop_mm_s"] = draw(st.floats(0.2, 10.0))
            row["omega_rad_s"] = draw(st.floats(2.0, 100.0))
        for name in sorted(optional):
            # an applied weight is a drilling load: 100 N and up (a column below that is kN, and refused)
            row[name] = (draw(st.sampled_from(TOOLS)) if name == "tool"
                         else draw(st.floats(100.0, 1e6)) if name == "applied_weight_n" else draw(finite_pos))
        rows.append(row)
    return rows


@FAST
@given(summaries())
def test_summary_round_trip(rows):
    with tempfile.TemporaryDirectory() as tmp:
        header = list(rows[0])
        path = write_rows(Path(tmp) / "s.csv", header, [tuple(r[k] for k in header) for r in rows])
        frame = load_drilloff_summary(path)
    assert list(frame["test_id"]) == [r["test_id"] for r in rows]
    for name in ("wob_n", "tob_nm", "applied_weight_n", "bhp_psi", "flow_gpm"):
        if name in header:
            assert np.array_equal(frame[name].to_numpy(), [r[name] for r in rows])
    if "tool" in header:
        assert list(frame["tool"]) == [r["tool"] for r in rows]
    if "depth_of_cut_mm" in header:
        expected = np.array([r["depth_of_cut_mm"] for r in rows]) * 1e-3
        assert "rop_m_s" not in frame
    else:
        expected = np.array([TWO_PI * r["rop_mm_s"] * 1e-3 / r["omega_rad_s"] for r in rows])
        assert np.allclose(frame["rop_m_s"], [r["rop_mm_s"] * 1e-3 for r in rows], rtol=1e-15, atol=0)
        assert np.array_equal(frame["omega_rad_s"], [r["omega_rad_s"] for r in rows])
    assert np.allclose(frame["depth_of_cut_m"], expected, rtol=1e-14, atol=0)


def test_summary_with_both_depth_and_rop_uses_depth(tmp_path):
    # Table 5.7's first two rows: d = 2*pi*ROP/omega to 4 digits.
    header = ("test_id", "wob_n", "tob_nm", "depth_of_cut_mm", "rop_mm_s", "omega_rad_s")
    path = write_rows(
        tmp_path / "s.csv",
        header,
        [("a", 1433.254, 15.0, 0.4037, 1.679, 26.133), ("b", 1505.702, 16.0, 0.4861, 1.996, 25.805)],
    )
    frame = load_drilloff_summary(path)
    assert np.allclose(frame["depth_of_cut_m"], [0.4037e-3, 0.4861e-3], rtol=1e-15)
    assert frame.attrs["source"] == str(path)
    assert not is_series_manifest(path)


def test_blank_lines_and_whitespace_are_tolerated(tmp_path):
    text = "test_id , wob_n,tob_nm,depth_of_cut_mm\n\n a ,1000, 12.5 ,0.4\n\nb,1200,14,0.5\n"
    path = tmp_path / "s.csv"
    path.write_text(text)
    frame = load_drilloff_summary(path)
    assert list(frame["test_id"]) == ["a", "b"] and list(frame["tob_nm"]) == [12.5, 14.0]


# --------------------------------------------------------------------------- summary: refusals


@FAST
@given(summaries(), st.data())
def test_bad_cell_is_located_exactly(rows, data):
    """Any cell made non-numeric / NaN / inf is reported with its editor line and column."""
    header = list(rows[0])
    numeric = [k for k in header if k not in ("test_id", "tool")]
    row = data.draw(st.integers(0, len(rows) - 1))
    column = data.draw(st.sampled_from(numeric))
    bad = data.draw(st.sampled_from(["abc", "", "nan", "inf", "-inf", "1,5".replace(",", ";")]))
    blank_after = data.draw(st.sets(st.integers(0, len(rows) - 1)))
    table = [tuple(r[k] for k in header) for r in rows]
    j = header.index(column)
    table[row] = table[row][:j] + (bad,) + table[row][j + 1 :]
    with tempfile.TemporaryDirectory() as tmp:
        path = write_rows(Path(tmp) / "s.csv", header, table, blank_after=blank_after)
        line = 2 + row + sum(1 for b in blank_after if b < row)
        err = refused(load_drilloff_summary, path, file=path, line=line, column=column)
    assert ("finite" in err.reason) if bad in ("nan", "inf", "-inf") else ("number is expected" in err.reason)


SUMMARY_REFUSALS = [
    # (id, header change, row change (row index, column, value) or None, line, column, fragments)
    ("missing wob", ("test_id", "tob_nm", "depth_of_cut_mm"), None, 1, "wob_n", ["missing column"]),
    (
        "duplicate column",
        ("test_id", "wob_n", "wob_n", "tob_nm", "depth_of_cut_mm"),
        None,
        1,
        "wob_n",
        ["duplicate column"],
    ),
    (
        "unknown column",
        ("test_id", "wob_n", "tob_Nm", "depth_of_cut_mm"),
        None,
        1,
        "tob_Nm",
        ["case-sensitive", "'tob_nm'"],
    ),
    ("no depth", ("test_id", "wob_n", "tob_nm"), None, 1, "depth_of_cut_mm", ["rop_mm_s and omega_rad_s"]),
    ("rop without omega", ("test_id", "wob_n", "tob_nm", "rop_mm_s"), None, 1, "omega_rad_s", ["missing"]),
    ("negative wob", None, (1, "wob_n", "-5"), 3, "wob_n", ["negative"]),
    ("negative depth", None, (2, "depth_of_cut_mm", "-0.1"), 4, "depth_of_cut_mm", ["negative"]),
    ("negative flow", None, (0, "flow_gpm", "-1"), 2, "flow_gpm", ["negative"]),
    ("duplicate id", None, (2, "test_id", "t1"), 4, "test_id", ["duplicate test id 't1'", "line 2"]),
    ("empty id", None, (1, "test_id", ""), 3, "test_id", ["empty test id"]),
    ("unknown tool", None, (1, "tool", "single_strong"), 3, "tool", ["unknown value", "'single-strong'"]),
    ("huge depth", None, (0, "depth_of_cut_mm", "350"), 2, "depth_of_cut_mm", ["exceeds 50 mm"]),
]


@pytest.mark.parametrize("case", SUMMARY_REFUSALS, ids=[c[0] for c in SUMMARY_REFUSALS])
def test_summary_refusals(tmp_path, case):
    _, header, change, line, column, fragments = case
    rows = summary_rows()
    if header is not None:
        rows = [
            tuple(
                {
                    "test_id": r[0],
                    "wob_n": r[1],
                    "tob_nm": r[2],
                    "depth_of_cut_mm": r[3],
                    "tob_Nm": r[2],
                    "rop_mm_s": 2.0,
                }[h]
                for h in header
            )
            for r in rows
        ]
        path = write_rows(tmp_path / "s.csv", header, rows)
    else:
        i, name, value = change
        j = SUMMARY_HEADER.index(name)
        rows[i] = rows[i][:j] + (value,) + rows[i][j + 1 :]
        path = write_summary(tmp_path, rows)
    refused(load_drilloff_summary, path, file=path, line=line, column=column, fragments=fragments)


def test_summary_depth_in_metres_is_refused(tmp_path):
    rows = [(r[0], r[1], r[2], r[3] * 1e-3, *r[4:]) for r in summary_rows()]
    path = write_summary(tmp_path, rows)
    refused(
        load_drilloff_summary,
        path,
        file=path,
        line=4,
        column="depth_of_cut_mm",
        fragments=["below 0.01 mm", "metres"],
    )


def test_summary_rop_in_m_per_s_is_refused(tmp_path):
    header = ("test_id", "wob_n", "tob_nm", "rop_mm_s", "omega_rad_s")
    path = write_rows(
        tmp_path / "s.csv", header, [("a", 1400.0, 15.0, 1.7e-3, 26.1), ("b", 1900.0, 20.0, 2.4e-3, 24.9)]
    )
    refused(load_drilloff_summary, path, file=path, line=3, column="rop_mm_s", fragments=["m/s"])


def test_summary_omega_in_rpm_is_refused(tmp_path):
    header = ("test_id", "wob_n", "tob_nm", "rop_mm_s", "omega_rad_s")
    path = write_rows(
        tmp_path / "s.csv", header, [("a", 1400.0, 15.0, 1.7, 26.1), ("b", 1900.0, 20.0, 2.4, 237.5)]
    )
    refused(load_drilloff_summary, path, file=path, line=3, column="omega_rad_s", fragments=["rpm"])
    path = write_rows(tmp_path / "z.csv", header, [("a", 1400.0, 15.0, 1.7, 0.0)])
    refused(load_drilloff_summary, path, file=path, line=2, column="omega_rad_s", fragments=["> 0"])


def test_summary_inconsistent_depth_and_rop_is_refused(tmp_path):
    header = ("test_id", "wob_n", "tob_nm", "depth_of_cut_mm", "rop_mm_s", "omega_rad_s")
    path = write_rows(
        tmp_path / "s.csv",
        header,
        [("a", 1433.0, 15.0, 0.4037, 1.679, 26.133), ("b", 1505.0, 16.0, 0.5861, 1.996, 25.805)],
    )
    refused(load_drilloff_summary, path, file=path, line=3, column="depth_of_cut_mm", fragments=["disagrees"])


def test_summary_empty_files_and_ragged_rows(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    refused(load_drilloff_summary, empty, file=empty, line=1, fragments=["empty file"])
    header_only = tmp_path / "header.csv"
    header_only.write_text(",".join(SUMMARY_HEADER) + "\n\n")
    refused(load_drilloff_summary, header_only, file=header_only, line=1, fragments=["no data rows"])
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\na,1000,12,0.4\n\nb,1100,13\nc,1,2,3,4\n")
    refused(
        load_drilloff_summary,
        ragged,
        file=ragged,
        line=4,
        column="depth_of_cut_mm",
        fragments=["missing value"],
    )
    ragged.write_text("test_id,wob_n,tob_nm,depth_of_cut_mm\na,1000,12,0.4,9\n")
    refused(
        load_drilloff_summary,
        ragged,
        file=ragged,
        line=2,
        column="depth_of_cut_mm",
        fragments=["extra value"],
    )
    refused(
        load_drilloff_summary, tmp_path / "nope.csv", file=tmp_path / "nope.csv", fragments=["no such file"]
    )


# --------------------------------------------------------------------------- time series: round trip


@st.composite
def series_sets(draw):
    n_tests = draw(st.integers(1, 3))
    tests = []
    for _ in range(n_tests):
        n = draw(st.integers(40, 200))
        dt = draw(st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3, 1e-2]))
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        t0 = draw(st.floats(-5.0, 5.0))
        t = t0 + dt * np.arange(n)
        omega = draw(st.floats(5.0, 60.0)) * (1 + 0.05 * rng.standard_normal(n))
        rop = draw(st.floats(1e-4, 5e-3))
        level = draw(st.floats(100.0, 3000.0))
        cols = {
            "time_s": t,
            "wob_n": level * (1 + 0.05 * rng.standard_normal(n)),
            "omega_rad_s": omega,
            # noise well below one step's travel: a 4 ms record's 1 um noise made its depth of cut look like
            # ms time stamps (the loader's unit check)
            "bit_position_m": draw(st.floats(-0.4, 0.4)) + rop * (t - t0) + 1e-2 * rop * dt * rng.standard_normal(n),
        }
        torque = draw(st.sampled_from(["tob_nm", "motor_current_a", "both"]))
        if torque in ("tob_nm", "both"):
            cols["tob_nm"] = 20 + rng.standard_normal(n)
        if torque in ("motor_current_a", "both"):
            cols["motor_current_a"] = 1.5 + 0.1 * rng.standard_normal(n)
        if draw(st.booleans()):
            cols["head_position_m"] = cols["bit_position_m"] + 0.2 + 1e-5 * rng.standard_normal(n)
        if draw(st.booleans()):
            cols["tool_deflection_m"] = 5e-3 + 1e-5 * rng.standard_normal(n)
        meta = {
            # the manifest's weight: none, or the record's load within a factor (a WOB 20x below it is kN)
            "applied_weight_n": draw(st.just(0.0) | st.floats(max(0.8 * level, 100.0), 1.6 * level + 100.0)),
            "omega_rad_s": draw(st.floats(1.0, 60.0)),
            "bhp_psi": draw(st.floats(0.0, 200.0)),
            "flow_gpm": draw(st.floats(0.0, 40.0)),
            "tool": draw(st.sampled_from(TOOLS)),
        }
        start = draw(st.none() | st.integers(0, n - 10))
        tests.append((cols, meta, start))
    return tests


@pytest.mark.filterwarnings("ignore::identification.data.SteadyStateWarning")  # random records, not drilling
@FAST
@given(series_sets())
def test_series_round_trip_and_averages(tests):
    cal = TorqueCalibration(intercept_nm=50.0, per_rpm_nm=-0.2, per_amp_nm=30.0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows = []
        for i, (cols, meta, start) in enumerate(tests):
            write_series(tmp / f"f{i}.csv", cols)
            rows.append(
                (
                    f"T{i}",
                    f"f{i}.csv",
                    *(meta[k] for k in MANIFEST_HEADER[2:6]),
                    meta["tool"],
                    "" if start is None else repr(float(cols["time_s"][start])),
                )
            )
        manifest = write_rows(tmp / "m.csv", list(MANIFEST_HEADER) + ["steady_start_s"], rows)
        assert is_series_manifest(manifest)
        data = load_drilloff_series(manifest, calibration=cal)
    assert len(data) == len(tests)
    for test, (cols, meta, start) in zip(data, tests, strict=True):
        for name, values in cols.items():
            assert np.array_equal(getattr(test, name), values), name
        assert (test.applied_weight_n, test.imposed_omega_rad_s, test.bhp_psi, test.flow_gpm, test.tool) == (
            meta["applied_weight_n"],
            meta["omega_rad_s"],
            meta["bhp_psi"],
            meta["flow_gpm"],
            meta["tool"],
        )
        k = test.steady.start_index
        assert test.steady.source == ("auto" if start is None else "manifest")
        if start is not None:
            assert k == start
        assert len(cols["time_s"]) - k >= 10
        t, u = cols["time_s"][k:], cols["bit_position_m"][k:]
        om = cols["omega_rad_s"][k:]
        theta = np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) * np.diff(t))])
        revs = (theta.max() - theta.min()) / TWO_PI
        design = [np.ones_like(t), t - t.mean()]
        harmonics = SteadyDetection.harmonics
        if revs >= 2 and len(t) / revs >= 4 * harmonics:  # the angle harmonics are fitted out beside the slope
            design += [f(h * theta) for h in range(1, harmonics + 1) for f in (np.cos, np.sin)]
        rop = np.linalg.lstsq(np.stack(design, axis=1), u, rcond=None)[0][1]
        omega = om.mean()
        avg = test.averages
        assert np.isclose(avg.rop_m_s, rop, rtol=1e-9, atol=1e-15)
        assert np.isclose(avg.omega_rad_s, omega, rtol=1e-12)
        assert np.isclose(avg.depth_of_cut_m, TWO_PI * rop / omega, rtol=1e-9, atol=1e-15)
        assert np.isclose(avg.wob_n, cols["wob_n"][k:].mean(), rtol=1e-12)
        if "tob_nm" in cols:
            assert avg.torque_source == "tob_nm" and np.isclose(
                avg.tob_nm, cols["tob_nm"][k:].mean(), rtol=1e-12
            )
        else:
            i_rms = np.sqrt(np.mean(cols["motor_current_a"][k:] ** 2))
            expected = 50.0 - 0.2 * omega * 60 / TWO_PI + 30.0 * i_rms
            assert avg.torque_source == "motor_current_a" and np.isclose(avg.tob_nm, expected, rtol=1e-12)
            assert np.isclose(avg.current_rms_a, i_rms, rtol=1e-12)
    frame = data.summary_frame()
    assert list(frame["test_id"]) == [f"T{i}" for i in range(len(tests))]
    assert np.allclose(frame["depth_of_cut_m"], [t.averages.depth_of_cut_m for t in data], rtol=1e-15)


def test_summary_frame_writes_a_loadable_summary(tmp_path):
    data = load_drilloff_series(write_manifest(tmp_path, n_tests=3))
    out = data.write_summary_csv(tmp_path / "out" / "summary.csv")
    back = load_drilloff_summary(out)
    frame = data.summary_frame()
    for name in ("wob_n", "tob_nm", "depth_of_cut_m", "rop_m_s", "omega_rad_s", "applied_weight_n"):
        assert np.allclose(back[name], frame[name], rtol=1e-9), name
    assert list(back["tool"]) == list(frame["tool"])
    # The operating point is a valid simulator config override.
    cfg = load_config({"preset": "lab-rigid"}, overrides=data["T1"].operation())
    assert cfg.params.applied_weight_n == data["T1"].applied_weight_n


def test_steady_start_argument_overrides_manifest(tmp_path):
    manifest = write_manifest(tmp_path, n_tests=2, extra=("steady_start_s", ["0.1", ""]))
    data = load_drilloff_series(manifest)
    assert data["T0"].steady.source == "manifest" and np.isclose(data["T0"].steady.start_s, 0.1)
    assert data["T1"].steady.source == "auto"
    data = load_drilloff_series(manifest, steady_start_s=0.2)
    assert all(t.steady.source == "argument" and np.isclose(t.steady.start_s, 0.2) for t in data)
    data = load_drilloff_series(manifest, steady_start_s={"T1": 0.25})
    assert data["T0"].steady.source == "manifest" and data["T1"].steady.source == "argument"
    refused(
        load_drilloff_series,
        manifest,
        steady_start_s={"T9": 0.1},
        file=manifest,
        line=1,
        column="test_id",
        fragments=["T9"],
    )
    refused(
        load_drilloff_series,
        manifest,
        steady_start_s=0.395,
        file=manifest,
        line=2,
        column="steady_start_s (argument)",
        fragments=["at least 10"],
    )


def test_motor_current_torque_uses_rms_over_the_steady_part(tmp_path):
    cols = series_columns(torque="motor_current_a", n=600)
    cols["motor_current_a"] = np.where(np.arange(600) % 2 == 0, 1.0, 2.0)  # RMS sqrt(2.5), mean 1.5
    data = load_drilloff_series(write_manifest(tmp_path, n_tests=1, series=[cols]), steady_start_s=0.0)
    avg = data[0].averages
    rpm = cols["omega_rad_s"].mean() * 60 / TWO_PI
    assert np.isclose(avg.current_rms_a, math.sqrt(2.5), rtol=1e-12)
    assert np.isclose(avg.tob_nm, 59.985 - 0.295 * rpm + 26.48 * math.sqrt(2.5), rtol=1e-12)
    assert data[0].tob_nm is None and data[0].torque_nm.shape == (600,)
    cal = TorqueCalibration()
    assert np.isclose(cal.torque(25.0, cal.current_rms(18.0, 25.0)), 18.0, rtol=1e-14)


# --------------------------------------------------------------------------- time series: refusals


def _mutate_series(tmp_path, change, n_tests=2):
    cols = [series_columns(seed=i) for i in range(n_tests)]
    change(cols[1])
    return write_manifest(tmp_path, n_tests=n_tests, series=cols)


SERIES_REFUSALS = [
    # (id, mutation of test 1's columns, line (None: from the mutation), column, fragments)
    (
        "time backwards",
        lambda c: c["time_s"].__setitem__(50, c["time_s"][48]),
        52,
        "time_s",
        ["strictly increasing"],
    ),
    (
        "time jitter",
        lambda c: c["time_s"].__setitem__(slice(100, None),
                                            c["time_s"][100:] + 0.12 * (c["time_s"][1] - c["time_s"][0])),
        102,
        "time_s",
        ["non-uniform", "10%"],
    ),
    ("nan wob", lambda c: c["wob_n"].__setitem__(7, np.nan), 9, "wob_n", ["finite"]),
    (
        "negative wob",
        lambda c: c["wob_n"].__setitem__(30, -400.0),
        32,
        "wob_n",
        ["negative beyond sensor noise"],
    ),
    ("negative omega", lambda c: c["omega_rad_s"].__setitem__(3, -10.0), 5, "omega_rad_s", ["negative"]),
    ("omega in rpm", lambda c: c["omega_rad_s"].__imul__(60 / TWO_PI), 2, "omega_rad_s", ["rpm"]),
    ("position in mm", lambda c: c["bit_position_m"].__imul__(1000.0), None, "bit_position_m", ["mm"]),
    (
        "current in mA",
        lambda c: (c.pop("tob_nm"), c.__setitem__("motor_current_a", np.full(400, 1600.0))),
        2,
        "motor_current_a",
        ["mA"],
    ),
    (
        "deflection in mm",
        lambda c: c.__setitem__("tool_deflection_m", np.linspace(0, 7.0, 400)),
        None,
        "tool_deflection_m",
        ["mm"],
    ),
    ("no torque", lambda c: c.pop("tob_nm"), 1, "tob_nm", ["tob_nm or motor_current_a"]),
    (
        "too short",
        lambda c: [c.__setitem__(k, v[:5]) for k, v in list(c.items())],
        6,
        "time_s",
        ["at least 10"],
    ),
    (
        "huge depth of cut",
        lambda c: c.__setitem__("bit_position_m", 0.9 * c["time_s"] / c["time_s"][-1]),
        None,
        "bit_position_m",
        ["50 mm", "positions in mm"],
    ),
]


@pytest.mark.parametrize("case", SERIES_REFUSALS, ids=[c[0] for c in SERIES_REFUSALS])
def test_series_refusals(tmp_path, case):
    _, change, line, column, fragments = case
    manifest = _mutate_series(tmp_path, change)
    err = refused(
        load_drilloff_series,
        manifest,
        file=tmp_path / "series" / "test1.csv",
        line=line,
        column=column,
        fragments=fragments,
    )
    assert err.line is not None and err.line >= 1


def test_manifest_refusals(tmp_path):
    manifest = write_manifest(tmp_path, n_tests=2)
    good = [line.split(",") for line in manifest.read_text().splitlines()]

    def variant(row, col, value, name):
        rows = [list(r) for r in good]
        rows[row][list(MANIFEST_HEADER).index(col)] = value
        path = tmp_path / name
        path.write_text("\n".join(",".join(r) for r in rows) + "\n")
        return path

    path = variant(2, "file", "series/missing.csv", "m1.csv")
    refused(
        load_drilloff_series,
        path,
        file=path,
        line=3,
        column="file",
        fragments=["no such file", "missing.csv"],
    )
    path = variant(2, "test_id", "T0", "m2.csv")
    refused(load_drilloff_series, path, file=path, line=3, column="test_id", fragments=["duplicate"])
    path = variant(1, "tool", "soft", "m3.csv")
    refused(load_drilloff_series, path, file=path, line=2, column="tool", fragments=["unknown value 'soft'"])
    path = variant(1, "omega_rad_s", "250", "m4.csv")
    refused(load_drilloff_series, path, file=path, line=2, column="omega_rad_s", fragments=["rpm"])
    path = variant(2, "bhp_psi", "-3", "m5.csv")
    refused(load_drilloff_series, path, file=path, line=3, column="bhp_psi", fragments=["negative"])
    path = variant(2, "applied_weight_n", "heavy", "m6.csv")
    refused(
        load_drilloff_series, path, file=path, line=3, column="applied_weight_n", fragments=["non-numeric"]
    )
    path = variant(1, "file", "series", "m7.csv")
    refused(load_drilloff_series, path, file=path, line=2, column="file", fragments=["not a regular file"])
    bad = write_manifest(tmp_path, n_tests=1, extra=("steady_start_s", ["soon"]), name="m8.csv")
    refused(load_drilloff_series, bad, file=bad, line=2, column="steady_start_s", fragments=["non-numeric"])
    bad = write_manifest(tmp_path, n_tests=1, extra=("steady_start_s", ["-1"]), name="m9.csv")
    refused(
        load_drilloff_series, bad, file=bad, line=2, column="steady_start_s", fragments=["inside the record"]
    )


# --------------------------------------------------------------------------- drop tests


def write_drops(tmp_path, kinds=("head", "string"), positions=None, t0=0.0, weights=None, name="drops.csv"):
    """A drop manifest and its files; ``weights`` (cells, str or float) adds the ``weight_n`` column."""
    rows = []
    for i, kind in enumerate(kinds):
        t = t0 + np.arange(200) * 1e-3
        z = 0.5 * 9.0 * np.clip(t, 0, None) ** 2 if positions is None else positions[i]
        write_rows(tmp_path / f"drop{i}.csv", ("time_s", "position_m"), list(zip(t, z, strict=True)))
        rows.append((f"D{i}", f"drop{i}.csv", kind) + (() if weights is None else (weights[i],)))
    header = ("test_id", "file", "kind") + (() if weights is None else ("weight_n",))
    return write_rows(tmp_path / name, header, rows)


def test_drop_round_trip(tmp_path):
    drops = load_drop_tests(write_drops(tmp_path))
    assert [d.kind for d in drops] == ["head", "string"] and [d.test_id for d in drops] == ["D0", "D1"]
    t = np.arange(200) * 1e-3
    assert np.array_equal(drops[0].time_s, t) and np.array_equal(drops[1].position_m, 4.5 * t**2)
    assert np.isclose(drops[0].dt_s, 1e-3)
    # Pre-release samples at rest are allowed.
    assert len(load_drop_tests(write_drops(tmp_path, t0=-0.01))) == 2
    # Without the optional weight_n column every drop falls under the config's rig.weight_top_n.
    assert [d.weight_n for d in drops] == [None, None]


def test_drop_weight_column(tmp_path):
    """Optional ``weight_n``: the weight W_top riding on the head in each drop [N] (SPEC §5)."""
    drops = load_drop_tests(write_drops(tmp_path, weights=(362.47, 600.0)))
    assert [d.weight_n for d in drops] == [362.47, 600.0]
    assert [d.kind for d in drops] == ["head", "string"]
    # A misspelt column is refused, with the right one suggested.
    path = write_rows(tmp_path / "m.csv", ("test_id", "file", "kind", "weight_N"), [("A", "drop0.csv", "head", "1")])
    refused(load_drop_tests, path, file=path, line=1, column="weight_N", fragments=["case-sensitive", "'weight_n'"])


@pytest.mark.parametrize("bad,fragment", [
    ("heavy", "non-numeric value 'heavy'"),
    ("", "an empty cell"),
    ("nan", "not a finite number"),
    ("inf", "not a finite number"),
    ("0", "must be > 0"),
    ("-362.47", "must be > 0"),
])
def test_drop_weight_refusals(tmp_path, bad, fragment):
    # The bad cell is on the second drop's row: manifest line 3, column weight_n.
    path = write_drops(tmp_path, weights=("362.47", bad))
    refused(load_drop_tests, path, file=path, line=3, column="weight_n", fragments=[fragment])


@FAST
@given(st.lists(st.floats(1e-3, 1e6, allow_nan=False, allow_infinity=False), min_size=1, max_size=4),
       st.booleans())
def test_drop_weight_parse_property(weights, crlf):
    # Any positive finite weights, written as repr floats (LF or CRLF line ends), come back exactly,
    # one per drop in manifest order.
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        kinds = ["head" if i % 2 == 0 else "string" for i in range(len(weights))]
        path = write_drops(tmp, kinds=kinds, weights=weights)
        if crlf:
            path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))
        drops = load_drop_tests(path)
        assert [d.weight_n for d in drops] == [float(w) for w in weights]
        assert [d.test_id for d in drops] == [f"D{i}" for i in range(len(weights))]


def test_drop_refusals(tmp_path):
    path = write_drops(tmp_path, kinds=("head", "pipe"))
    refused(
        load_drop_tests, path, file=path, line=3, column="kind", fragments=["unknown value 'pipe'", "head"]
    )
    t = np.arange(200) * 1e-3
    path = write_drops(tmp_path, positions=[0.25 + 4.5 * t**2, 4.5 * t**2])
    refused(
        load_drop_tests,
        path,
        file=tmp_path / "drop0.csv",
        line=2,
        column="position_m",
        fragments=["0 at release"],
    )
    path = write_drops(tmp_path, positions=[4.5 * t**2, 1000 * 4.5 * t**2])
    refused(load_drop_tests, path, file=tmp_path / "drop1.csv", column="position_m", fragments=["mm"])
    path = write_drops(tmp_path, t0=0.5)
    refused(
        load_drop_tests, path, file=tmp_path / "drop0.csv", line=2, column="time_s", fragments=["release"]
    )
    (tmp_path / "drop1.csv").write_text("time_s,pos_m\n0,0\n")
    path = write_rows(tmp_path / "d2.csv", ("test_id", "file", "kind"), [("A", "drop1.csv", "string")])
    refused(
        load_drop_tests,
        path,
        file=tmp_path / "drop1.csv",
        line=1,
        column="position_m",
        fragments=["missing column", "the file has 'pos_m'"],
    )


# --------------------------------------------------------------------------- steady-state detection


def transient_record(
    seed=0,
    duration=12.0,
    fs=1000.0,
    tau=0.8,
    rop=2.4e-3,
    wob=1800.0,
    omega=25.0,
    vib_m=30e-6,
    vib_wob=0.05,
    noise_m=5e-6,
    noise_wob=0.02,
):
    """Drill-off record: exponential approach to steady drilling, 1x/2x/3x rotor-unbalance, white noise.

    ROP(t) = rop (1 - 0.6 e^{-t/tau}), WOB(t) = wob (1 + 0.3 e^{-t/tau}), Ω spins up with 0.2 s.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1 / fs)
    om = omega * (1 - 0.5 * np.exp(-t / 0.2)) + rng.normal(0, 0.01 * omega, t.size)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) / fs)])
    phases = rng.uniform(0, TWO_PI, 3)
    unbalance = sum(np.sin(h * theta + phases[h - 1]) / h for h in (1, 2, 3))
    u = (
        0.123
        + rop * (t - 0.6 * tau * (1 - np.exp(-t / tau)))
        + vib_m * unbalance
        + rng.normal(0, noise_m, t.size)
    )
    w = (
        wob * (1 + 0.3 * np.exp(-t / tau))
        + wob * vib_wob * unbalance
        + rng.normal(0, noise_wob * wob, t.size)
    )
    return t, u, w, om


def steady_depth(t, u, om, start):
    k = np.searchsorted(t, start)
    tc = t[k:] - t[k:].mean()
    return TWO_PI * np.dot(tc, u[k:] - u[k:].mean()) / np.dot(tc, tc) / om[k:].mean()


def test_detection_finds_the_end_of_the_transient():
    truth = TWO_PI * 2.4e-3 / 25.0
    for seed in range(3):
        t, u, w, om = transient_record(seed)
        start = detect_steady_start(t, u, w, om)
        # ROP is within 3 % of steady after 0.8 ln 20 = 2.4 s; WOB within 3 % after 1.8 s.
        assert 2.0 <= start <= 3.5
        assert abs(steady_depth(t, u, om, start) / truth - 1) < 3e-3


def test_detection_without_transient_starts_early():
    t, u, w, om = transient_record(1, tau=1e-3)
    assert detect_steady_start(t, u, w, om) < 1.0  # only Ω's 0.2 s spin-up remains


def test_angle_harmonics_make_detection_robust_to_unbalance():
    """Strong 1x/2x/3x vibration: with the harmonics fitted out the start stays near the transient's end."""
    starts = {h: [] for h in (0, 3)}
    for seed in range(3):
        t, u, w, om = transient_record(seed, vib_m=300e-6, vib_wob=0.2, noise_m=20e-6, noise_wob=0.05)
        for h in starts:
            starts[h].append(detect_steady_start(t, u, w, om, SteadyDetection(harmonics=h)))
    assert max(starts[3]) < 3.5
    assert max(starts[0]) > max(starts[3])


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 2**31),
    st.floats(0.2, 1.5),
    st.floats(0.0, 200e-6),
    st.floats(0.0, 20e-6),
    st.floats(0.0, 0.1),
)
def test_detection_property(seed, tau, vib, noise, vib_wob):
    t, u, w, om = transient_record(seed, tau=tau, vib_m=vib, noise_m=noise, vib_wob=vib_wob)
    start = detect_steady_start(t, u, w, om)
    assert t[0] <= start <= t[0] + 0.75 * (t[-1] - t[0]) + 1.0
    truth = TWO_PI * 2.4e-3 / 25.0
    assert abs(steady_depth(t, u, om, start) / truth - 1) < 0.01
    # Not inside the early transient: the ROP deficit at the start is below 20 %.
    assert 0.6 * np.exp(-start / tau) < 0.2


def test_detection_through_the_loader(tmp_path):
    t, u, w, om = transient_record(4)
    cols = {"time_s": t, "wob_n": w, "omega_rad_s": om, "bit_position_m": u, "tob_nm": np.full(t.size, 20.0)}
    data = load_drilloff_series(write_manifest(tmp_path, n_tests=1, series=[cols]))
    test = data[0]
    assert test.steady.source == "auto" and 2.0 <= test.steady.start_s <= 3.5
    assert abs(test.averages.depth_of_cut_m / (TWO_PI * 2.4e-3 / 25.0) - 1) < 3e-3
    assert abs(test.averages.wob_n / 1800.0 - 1) < 5e-3


def test_unsteady_end_of_record_warns(tmp_path):
    """Growing oscillation of the bit (bit bounce setting in): the averages are flagged, not silently used."""
    t, u, w, om = transient_record(5)
    growth = np.where(t > 6.0, (t - 6.0) ** 2, 0.0)
    u = u + 2e-3 * growth * np.sin(TWO_PI * 1.3 * t)  # not locked to the rotation
    cols = {"time_s": t, "wob_n": w, "omega_rad_s": om, "bit_position_m": u, "tob_nm": np.full(t.size, 20.0)}
    with pytest.warns(SteadyStateWarning, match="does not look steady"):
        data = load_drilloff_series(write_manifest(tmp_path, n_tests=1, series=[cols]))
    assert data[0].steady.final_rop_spread > 0.1
    t, u, w, om = transient_record(5)
    steady = {
        "time_s": t,
        "wob_n": w,
        "omega_rad_s": om,
        "bit_position_m": u,
        "tob_nm": np.full(t.size, 20.0),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error", SteadyStateWarning)
        data = load_drilloff_series(write_manifest(tmp_path, n_tests=1, series=[steady], name="steady.csv"))
    assert data[0].steady.final_rop_spread < 0.05


def blade_locked_stick_slip(duration=4.0, fs=1000.0, omega=24.874, rop=1.3e-3, onset_s=None, seed=0):
    """The rigid tool's limit cycle: per blade pass (2 blades) the bit cuts for 40 % of the period and
    stands still for the rest, with ~100 N of WOB chatter; before ``onset_s`` (if given) it drills
    smoothly at 0.6 rop with only the load cell's 5 N noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1 / fs)
    om = omega + rng.normal(0, 0.05, t.size)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (om[1:] + om[:-1]) / fs)])
    phase = theta / np.pi  # blade passes
    step = rop * np.pi / omega
    u = step * (np.floor(phase) + np.minimum(1.0, (phase % 1.0) / 0.4))
    w = 1440.0 + 100.0 * np.sqrt(2) * np.sin(TWO_PI * 300.0 * t) + rng.normal(0, 5.0, t.size)
    if onset_s is not None:
        before = t < onset_s
        k = np.searchsorted(t, onset_s)
        u = np.where(before, rop * t, u - u[k] + rop * t[k])
        w = np.where(before, 1440.0 + rng.normal(0, 5.0, t.size), w)
    return t, u + 0.1 + rng.normal(0, 2e-6, t.size), w, om


def test_a_partial_revolution_at_the_end_does_not_fake_an_unsteady_record():
    # Bug: the record's last 0.8 revolution was a block of its own. Its slope and 1x harmonic are
    # nearly collinear, so a blade-locked stick-slip put its ROP anywhere (4e-5 against 2e-3 m/s on
    # the rigid tool) and every shipped example warned "does not look steady" (block spread 14 %).
    t, u, w, om = blade_locked_stick_slip()
    revolutions = np.sum(0.5 * (om[1:] + om[:-1]) * np.diff(t)) / TWO_PI
    assert 0.5 < revolutions % 1 < 0.95  # the record ends inside a revolution
    start, spread = steady_state_check(t, u, w, om)
    assert start == t[0] and spread < 0.05


def test_detection_waits_for_a_vibration_limit_cycle():
    # The onset of a limit cycle that leaves the mean ROP, WOB and speed alone: only the jump of
    # the WOB vibration level (5 N of noise to 100 N of chatter) marks the transient.
    t, u, w, om = blade_locked_stick_slip(onset_s=2.0)
    start = detect_steady_start(t, u, w, om)
    assert 2.0 <= start <= 2.6
    assert detect_steady_start(t, u, w, om, SteadyDetection(vibration_tol=np.inf)) == t[0]


def test_head_vibration_spread_ignores_the_rotor_unbalance():
    # The head position carries the 1x-3x unbalance (30/12/6 um) beside the axial vibration; fitted
    # out as angle harmonics, the spread is the vibration's own, less the transducer's white noise.
    from identification.estimators import rotation_angle, vibration_std, window_taper

    rng = np.random.default_rng(7)
    t = np.arange(0.0, 2.0, 1e-3)
    omega = np.full(t.size, 24.874)
    theta = rotation_angle(t, omega)
    vibration = 10e-6 * np.sin(TWO_PI * 15.5 * t + 0.3)
    unbalance = sum(a * np.sin((k + 1) * theta + 1.1 * k) for k, a in enumerate((30e-6, 12e-6, 6e-6)))
    x = 0.05 + 2e-3 * t + vibration + unbalance + rng.normal(0, 2e-6, t.size)
    w = window_taper(t.size)
    truth = math.sqrt(np.sum(w * vibration**2) / np.sum(w))
    assert vibration_std(t, x, w, np, theta, 3) == pytest.approx(truth, rel=0.02)
    assert vibration_std(t, x, w) > 2 * truth  # without the harmonics the unbalance dominates


def test_detector_block_statistics_are_the_window_estimators():
    # The detector's block fit (unweighted, with standard errors) fits the model of the averages'
    # ROP: the same slope, the levels with the rotation-locked vibration taken out, the noise's RMS.
    from identification.estimators import robust_std, rop_slope, rotation_angle, trend_statistics

    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1.0, 1e-3)
    theta = rotation_angle(t, np.full(t.size, 24.874))
    u = 0.1 + 1e-3 * t + 20e-6 * np.sin(2 * theta + 0.4) + rng.normal(0, 1e-7, t.size)
    w = 1500.0 + 50.0 * np.sin(theta) + rng.normal(0, 5.0, t.size)
    level, se_level, slope, se_slope, rms = trend_statistics(t, theta, np.stack([u, w], axis=1), 6)
    assert slope[0] == pytest.approx(rop_slope(t, theta, u, np.ones_like(t), 6), rel=1e-8)
    assert slope[0] == pytest.approx(1e-3, abs=5 * se_slope[0])
    assert level[1] == pytest.approx(1500.0, abs=5 * se_level[1])
    assert rms[1] == pytest.approx(5.0, rel=0.1)
    scatter = np.concatenate([rng.normal(0, 2.0, 1900), np.full(100, 1e3)])  # 5 % outliers
    assert robust_std(scatter) == pytest.approx(2.0, rel=0.15) and np.std(scatter) > 100


def test_force_deflection_rate_covariance_is_the_damping_times_the_rate_variance():
    # Over whole periods of x = A sin(wt) + trend, with f = k x + R x' + trend: c_v = R A² w sin(w dt)/(2 dt)
    # (the central difference of a sinusoid), for any trends and any stiffness, in NumPy and traced
    # under jit; a spring alone gives none.
    import jax

    from identification.estimators import force_deflection_rate_covariance

    dt, w_rad = 1e-3, TWO_PI * 16.0
    t = np.arange(0.0, 2.0, dt)  # 32 whole periods
    a, k, r = 40e-6, 6e5, 2200.0
    x = 2e-3 + 1e-4 * t + a * np.sin(w_rad * t)
    f = 1500.0 - 30.0 * t + k * a * np.sin(w_rad * t) + r * a * w_rad * np.cos(w_rad * t)
    weight = np.ones_like(t)
    c_v = force_deflection_rate_covariance(t, f, x, weight)
    assert c_v == pytest.approx(r * a**2 * w_rad * math.sin(w_rad * dt) / (2 * dt), rel=2e-3)
    traced = jax.jit(lambda *s: force_deflection_rate_covariance(*s, xp=jax.numpy))(t, f, x, weight)
    assert float(traced) == pytest.approx(c_v, rel=1e-12)
    assert abs(force_deflection_rate_covariance(t, k * a * np.sin(w_rad * t), x, weight)) < 1e-3 * c_v


def test_covariance_standard_error_matches_monte_carlo_and_noise_does_not_bias():
    # Independent white noise on the force and the deflection leaves the covariance unbiased, and
    # its scatter over noise draws is what the fit's sigma floor says, within a factor of 2.
    from identification.estimators import effective_samples, rate_covariance_with_floor, window_taper

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 2.0, 1e-3)
    w = window_taper(t.size)
    n_eff = float(effective_samples(w))
    x0 = 40e-6 * np.sin(TWO_PI * 16.0 * t)
    f0 = 6e5 * x0 + 2200.0 * np.gradient(x0, t)
    clean, _ = rate_covariance_with_floor(t, f0, x0, w, n_eff)
    draws = [rate_covariance_with_floor(t, f0 + rng.normal(0, 5.0, t.size), x0 + rng.normal(0, 0.5e-6, t.size), w,
                                         n_eff) for _ in range(300)]
    values, floors = np.asarray(draws).T
    assert abs(np.mean(values) - clean) < 4 * np.std(values) / math.sqrt(300)
    assert 0.5 * np.mean(floors) < np.std(values) < 2.0 * np.mean(floors)


def test_spread_standard_error_matches_monte_carlo():
    # The fit's floor on the sigma of a spread feature (its white-noise standard error) against the
    # scatter of the estimate over noise draws, for a vibration well above and one lost in the noise.
    from identification.estimators import effective_samples, spread_standard_error, vibration_std, window_taper

    rng = np.random.default_rng(11)
    t = np.arange(0.0, 1.0, 1e-3)
    w = window_taper(t.size)
    noise = 0.5e-6
    for amplitude in (10e-6, 0.0):
        signal = amplitude * np.sin(TWO_PI * 15.5 * t)
        draws = [vibration_std(t, signal + rng.normal(0, noise, t.size), w) for _ in range(400)]
        s = float(np.mean(draws))
        predicted = spread_standard_error(s, noise**2, float(effective_samples(w)))
        assert 0.5 < predicted / np.std(draws) < 2.0, amplitude
