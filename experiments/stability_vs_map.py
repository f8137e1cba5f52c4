"""The linear boundary beside a simulated map of the field string (issue 32): WOB x Omega, Table 4.1's base.

The simulated map (``drilljax.stability_map``, 60 s per cell, kick 1 %, window from 30 s) labels a cell
unsteady when its regime is not ``steady``. The linear prediction of the same label: a kick of p = 0.01
on Omega grows to the severity threshold 0.05 of SPEC §6 within the run when e^(Re lam T) p > 0.05, i.e.
Re lam > ln(5)/T (T = 60 s). Every cell where the two labels differ is listed with its distance, in grid
steps, to the nearest cell of the other label.

    python experiments/stability_vs_map.py [--n N] [--quick]

Writes results/stability_vs_map.{csv,md,png}.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import drilljax as dj
from drilljax.stability import plot_stability, stability_grid

RESULTS = Path(__file__).resolve().parents[1] / "results"
KICK, THRESHOLD = 0.01, 0.05


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=16, help="cells per axis")
    parser.add_argument("--quick", action="store_true", help="4 x 4 cells of 10 s (a smoke test)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n, duration = (4, 10.0) if args.quick else (args.n, 60.0)
    config = dj.load_config({"preset": "table4.1-sim1"}, [f"numerics.duration_s={duration}",
                                                          f"numerics.perturbation={KICK}"])
    x = ("operation.wob_n", np.linspace(5e4, 1.5e5, n))
    y = ("operation.omega_rad_s", np.linspace(8.0, 30.0, n))
    linear = stability_grid(config, x, y)
    simulated = dj.stability_map(config, x, y, progress=False)
    threshold = math.log(THRESHOLD / KICK) / duration
    frame = linear.assign(regime=simulated["regime"].to_numpy(),
                          simulated_unsteady=(simulated["regime"] != "steady").to_numpy(),
                          linear_unsteady=(linear["rightmost_real_1_s"] > threshold).to_numpy())
    ix = np.tile(np.arange(n), n)
    iy = np.repeat(np.arange(n), n)
    frame["disagree"] = frame["simulated_unsteady"] != frame["linear_unsteady"]
    distance = []
    for i in range(len(frame)):
        other = frame["linear_unsteady"].to_numpy() != frame["linear_unsteady"].iloc[i]
        d = np.hypot(ix[other] - ix[i], iy[other] - iy[i])
        distance.append(float(d.min()) if d.size else math.inf)
    frame["steps_to_linear_boundary"] = distance
    frame.to_csv(out / "stability_vs_map.csv", index=False)
    bad = frame[frame["disagree"]]
    lines = ["# Linear boundary against a simulated map (`experiments/stability_vs_map.py`)", "",
             f"Field string, Table 4.1 base, {n} x {n} cells, WOB_o {x[1][0] / 1e3:g}-{x[1][-1] / 1e3:g} kN x "
             f"Ω_o {y[1][0]:g}-{y[1][-1]:g} rad/s; simulated {duration:g} s per cell from a {KICK:g} kick; the "
             f"linear label: Re λ > ln({THRESHOLD / KICK:g})/T = {threshold:.4f} 1/s.", "",
             f"- cells: {len(frame)}; simulated unsteady {int(frame['simulated_unsteady'].sum())}, linear unsteady "
             f"{int(frame['linear_unsteady'].sum())}; labels differ in {len(bad)}",
             f"- of those, within one grid step of the linear boundary: "
             f"{int((bad['steps_to_linear_boundary'] <= 1.0).sum())}", ""]
    if len(bad):
        lines += ["| WOB_o [kN] | Ω_o [rad/s] | Re λ [1/s] | mode | simulated regime | steps to the linear boundary |",
                  "|---|---|---|---|---|---|"]
        for r in bad.itertuples(index=False):
            lines.append(f"| {r[0] / 1e3:.1f} | {r[1]:.2f} | {r.rightmost_real_1_s:.4g} | {r.mode} | {r.regime} | "
                         f"{r.steps_to_linear_boundary:.2g} |")
    (out / "stability_vs_map.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    fig = plot_stability(linear, x[0], y[0], overlay=frame, title="field string: linear growth rate and the "
                         f"simulated regimes ({duration:g} s per cell)")
    fig.axes[0].contour(x[1] / 1e3, y[1], linear["rightmost_real_1_s"].to_numpy().reshape(n, n), levels=[threshold],
                        colors="m", linewidths=1.2, linestyles="--")
    fig.savefig(out / "stability_vs_map.png", dpi=110)


if __name__ == "__main__":
    main()
