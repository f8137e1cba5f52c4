"""The verification summaries: what a refactor must leave bit-identical (issue 12).

Runs the CLI as a user would, on the presets and the shipped example data, and records every
number of the machine-readable outputs (``summary.json``, ``regression.json``, ``map.csv``,
the cuttings tables, a short ``fit.json`` and a drop-only ``fit.json``) as exact float hex, so
that two builds can be compared to the last bit::

    python experiments/verification_summaries.py --out /tmp/before.json
    ...change the code...
    python experiments/verification_summaries.py --out /tmp/after.json --compare /tmp/before.json

Wall times, paths and dates are left out: they differ between any two runs.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "data" / "examples"
VOLATILE = ("time", "wall", "elapsed", "date", "path", "created", "version", "seconds")


def _exact(value):
    """A JSON value with every float as its exact hex (NaN and inf spelled out), and the checkout's own
    path as ``<repo>`` (so that two checkouts compare)."""
    if isinstance(value, str):
        return value.replace(str(REPO), "<repo>")
    if isinstance(value, float):
        return value.hex() if math.isfinite(value) else repr(value)
    if isinstance(value, dict):
        return {k: _exact(v) for k, v in value.items() if not any(w in k.lower() for w in VOLATILE)}
    if isinstance(value, list):
        return [_exact(v) for v in value]
    return value


def _csv(path: Path) -> dict:
    frame = pd.read_csv(path)
    return {col: _exact([float(v) if isinstance(v, (int, float)) else v for v in frame[col].tolist()])
            for col in frame.columns if not any(w in col.lower() for w in VOLATILE)}


def _drilljax(*args) -> None:
    cmd = [sys.executable, "-m", "drilljax", *map(str, args), "--quiet"]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {done.returncode}:\n{done.stderr[-2000:]}")


def collect(tmp: Path, *, fit: bool) -> dict:
    out = {}
    for preset, seconds in (("table4.1-sim2", 2.0), ("table4.1-sim3", 2.0), ("table4.2-sim8", 2.0),
                            ("lab-rigid", 0.5), ("lab-single-strong", 0.5), ("lab-double-strong", 0.5)):
        folder = tmp / f"sim-{preset}"
        (tmp / f"{preset}.toml").write_text(f'preset = "{preset}"\n')
        _drilljax("simulate", tmp / f"{preset}.toml", "--set", f"numerics.duration_s={seconds}",
                  "--out", folder)
        out[f"simulate {preset}"] = _exact(json.loads((folder / "summary.json").read_text()))
    folder = tmp / "switch"
    _drilljax("simulate", tmp / "lab-single-strong.toml", "--set", "numerics.duration_s=0.5",
              "--set", "numerics.method=imex-switch", "--out", folder)
    out["simulate lab-single-strong imex-switch"] = _exact(json.loads((folder / "summary.json").read_text()))
    folder = tmp / "map"
    _drilljax("map", tmp / "table4.1-sim2.toml", "--x", "operation.omega_rad_s=5:25:3",
              "--y", "operation.wob_n=30000:90000:3", "--set", "numerics.duration_s=2", "--out", folder)
    out["map"] = _csv(folder / "map.csv")
    folder = tmp / "regress"
    _drilljax("regress", EXAMPLES / "drilloff.csv", "--config", EXAMPLES / "rig.toml", "--out", folder)
    out["regress"] = _exact(json.loads((folder / "regression.json").read_text()))
    folder = tmp / "cuttings"
    _drilljax("cuttings", EXAMPLES / "cuttings" / "sieves.csv", "--samples",
              EXAMPLES / "cuttings" / "samples.csv", "--out", folder)
    out["cuttings"] = {p.name: _csv(p) for p in sorted(folder.glob("*.csv"))}
    folder = tmp / "fit-drops"
    _drilljax("fit", "--drop", EXAMPLES / "drops.csv", "--config", EXAMPLES / "rig.toml", "--out", folder)
    out["fit drops"] = _exact(json.loads((folder / "fit.json").read_text()))
    if fit:
        folder = tmp / "fit"
        _drilljax("fit", "--drilloff", EXAMPLES / "drilloff.csv", "--drop", EXAMPLES / "drops.csv",
                  "--config", EXAMPLES / "rig.toml", "--free", "epsilon_pa,zeta", "--out", folder)
        out["fit"] = _exact(json.loads((folder / "fit.json").read_text()))
    return out


def _differences(a, b, where="") -> list:
    if isinstance(a, dict) and isinstance(b, dict):
        rows = [f"{where}/{k}: only in one" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            rows += _differences(a[k], b[k], f"{where}/{k}")
        return rows
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [r for i, (x, y) in enumerate(zip(a, b)) for r in _differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="JSON file of the exact summaries")
    parser.add_argument("--compare", help="an earlier --out file: list every difference")
    parser.add_argument("--no-fit", action="store_true", help="skip the drill-off fit (minutes)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        record = collect(Path(tmp), fit=not args.no_fit)
    Path(args.out).write_text(json.dumps(record, indent=1, sort_keys=True))
    if args.compare:
        before = json.loads(Path(args.compare).read_text())
        if args.no_fit:
            before.pop("fit", None)
        rows = _differences(before, record)
        print("\n".join(rows[:200]) if rows else "bit-identical: every recorded number")
        return 1 if rows else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
