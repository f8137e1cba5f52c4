"""map.csv and its sidecar: the rows as text, the fingerprint, the resume check, the append.

Floats are written as the shortest text that reads back to the same float, so a
map read back from its file is the map that was computed. The sidecar
``<name>.meta.json`` holds a fingerprint of the config, the grid and the
columns; a rerun resumes only a file whose fingerprint matches.
"""

from __future__ import annotations

import csv
import hashlib
import io as _io
import json
import math
import os
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd

from drilljax._faults import FAULTS
from drilljax._simulation import REGIMES
from drilljax.config import Config
from drilljax.maps._grid import SUMMARY_KEYS, mse_pa

MAP_FORMAT = 1  # bump when the CSV layout changes: old files are then refused, not misread


class MapResumeError(ValueError):
    """An existing map CSV does not belong to this map (config, grid or columns differ)."""


# --------------------------------------------------------------------------- rows as text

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
                        dtype={"regime": str, "fault": str, "settled_motion": str}, keep_default_na=False,
                        na_values={c: [""] for c in columns if c not in ("regime", "fault", "settled_motion")})
    for col in ("regime", "fault", "settled_motion"):
        if col in frame:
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
