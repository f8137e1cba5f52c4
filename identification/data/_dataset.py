"""The drill-off and drop-test records of SPEC §5 and their loaders (checks: the package docstring)."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Optional, Union

import numpy as np
import pandas as pd

from drilljax import DROP_KINDS, TOOLS
from drilljax.outputs import write_csv
from identification import estimators
from identification.data._calibration import TorqueCalibration
from identification.data._files import DataError, DataWarning, Table, _choices, _ids, _nonnegative, read_table
from identification.data._steady import MIN_SAMPLES, SteadyDetection, steady_state_check
from identification.estimators import TWO_PI

# ---------------------------------------------------------------- thresholds (SI)
TIME_STEP_REL_TOL = 0.10
# Dropped samples (a DAQ buffer overrun): a step of k median steps, k = 2..GAP_MAX_SAMPLES + 1, each
# within TIME_STEP_REL_TOL of the step, is a gap of k - 1 samples. A record is used while at most
# GAP_MAX_FRACTION of its steps are gaps (a 2 ms gap in 10 000 samples at 1 kHz is 0.01 %); a drill-off
# record's gaps are filled on the uniform grid by linear interpolation (the fit takes sample k at k dt),
# a drop record's used as recorded (the fit reads its simulated drop at the recorded times).
GAP_MAX_SAMPLES = 3
GAP_MAX_FRACTION = 0.01
NEGATIVE_NOISE_FRACTION = 0.05
OMEGA_MAX_RAD_S = 100.0
POSITION_SPAN_MAX_M = 1.0
DEFLECTION_SPAN_MAX_M = 0.1
DEPTH_OF_CUT_MAX_M = 0.05
DEPTH_OF_CUT_MIN_MM = 0.01
TIME_UNITS_DEPTH_MM = 0.001
WOB_CONTACT_N = 100.0
CURRENT_MAX_A = 100.0
DEPTH_CONSISTENCY_REL_TOL = 0.05
DROP_RELEASE_POSITION_TOL_M = 1e-3
UNSTEADY_SPREAD = 0.10
# time_s in ms, per record (the dataset-wide TIME_UNITS_DEPTH_MM misses one such record among
# good ones, and every record of a rig that cuts over 1 mm per turn). A lab DAQ resolves the
# rotation (1 kHz: 250 samples per turn at 25 rad/s); ms stamps make that 4 turns per sample and
# the depth of cut 1000x too small. Refused: a record with more than TIME_UNITS_TURNS_PER_SAMPLE
# turns per sample and d below TIME_UNITS_RECORD_DEPTH_MM; a record sampled TIME_UNITS_STEP_RATIO
# times more coarsely than the finest and cutting TIME_UNITS_DEPTH_RATIO times less than those
# (fit refuses mixed rates).
TIME_UNITS_TURNS_PER_SAMPLE = 0.25
TIME_UNITS_RECORD_DEPTH_MM = 0.01
TIME_UNITS_STEP_RATIO = 200.0
TIME_UNITS_DEPTH_RATIO = 20.0
# A drop's time_s in ms: under its own weight the lab rig falls at ~0.4-2 m/s (W_top over the rack-pinion
# and seal resistances), so a fall whose mean speed to 90 % of its span is below DROP_SPEED_MIN_M_S is
# 1000x too slow; a record that moves less than DROP_SPEED_SPAN_M is left to the other checks.
DROP_SPEED_MIN_M_S = 0.01
# A record's mean WOB below this fraction of its manifest's applied weight is in kN (the WOB is the applied
# weight less the hydraulic force and friction: tens of % off it, not 100x); and a manifest speed more than
# OMEGA_MISMATCH_REL off the record's mean is warned of (the motor holds its set point within a few %).
WOB_KN_RATIO = 0.05
OMEGA_MISMATCH_REL = 0.10
DROP_SPEED_SPAN_M = 5e-3


# Column sets: (required, optional).
SUMMARY_COLUMNS = (
    ("test_id", "wob_n", "tob_nm"),
    ("depth_of_cut_mm", "rop_mm_s", "omega_rad_s", "applied_weight_n", "bhp_psi", "flow_gpm", "tool"),
)
MANIFEST_COLUMNS = (
    ("test_id", "file", "applied_weight_n", "omega_rad_s", "bhp_psi", "flow_gpm", "tool"),
    ("steady_start_s",),
)
# The manifest columns that only the fit uses (each test's simulated operating point):
# optional for a command that reduces the records only (regress).
OPERATING_COLUMNS = ("bhp_psi", "flow_gpm", "tool")
SERIES_COLUMNS = (
    ("time_s", "wob_n", "omega_rad_s", "bit_position_m"),
    ("tob_nm", "motor_current_a", "head_position_m", "tool_deflection_m"),
)
DROP_MANIFEST_COLUMNS = (("test_id", "file", "kind"), ("weight_n",))
DROP_SERIES_COLUMNS = (("time_s", "position_m"), ())



class SteadyStateWarning(UserWarning):
    """A drill-off record does not end in steady drilling (its averages are suspect)."""


# ---------------------------------------------------------------- column checks


def _omega_not_rpm(table: Table, column: str, values: np.ndarray, *, per_sample: bool = False) -> None:
    suspicious = np.median(values) > OMEGA_MAX_RAD_S if per_sample else values.max() > OMEGA_MAX_RAD_S
    if suspicious:
        i = int(np.flatnonzero(values > OMEGA_MAX_RAD_S)[0])
        raise table.error(
            f"{values[i]:.6g} rad/s exceeds {OMEGA_MAX_RAD_S:g} rad/s "
            f"({OMEGA_MAX_RAD_S * 60 / TWO_PI:.0f} rpm): this looks like rpm; convert with "
            f"rad/s = rpm * 2*pi/60", i, column)


def _span_check(table: Table, column: str, values: np.ndarray, limit: float) -> None:
    excursion = np.abs(values - values[0])
    if excursion.max() > limit:
        i = int(np.flatnonzero(excursion > limit)[0])
        raise table.error(
            f"moves {excursion[i]:.6g} from its first value, more than {limit:g} m in one test: "
            f"this looks like mm; positions are in m", i, column)


@dataclasses.dataclass(frozen=True)
class TimeGaps:
    """The gaps of a record's ``time_s`` (:data:`GAP_MAX_SAMPLES`): ``after[j]`` is the index of the sample
    before gap j, ``missing[j]`` how many samples it lacks."""

    after: np.ndarray
    missing: np.ndarray

    def __len__(self) -> int:
        return len(self.after)

    def describe(self, table: Table, t: np.ndarray, limit: int = 5) -> str:
        """"2 gaps in time_s where 3 samples were dropped, after 4.123 s (line 4125, 2 missing), ...": the
        first ``limit`` named."""
        where = [f"after {t[i]:.6g} s (line {table.lines[i]}" + (f", {k} missing)" if k > 1 else ")")
                 for i, k in zip(self.after[:limit], self.missing[:limit], strict=True)]
        more = f" and {len(self) - limit} more" if len(self) > limit else ""
        total = int(self.missing.sum())
        return (f"{len(self)} gap{'s' if len(self) > 1 else ''} in time_s where {total} sample"
                f"{'s were' if total > 1 else ' was'} dropped, {', '.join(where)}{more}")


def _time_axis(table: Table) -> tuple:
    """Check time_s strictly increasing and uniform but for isolated gaps; return (t, dt, TimeGaps)."""
    t = table.numbers("time_s")
    if len(t) < MIN_SAMPLES:
        raise table.error(f"only {len(t)} samples; a time series needs at least {MIN_SAMPLES}",
                          len(t) - 1, "time_s")
    steps = np.diff(t)
    back = np.flatnonzero(steps <= 0)
    if back.size:
        i = int(back[0]) + 1
        raise table.error(f"time {t[i]:.10g} s is not after the previous sample's {t[i - 1]:.10g} s "
                          f"(time must be strictly increasing)", i, "time_s")
    dt = float(np.median(steps))
    whole = np.rint(steps / dt)
    on_grid = np.abs(steps - whole * dt) <= TIME_STEP_REL_TOL * dt
    gap = on_grid & (whole >= 2) & (whole <= GAP_MAX_SAMPLES + 1)
    off = np.flatnonzero((np.abs(steps - dt) > TIME_STEP_REL_TOL * dt) & ~gap)
    if off.size:
        i = int(off[0]) + 1
        step = steps[i - 1]
        hint = (f" (a gap of {int(whole[i - 1]) - 1} dropped samples: a gap may miss at most {GAP_MAX_SAMPLES})"
                if on_grid[i - 1] and whole[i - 1] > GAP_MAX_SAMPLES + 1 else "")
        raise table.error(f"non-uniform sampling: step {step:.6g} s differs from the median step "
                          f"{dt:.6g} s by more than {TIME_STEP_REL_TOL:.0%}{hint}", i, "time_s")
    after = np.flatnonzero(gap)
    gaps = TimeGaps(after, (whole[after] - 1).astype(np.int64))
    if len(gaps) > GAP_MAX_FRACTION * len(steps):
        i = int(after[0]) + 1
        raise table.error(f"non-uniform sampling: {gaps.describe(table, t)}; gaps in {len(gaps) / len(steps):.2%} of "
                          f"the steps, more than the {GAP_MAX_FRACTION:.0%} a record may have (isolated dropped "
                          "samples are filled, a record this broken is refused)", i, "time_s")
    return t, dt, gaps


def _fill_gaps(t: np.ndarray, gaps: TimeGaps, series: dict, lines: np.ndarray) -> tuple:
    """The record on its uniform grid: each gap's missing samples inserted evenly across it, every column
    interpolated linearly between the gap's two neighbours (the recorded samples are kept as they are).
    Returns (t, series, lines), an inserted sample on the line of the sample after its gap."""
    positions = np.repeat(gaps.after + 1, gaps.missing)
    fraction = np.concatenate([np.arange(1, k + 1) / (k + 1) for k in gaps.missing])
    inserted = t[positions - 1] + fraction * (t[positions] - t[positions - 1])
    filled = {name: np.insert(values, positions, np.interp(inserted, t, values)) for name, values in series.items()}
    return np.insert(t, positions, inserted), filled, np.insert(lines, positions, lines[positions])


# ---------------------------------------------------------------- summary


def load_drilloff_summary(path, *, for_fit: bool = False) -> pd.DataFrame:
    """Load a drill-off summary CSV (SPEC §5), one row per test.

    File columns: ``test_id, wob_n, tob_nm`` and either ``depth_of_cut_mm`` or both
    ``rop_mm_s, omega_rad_s`` (d = 2π·ROP/Ω, as the thesis derives d from ROP);
    optional ``applied_weight_n, bhp_psi, flow_gpm, tool``.

    With ``for_fit`` (``drilljax fit --summary``: each mean it holds against the simulated one, at
    the test's own operating point) ``wob_n`` and ``tob_nm`` are optional, ``applied_weight_n`` and
    ``omega_rad_s`` required, and the file must hold at least one mean (ROP or d, WOB, TOB).

    Returns:
      DataFrame with one row per test, in file order: ``test_id`` (str), ``wob_n``
      [N], ``tob_nm`` [N m], ``depth_of_cut_m`` [m per revolution]; ``rop_m_s``
      [m/s] and ``omega_rad_s`` [rad/s] when the file has them; the optional columns
      passed through. ``frame.attrs["source"]`` is the path.

    Raises:
      DataError: see the module docstring for every check.
    """
    path = Path(path)
    table = read_table(path, SUMMARY_COLUMNS, what="drill-off summary",
                       optional_required=("wob_n", "tob_nm") if for_fit else (),
                       either=() if for_fit else ((("depth_of_cut_mm",), ("rop_mm_s", "omega_rad_s")),))
    has_depth = table.has("depth_of_cut_mm")
    has_rop = table.has("rop_mm_s") or (table.has("omega_rad_s") and not for_fit)
    if for_fit:
        for name in ("applied_weight_n", "omega_rad_s"):
            if not table.has(name):
                raise table.error("missing column (a fit from averages simulates each test at its own "
                                  "operating point: it needs applied_weight_n and omega_rad_s)", column=name)
        if not (has_depth or has_rop or table.has("wob_n") or table.has("tob_nm")):
            raise table.error("no measured mean to fit: give rop_mm_s or depth_of_cut_mm, wob_n or tob_nm",
                              column="rop_mm_s")
    elif not has_depth and not has_rop:
        raise table.error("missing column: give depth_of_cut_mm, or both rop_mm_s and omega_rad_s",
                          column="depth_of_cut_mm")
    if has_rop:
        for name in ("rop_mm_s", "omega_rad_s"):
            if not table.has(name):
                other = "omega_rad_s" if name == "omega_rad_s" else "rop_mm_s"
                raise table.error(f"missing column ({other} needs it to give d = 2*pi*ROP/omega)",
                                  column=name)

    ids = _ids(table)
    data = {"test_id": ids}
    wob = np.full(table.n_rows, np.nan)
    for name in ("wob_n", "tob_nm"):
        if table.has(name):
            values = table.numbers(name)
            _nonnegative(table, name, values)
            data[name] = values
    if table.has("wob_n"):
        wob = data["wob_n"]
        _weight_not_kn(table, "wob_n", wob)

    depth_from_rop = depth = None
    if has_rop:
        rop_mm = table.numbers("rop_mm_s")
        _nonnegative(table, "rop_mm_s", rop_mm)
        omega = table.numbers("omega_rad_s")
        _nonnegative(table, "omega_rad_s", omega, strict=True)
        _omega_not_rpm(table, "omega_rad_s", omega)
        depth_from_rop = TWO_PI * rop_mm * 1e-3 / omega
    if has_depth:
        depth_mm = table.numbers("depth_of_cut_mm")
        _nonnegative(table, "depth_of_cut_mm", depth_mm)
        _depth_units(table, "depth_of_cut_mm", depth_mm * 1e-3, wob, "metres under a _mm column")
        depth = depth_mm * 1e-3
        if depth_from_rop is not None:
            scale = np.maximum(np.abs(depth), np.abs(depth_from_rop))
            off = np.abs(depth - depth_from_rop) > DEPTH_CONSISTENCY_REL_TOL * scale
            if off.any():
                i = int(np.flatnonzero(off)[0])
                raise table.error(
                    f"{depth_mm[i]:.6g} mm disagrees with 2*pi*rop_mm_s/omega_rad_s = "
                    f"{depth_from_rop[i] * 1e3:.6g} mm by more than {DEPTH_CONSISTENCY_REL_TOL:.0%}",
                    i, "depth_of_cut_mm")
    elif depth_from_rop is not None:
        _depth_units(table, "rop_mm_s", depth_from_rop, wob, "m/s under a _mm_s column")
        depth = depth_from_rop
    if depth is not None:
        data["depth_of_cut_m"] = depth
    if has_rop:
        data["rop_m_s"] = rop_mm * 1e-3
        data["omega_rad_s"] = omega
    elif for_fit:
        omega = table.numbers("omega_rad_s")
        _nonnegative(table, "omega_rad_s", omega, strict=True)
        _omega_not_rpm(table, "omega_rad_s", omega)
        data["omega_rad_s"] = omega
        if has_depth:  # the fit compares ROP, the thesis's d = 2 pi ROP/Omega read backwards
            data["rop_m_s"] = depth * omega / TWO_PI
    for name in ("applied_weight_n", "bhp_psi", "flow_gpm"):
        if table.has(name):
            values = table.numbers(name)
            _nonnegative(table, name, values)
            if name == "applied_weight_n":
                _weight_not_kn(table, name, values)
            data[name] = values
    if table.has("tool"):
        data["tool"] = _choices(table, "tool", TOOLS)
    frame = pd.DataFrame(data)
    frame.attrs["source"] = str(path)
    return frame


def _weight_not_kn(table: Table, column: str, values: np.ndarray) -> None:
    """Refuse a weight column whose every value is below WOB_CONTACT_N: no drilling load is (the lab rig's
    applied weight starts at W_bot = 84 N and drills at 1.2-2.3 kN; field WOBs are tens of kN), so it is kN.
    A kN column once regressed to zeta 0.0008 and gamma*mu 1900 without a word."""
    finite = values[np.isfinite(values)]
    if finite.size and 0 < finite.max() < WOB_CONTACT_N:
        i = int(np.nanargmax(values))
        raise table.error(f"every value is below {WOB_CONTACT_N:g} N (largest {values[i]:.6g}): this looks like "
                          f"kN; {column} is in N (1.3 kN = 1300)", i, column)


def _depth_units(table: Table, column: str, depth_m: np.ndarray, wob: np.ndarray, looks_like: str) -> None:
    big = depth_m > DEPTH_OF_CUT_MAX_M
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise table.error(f"depth of cut {depth_m[i] * 1e3:.6g} mm per revolution exceeds "
                          f"{DEPTH_OF_CUT_MAX_M * 1e3:g} mm: wrong unit?", i, column)
    if depth_m.max() < DEPTH_OF_CUT_MIN_MM * 1e-3 and wob.max() >= WOB_CONTACT_N:
        i = int(np.argmax(depth_m))
        raise table.error(
            f"every depth of cut is below {DEPTH_OF_CUT_MIN_MM:g} mm (largest {depth_m[i] * 1e3:.3g} mm) "
            f"while WOB reaches {wob.max():.6g} N: this looks like {looks_like}", i, column)


# ---------------------------------------------------------------- steady state


@dataclasses.dataclass(frozen=True)
class SteadyWindow:
    """The steady part of a test: samples ``start_index`` to the end.

    ``source``: "auto" (:func:`detect_steady_start`), "manifest" (its ``steady_start_s``
    column) or "argument" (the ``steady_start_s`` argument of :func:`load_drilloff_series`).
    ``final_rop_spread``: relative spread of the block ROPs at the end of the record
    (:func:`steady_state_check`); above :data:`UNSTEADY_SPREAD` the loader warns.
    """

    start_s: float
    end_s: float
    start_index: int
    source: str
    final_rop_spread: float = math.nan


@dataclasses.dataclass(frozen=True)
class SteadyAverages:
    """Averages of one test over its steady window (SPEC §6 summary definitions).

    Attributes:
      rop_m_s: least-squares slope of the bit position [m/s], with the 1x-6x angle harmonics
        (rotor unbalance, blade passing) fitted out beside it where the window spans at
        least two revolutions (:func:`identification.estimators.rop_slope`).
      omega_rad_s: mean measured Ω [rad/s].
      depth_of_cut_m: d = 2π·ROP/Ω [m per revolution].
      wob_n: mean WOB [N].
      tob_nm: mean TOB [N m]: mean of ``tob_nm`` or eq. B.4 of the mean speed and the RMS current.
      current_rms_a: RMS motor current [A] (eq. B.1), None if the file has no current.
      torque_source: "tob_nm" or "motor_current_a".
    """

    rop_m_s: float
    omega_rad_s: float
    depth_of_cut_m: float
    wob_n: float
    tob_nm: float
    current_rms_a: Optional[float]
    torque_source: str


@dataclasses.dataclass(frozen=True, eq=False)
class DrilloffTest:
    """One drill-off test: its manifest metadata, raw series (SI, shape (N,)), steady window and averages.

    The metadata are the operating inputs of the simulator (SPEC §4 ``operation``
    and ``rig.tool``): ``imposed_omega_rad_s`` is the manifest's Ω_o, the measured
    speed is the ``omega_rad_s`` series. Optional series are None when absent.
    """

    test_id: str
    file: Path
    manifest_line: int
    applied_weight_n: float
    imposed_omega_rad_s: float
    bhp_psi: float
    flow_gpm: float
    tool: Optional[str]
    time_s: np.ndarray
    wob_n: np.ndarray
    omega_rad_s: np.ndarray
    bit_position_m: np.ndarray
    tob_nm: Optional[np.ndarray]
    motor_current_a: Optional[np.ndarray]
    head_position_m: Optional[np.ndarray]
    tool_deflection_m: Optional[np.ndarray]
    steady: SteadyWindow
    averages: SteadyAverages
    calibration: TorqueCalibration = TorqueCalibration()

    @property
    def dt_s(self) -> float:
        """Sampling step [s]: the mean step, which DAQ jitter (up to 10 %, SPEC §5) barely moves."""
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))

    @property
    def steady_slice(self) -> slice:
        return slice(self.steady.start_index, len(self.time_s))

    @property
    def torque_nm(self) -> np.ndarray:
        """TOB per sample [N m]: measured, or eq. B.4 per sample (:meth:`TorqueCalibration.torque_series`)."""
        if self.tob_nm is not None:
            return self.tob_nm
        return self.calibration.torque_series(self.omega_rad_s, self.motor_current_a)

    def operation(self) -> dict:
        """Config overrides of this test's operating point (``load_config(..., overrides=...)``)."""
        if self.tool is None or not (math.isfinite(self.bhp_psi) and math.isfinite(self.flow_gpm)):
            raise DataError(f"test {self.test_id!r} has no bhp_psi, flow_gpm and tool: the manifest must give "
                            "them to simulate the test", file=self.file)
        return {
            "operation.applied_weight_n": self.applied_weight_n,
            "operation.omega_rad_s": self.imposed_omega_rad_s,
            "operation.bhp_psi": self.bhp_psi,
            "operation.flow_gpm": self.flow_gpm,
            "rig.tool": self.tool,
        }

    def arrays(self) -> dict:
        """The series present, by column name (``tob_nm`` is :attr:`torque_nm` when derived)."""
        out = {"time_s": self.time_s, "wob_n": self.wob_n, "omega_rad_s": self.omega_rad_s,
               "bit_position_m": self.bit_position_m, "tob_nm": self.torque_nm}
        for name in ("motor_current_a", "head_position_m", "tool_deflection_m"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class DrilloffDataset:
    """The tests of a time-series manifest, in manifest order."""

    manifest: Path
    tests: tuple
    calibration: TorqueCalibration = TorqueCalibration()

    def __len__(self) -> int:
        return len(self.tests)

    def __iter__(self):
        return iter(self.tests)

    def __getitem__(self, key) -> DrilloffTest:
        if isinstance(key, str):
            for test in self.tests:
                if test.test_id == key:
                    return test
            raise KeyError(key)
        return self.tests[key]

    def summary_frame(self) -> pd.DataFrame:
        """The tests reduced to their steady averages, in the layout :func:`load_drilloff_summary` returns.

        Columns: test_id, wob_n, tob_nm, depth_of_cut_m, rop_m_s, omega_rad_s (mean
        measured), applied_weight_n, bhp_psi, flow_gpm, tool, steady_start_s, steady_end_s,
        steady_rop_spread (:attr:`SteadyWindow.final_rop_spread`).
        """
        rows = []
        for test in self.tests:
            avg = test.averages
            rows.append({
                "test_id": test.test_id, "wob_n": avg.wob_n, "tob_nm": avg.tob_nm,
                "depth_of_cut_m": avg.depth_of_cut_m, "rop_m_s": avg.rop_m_s, "omega_rad_s": avg.omega_rad_s,
                "applied_weight_n": test.applied_weight_n, "bhp_psi": test.bhp_psi, "flow_gpm": test.flow_gpm,
                "tool": test.tool, "steady_start_s": test.steady.start_s, "steady_end_s": test.steady.end_s,
                "steady_rop_spread": test.steady.final_rop_spread,
            })
        frame = pd.DataFrame(rows)
        frame.attrs["source"] = str(self.manifest)
        return frame

    def write_summary_csv(self, path) -> Path:
        """Write the summary as a drill-off summary CSV (SPEC §5 file layout, mm units), atomically."""
        frame = self.summary_frame()
        out = pd.DataFrame({
            "test_id": frame["test_id"], "wob_n": frame["wob_n"], "tob_nm": frame["tob_nm"],
            "depth_of_cut_mm": frame["depth_of_cut_m"] * 1e3, "rop_mm_s": frame["rop_m_s"] * 1e3,
            "omega_rad_s": frame["omega_rad_s"], "applied_weight_n": frame["applied_weight_n"],
            "bhp_psi": frame["bhp_psi"], "flow_gpm": frame["flow_gpm"], "tool": frame["tool"],
        })
        # Columns the manifest did not give are left out, not written as NaN cells.
        return write_csv(path, out.dropna(axis=1, how="all"))


# ---------------------------------------------------------------- time series


def _steady_overrides(table: Table, ids: list, steady_start_s) -> list:
    """Per test: (start or None, source, column label) from the argument and the manifest column."""
    out = [(None, "auto", None)] * len(ids)
    if table.has("steady_start_s"):
        raw = table.strings("steady_start_s")
        for i, text in enumerate(raw):
            if text == "":
                continue  # empty: detect automatically
            try:
                if "_" in text:
                    raise ValueError
                value = float(text)
            except ValueError:
                raise table.error(f"non-numeric value {text!r}; a time in s or an empty cell is expected",
                                  i, "steady_start_s") from None
            if not math.isfinite(value):
                raise table.error(f"{text!r} is not a finite number", i, "steady_start_s")
            out[i] = (value, "manifest", "steady_start_s")
    if steady_start_s is None:
        return out
    if isinstance(steady_start_s, Mapping):
        unknown = sorted(set(steady_start_s) - set(ids))
        if unknown:
            raise table.error(f"steady_start_s argument names unknown test ids {unknown}", column="test_id")
        for i, test_id in enumerate(ids):
            if test_id in steady_start_s:
                out[i] = (float(steady_start_s[test_id]), "argument", "steady_start_s (argument)")
        return out
    value = float(steady_start_s)
    return [(value, "argument", "steady_start_s (argument)")] * len(ids)


def _load_series(manifest: Table, row: int, path: Path) -> dict:
    table = read_table(path, SERIES_COLUMNS, what="drill-off time series",
                        referenced_from=(manifest, row, "file"), either=(("tob_nm", "motor_current_a"),))
    t, dt, gaps = _time_axis(table)
    series = {"time_s": t}
    wob = table.numbers("wob_n")
    _nonnegative(table, "wob_n", wob, noise=NEGATIVE_NOISE_FRACTION * max(np.abs(wob).max(), 1.0))
    omega = table.numbers("omega_rad_s")
    _nonnegative(table, "omega_rad_s", omega, noise=NEGATIVE_NOISE_FRACTION * max(np.abs(omega).max(), 1e-3))
    _omega_not_rpm(table, "omega_rad_s", omega, per_sample=True)
    series["wob_n"], series["omega_rad_s"] = wob, omega
    if not np.any(wob):
        raise table.error("every sample is 0 N: a dead load cell? (a drill-off test has weight on the bit)",
                          0, "wob_n")
    for name in ("bit_position_m", "head_position_m"):
        if table.has(name):
            values = table.numbers(name)
            _span_check(table, name, values, POSITION_SPAN_MAX_M)
            if name == "bit_position_m" and np.ptp(values) == 0:
                raise table.error(f"frozen channel: every sample is {values[0]:.6g} m (the bit must advance "
                                  "in a drill-off test)", 0, name)
            series[name] = values
    if table.has("tool_deflection_m"):
        values = table.numbers("tool_deflection_m")
        _span_check(table, "tool_deflection_m", values, DEFLECTION_SPAN_MAX_M)
        series["tool_deflection_m"] = values
    if table.has("tob_nm"):
        series["tob_nm"] = table.numbers("tob_nm")
    if table.has("motor_current_a"):
        current = table.numbers("motor_current_a")
        if np.median(np.abs(current)) > CURRENT_MAX_A:
            i = int(np.flatnonzero(np.abs(current) > CURRENT_MAX_A)[0])
            raise table.error(f"median |current| {np.median(np.abs(current)):.6g} A exceeds "
                              f"{CURRENT_MAX_A:g} A: this looks like mA", i, "motor_current_a")
        series["motor_current_a"] = current
    if len(gaps):
        # The fit takes sample k at k * dt (its simulated series sampled like the data): a dropped
        # sample would shift every later one, so the record is put on its uniform grid.
        found = gaps.describe(table, t)
        columns = {k: v for k, v in series.items() if k != "time_s"}
        t, columns, lines = _fill_gaps(t, gaps, columns, table.lines)
        series = {"time_s": t, **columns}
        table = dataclasses.replace(table, lines=lines)  # the inserted samples' errors name the line after the gap
        series["_gaps"] = (f"{path}: {found}; filled on the uniform {dt:.6g} s grid by linear interpolation "
                           "between each gap's neighbours, so that the fit's sample k lies at k·dt (at most "
                           f"{GAP_MAX_FRACTION:.0%} of the steps may be gaps of up to {GAP_MAX_SAMPLES} samples)")
    series["_table"] = table
    return series


def load_drilloff_series(manifest_path, *, steady_start_s: Union[None, float, Mapping] = None,
                         calibration: TorqueCalibration = TorqueCalibration(),
                         detection: SteadyDetection = SteadyDetection(),
                         require_operating_point: bool = True) -> DrilloffDataset:
    """Load a drill-off time-series manifest and reduce each test to its steady averages.

    Manifest columns: ``test_id, file, applied_weight_n, omega_rad_s, bhp_psi,
    flow_gpm, tool`` (``file`` relative to the manifest's folder), optional
    ``steady_start_s`` (empty cell: detect). Each file: uniformly sampled ``time_s,
    wob_n, omega_rad_s, bit_position_m`` (down positive, any constant offset; isolated
    gaps of dropped samples, :data:`GAP_MAX_SAMPLES` and :data:`GAP_MAX_FRACTION`, are
    filled on the uniform grid by linear interpolation and named in a DataWarning) and
    ``tob_nm`` or ``motor_current_a`` (tob_nm wins if both, named in a DataWarning); optional
    ``head_position_m``, ``tool_deflection_m``. ``omega_rpm`` may stand for
    ``omega_rad_s`` in the manifest and the files.

    ``require_operating_point=False`` (``regress``, which reduces the records only)
    makes ``bhp_psi, flow_gpm, tool`` optional: a test without them has NaN
    pressure and flow and tool None, and :meth:`DrilloffTest.operation` refuses it.

    Steady part: from ``steady_start_s`` to the end of the record. Its start is,
    in order of precedence, the argument (a float for every test, or a mapping
    test_id -> s for some), the manifest column, or :func:`detect_steady_start`.
    It must leave at least :data:`MIN_SAMPLES` samples.

    Averages over it (:class:`SteadyAverages`): ROP = least-squares slope of the bit
    position; Ω = mean measured speed; d = 2π·ROP/Ω; WOB = mean; TOB = mean of
    ``tob_nm``, or eq. B.4 (``calibration``) of the mean speed in rpm and the RMS
    current over the steady part (eq. B.1), as the calibration itself was made.

    Returns:
      :class:`DrilloffDataset`; ``.summary_frame()`` feeds ``regress``.

    Raises:
      DataError: in the manifest or any series file, before anything is returned.
    """
    manifest_path = Path(manifest_path)
    table = read_table(manifest_path, MANIFEST_COLUMNS, what="drill-off time-series manifest",
                        optional_required=() if require_operating_point else OPERATING_COLUMNS)
    ids = _ids(table)
    weights = table.numbers("applied_weight_n")
    _nonnegative(table, "applied_weight_n", weights)
    _weight_not_kn(table, "applied_weight_n", weights)
    omegas = table.numbers("omega_rad_s")
    _nonnegative(table, "omega_rad_s", omegas, strict=True)
    _omega_not_rpm(table, "omega_rad_s", omegas)
    missing = np.full(len(ids), np.nan)
    bhp = table.numbers("bhp_psi") if table.has("bhp_psi") else missing
    _nonnegative(table, "bhp_psi", bhp)
    flow = table.numbers("flow_gpm") if table.has("flow_gpm") else missing
    _nonnegative(table, "flow_gpm", flow)
    tools = _choices(table, "tool", TOOLS) if table.has("tool") else [None] * len(ids)
    files = table.strings("file")
    for i, name in enumerate(files):
        if name == "":
            raise table.error("an empty file name", i, "file")
    _distinct_files(table, manifest_path, files)
    starts = _steady_overrides(table, ids, steady_start_s)

    tests, notes, torque_notes, gap_notes, first_step_lines = [], [], [], [], []
    for i, test_id in enumerate(ids):
        path = manifest_path.parent / files[i]
        series = _load_series(table, i, path)
        series_table = series.pop("_table")
        if "_gaps" in series:
            gap_notes.append(series.pop("_gaps").replace(f"{path}: ", f"{path}: test {test_id!r}: ", 1))
        t = series["time_s"]
        start, source, label = starts[i]
        detected, spread = steady_state_check(t, series["bit_position_m"], series["wob_n"],
                                              series["omega_rad_s"], detection)
        if start is None:
            start = detected
        if spread > UNSTEADY_SPREAD:  # NaN (too few blocks to tell) passes silently; inf: the bit does not advance
            if math.isfinite(spread):
                shown = f"spread by {spread:.0%} (1.4826 MAD)"
            else:
                shown = "do not advance the bit"
            notes.append(f"{path}: test {test_id!r}: the end of the record does not look steady: the block "
                         f"ROPs over its last {detection.final_fraction:.0%} {shown}; its averages may "
                         f"not be steady-state values")
        index = int(np.searchsorted(t, start - 1e-9 * max(abs(start), 1.0), side="left"))
        if index > len(t) - MIN_SAMPLES or start < t[0] - 1e-9 * max(abs(t[0]), 1.0):
            raise table.error(
                f"steady start {start:.6g} s leaves {max(len(t) - index, 0)} samples of "
                f"{series_table.path.name} "
                f"(record {t[0]:.6g}..{t[-1]:.6g} s); the steady part needs at least {MIN_SAMPLES} and must "
                f"lie inside the record", i, label)
        averages = _averages(series, index, calibration, detection.harmonics)
        if averages.omega_rad_s <= 0:
            raise series_table.error("the mean speed over the steady part is not positive",
                                     index, "omega_rad_s")
        if averages.depth_of_cut_m > DEPTH_OF_CUT_MAX_M:
            raise series_table.error(
                f"the steady ROP {averages.rop_m_s:.6g} m/s gives a depth of cut of "
                f"{averages.depth_of_cut_m * 1e3:.6g} mm per revolution (> {DEPTH_OF_CUT_MAX_M * 1e3:g} mm): "
                f"positions in mm?", index, "bit_position_m")
        _record_time_units(series_table, test_id, t, averages)
        if math.isfinite(weights[i]) and weights[i] >= WOB_CONTACT_N and 0 < averages.wob_n < WOB_KN_RATIO * weights[i]:
            raise series_table.error(
                f"the mean WOB {averages.wob_n:.6g} N over the steady part is {averages.wob_n / weights[i]:.2%} of "
                f"the manifest's applied_weight_n ({weights[i]:.6g} N): this looks like kN; wob_n is in N",
                index, "wob_n")
        if math.isfinite(omegas[i]) and abs(averages.omega_rad_s / omegas[i] - 1) > OMEGA_MISMATCH_REL:
            gap_notes.append(f"{path}: test {test_id!r}: the manifest's omega_rad_s = {omegas[i]:.6g} rad/s differs "
                         f"from the record's mean speed over its steady part, {averages.omega_rad_s:.6g} rad/s, "
                         f"by {averages.omega_rad_s / omegas[i] - 1:+.0%}; the fit simulates the manifest's (the "
                         f"motor's set point): correct the manifest (line {table.lines[i]}) if it is not that")
        first_step_lines.append(int(series_table.lines[1]))
        if "tob_nm" in series and "motor_current_a" in series:
            torque_notes.append(_two_torques(path, test_id, series, index, averages, calibration))
        tests.append(DrilloffTest(
            test_id=test_id, file=path, manifest_line=int(table.lines[i]),
            applied_weight_n=float(weights[i]), imposed_omega_rad_s=float(omegas[i]), bhp_psi=float(bhp[i]),
            flow_gpm=float(flow[i]), tool=tools[i],
            time_s=t, wob_n=series["wob_n"], omega_rad_s=series["omega_rad_s"],
            bit_position_m=series["bit_position_m"], tob_nm=series.get("tob_nm"),
            motor_current_a=series.get("motor_current_a"), head_position_m=series.get("head_position_m"),
            tool_deflection_m=series.get("tool_deflection_m"),
            steady=SteadyWindow(float(t[index]), float(t[-1]), index, source, spread),
            averages=averages, calibration=calibration,
        ))
    _time_units(table, tests)
    _mixed_time_units(tests, first_step_lines)
    # Warn only once everything has been validated.
    for note in notes:
        warnings.warn(note, SteadyStateWarning, stacklevel=2)
    for note in torque_notes + gap_notes:
        warnings.warn(note, DataWarning, stacklevel=2)
    return DrilloffDataset(manifest_path, tuple(tests), calibration)


def _distinct_files(table: Table, folder_of: Path, files: list) -> None:
    """Refuse the same file listed for two tests (a copy-paste slip that doubles one test's weight)."""
    first = {}
    for i, name in enumerate(files):
        if name == "":
            continue
        key = (folder_of.parent / name).resolve()
        if key in first:
            raise table.error(f"{name!r} is the file of test on line {table.lines[first[key]]} too; each test "
                              "needs its own record", i, "file")
        first[key] = i


def _time_units(table: Table, tests: list) -> None:
    """Refuse records whose depth of cut is evidently off by a unit in every test (time_s in ms)."""
    if not tests:
        return
    depths = np.abs([t.averages.depth_of_cut_m for t in tests])  # a noisy short window may give d < 0
    wobs = np.array([t.averages.wob_n for t in tests])
    # 1 um per turn: drilling never goes that slowly, and ms stamps give ~1000x less than the truth
    if np.all(depths * 1e3 < TIME_UNITS_DEPTH_MM) and np.any(wobs >= WOB_CONTACT_N):
        t = tests[int(np.argmax(wobs))]
        raise DataError(
            f"test {t.test_id!r}: the steady depth of cut is {t.averages.depth_of_cut_m * 1e3:.3g} mm per "
            f"revolution at {t.averages.wob_n:.4g} N, and below {TIME_UNITS_DEPTH_MM:g} mm in every test: is "
            f"time_s in ms (or positions not in m)?", file=t.file, line=1, column="time_s")


def _record_time_units(table: Table, test_id: str, t: np.ndarray, avg: SteadyAverages) -> None:
    """Refuse one record whose time stamps are evidently ms (:data:`TIME_UNITS_RECORD_DEPTH_MM`)."""
    dt = float((t[-1] - t[0]) / (len(t) - 1))
    turns = avg.omega_rad_s * dt / TWO_PI
    depth_mm = abs(avg.depth_of_cut_m) * 1e3
    if turns > TIME_UNITS_TURNS_PER_SAMPLE and depth_mm < TIME_UNITS_RECORD_DEPTH_MM and avg.wob_n >= WOB_CONTACT_N:
        raise table.error(
            f"test {test_id!r}: one sample every {dt:.6g} s is {turns:.3g} turns per sample at "
            f"{avg.omega_rad_s:.4g} rad/s, and the steady depth of cut {depth_mm:.3g} mm per revolution at "
            f"{avg.wob_n:.4g} N is below {TIME_UNITS_RECORD_DEPTH_MM:g} mm: is time_s in ms? (time_s is in s: "
            "divide ms by 1000)", 1, "time_s")


def _mixed_time_units(tests: list, first_step_lines: list) -> None:
    """Refuse a record sampled far more coarsely than the others and cutting far less: ms among s stamps."""
    if len(tests) < 2:
        return
    steps = np.array([t.dt_s for t in tests])
    depths = np.abs([t.averages.depth_of_cut_m for t in tests])
    finest = int(np.argmin(steps))
    coarse = steps >= TIME_UNITS_STEP_RATIO * steps[finest]
    if not coarse.any():
        return
    reference = float(np.median(depths[~coarse]))
    for k in np.flatnonzero(coarse):
        t = tests[k]
        if depths[k] * TIME_UNITS_DEPTH_RATIO <= reference and t.averages.wob_n >= WOB_CONTACT_N:
            other = tests[finest]
            raise DataError(
                f"test {t.test_id!r} is sampled every {steps[k]:.6g} s, {steps[k] / steps[finest]:.4g} times "
                f"the step of test {other.test_id!r} ({steps[finest]:.6g} s, {other.file}), and its steady depth "
                f"of cut {depths[k] * 1e3:.3g} mm per revolution is {reference / max(depths[k], 1e-300):.4g} "
                f"times below the others' (median {reference * 1e3:.3g} mm): is time_s in ms in this file? "
                "(time_s is in s: divide ms by 1000)", file=t.file, line=first_step_lines[k], column="time_s")


def _two_torques(path: Path, test_id: str, series: dict, index: int, avg: SteadyAverages,
                 calibration: TorqueCalibration) -> str:
    """The warning for a record with both torque channels: which one the TOB comes from, and the other's."""
    window = slice(index, None)
    other = float(estimators.tob_from_current(series["omega_rad_s"][window], series["motor_current_a"][window],
                                              np.ones(len(series["time_s"]) - index), calibration))
    apart = abs(avg.tob_nm - other) / max(abs(avg.tob_nm), abs(other), 1e-300)
    return (f"{path}: test {test_id!r} has both columns 'tob_nm' and 'motor_current_a': the TOB is the mean of "
            f"'tob_nm' ({avg.tob_nm:.6g} N m); 'motor_current_a' would give {other:.6g} N m by eq. B.4 "
            f"({apart:.1%} apart) and is not used for it; remove the column you do not trust")


def _averages(series: dict, index: int, calibration: TorqueCalibration,
              harmonics: int = SteadyDetection.harmonics) -> SteadyAverages:
    t = series["time_s"][index:]
    u = series["bit_position_m"][index:]
    omega_series = series["omega_rad_s"][index:]
    weight = np.ones_like(t)
    theta = estimators.rotation_angle(t, omega_series)
    used = estimators.harmonics_resolved(theta, t.size, harmonics)
    rop = float(estimators.rop_slope(t, theta, u, weight, used))
    omega = float(omega_series.mean())
    depth = TWO_PI * rop / omega if omega > 0 else math.inf
    wob = float(series["wob_n"][index:].mean())
    current_rms = None
    if "tob_nm" in series:
        tob, source = float(series["tob_nm"][index:].mean()), "tob_nm"
    else:
        source = "motor_current_a"
    if "motor_current_a" in series:
        current = series["motor_current_a"][index:]
        current_rms = float(np.sqrt(np.mean(current**2)))
        if source == "motor_current_a":  # the same estimator the fit applies to simulated current
            tob = float(estimators.tob_from_current(omega_series, current, weight, calibration))
    return SteadyAverages(rop, omega, depth, wob, tob, current_rms, source)


# ---------------------------------------------------------------- drop tests


@dataclasses.dataclass(frozen=True, eq=False)
class DropTest:
    """One drop test (SPEC §5): ``kind`` "head" (fits R_rp) or "string" (fits R_seal).

    ``time_s`` and ``position_m`` (down positive, 0 at release t = 0) have shape (N,).
    ``weight_n``: the weight W_top riding on the head in this drop [N], from the
    manifest's optional ``weight_n`` column; None when the manifest has none, and the
    drop then falls under the config's ``rig.weight_top_n``.
    """

    test_id: str
    kind: str
    file: Path
    manifest_line: int
    time_s: np.ndarray
    position_m: np.ndarray
    weight_n: Optional[float] = None

    @property
    def dt_s(self) -> float:
        """Sampling step [s]: the mean step, which DAQ jitter (up to 10 %, SPEC §5) barely moves."""
        return float((self.time_s[-1] - self.time_s[0]) / (len(self.time_s) - 1))


def load_drop_tests(manifest_path) -> list:
    """Load a drop-test manifest ``test_id, file, kind`` and its files ``time_s, position_m``.

    The manifest's optional column ``weight_n`` is the weight W_top riding on the head
    in each drop [N]: when the column is there every row needs a finite value > 0 (a
    drop without one would silently fall under another weight); without the column
    every drop falls under the config's ``rig.weight_top_n``.

    Besides the common checks, the record must start at the release: its first
    sample no later than 1.5 steps after t = 0, and the position of the sample
    nearest t = 0 within :data:`DROP_RELEASE_POSITION_TOL_M` (1 mm) of zero.
    A pre-trigger (samples before t = 0, which DAQs record ahead of their trigger) is
    accepted if the rig is at rest in it (every position within 1 mm of zero) and is
    not used: the record starts at the sample nearest t = 0, and a :class:`DataWarning`
    names the samples left out. Isolated gaps (:data:`GAP_MAX_SAMPLES`,
    :data:`GAP_MAX_FRACTION`) are used as recorded, named in a warning.

    Returns:
      list of :class:`DropTest`, in manifest order.
    """
    manifest_path = Path(manifest_path)
    table = read_table(manifest_path, DROP_MANIFEST_COLUMNS, what="drop-test manifest")
    ids = _ids(table)
    kinds = _choices(table, "kind", DROP_KINDS)
    files = table.strings("file")
    weights = None
    if table.has("weight_n"):
        weights = table.numbers("weight_n")
        _nonnegative(table, "weight_n", weights, strict=True)
    _distinct_files(table, manifest_path, files)
    drops, notes = [], []
    for i, test_id in enumerate(ids):
        if files[i] == "":
            raise table.error("an empty file name", i, "file")
        path = manifest_path.parent / files[i]
        series = read_table(path, DROP_SERIES_COLUMNS, what="drop-test series",
                             referenced_from=(table, i, "file"))
        t, dt, gaps = _time_axis(series)
        position = series.numbers("position_m")
        if t[0] > 1.5 * dt:
            raise series.error(f"the record starts at {t[0]:.6g} s; a drop record starts at the release, "
                               "t = 0", 0, "time_s")
        _span_check(series, "position_m", position, POSITION_SPAN_MAX_M)
        k = int(np.argmin(np.abs(t)))
        if abs(position[k]) > DROP_RELEASE_POSITION_TOL_M:
            raise series.error(f"position {position[k]:.6g} m at t = {t[k]:.6g} s: the position must be 0 at "
                               f"release (subtract the release position)", k, "position_m")
        if k > 0:  # a pre-trigger: the rig must be at rest in it, and the drop starts at the release
            moving = np.flatnonzero(np.abs(position[:k]) > DROP_RELEASE_POSITION_TOL_M)
            if moving.size:
                j = int(moving[0])
                raise series.error(f"position {position[j]:.6g} m at t = {t[j]:.6g} s, before the release: in a "
                                   "pre-trigger the rig is at rest at position 0; time_s must be 0 at the release "
                                   "(shift time_s, or remove the samples before it)", j, "position_m")
            if len(t) - k < MIN_SAMPLES:
                raise series.error(f"only {len(t) - k} samples from the release at t = 0; a drop record needs at "
                                   f"least {MIN_SAMPLES}", len(t) - 1, "time_s")
            notes.append(f"{path}: drop {test_id!r}: the {k} sample{'s' if k > 1 else ''} before the release (t "
                         f"from {t[0]:.6g} to {t[k - 1]:.6g} s, lines {series.lines[0]}-{series.lines[k - 1]}, at "
                         "rest) are not used: a drop is simulated from rest at its release, t = 0")
            kept = gaps.after >= k
            gaps = TimeGaps(gaps.after[kept], gaps.missing[kept])
        if len(gaps):
            notes.append(f"{path}: drop {test_id!r}: {gaps.describe(series, t)}; used as recorded: the fit reads "
                         f"the simulated drop at the recorded times (at most {GAP_MAX_FRACTION:.0%} of the steps may "
                         f"be gaps of up to {GAP_MAX_SAMPLES} samples)")
        first_of_tail = len(position) * 9 // 10
        tail = position[first_of_tail:]
        if np.median(tail) < -DROP_RELEASE_POSITION_TOL_M:
            raise series.error(f"the record's last 10 % (from this line on) lies {np.median(tail):.6g} m (median) "
                               "from the release, upward: position_m is down positive (a drop falls)",
                               first_of_tail, "position_m")
        span = float(np.max(position[k:]) - position[k])
        if span > DROP_SPEED_SPAN_M:
            j = k + int(np.argmax(position[k:] - position[k] >= 0.9 * span))
            speed = 0.9 * span / max(float(t[j] - t[k]), 1e-300)
            if speed < DROP_SPEED_MIN_M_S:
                raise series.error(f"the drop falls {0.9 * span:.3g} m in {t[j] - t[k]:.4g} s ({speed:.3g} m/s); "
                                   f"the rig falls under its own weight at ~0.4-2 m/s: is time_s in ms? (time_s is "
                                   "in s: divide by 1000)", j, "time_s")
        t, position = t[k:], position[k:]
        weight = None if weights is None else float(weights[i])
        drops.append(DropTest(test_id, kinds[i], path, int(table.lines[i]), t, position, weight))
    for note in notes:  # once every drop has been validated
        warnings.warn(note, DataWarning, stacklevel=2)
    return drops
