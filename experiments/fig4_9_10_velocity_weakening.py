"""Figures 4.9-4.10: mean TOB against Omega_o (apparent velocity weakening) and the axial oscillation.

The law has no rate dependence: in steady drilling d0 = (WOB_o - a l sigma)/(zeta eps a) and
the torque m2 d0 + b2 do not depend on Omega_o. The thesis shows that the mean TOB
nevertheless rises as Omega_o falls (it "decreases with angular velocity"), together with a
growing axial oscillation of d that reaches d < 0 (loss of contact). Sweep: Table 4.1's base
(76.9 kN) at Omega_o = 10 ... 22 rad/s and 19.15 rad/s, 100 s from the steady start, metrics
over the last 50 s, three kicks (1, 2, 3 %) per speed so that the chaotic cases show their
spread, both depth-of-cut semantics.

Writes results/fig4_9_10_sweep.csv (every run), results/fig4_9_10_by_speed.csv (mean and
spread over the kicks), results/fig4_10_timeseries.csv and results/fig4_9_tob.png,
results/fig4_10_depth_of_cut.png.

    python experiments/fig4_9_10_velocity_weakening.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from drilljax import bit_rock_forces, steady_depth_of_cut
from experiments import common

SHOWN = (21.28, 17.0, 14.0, 12.0, 10.0)  # Fig. 4.10 panels


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig4_9_10_velocity_weakening", args)
    common.style()
    if run.quick:
        speeds, kicks, duration = np.array([10.0, 21.28]), np.array([0.01]), 4.0
    else:
        speeds = np.array(sorted(set(np.arange(10.0, 22.5, 1.0)) | {19.15, 21.28}))
        kicks, duration = np.array([0.01, 0.02, 0.03]), 100.0
    omega = np.repeat(speeds, kicks.size)
    kick = np.tile(kicks, speeds.size)

    base = common.config("table4.1-sim2")
    d0, v0 = steady_depth_of_cut(base.params, base.params.wob_n)
    _, tob0 = bit_rock_forces(base.params, d0, base.params.omega_rad_s, v0)

    rows, shown = [], {}
    for sem in common.SEMANTICS:
        cfg = common.config("table4.1-sim2", {"numerics.duration_s": duration, "contact.depth_of_cut": sem})
        tr = common.run_batch(cfg, omega.size, omega_rad_s=omega, perturbation=kick)
        for i in range(omega.size):
            m = common.member(tr, i)
            w = m.t >= cfg.window_start_s
            row = {"omega0_rad_s": omega[i], "perturbation": kick[i], "semantics": sem, "duration_s": duration,
                   "static_tob_nm": float(tob0), "static_d_mm": float(d0) * 1e3}
            row.update(common.summary_row(m.summary, m.fault, cfg.settings))
            d = m.depth_of_cut[w]
            row["d_mean_mm"] = float(np.nanmean(d) * 1e3)
            row["d_std_mm"] = float(np.nanstd(d) * 1e3)
            row["d_min_mm"] = float(np.nanmin(d) * 1e3)
            row["d_max_mm"] = float(np.nanmax(d) * 1e3)
            row["tob_pct_above_static"] = float(common.pct(row["tob_nm"], tob0))
            rows.append(row)
            if kick[i] == kicks[0] and (omega[i] in SHOWN or run.quick):
                shown[(omega[i], sem)] = m
    sweep = pd.DataFrame(rows)
    run.csv("fig4_9_10_sweep.csv", sweep)

    ok = sweep[sweep.regime != "faulted"]
    by = (ok.groupby(["semantics", "omega0_rad_s"])
          .agg(tob_mean_nm=("tob_nm", "mean"), tob_min_nm=("tob_nm", "min"), tob_max_nm=("tob_nm", "max"),
               tob_pct_above_static=("tob_pct_above_static", "mean"), rop_mean_m_s=("rop_m_s", "mean"),
               d_std_mm=("d_std_mm", "mean"), d_min_mm=("d_min_mm", "min"),
               bounce_fraction=("bit_bounce_fraction", "mean"), stick_fraction=("stick_fraction", "mean"),
               severity=("stick_slip_severity", "mean"), runs=("tob_nm", "size"))
          .reset_index())
    counts = (sweep.assign(faulted=sweep.regime == "faulted").groupby(["semantics", "omega0_rad_s"])
              .agg(faulted_runs=("faulted", "sum")).reset_index())
    by = counts.merge(by, on=["semantics", "omega0_rad_s"], how="left")
    by["runs"] = by["runs"].fillna(0).astype(int)
    by["faulted_runs"] = by["faulted_runs"].astype(int)
    run.csv("fig4_9_10_by_speed.csv", by)

    ts = {}
    for (omega0, sem), m in shown.items():
        keep = m.t >= m.t[-1] - 5.0
        ts.setdefault("time_s", m.t[keep])
        ts[f"d_{omega0:g}_{sem}_m"] = m.depth_of_cut[keep]
    run.csv("fig4_10_timeseries.csv", pd.DataFrame(ts))

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for k, sem in enumerate(common.SEMANTICS):
        b = by[by.semantics == sem]
        ax.errorbar(b.omega0_rad_s, b.tob_mean_nm / 1e3,
                    yerr=[(b.tob_mean_nm - b.tob_min_nm) / 1e3, (b.tob_max_nm - b.tob_mean_nm) / 1e3],
                    fmt="o-" if sem == "surface" else "s--", ms=4, capsize=2, color=f"C{k}",
                    label=f"mean TOB, {sem} (bars: range over kicks)")
    ax.axhline(float(tob0) / 1e3, color="k", ls=":", lw=0.8, label="steady drilling (rate independent)")
    ax.set_xlabel(r"$\Omega_o$ (rad/s)")
    ax.set_ylabel("average TOB (kN·m)")
    ax.legend()
    ax.set_title("Fig. 4.9: evolution of average TOB with $\\Omega_o$ (Table 4.1, WOB$_o$ = 76.9 kN)")
    run.png("fig4_9_tob.png", fig)

    panels = sorted({o for o, _ in shown}, reverse=True)
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 1.6 * len(panels) + 1), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, omega0 in zip(axes, panels):
        for sem in common.SEMANTICS:
            m = shown[(omega0, sem)]
            keep = m.t >= m.t[-1] - 5.0
            ax.plot(m.t[keep], m.depth_of_cut[keep] * 1e3, common.LINESTYLES[sem],
                         lw=0.6, label=sem, zorder=common.ZORDER[sem])
        ax.axhline(0, color="k", lw=0.5)
        # Scale to the surface curve; a delay run that climbs out (or faulted) is marked off scale.
        m = shown[(omega0, "surface")]
        ref = m.depth_of_cut[m.t >= m.t[-1] - 5.0] * 1e3
        lo, hi = np.nanmin(ref), np.nanmax(ref)
        pad = 0.15 * max(hi - lo, 1.0)
        ax.set_ylim(min(lo, 0.0) - pad, hi + pad)
        md = shown[(omega0, "delay")]
        dd = md.depth_of_cut[md.t >= md.t[-1] - 5.0] * 1e3
        if np.nanmax(np.abs(dd)) > max(abs(lo), abs(hi)) + pad or not np.all(np.isfinite(dd)):
            ax.text(0.99, 0.05, "delay off scale or faulted", transform=ax.transAxes, ha="right", fontsize=7,
                    color="C1")
        ax.set_ylabel(r"$d$ (mm/rev)")
        common.panel_label(ax, f"$\\Omega_o$ = {omega0:g} rad/s")
    axes[0].legend(loc="lower right")
    axes[-1].set_xlabel("Time (s)")
    fig.suptitle("Fig. 4.10: axial oscillation of the depth of cut as $\\Omega_o$ falls (last 5 s)")
    run.png("fig4_10_depth_of_cut.png", fig)

    print(common.markdown_table(by[["semantics", "omega0_rad_s", "tob_mean_nm", "tob_min_nm", "tob_max_nm",
                                    "tob_pct_above_static", "d_std_mm", "d_min_mm", "bounce_fraction",
                                    "stick_fraction", "faulted_runs"]]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
