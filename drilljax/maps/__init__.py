"""Stability maps: the drilling regime and its metrics over a grid of two parameters.

``stability_map(config, x=(key, values), y=(key, values))`` simulates every cell
of the grid ``values_y x values_x`` (cell ``i`` has ``x = values_x[i % nx]`` and
``y = values_y[i // nx]``: y outer, x inner) and returns one row per cell: the two
swept keys, every SPEC §6 ``summary.json`` key, the mechanical specific energy
``mse_pa`` and a ``fault`` column. ``plot_map`` draws the regime map beside a
stick-slip-severity heatmap. ``drilljax map`` (``drilljax.cli_map``) wraps both.

Any two config keys that are *physical parameters* (fields of
``FieldStringParams``/``LabRigParams``) can be swept: WOB x Omega, epsilon x
sigma, wearflat x zeta, tool stiffness x applied weight, ... Static settings
(``numerics.history_cells``, ``numerics.dt_s``, ``bit.blades``, ...) change the
compiled program and are refused. Every swept value is validated through
``Config.replace`` before anything is computed.

How the cells run (``drilljax.batch.simulate_batch``, ``summary_only=True``):
on CPU each device (one per core) runs its share of a chunk one trajectory after
another (``lax.map``); a plain ``vmap`` is 2-6x slower per trajectory-step there
(gathers/scatters on the history). On GPU, ``vmap`` over 1e4+ cells per chunk.

Memory per chunk (summary-only; XLA's ``memory_analysis`` of the compiled
per-device program, variant 1, K = 1024, measured in ``experiments/bench_map.py``,
see docs/maps.md): inputs and outputs are O(chunk) floats, 128 B + ~140 B per
cell (16 parameters in; 12 summary values and the fault record out, float64).
The running state is O(K) per trajectory in flight: one per device with
``"map"`` (22.1 KiB per device, whatever the chunk), the whole chunk with
``"vmap"`` (~8.4 KiB per cell: the K-cell history dominates; 16384 cells ~
135 MiB). A 256 x 256 map therefore needs a few MiB per chunk on the CPU, plus
the returned DataFrame (~20 columns x 65536 rows, ~10 MiB).

Crash safety and resume (``out_csv``): a sidecar ``<name>.meta.json`` stores a
fingerprint of the config, the grid and the columns. Each chunk's rows are
appended with one write, then flushed and fsynced, so a crash loses at most
the chunk in flight. A rerun with the same arguments resumes after the last
complete row (a truncated last line is discarded); a rerun whose config, grid
or columns differ is refused with the difference named.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io as _io
import json
import math
import os
import tomllib
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import pandas as pd

from drilljax import presets as _presets
from drilljax.config import SCHEMA, Config, ConfigError, key_spec, param_key
from drilljax.parameters import params_class
from drilljax.simulation import FAULTS, REGIMES, Summary

__all__ = [
    "COLUMNS_AFTER_KEYS",
    "DEFAULT_CHUNK_CELLS",
    "MapResumeError",
    "SUMMARY_KEYS",
    "map_columns",
    "map_grid",
    "mse_pa",
    "plot_map",
    "sidecar_path",
    "stability_map",
    "sweepable_keys",
    "table41_points",
    "validate_grid",
]

MAP_FORMAT = 1  # bump when the CSV layout changes: old files are then refused, not misread

# SPEC §6 summary.json keys (in Summary order, regime last), the run metadata the
# CLI also writes to summary.json, then the map's own columns.
SUMMARY_KEYS = tuple(f for f in Summary._fields if f != "regime_code") + ("regime",)
META_KEYS = ("variant", "duration_s", "window_start_s")
EXTRA_KEYS = ("mse_pa", "fault")
COLUMNS_AFTER_KEYS = SUMMARY_KEYS + META_KEYS + EXTRA_KEYS

# Cells per chunk by strategy. "map" (CPU): a chunk costs O(chunk) floats, so the
# size only trades progress/crash granularity against per-call overhead (~ms,
# against ~0.1-0.2 s per 30 s trajectory); 256 cells = 16 chunks for 64 x 64.
# "vmap" (GPU): a scan iteration costs microseconds whatever the batch, so the
# batch must be large (SPEC §2); 16384 cells hold ~0.3 GiB of running state.
DEFAULT_CHUNK_CELLS = {"map": 256, "vmap": 16384}


class MapResumeError(ValueError):
    """An existing map CSV does not belong to this map (config, grid or columns differ)."""


# --------------------------------------------------------------------------- keys and grid

def _param_fields(variant: int) -> dict:
    """``{config key: params field}`` of a variant (the sweepable keys)."""
    return {param_key(name, variant): name for name in params_class(variant)._fields}


def sweepable_keys(variant: int) -> tuple:
    """The config keys a map can sweep in ``variant``, in schema order."""
    fields = _param_fields(variant)
    return tuple(s.full for s in SCHEMA if s.full in fields)


def _check_key(config: Config, key: str, axis: str) -> str:
    """Validate a swept key; returns its params field name. Raises ConfigError naming the key."""
    allowed = sweepable_keys(config.variant)
    listing = f"sweepable keys of a variant-{config.variant} config: {', '.join(allowed)}"
    if not isinstance(key, str) or not key:
        raise ConfigError(f"map {axis}: the key must be a 'section.key' string, got {key!r}; {listing}")
    try:
        spec = key_spec(key)
    except KeyError:
        hit = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        hint = f"; did you mean {hit[0]}?" if hit else ""
        raise ConfigError(f"map {axis}: unknown key {key!r}{hint} ({listing})") from None
    if not spec.applies_to(config.variant):
        raise ConfigError(f"map {axis}: {key} applies to variant {spec.variants[0]} only; this config "
                          f"is variant {config.variant} ({listing})")
    fields = _param_fields(config.variant)
    if key not in fields:
        kind = {"int": "an integer", "str": "a string", "bool": "a boolean"}.get(spec.type, "a")
        raise ConfigError(
            f"map {axis}: {key} is {kind} static setting, not a physical parameter: changing it "
            f"changes the compiled program (array sizes, step counts or branches), so it cannot vary "
            f"across a map's cells; set it once with --set/Config.replace instead ({listing})")
    if (config.variant == 2 and key in ("rig.tool_stiffness_n_m", "rig.tool_damping_ns_m")
            and config.tool == "none"):
        raise ConfigError(f'map {axis}: {key} has no effect with rig.tool = "none" (top and bottom move '
                          f"as one mass); choose a tool, e.g. --set rig.tool=custom")
    return fields[key]


def _as_values(key: str, values, axis: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"map {axis} = {key}: the values must be numbers, got {values!r}") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(f"map {axis} = {key}: need a non-empty 1-D sequence of values, "
                          f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][0]
        raise ConfigError(f"map {axis} = {key}: every value must be finite, got {bad!r}")
    if np.unique(arr).size != arr.size:
        raise ConfigError(f"map {axis} = {key}: the values must be distinct")
    return arr


def _sweep_base(config: Config, keys: Sequence[str]) -> Config:
    """The config the cells start from.

    Sweeping a variant-2 tool constant with a Table 5.2 tool means a custom tool:
    Config refuses a constant that differs from the table under a named tool.
    """
    tool_keys = ("rig.tool_stiffness_n_m", "rig.tool_damping_ns_m")
    if config.variant == 2 and any(k in tool_keys for k in keys) and config.tool in _presets.TOOL_CONSTANTS:
        return config.replace({"rig.tool": "custom", **{k: config.get(k) for k in tool_keys}})
    return config


# Sane sizes, checked before anything: a 1e8-value axis spent minutes in the per-value checks.
MAX_AXIS_VALUES = 10_000
MAX_MAP_CELLS = 1_000_000


def validate_grid(config: Config, x, y) -> tuple:
    """Check a map's axes before any compute; returns ``(base, (xkey, xs, xfield), (ykey, ys, yfield))``.

    Every value of each axis goes through ``Config.replace`` (ranges, types), and
    the four corners too, which covers the cross-key rules: they are monotone in
    each key (e.g. the history-cells rule is checked at the largest Omega_o).
    Raises ConfigError with the axis and the key named.
    """
    try:
        (xkey, xvals), (ykey, yvals) = x, y
    except (TypeError, ValueError):
        raise ConfigError("map axes must be (key, values) pairs, e.g. x=('operation.wob_n', [3e4, 5e4])") \
            from None
    xfield = _check_key(config, xkey, "x")
    yfield = _check_key(config, ykey, "y")
    if xkey == ykey:
        raise ConfigError(f"map x and y are both {xkey}: sweep two different keys")
    xs = _as_values(xkey, xvals, "x")
    ys = _as_values(ykey, yvals, "y")
    for axis, values in (("x", xs), ("y", ys)):
        if values.size > MAX_AXIS_VALUES:
            raise ConfigError(f"map {axis} has {values.size:,} values, more than {MAX_AXIS_VALUES:,}: every value is "
                              "checked before the compute and every cell simulated; sweep a coarser grid")
    if xs.size * ys.size > MAX_MAP_CELLS:
        raise ConfigError(f"map of {xs.size:,} x {ys.size:,} = {xs.size * ys.size:,} cells, more than "
                          f"{MAX_MAP_CELLS:,} (days of compute at the thesis's sizes); sweep a coarser grid or "
                          "split it into maps")
    base = _sweep_base(config, (xkey, ykey))

    def check(overrides: dict, what: str):
        try:
            return base.replace(overrides)
        except ConfigError as err:
            raise ConfigError(f"map {what}: {err}") from None

    for v in xs:
        check({xkey: float(v)}, f"x = {xkey}")
    for v in ys:
        check({ykey: float(v)}, f"y = {ykey}")
    for xv in (xs.min(), xs.max()):
        for yv in (ys.min(), ys.max()):
            check({xkey: float(xv), ykey: float(yv)}, f"corner {xkey} = {xv:g}, {ykey} = {yv:g}")
    return base, (xkey, xs, xfield), (ykey, ys, yfield)


def map_columns(xkey: str, ykey: str) -> list:
    """map.csv columns: the swept keys in full, every summary.json key, mse_pa, fault."""
    return [xkey, ykey, *COLUMNS_AFTER_KEYS]


# --------------------------------------------------------------------------- metrics

def mse_pa(wob_n, tob_nm, omega_rad_s, rop_m_s, radius_m):
    """Teale's mechanical specific energy [Pa]: WOB/A + Omega_o TOB/(A ROP), A = pi a^2.

    WOB [N] and TOB [N m] are the window means at the bit, Omega_o [rad/s] the
    imposed speed, ROP [m/s]. Where ROP <= 0 (no net penetration, or the bit
    backing out) the energy per volume of rock removed is undefined, and NaN is
    returned (an empty cell in map.csv), as for any non-finite input.
    """
    wob, tob, omega, rop, a = np.broadcast_arrays(*(np.asarray(v, np.float64) for v in
                                                    (wob_n, tob_nm, omega_rad_s, rop_m_s, radius_m)))
    area = np.pi * a**2
    with np.errstate(divide="ignore", invalid="ignore"):
        out = wob / area + omega * tob / (area * rop)
    return np.where((rop > 0) & np.isfinite(out), out, np.nan)


def _cell_rows(summary, fault, xs_chunk, ys_chunk, radius, omega, meta) -> list:
    """CSV rows (lists of strings) of one chunk; faulted cells keep only the fault."""
    s = {k: np.asarray(v) for k, v in summary._asdict().items()}
    steps = np.asarray(fault.step)
    codes = np.asarray(fault.code)
    mse = mse_pa(s["wob_n"], s["tob_nm"], omega, s["rop_m_s"], radius)
    rows = []
    float_keys = SUMMARY_KEYS[:-1]
    for i in range(steps.shape[0]):
        faulted = steps[i] >= 0
        row = [_fmt(xs_chunk[i]), _fmt(ys_chunk[i])]
        # A faulted run's metrics describe a run that went wrong: leave them empty.
        row += ["" if faulted else _fmt(s[k][i]) for k in float_keys]
        row.append("" if faulted else REGIMES[int(s["regime_code"][i])])
        row += [str(meta["variant"]), _fmt(meta["duration_s"]), _fmt(meta["window_start_s"])]
        row.append("" if faulted else _fmt(mse[i]))
        row.append(FAULTS[int(codes[i])] if faulted else "")
        rows.append(row)
    return rows


def _fmt(value) -> str:
    """A float as the shortest text that reads back to the same float; NaN as empty."""
    v = float(value)
    if math.isnan(v):
        return ""
    return repr(v)


def _rows_text(rows) -> str:
    buf = _io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def _frame_from_text(text: str, columns: list) -> pd.DataFrame:
    """Parse map.csv text into the frame ``stability_map`` returns (same for file or memory)."""
    # Exact round trip of the repr-written floats: pandas >= 3 parses exactly by default
    # (and deprecates the option); older pandas needs float_precision="round_trip".
    exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    frame = pd.read_csv(_io.StringIO(text), **exact,
                        dtype={"regime": str, "fault": str}, keep_default_na=False,
                        na_values={c: [""] for c in columns if c not in ("regime", "fault")})
    for col in ("regime", "fault"):
        frame[col] = frame[col].fillna("").astype(str)
    frame["variant"] = frame["variant"].astype(int)
    return frame


# --------------------------------------------------------------------------- resume

def sidecar_path(out_csv) -> Path:
    """The fingerprint sidecar of a map CSV: ``map.csv`` -> ``map.meta.json``."""
    out_csv = Path(out_csv)
    return out_csv.with_name(out_csv.stem + ".meta.json")


def _fingerprint_record(base: Config, xkey, xs, ykey, ys, columns) -> dict:
    record = {
        "format": MAP_FORMAT,
        "x": {"key": xkey, "values": [float(v) for v in xs]},
        "y": {"key": ykey, "values": [float(v) for v in ys]},
        "columns": list(columns),
        "config_toml": base.to_toml(),
    }
    blob = json.dumps(record, sort_keys=True).encode()
    return {"fingerprint": hashlib.sha256(blob).hexdigest(), **record}


def _flat_toml(text: str) -> dict:
    out = {}
    for name, value in tomllib.loads(text).items():
        if isinstance(value, dict):
            out.update({f"{name}.{k}": v for k, v in value.items()})
        else:
            out[name] = value
    return out


def _describe_mismatch(old: dict, new: dict) -> str:
    why = []
    if old.get("format") != new["format"]:
        why.append(f"file format {old.get('format')} != {new['format']}")
    for axis in ("x", "y"):
        o, n = old.get(axis, {}), new[axis]
        if o.get("key") != n["key"]:
            why.append(f"{axis} key {o.get('key')} != {n['key']}")
        elif o.get("values") != n["values"]:
            ov = o.get("values") or [float("nan")]
            why.append(f"{axis} = {n['key']} values differ (file: {len(ov)} values {min(ov):g}..{max(ov):g}; "
                       f"now: {len(n['values'])} values {min(n['values']):g}..{max(n['values']):g})")
    if old.get("columns") != new["columns"]:
        why.append("columns differ")
    if old.get("config_toml") != new["config_toml"]:
        try:
            a, b = _flat_toml(old.get("config_toml", "")), _flat_toml(new["config_toml"])
            keys = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            why.append("config differs in " + ", ".join(f"{k} ({a.get(k)!r} -> {b.get(k)!r})" for k in keys))
        except tomllib.TOMLDecodeError:
            why.append("config differs")
    return "; ".join(why) or "fingerprint differs"


def _prepare_output(out_csv: Path, record: dict, columns: list, xs, ys) -> int:
    """Create or check map.csv and its sidecar; returns the number of cells already done.

    Refuses (MapResumeError) a CSV without sidecar, a sidecar of another map, a
    header that differs, or rows whose swept values are not the grid's, in order.
    Drops a truncated last line (a crash mid-write) from the file.
    """
    meta = sidecar_path(out_csv)
    header = _rows_text([columns])
    if out_csv.exists():
        if not meta.exists():
            raise MapResumeError(f"{out_csv} exists but has no {meta.name}: it was not written by "
                                 f"stability_map, or its sidecar was lost; move it away or choose another "
                                 f"output")
        try:
            old = json.loads(meta.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise MapResumeError(f"{meta}: cannot read the map fingerprint ({err})") from None
        if old.get("fingerprint") != record["fingerprint"]:
            raise MapResumeError(f"{out_csv} belongs to another map and is not resumed: "
                                 f"{_describe_mismatch(old, record)}. Move it away or choose another output")
        data = out_csv.read_bytes()
        complete = data[: data.rfind(b"\n") + 1]
        text = complete.decode("utf-8")
        if not text.startswith(header):
            raise MapResumeError(f"{out_csv}: the header differs from the map's columns; move it away")
        rows = list(csv.reader(_io.StringIO(text[len(header):])))
        nx = len(xs)
        for i, row in enumerate(rows):
            line = i + 2
            if len(row) != len(columns):
                raise MapResumeError(f"{out_csv}, line {line}: {len(row)} fields, expected {len(columns)}")
            if i >= len(xs) * len(ys):
                raise MapResumeError(f"{out_csv}, line {line}: more rows than the grid's "
                                     f"{len(xs) * len(ys)} cells")
            if float(row[0]) != xs[i % nx] or float(row[1]) != ys[i // nx]:
                raise MapResumeError(f"{out_csv}, line {line}: ({columns[0]}, {columns[1]}) = ({row[0]}, "
                                     f"{row[1]}) is not grid cell {i} ({xs[i % nx]!r}, {ys[i // nx]!r})")
        if len(complete) != len(data):
            # The last line was cut short by a crash: drop it before appending.
            with open(out_csv, "r+b") as fh:
                fh.truncate(len(complete))
                fh.flush()
                os.fsync(fh.fileno())
        return len(rows)
    from drilljax import outputs as dj_io

    dj_io.write_json(meta, record)
    dj_io.write_text(out_csv, header)
    return 0


def _append(out_csv: Path, text: str) -> None:
    """Append complete rows with one write, then flush and fsync (a crash loses at most these)."""
    with open(out_csv, "a", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


# --------------------------------------------------------------------------- the map

def map_grid(frame: pd.DataFrame, metric: str):
    """A map as a grid: (x values, y values, Z) with Z[j, i] the ``metric`` at (x[i], y[j]).

    ``frame`` is what :func:`stability_map` returns or map.csv as read back; its first two
    columns are the swept keys. ``metric`` is any numeric column (``stick_slip_severity``,
    ``rop_m_s``, ``axial_severity``...). Cells not simulated (an interrupted map) are NaN.
    """
    xkey, ykey = frame.columns[0], frame.columns[1]
    if metric not in frame.columns:
        raise KeyError(f"{metric!r} is not a column of the map (columns: {', '.join(frame.columns[2:])})")
    table = frame.pivot_table(index=ykey, columns=xkey, values=metric, aggfunc="first", dropna=False)
    return (table.columns.to_numpy(dtype=float), table.index.to_numpy(dtype=float),
            table.to_numpy(dtype=float))


def stability_map(config: Config, x, y, *, chunk_cells: Optional[int] = None, out_csv=None,
                  progress: bool = True, devices: Optional[int] = None, strategy: Optional[str] = None,
                  on_chunk: Optional[Callable[[int, int], None]] = None) -> pd.DataFrame:
    """Simulate every cell of a two-parameter grid and label its regime (SPEC §6).

    Args:
      config: validated base ``Config``; every cell is it with the two swept keys
        replaced. Its numerics (duration, dt, history cells, window) apply to all.
      x, y: ``(key, values)``: a config key that is a physical parameter
        (``operation.wob_n`` [N], ``operation.omega_rad_s`` [rad/s],
        ``rock.epsilon_pa`` [Pa], ``bit.wearflat_length_m`` [m], ...; see
        ``sweepable_keys``) and its distinct, finite values in the key's SI unit.
      chunk_cells: cells per call of ``simulate_batch`` (default by strategy,
        ``DEFAULT_CHUNK_CELLS``); rounded so that chunks are equal and a multiple
        of the device count. Results do not depend on it.
      out_csv: path of map.csv. Rows are appended chunk by chunk (a crash loses
        at most one chunk) and a rerun with the same config and grid resumes;
        ``<stem>.meta.json`` holds the fingerprint. None: nothing is written.
      progress: a tqdm bar counting cells.
      devices: how many of ``jax.devices()`` to shard over (default: all).
      strategy: ``"map"`` (sequential per device, the CPU default) or ``"vmap"``
        (the GPU default); see ``drilljax.batch``.
      on_chunk: called as ``on_chunk(cells_done, cells_total)`` after each chunk
        is written (progress hooks; tests use it to simulate a crash).

    Multi-host: after ``jax.distributed.initialize()`` every process makes the
    same call; the chunks are sharded over all global devices and process 0
    writes ``out_csv`` (docs/maps.md). Processes other than 0 return only the
    cells computed in this call.

    Returns:
      DataFrame, one row per cell (y outer, x inner): ``map_columns(xkey, ykey)``.
      Summary metrics in SI units as in summary.json, ``first_stick_time_s`` NaN
      where the bit never sticks, ``mse_pa`` [Pa] NaN where ROP <= 0, ``fault``
      empty or the fault kind (``drilljax.simulation.FAULTS``); a faulted cell
      has empty metrics and regime, and does not stop the map.

    Raises:
      ConfigError: a key that is unknown, of the other variant or not a
        parameter, or a value out of range (checked before any compute).
      MapResumeError: ``out_csv`` exists but belongs to another map.
    """
    import jax
    from tqdm.auto import tqdm

    from drilljax.batch import default_strategy, simulate_batch

    base, (xkey, xs, xfield), (ykey, ys, yfield) = validate_grid(config, x, y)
    strategy = strategy or default_strategy()
    columns = map_columns(xkey, ykey)
    nx, ny = len(xs), len(ys)
    n_cells = nx * ny
    n_dev = min(devices or len(jax.devices()), len(jax.devices()))

    requested = int(chunk_cells) if chunk_cells is not None else DEFAULT_CHUNK_CELLS.get(strategy, 256)
    if requested < 1:
        raise ValueError(f"chunk_cells must be >= 1, got {chunk_cells}")
    # Equal chunks, each a multiple of the device count: one compiled shape for the
    # whole map (a smaller last chunk would recompile) and no idle device.
    n_chunks = -(-n_cells // requested)
    chunk = -(-n_cells // n_chunks)
    chunk = -(-chunk // n_dev) * n_dev
    # At least two cells per device: XLA simplifies a lax.map of length 1, and the
    # differently fused program rounds differently (~1e-15 relative); in stick-slip
    # the dynamics are chaotic and amplify that to O(1) within tens of seconds.
    # With >= 2 per device every cell gets the same bits whatever the chunk, the
    # device count or a resume ("map" strategy; "vmap" rounding depends on the
    # vector width, i.e. on the per-device batch).
    chunk = max(chunk, 2 * n_dev)

    # Multi-host (jax.distributed.initialize): every process runs this same call
    # (SPMD); chunks are sharded over all global devices, the results gathered to
    # every process, and process 0 alone writes the CSV and tells the others where
    # to resume.
    multi = jax.process_count() > 1
    writer = jax.process_index() == 0
    done = 0
    out_path = None
    if out_csv is not None:
        out_path = Path(out_csv)
        record = _fingerprint_record(base, xkey, xs, ykey, ys, columns)
        record["note"] = ("drilljax stability map; rows are cells y-outer x-inner; the fingerprint covers "
                          "format, axes, columns and config_toml")
        refusal = None
        if writer:
            try:
                done = _prepare_output(out_path, record, columns, xs, ys)
            except MapResumeError as err:
                refusal, done = err, -1
        if multi:
            from jax.experimental import multihost_utils

            done = int(multihost_utils.broadcast_one_to_all(np.int64(done)))
        if refusal is not None:
            raise refusal
        if done < 0:
            raise MapResumeError(f"process 0 refused to resume {out_path} (see its error)")

    settings = base.settings
    params0 = base.params
    cell_x = np.tile(xs, ny)
    cell_y = np.repeat(ys, nx)
    meta = {"variant": base.variant, "duration_s": base.duration_s, "window_start_s": base.window_start_s}
    fields = {name: np.full(n_cells, float(v)) for name, v in params0._asdict().items()}
    fields[xfield] = cell_x
    fields[yfield] = cell_y
    cls = type(params0)

    # Deal a chunk's cells to the devices round-robin (device d gets cells d, d + n_dev,
    # ...): neighbouring cells share a regime and stick-slip steps cost up to ~1.4x
    # steady ones, so contiguous blocks would leave one device idle at the end.
    deal = np.arange(chunk).reshape(chunk // n_dev, n_dev).T.ravel()
    undeal = np.argsort(deal)

    texts = []
    with tqdm(total=n_cells, initial=done, unit="cell", desc="map", disable=not (progress and writer)) as bar:
        start = done
        while start < n_cells:
            stop = min(start + chunk, n_cells)
            idx = np.arange(start, start + chunk).clip(max=n_cells - 1)  # pad with the last cell
            params = cls(**{name: arr[idx[deal]] for name, arr in fields.items()})
            summary, fault = simulate_batch(params, settings, summary_only=True, check=False,
                                            devices=n_dev, strategy=strategy)
            summary, fault = _fetch((summary, fault))
            keep = undeal[: stop - start]
            summary, fault = jax.tree_util.tree_map(lambda a, k=keep: np.asarray(a)[k], (summary, fault))
            rows = _cell_rows(summary, fault, cell_x[start:stop], cell_y[start:stop],
                              fields["radius_m"][start:stop], fields["omega_rad_s"][start:stop], meta)
            text = _rows_text(rows)
            if out_path is not None and writer:
                _append(out_path, text)
            else:
                texts.append(text)
            if stop < n_cells:
                bar.update(stop - start)
            else:  # the bar's close draws the final line; an update would draw it too (twice in a log)
                bar.n = n_cells
            start = stop
            if on_chunk is not None:
                on_chunk(start, n_cells)

    if out_path is not None and writer:
        text = out_path.read_text(encoding="utf-8")
    else:  # on processes other than 0: the cells computed in this call
        text = _rows_text([columns]) + "".join(texts)
    return _frame_from_text(text, columns)


def _fetch(tree):
    """Device results to NumPy; gathered from every process when they span several hosts."""
    import jax

    if all(getattr(leaf, "is_fully_addressable", True) for leaf in jax.tree_util.tree_leaves(tree)):
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


# --------------------------------------------------------------------------- plotting

# Regime colours: fixed, so maps compare at a glance; grey for a faulted cell.
REGIME_COLOURS = {
    "steady": "#4daf4a",
    "torsional-oscillation": "#ffd92f",
    "stick-slip": "#e41a1c",
    "bit-bounce": "#377eb8",
    "stick-slip+bit-bounce": "#984ea3",
    "axial-stick-slip": "#ff7f00",
    "axial-oscillation": "#a6d854",
    "fault": "#999999",
}

_LABELS = {
    "operation.wob_n": "WOB_o", "operation.omega_rad_s": "Ω_o",
    "operation.applied_weight_n": "applied weight",
    "operation.bhp_psi": "bottom-hole pressure", "operation.flow_gpm": "flow rate",
    "rock.epsilon_pa": "ε", "rock.sigma_pa": "σ", "rock.zeta": "ζ", "rock.gamma_mu": "γμ",
    "bit.radius_m": "bit radius a", "bit.wearflat_length_m": "wearflat length l",
    "string.mass_kg": "string mass M", "string.inertia_kgm2": "string inertia J",
    "string.torsional_stiffness_nm_rad": "torsional stiffness k_t",
    "rig.tool_stiffness_n_m": "tool stiffness k_s", "rig.tool_damping_ns_m": "tool damping R_d",
    "numerics.perturbation": "perturbation",
}

# Key suffix -> (unit shown, factor from SI). Longest suffix first: "_n_m" before "_m".
_UNITS = (
    ("_nms_rad", "N·m·s/rad", 1.0), ("_nm_rad", "N·m/rad", 1.0), ("_ns_m", "N·s/m", 1.0),
    ("_n_m", "kN/m", 1e-3), ("_rad_s", "rad/s", 1.0), ("_kgm2", "kg·m²", 1.0), ("_kg", "kg", 1.0),
    ("_pa", "MPa", 1e-6), ("_psi", "psi", 1.0), ("_gpm", "gpm", 1.0), ("_n", "kN", 1e-3),
    ("_m", "mm", 1e3),
)


def axis_unit(key: str) -> tuple:
    """``(label with unit, factor from SI)`` of an axis from its key suffix (``_n``: kN, ``_pa``: MPa)."""
    name = key.rpartition(".")[2]
    label = _LABELS.get(key, key)
    for suffix, unit, factor in _UNITS:
        if name.endswith(suffix):
            return f"{label} [{unit}]", factor
    return f"{label} [-]", 1.0


def table41_points() -> dict:
    """Table 4.1's operating points ``{"sim k": (WOB_o [N], Omega_o [rad/s])}``, sims 1-6."""
    out = {}
    for k in range(1, 7):
        op = _presets.PRESETS[f"table4.1-sim{k}"]["operation"]
        out[f"sim {k}"] = (op["wob_n"], op["omega_rad_s"])
    return out


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres (midpoints; half a step beyond the ends)."""
    if values.size == 1:
        half = 0.05 * abs(values[0]) or 0.5
        return np.array([values[0] - half, values[0] + half])
    mid = 0.5 * (values[1:] + values[:-1])
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


METRIC_LABELS = {
    "stick_slip_severity": "stick-slip severity (Ω_max − Ω_min)/(2 Ω_o) [-]",
    "axial_severity": "axial severity (V_max − V_min)/(2 V0) [-]",
    "axial_stick_fraction": "axial stick fraction (V ≤ 0.05 V0, d > 0) [-]",
    "stick_fraction": "stick fraction (Ω ≤ 0.05 Ω_o) [-]",
    "bit_bounce_fraction": "bit-bounce fraction (d ≤ 0) [-]",
}


def map_metrics() -> tuple:
    """The map.csv columns a map can show as its heatmap (``drilljax map --metric``)."""
    return tuple(k for k in SUMMARY_KEYS if k != "regime") + ("mse_pa",)


_SI_SUFFIXES = (("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_nm", "N·m"), ("_pa", "Pa"), ("_n", "N"),
                ("_m", "m"), ("_s", "s"))


def _metric_label(metric: str) -> str:
    """The heatmap's colour-bar label, in the column's own SI unit (the values are not rescaled)."""
    if metric in METRIC_LABELS:
        return METRIC_LABELS[metric]
    unit = next((u for suffix, u in _SI_SUFFIXES if metric.endswith(suffix)), "-")
    return f"{metric} [{unit}]"


def plot_map(frame: pd.DataFrame, x_key: str, y_key: str, *, title: str = "", mark_table41: bool = True,
             metric: str = "stick_slip_severity"):
    """Regime map (categorical colours, legend) beside a heatmap of ``metric`` (default the
    stick-slip severity, with contours; any ``map_metrics()`` column).

    Axes are labelled with units from the key suffix (WOB in kN, stresses in MPa,
    lengths in mm). When the map is WOB_o x Omega_o of variant 1 (either way
    round), Table 4.1's operating points (sims 1-6) that fall inside are marked.
    Cells not (yet) in ``frame`` are left blank. Returns the Figure.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    from drilljax import plotting  # noqa: F401  (selects the headless backend)

    xs = np.unique(frame[x_key].to_numpy(float))
    ys = np.unique(frame[y_key].to_numpy(float))
    xi = np.searchsorted(xs, frame[x_key].to_numpy(float))
    yi = np.searchsorted(ys, frame[y_key].to_numpy(float))
    names = list(REGIME_COLOURS)
    regime = frame["regime"].fillna("").astype(str).to_numpy()
    # An all-empty fault column reads back as float NaN: map it to "" without fillna's dtype clash.
    faults = (np.where(frame["fault"].isna(), "", frame["fault"].astype(str)) if "fault" in frame
              else np.full(len(frame), ""))
    codes = np.array([names.index("fault") if f else names.index(r) if r in names else -1
                      for r, f in zip(regime, faults, strict=True)])
    grid = np.full((ys.size, xs.size), np.nan)
    grid[yi, xi] = np.where(codes >= 0, codes, np.nan)
    if metric not in map_metrics():
        raise ValueError(f"metric {metric!r}: expected one of {', '.join(map_metrics())}")
    severity = np.full((ys.size, xs.size), np.nan)
    severity[yi, xi] = frame[metric].to_numpy(float)

    xlabel, xf = axis_unit(x_key)
    ylabel, yf = axis_unit(y_key)
    xe, ye = _edges(xs) * xf, _edges(ys) * yf

    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(13, 5.2), constrained_layout=True)
    cmap = ListedColormap([REGIME_COLOURS[n] for n in names])
    norm = BoundaryNorm(np.arange(len(names) + 1) - 0.5, cmap.N)
    ax_r.pcolormesh(xe, ye, np.ma.masked_invalid(grid), cmap=cmap, norm=norm)
    present = {names[int(c)] for c in codes if c >= 0}
    shown = [n for n in names if n != "fault" or "fault" in present]
    ax_r.legend(handles=[Patch(facecolor=REGIME_COLOURS[n], edgecolor="k", lw=0.5,
                               label=n + ("" if n in present else " (none)")) for n in shown],
                loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="regime (SPEC §6)",
                title_fontsize=8, frameon=False)
    ax_r.set_title("regime")

    sev = np.ma.masked_invalid(severity)
    if metric in ("stick_slip_severity", "axial_severity"):
        # Cap the colour scale at 2 (Omega or V swinging over twice its mean): runaway cells
        # reach 10-20 and would wash out the boundary region, which is what users read.
        top = float(np.nanmax(severity)) if np.isfinite(severity).any() else 1.0
        vmax, vmin = max(min(top, 2.0), 0.1), 0.0
    else:
        finite = severity[np.isfinite(severity)]
        top = vmax = float(finite.max()) if finite.size else 1.0
        vmin = float(finite.min()) if finite.size else 0.0
    mesh = ax_s.pcolormesh(xe, ye, sev, cmap="magma", shading="flat", vmin=vmin, vmax=vmax)
    fig.colorbar(mesh, ax=ax_s, extend="max" if top > vmax else "neither", label=_metric_label(metric))
    if metric in ("stick_slip_severity", "axial_severity") and xs.size >= 2 and ys.size >= 2 \
            and np.isfinite(severity).sum() >= 4:
        lo, hi = np.nanmin(severity), np.nanmax(severity)
        levels = [v for v in (0.05, 0.25, 0.5, 1.0, 1.5, 2.0) if lo < v < hi]
        if levels:
            cs = ax_s.contour(xs * xf, ys * yf, severity, levels=levels, colors="w", linewidths=0.8)
            ax_s.clabel(cs, fmt="%g", fontsize=7)
    if metric == "stick_slip_severity":
        ax_s.set_title("stick-slip severity (contour 0.05: torsional-oscillation threshold)", fontsize=9)
    elif metric == "axial_severity":
        ax_s.set_title("axial severity (contour 0.05: axial-oscillation threshold)", fontsize=9)
    else:
        ax_s.set_title(metric, fontsize=9)

    wob_omega = {x_key, y_key} == {"operation.wob_n", "operation.omega_rad_s"}
    variant_1 = "variant" not in frame or (frame["variant"] == 1).all()
    if mark_table41 and wob_omega and variant_1:
        points = {}
        for label, (wob, omega) in table41_points().items():
            px, py = (wob, omega) if x_key == "operation.wob_n" else (omega, wob)
            px, py = px * xf, py * yf
            if min(xe) <= px <= max(xe) and min(ye) <= py <= max(ye):
                points[label] = (px, py)
        span_x, span_y = max(xe) - min(xe), max(ye) - min(ye)
        for label, (px, py) in points.items():
            # Label to the right, unless another point sits just right of this one (sims 2 and 3
            # share WOB_o 2 rad/s apart) or the axes end there: then to the left.
            crowded = max(xe) - px < 0.1 * span_x or any(
                0 < qx - px < 0.1 * span_x and abs(qy - py) < 0.04 * span_y
                for other, (qx, qy) in points.items() if other != label)
            offset, align = ((-4, 4), "right") if crowded else ((4, 4), "left")
            for ax in (ax_r, ax_s):
                ax.plot(px, py, "o", ms=6, mfc="w", mec="k", mew=1.0)
                ax.annotate(label, (px, py), xytext=offset, textcoords="offset points", fontsize=7, ha=align,
                            color="k", bbox=dict(boxstyle="round,pad=0.1", fc="w", ec="none", alpha=0.7))
    for ax in (ax_r, ax_s):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
    if title:
        fig.suptitle(title)
    return fig
