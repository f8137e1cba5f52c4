"""The default ``drilljax fit`` on the datasets of ``experiments/lab_datasets.py``: the study or the holdout (issue 30).

Each draw is fitted exactly as a lab user would (``identification.run_fit``: the regression's start, the
default free parameters, the nominal ``rig.toml``, no numerics given) by
``experiments.identification_study.identify``, which also runs the closed-form regression and writes
the per-parameter rows (truth, fit, standard error, error/SE, covered, converged, time, simulations).

    python experiments/lab_datasets.py --set holdout            # the data (seconds per draw)
    python experiments/operating_space_study.py --set holdout [--tools T] [--draws 1,2] [--out results]
    python experiments/operating_space_study.py --set holdout --merge DIR1 DIR2    # runs side by side

Writes ``OUT/operating_space_<set>.csv`` and ``.md`` (the study's summary table) and
``OUT/operating_space_<set>_tests.csv`` (per test: its operating point, whether the fit excluded it,
the settled motion its record is on against drilljax's steady start, measured and simulated
features), after every fit.
The holdout is fitted once, with the fit as it is at the end of the tuning on the study's draws;
its numbers are reported beside the study's, not tuned on.
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import json
import math
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd

import drilljax.outputs as dio
from experiments.identification_study import identify, summary_markdown
from experiments.lab_datasets import SETS, SIZE, TOOLS, dataset_folder

GROUPS = {"rock": ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu"), "k_s": ("tool_stiffness_n_m",),
          "R_d": ("tool_damping_ns_m",), "R_rp, R_seal": ("rack_pinion_ns_m", "seal_ns_m")}


def side_by_side(frames: dict) -> str:
    """One markdown table per set and tool: the largest |error| per parameter group, the coverage of the
    standard errors, convergence, refusals, fit time (median, worst) and simulations (median)."""
    lines = ["| set | tool | draws | rock | k_s | R_d | R_rp, R_seal | abs(error) ≤ 2 SE | converged | refused "
             "| time median / worst [s] | simulations median |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, frame in frames.items():
        for tool, g in frame.groupby("tool", sort=False):
            per_draw = g.groupby("seed").first()
            cells = []
            for params in GROUPS.values():
                e = g[g.parameter.isin(params)].fit_error_pct.abs()
                cells.append(f"{e.max():.2f} %" if len(e) and e.notna().any() else "—")
            ran = g[~g.refused]
            lines.append(f"| {name} | {tool} | {per_draw.shape[0]} | " + " | ".join(cells)
                         + f" | {int(ran.covered.sum())}/{len(ran)} | {int(per_draw.converged.sum())}/{len(per_draw)} "
                         f"| {int(per_draw.refused.sum())} | {per_draw.fit_seconds.median():.0f} / "
                         f"{per_draw.fit_seconds.max():.0f} | {per_draw.fit_simulations.median():.0f} |")
    return "\n".join(lines) + "\n"


def _test_rows(set_name: str, tool: str, draw: int, folder: Path) -> list:
    """The per-test rows of a draw's fit.json (none where the fit refused)."""
    try:
        result = json.loads((folder / "fit" / "fit.json").read_text())
    except (OSError, ValueError):
        return []
    keep = ("test_id", "applied_weight_n", "omega_rad_s", "bhp_psi", "excluded", "settled_motion",
            "steady_start_difference", "steady_start_s")
    rows = []
    for row in result.get("tests", []):
        record = {"set": set_name, "tool": tool, "draw": draw, **{k: row.get(k) for k in keep}}
        record.update({k: v for k, v in row.items() if k.startswith(("measured_", "simulated_"))})
        rows.append(record)
    return rows


def _titled(text: str, set_name: str) -> str:
    return text.replace("# Identification study on independent lab-like data (issue 11)",
                        f"# The default fit on the {set_name} set (experiments/lab_datasets.py, issue 30)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", default=None, choices=tuple(SETS))
    ap.add_argument("--tools", default=",".join(TOOLS))
    ap.add_argument("--draws", default="1,2,3,4,5")
    ap.add_argument("--data", default=None, help="default: results/lab_datasets/SET")
    ap.add_argument("--out", default="results")
    ap.add_argument("--side-by-side", action="store_true",
                    help="only print the study's and the holdout's tables side by side from OUT's CSVs")
    ap.add_argument("--merge", nargs="+", default=None, metavar="DIR",
                    help="only merge the CSVs of earlier runs of --set (e.g. one per core, each with its own "
                         "--out) into OUT")
    args = ap.parse_args(argv)
    if args.merge:
        if args.set is None:
            ap.error("--merge needs --set")
        out = Path(args.out)
        for suffix in ("", "_tests"):
            parts = [pd.read_csv(Path(d) / f"operating_space_{args.set}{suffix}.csv", keep_default_na=False,
                                 na_values=[""]) for d in args.merge]
            dio.write_csv(out / f"operating_space_{args.set}{suffix}.csv", pd.concat(parts, ignore_index=True))
        frame = pd.read_csv(out / f"operating_space_{args.set}.csv", keep_default_na=False, na_values=[""])
        text = _titled(summary_markdown(frame, {**SIZE, "fit_options": None}, math.nan), args.set)
        dio.write_text(out / f"operating_space_{args.set}.md", text)
        print(text)
        return 0
    if args.side_by_side:
        frames = {}
        # "study_rerun": the study's draws refitted with the final code (as many as time allowed)
        for name in ("study", "study_rerun", *[n for n in SETS if n != "study"]):
            path = Path(args.out) / f"operating_space_{name}.csv"
            if path.exists():
                frames[name] = pd.read_csv(path, keep_default_na=False, na_values=[""])
        text = side_by_side(frames)
        dio.write_text(Path(args.out) / "operating_space_side_by_side.md", text)
        print(text)
        return 0
    if args.set is None:
        ap.error("--set is required (or --side-by-side)")
    data = Path(args.data or Path("results") / "lab_datasets" / args.set)
    out = Path(args.out)
    tools = args.tools.split(",")
    draws = [int(d) for d in args.draws.split(",")]
    rows, tests, t0 = [], [], time.perf_counter()
    size = {**SIZE, "fit_options": None}
    total = len(draws) * len(tools)
    for draw in draws:  # draw-major: a run stopped early has whole draws of every tool
        for tool in tools:
            folder = dataset_folder(data, tool, draw)
            truth = json.loads((folder / "truth.json").read_text())
            new = identify(tool, draw, folder, truth)
            for r in new:
                r["set"] = args.set
            rows += new
            r0 = new[0] if new else {}
            print(f"== {args.set} {tool} draw {draw}: {r0.get('fit_seconds', math.nan):.0f} s, "
                  f"{r0.get('fit_simulations', 0)} simulations, "
                  + (f"REFUSED: {r0['refusal']}" if r0.get("refused") else
                     f"converged {r0.get('converged')}: "
                     + ", ".join(f"{r['parameter']} {r['fit_error_pct']:+.2f} % ({r['fit_error_in_stderr']:+.1f} SE)"
                                 for r in new)), flush=True)
            tests += _test_rows(args.set, tool, draw, folder)
            dio.write_csv(out / f"operating_space_{args.set}_tests.csv", pd.DataFrame(tests))
            frame = pd.DataFrame(rows)
            dio.write_csv(out / f"operating_space_{args.set}.csv", frame)
            done = frame.drop_duplicates(["tool", "seed"]).shape[0]
            text = summary_markdown(frame, size, time.perf_counter() - t0, partial=done < total)
            dio.write_text(out / f"operating_space_{args.set}.md", _titled(text, args.set))
    print((out / f"operating_space_{args.set}.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
