"""The thesis's own measurements (Table 5.7) fitted through the simulator from their averages (issue 33).

The rigid configuration of the compliant tool: six drill-off tests at 1433-2127 N, 100-135 psi and
24.6-26.1 rad/s, each with its measured mean ROP (``data/thesis/table5_6_5_7.csv``). The thesis
simulated them with no axial compliance (Table 5.6: 46.72 % mean ROP miss on its two tests) and with
a guessed 30 MN/m and 2500 N s/m (Table 5.7: 10.24 %). Here, with the rock held at Table 5.1's values
(the ``lab-rigid`` preset):

- drilljax at the thesis's two guesses (tool "none"; 30 MN/m, 2500 N s/m), same settle and window;
- the effective axial stiffness and damping fitted to all six ROPs (``drilljax fit --summary``'s
  ``fit_summary``), and the in-sample miss;
- the leave-one-test-out prediction miss: each test predicted by a fit of the other five;
- the loss over (k_s, R_d) on a 7 x 7 grid over x/÷30 (the fit's own grid stage is every other of
  these points), and its profile along k_s;
- the sensitivity of the fitted point's ROPs to the settling time and the window.

Writes ``OUT/summary_fit_thesis.csv`` (per test), ``summary_fit_thesis.md``,
``summary_fit_thesis_grid.csv`` and ``summary_fit_thesis.png``.

    python experiments/summary_fit_thesis.py [--quick] [--fit-only] [--out results]
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import dataclasses
import math
import os
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

import drilljax
import drilljax.outputs as dio
from experiments.common import markdown_table
from identification import SummaryOptions, fit_summary, load_drilloff_summary, simulated_means

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "thesis" / "table5_6_5_7.csv"
FREE = ("tool_stiffness_n_m", "tool_damping_ns_m")
THESIS = {"Table 5.6 (no compliance), thesis": 46.72, "Table 5.7 (30 MN/m, 2500 N s/m), thesis": 10.24}
QUICK = SummaryOptions(settle_s=1.0, window_s=1.0, grid_points=3, max_iterations=2)
LANDSCAPE_POINTS = 7  # the loss surface's grid per parameter (the fit's stage: SummaryOptions.grid_points)


def predict(config, frame, values: dict, options: SummaryOptions) -> np.ndarray:
    """Each test's simulated mean ROP [m/s] at ``values`` (e.g. a fit's), the fit's settle and window."""
    return simulated_means(config.with_params(values), frame, options)["rop_m_s"]


def landscape(config, frame, options: SummaryOptions, points: int) -> pd.DataFrame:
    """The loss ½Σr² at the first pass's sigma (``options.initial_sigma``) on ``points`` x ``points`` values
    of (k_s, R_d) over the config's x/÷ ``options.grid_span``, as the fit's grid stage computes it (the
    stage's own points, at ``options.grid_points``, are every other of 7 at the defaults)."""
    axis = np.linspace(-math.log(options.grid_span), math.log(options.grid_span), points)
    reference = np.asarray([getattr(config.params, name) for name in FREE], float)
    measured = frame["rop_m_s"].to_numpy(float)
    rows = []
    for a in axis:
        for b in axis:
            values = dict(zip(FREE, (reference * np.exp(np.asarray([a, b]))).tolist(), strict=True))
            r = (predict(config, frame, values, options) - measured) / (options.initial_sigma * np.abs(measured))
            rows.append({**values, "loss": float(0.5 * np.nansum(np.where(np.isfinite(r), r, 1e6) ** 2))})
    return pd.DataFrame(rows)


def _none_tool(config, frame, options) -> np.ndarray:
    """Each test's ROP with the tool "none" (one rigid mass: Table 5.6's model)."""
    return simulated_means(config.replace({"rig.tool": "none"}), frame.drop(columns=["tool"]), options)["rop_m_s"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI size (1 s settle, 3-point grid; numbers not meaningful)")
    ap.add_argument("--fit-only", action="store_true",
                    help="only the fit of all six (what `drilljax fit --summary` does): print its estimates, "
                         "simulations and time, write nothing")
    ap.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    options = QUICK if args.quick else SummaryOptions()
    out = Path(args.out)
    config = drilljax.load_config({"variant": 2, "preset": "lab-rigid"})
    frame = load_drilloff_summary(DATA, for_fit=True)
    measured = frame["rop_m_s"].to_numpy()
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    full = fit_summary(config, frame, free=FREE, options=options, progress=args.fit_only)
    fit_s = time.perf_counter() - t0
    load = (load, os.getloadavg()[0])
    fitted = {n: full.parameters[n].value for n in FREE}
    cost = (f"{full.simulations} simulations, {fit_s:.0f} s (1-minute load average {load[0]:.1f} before, "
            f"{load[1]:.1f} after, on {os.cpu_count()} cores)")
    if args.fit_only:
        print(", ".join(f"{n} {e.value:.6g} ± {e.stderr:.4g}" for n, e in full.parameters.items())
              + f"; converged {full.converged}; {cost}")
        return 0
    in_sample = np.asarray([row["simulated_rop_m_s"] for row in full.tests])
    loo, loo_fits = np.full(len(frame), np.nan), []
    for i in range(len(frame) if not args.quick else 2):
        rest = frame.drop(index=frame.index[i]).reset_index(drop=True)
        rest.attrs = frame.attrs
        part = fit_summary(config, rest, free=FREE, options=options, progress=False)
        values = {n: part.parameters[n].value for n in FREE}
        loo[i] = predict(config, frame.iloc[[i]].reset_index(drop=True), values, options)[0]
        loo_fits.append({"left_out": frame["test_id"].iloc[i], **values, "converged": part.converged,
                         "excluded": " ".join(part.excluded)})
        print(f"left out {frame['test_id'].iloc[i]}: k_s {values[FREE[0]]:.4g} N/m, R_d {values[FREE[1]]:.4g} N s/m, "
              f"predicted ROP {loo[i] * 1e3:.4f} mm/s against {measured[i] * 1e3:.4f}", flush=True)
    guess = predict(config, frame, {"tool_stiffness_n_m": 3e7, "tool_damping_ns_m": 2500.0}, options)
    none = _none_tool(config, frame, options)
    table = pd.read_csv(ROOT / "data" / "thesis" / "table_5_7.csv", comment="#")
    rows = pd.DataFrame({
        "test_id": frame["test_id"], "applied_weight_n": frame["applied_weight_n"], "bhp_psi": frame["bhp_psi"],
        "omega_rad_s": frame["omega_rad_s"], "measured_rop_mm_s": measured * 1e3,
        "thesis_30mn_rop_mm_s": table["simulated_rop_mm_s"].to_numpy(),
        "drilljax_none_rop_mm_s": none * 1e3, "drilljax_30mn_rop_mm_s": guess * 1e3,
        "fit_rop_mm_s": in_sample * 1e3, "leave_one_out_rop_mm_s": loo * 1e3,
        "fit_regime": [row["simulated_regime"] for row in full.tests]})
    for col in ("thesis_30mn", "drilljax_none", "drilljax_30mn", "fit", "leave_one_out"):
        rows[f"{col}_abs_pct"] = 100 * np.abs(rows[f"{col}_rop_mm_s"] / rows["measured_rop_mm_s"] - 1)
    dio.write_csv(out / "summary_fit_thesis.csv", rows)
    grid = landscape(config, frame, options, options.grid_points if args.quick else LANDSCAPE_POINTS)
    dio.write_csv(out / "summary_fit_thesis_grid.csv", grid)

    # The fitted point's ROPs against the settling time and the window (the fit's own choice: 6 s + 4 s).
    sensitivity = []
    for settle, window in ((2.0, 4.0), (4.0, 4.0), (6.0, 4.0), (10.0, 4.0), (6.0, 2.0), (6.0, 8.0)):
        if args.quick and (settle, window) != (2.0, 4.0):
            continue
        o = dataclasses.replace(options, settle_s=settle, window_s=window)
        rop = predict(config, frame, fitted, o)
        sensitivity.append({"settle_s": settle, "window_s": window,
                            "max_abs_change_pct_vs_fit": float(100 * np.max(np.abs(rop / in_sample - 1)))})
    sens = pd.DataFrame(sensitivity)

    se = {n: full.parameters[n].stderr for n in FREE}
    lines = ["# Table 5.7's rigid configuration fitted from its averages (experiments/summary_fit_thesis.py, issue 33)",
             "", f"Data: {DATA.relative_to(ROOT)} (the thesis's measured mean ROPs, values as printed). Rock held at "
             "Table 5.1's values (`lab-rigid` preset); free: the effective axial stiffness and damping of the "
             f"\"rigid\" stack. Each test simulated {options.settle_s:g} s from the steady start plus the 1 % kick, "
             f"means over the next {options.window_s:g} s." + (" QUICK (CI size; numbers not meaningful)." if args.quick
                                                                 else ""), "",
             f"Fit of all six: k_s = {fitted[FREE[0]] / 1e3:.0f} ± {se[FREE[0]] / 1e3:.0f} kN/m, R_d = "
             f"{fitted[FREE[1]]:.0f} ± {se[FREE[1]]:.0f} N·s/m (the larger of Gauss-Newton's and the jackknife's "
             f"standard errors), converged {full.converged}, {cost}, its grid stage "
             f"{options.grid_points}x{options.grid_points} points; the ROP residuals' relative sigma "
             f"{100 * full.relative_sigma.get('rop_m_s', math.nan):.1f} %."
             + (f" Excluded: {', '.join(full.excluded)}." if full.excluded else ""), "",
             "| model | tests | mean abs ROP miss [%] |", "|---|---|---|"]
    for name, value in THESIS.items():
        lines.append(f"| {name} | {2 if '5.6' in name else 6} | {value:.2f} |")
    lines += [f"| drilljax, tool \"none\" (Table 5.6's model) | 6 | {rows.drilljax_none_abs_pct.mean():.2f} |",
              f"| drilljax, 30 MN/m, 2500 N·s/m (Table 5.7's guess) | 6 | {rows.drilljax_30mn_abs_pct.mean():.2f} |",
              f"| drilljax, fitted k_s and R_d, in sample | 6 | {rows.fit_abs_pct.mean():.2f} |",
              f"| drilljax, leave-one-test-out prediction | {int(np.isfinite(loo).sum())} | "
              f"{np.nanmean(rows.leave_one_out_abs_pct):.2f} |", "",
              "Per test:", "", markdown_table(rows), "",
              "Leave-one-test-out fits:", "", markdown_table(pd.DataFrame(loo_fits)), "",
              "The fitted point's ROPs against the settling time and the window (largest change over the six "
              "tests):", "", markdown_table(sens, ".3g"), ""]
    text = "\n".join(lines)
    dio.write_text(out / "summary_fit_thesis.md", text)
    _plot(rows, grid, fitted, out / "summary_fit_thesis.png", full.grid)
    print(text)
    return 0


def _plot(rows, grid, fitted, path, stage=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 5))
    w = rows["applied_weight_n"]
    a.plot(w, rows["measured_rop_mm_s"], "ko", ms=8, label="measured (Table 5.7)")
    a.plot(w, rows["thesis_30mn_rop_mm_s"], "s", mfc="none", label="thesis, 30 MN/m")
    a.plot(w, rows["drilljax_30mn_rop_mm_s"], "v", label="drilljax, 30 MN/m")
    a.plot(w, rows["fit_rop_mm_s"], "x", ms=9, mew=2, label="drilljax, fitted (in sample)")
    a.plot(w, rows["leave_one_out_rop_mm_s"], "+", ms=11, mew=2, label="drilljax, leave-one-out prediction")
    a.set_xlabel("total applied weight [N]")
    a.set_ylabel("mean ROP [mm/s]")
    a.grid(alpha=0.3)
    a.legend(fontsize=8)
    if grid is not None:
        ks = np.unique(grid["tool_stiffness_n_m"])
        rd = np.unique(grid["tool_damping_ns_m"])
        loss = grid.pivot(index="tool_damping_ns_m", columns="tool_stiffness_n_m", values="loss").to_numpy()
        mesh = b.pcolormesh(ks, rd, np.log10(loss), shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=b, label="log10 loss ½Σr² (ROP residuals at 1 % sigma)")
        if stage:
            b.plot(*np.asarray(stage["values"]).T, "w+", ms=7, label="the fit's grid stage")
        b.plot(fitted["tool_stiffness_n_m"], fitted["tool_damping_ns_m"], "r*", ms=14, label="fit")
        b.plot(3e7, 2500.0, "wo", mfc="none", ms=10, label="thesis's guess")
        b.set_xscale("log")
        b.set_yscale("log")
        b.set_xlabel("axial stiffness k_s [N/m]")
        b.set_ylabel("axial damping R_d [N·s/m]")
        b.set_title("loss over the stack's stiffness and damping", fontsize=10)
        b.legend(fontsize=8)
    fig.tight_layout()
    dio.save_figure(path, fig)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
