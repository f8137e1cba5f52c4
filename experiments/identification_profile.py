"""The fit's loss over the tool's (k_s, R_d), the rest at the truth, from either start (issue 30).

For a dataset with a ``truth.json`` (``data/examples``, or a draw of ``experiments/lab_datasets.py``),
the loss 1/2 chi^2 of the default fit's residuals (the initial sigmas: 1 % on the means, 5 % or the
sensor floor on the axial features, 1 mm on the drops) on an N x N grid of log k_s and log R_d
around the truth, every other parameter at its true value, with each test simulated

* from its record's measured state (``FitOptions.start = "record"``, the default), and
* from drilljax's steady start, settled for 6 s (``"steady"``, the fit before issue 30).

Where cycles coexist the two differ: from the steady start a test can settle on another cycle than
its record's. Points given with ``--mark NAME=KS_FACTOR,RD_FACTOR`` (e.g. the end points of earlier
fits, as factors of the truth) are drawn on the maps.

    python experiments/identification_profile.py data/examples --points 9 --span 0.4 \\
        --mark "fit before issue 30=0.75,1.59" --out results/identification_profile_examples

Writes ``OUT.csv`` (k_s, R_d, start, loss, drill-off part, drops part) and ``OUT.png``.
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import json
import math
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
from identification.data import load_drilloff_series, load_drop_tests
from identification.fitting import FIT_PARAMETERS, FitOptions, FitProblem

TOOL = ("tool_stiffness_n_m", "tool_damping_ns_m")


def profile(folder: Path, points: int, span: float, start: str) -> pd.DataFrame:
    truth = json.loads((folder / "truth.json").read_text())["parameters"]
    cfg = load_config(folder / "rig.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset = load_drilloff_series(folder / "drilloff.csv")
    drops = load_drop_tests(folder / "drops.csv")
    free = FIT_PARAMETERS
    problem = FitProblem(cfg, dataset, drops, free, FitOptions(start=start), {n: truth[n] for n in free})
    axis = np.linspace(-span, span, points)
    deltas = np.zeros((points**2, len(free)))
    deltas[:, free.index(TOOL[0])] = np.repeat(axis, points)
    deltas[:, free.index(TOOL[1])] = np.tile(axis, points)
    r = problem.residuals_at(np.zeros(len(free)), deltas)
    n_drilloff = int(problem.mask.sum())
    return pd.DataFrame({
        "tool_stiffness_n_m": truth[TOOL[0]] * np.exp(deltas[:, free.index(TOOL[0])]),
        "tool_damping_ns_m": truth[TOOL[1]] * np.exp(deltas[:, free.index(TOOL[1])]),
        "start": start,
        "loss": 0.5 * np.sum(r**2, axis=1),
        "loss_drilloff": 0.5 * np.sum(r[:, :n_drilloff] ** 2, axis=1),
        "loss_drops": 0.5 * np.sum(r[:, n_drilloff:] ** 2, axis=1),
    }), truth


def plot(frame: pd.DataFrame, truth: dict, marks: dict, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    starts = list(dict.fromkeys(frame.start))
    fig, axes = plt.subplots(1, len(starts), figsize=(6.2 * len(starts), 5.2), squeeze=False)
    for ax, start in zip(axes[0], starts, strict=True):
        g = frame[frame.start == start]
        ks = np.sort(g.tool_stiffness_n_m.unique())
        rd = np.sort(g.tool_damping_ns_m.unique())
        table = g.pivot_table(index="tool_damping_ns_m", columns="tool_stiffness_n_m", values="loss_drilloff")
        z = np.log10(np.maximum(table.to_numpy(), 1e-3))
        mesh = ax.pcolormesh(ks / 1e3, rd, z, shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="log10 drill-off 1/2 chi^2 (initial sigmas)")
        ax.plot(truth[TOOL[0]] / 1e3, truth[TOOL[1]], "w*", ms=14, label="truth")
        for (name, (fk, fr)), marker in zip(marks.items(), ("rs", "m^", "cD", "yo"), strict=False):
            ax.plot(truth[TOOL[0]] * fk / 1e3, truth[TOOL[1]] * fr, marker, ms=9, mfc="none", mew=2, label=name)
        best = g.loc[g.loss_drilloff.idxmin()]
        ax.plot(best.tool_stiffness_n_m / 1e3, best.tool_damping_ns_m, "wx", ms=10, mew=2, label="grid minimum")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("tool stiffness k_s [kN/m]")
        ax.set_ylabel("tool damping R_d [N·s/m]")
        ax.set_title(f"{title}: each test from the {'record' if start == 'record' else 'steady'} start", fontsize=10)
        ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("--points", type=int, default=9)
    ap.add_argument("--span", type=float, default=0.4, help="half-width of the grid in log units (0.4: x0.67-x1.49)")
    ap.add_argument("--starts", default="record,steady")
    ap.add_argument("--mark", action="append", default=[], metavar="NAME=KS_FACTOR,RD_FACTOR")
    ap.add_argument("--out", required=True, help="output path without extension")
    ap.add_argument("--title", default=None, help="the maps' title (default: the folder)")
    ap.add_argument("--replot", action="store_true", help="only redraw OUT.png from OUT.csv")
    args = ap.parse_args(argv)
    marks = {}
    for m in args.mark:
        name, _, factors = m.rpartition("=")
        fk, fr = (float(x) for x in factors.split(","))
        marks[name] = (fk, fr)
    out = Path(args.out)
    title = args.title or str(Path(args.folder))
    if args.replot:
        frame = pd.read_csv(out.with_suffix(".csv"))
        truth = json.loads((Path(args.folder) / "truth.json").read_text())["parameters"]
        dio.save_figure(out.with_suffix(".png"), plot(frame, truth, marks, title))
        print(f"wrote {out.with_suffix('.png')}")
        return 0
    frames = []
    for start in args.starts.split(","):
        frame, truth = profile(Path(args.folder), args.points, args.span, start)
        frames.append(frame)
        best = frame.loc[frame.loss_drilloff.idxmin()]
        print(f"{start}: grid minimum at k_s x{best.tool_stiffness_n_m / truth[TOOL[0]]:.3f}, "
              f"R_d x{best.tool_damping_ns_m / truth[TOOL[1]]:.3f}, drill-off 1/2 chi^2 {best.loss_drilloff:.4g}; "
              f"at the truth {frame.loss_drilloff.iloc[len(frame) // 2]:.4g}", flush=True)
    frame = pd.concat(frames, ignore_index=True)
    dio.write_csv(out.with_suffix(".csv"), frame)
    fig = plot(frame, truth, marks, title)
    dio.save_figure(out.with_suffix(".png"), fig)
    print(f"wrote {out.with_suffix('.csv')}, {out.with_suffix('.png')}")
    return 0 if math.isfinite(frame.loss.min()) else 1


if __name__ == "__main__":
    sys.exit(main())
