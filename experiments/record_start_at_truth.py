"""Each test at the true parameters, from its record's measured state and from drilljax's steady start (issue 30).

For every draw of ``experiments/lab_datasets.py``'s study (or holdout) set: the fit's model at the
truth, every test simulated (a) from its record's measured state (``FitOptions.start = "record"``)
and (b) from drilljax's steady start settled for 6 s (``"steady"``), and each feature's relative
difference from the record's. Where the two starts differ by more than 2 % in the ROP or an axial
feature, another settled motion coexists at that test's operating point (``settled_motion``
"coexisting"); where both miss the record, its motion is chaotic or not yet settled.

    python experiments/record_start_at_truth.py [--set study] [--out results]

Writes ``OUT/record_start_at_truth_<set>.csv`` (one row per test and start) and prints the summary.
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import json
import sys
import warnings
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

import drilljax  # noqa: F401
import drilljax.outputs as dio
from drilljax.config import load_config
from experiments.lab_datasets import TOOLS, dataset_folder
from identification.data import load_drilloff_series
from identification.fitting import FEATURES, FIT_PARAMETERS, FitOptions, FitProblem

COEXISTING = 0.02


def at_truth(folder: Path) -> list:
    truth = json.loads((folder / "truth.json").read_text())["parameters"]
    cfg = load_config(folder / "rig.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset = load_drilloff_series(folder / "drilloff.csv")
    free = FIT_PARAMETERS
    values = {}
    for start in ("record", "steady"):
        problem = FitProblem(cfg, dataset, None, free, FitOptions(start=start), {n: truth[n] for n in free})
        values[start], _, _, _ = problem.drilloff(np.zeros(len(free)), jacobian=False)
    measured, mask = problem.measured, problem.mask
    compared = mask.copy()
    compared[:, :2] = False  # WOB and TOB follow the weights on every cycle
    between = np.where(compared, np.abs(values["steady"] / values["record"] - 1), 0.0).max(axis=1)
    rows = []
    for i, test in enumerate(dataset):
        for start in ("record", "steady"):
            rel = np.where(mask[i], values[start][i] / measured[i] - 1, np.nan)
            rows.append({"test_id": test.test_id, "applied_weight_n": test.applied_weight_n,
                         "omega_rad_s": test.imposed_omega_rad_s, "bhp_psi": test.bhp_psi, "start": start,
                         **{f"{f}_relative": float(r) for f, r in zip(FEATURES, rel, strict=True)},
                         "starts_apart": float(between[i]),
                         "settled_motion": "coexisting" if between[i] > COEXISTING else "unique"})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", default="study", choices=("study", "holdout"))
    ap.add_argument("--tools", default=",".join(TOOLS))
    ap.add_argument("--draws", default="1,2,3,4,5")
    ap.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    root = Path("results") / "lab_datasets" / args.set
    rows = []
    for tool in args.tools.split(","):
        for draw in (int(d) for d in args.draws.split(",")):
            folder = dataset_folder(root, tool, draw)
            if not (folder / "truth.json").exists():
                continue
            rows += [{"tool": tool, "draw": draw, **r} for r in at_truth(folder)]
            print(f"{tool} draw {draw}: done", flush=True)
    frame = pd.DataFrame(rows)
    dio.write_csv(Path(args.out) / f"record_start_at_truth_{args.set}.csv", frame)
    record = frame[frame.start == "record"]
    steady = frame[frame.start == "steady"]
    close = 6e-4  # within 0.06 % of the record's ROP
    print(f"{len(record)} tests: ROP within {close:.2%} of the record's from the record start "
          f"{int((record.rop_m_s_relative.abs() <= close).sum())}, from the steady start "
          f"{int((steady.rop_m_s_relative.abs() <= close).sum())}; coexisting (starts > {COEXISTING:.0%} apart) "
          f"{int((record.settled_motion == 'coexisting').sum())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
