"""Figure 4.4: influence of the applied weight WOB_o on torsional vibration (Table 4.1 sims 4-6).

Sims 4-6 run Table 4.1's base at Omega_o = 21.28 rad/s with WOB_o = 30, 50 and 90 kN (sim 2,
76.9 kN, is added as the reference). Because the base at 21.28 rad/s barely amplifies its
1 % kick, the same four weights are also run at sim 3's 19.15 rad/s, where the oscillation
grows, to show the weight trend. Steady start, both depth-of-cut semantics.

Writes results/fig4_4_summary.csv, results/fig4_4_timeseries.csv and
results/fig4_4_wob_effect.png.

    python experiments/fig4_4_wob_effect.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from experiments import common

WEIGHTS = {"table4.1-sim4": 30_000.0, "table4.1-sim5": 50_000.0, "table4.1-sim2": 76_900.0,
           "table4.1-sim6": 90_000.0}
SPEEDS = (21.28, 19.15)


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig4_4_wob_effect", args)
    common.style()
    duration = 4.0 if run.quick else 60.0
    edge = 1.0 if run.quick else 2.0
    names, weights = list(WEIGHTS), list(WEIGHTS.values())
    n = len(names)

    rows, series = [], {}
    for sem in common.SEMANTICS:
        cfg = common.config("table4.1-sim4", {"numerics.duration_s": duration, "contact.depth_of_cut": sem})
        speeds = np.repeat(SPEEDS, n)
        tr = common.run_batch(cfg, len(speeds), omega_rad_s=speeds, wob_n=np.tile(weights, len(SPEEDS)))
        for i, (omega0, name, wob) in enumerate(zip(speeds, names * len(SPEEDS), weights * len(SPEEDS))):
            m = common.member(tr, i)
            row = {"sim": name if omega0 == SPEEDS[0] else f"{name} at 19.15 rad/s", "omega0_rad_s": omega0,
                   "wob0_n": wob, "semantics": sem, "duration_s": duration}
            row.update(common.summary_row(m.summary, m.fault, cfg.settings))
            row["severity_first_2s"] = common.window_severity(m.t, m.omega, omega0, 0.0, edge)
            row["severity_last_2s"] = common.window_severity(m.t, m.omega, omega0, duration - edge, duration)
            row["growth_last_over_first"] = row["severity_last_2s"] / row["severity_first_2s"]
            rows.append(row)
            series[(omega0, name, sem)] = m
    summary = pd.DataFrame(rows)
    summary["max_abs_omega_surface_minus_delay_rad_s"] = [
        common.max_abs_diff(series[(r.omega0_rad_s, name, "surface")].omega,
                            series[(r.omega0_rad_s, name, "delay")].omega)
        for r, name in zip(summary.itertuples(), names * len(SPEEDS) * len(common.SEMANTICS))]
    run.csv("fig4_4_summary.csv", summary)

    t = series[(SPEEDS[0], names[0], "surface")].t
    ts = {"time_s": t}
    for (omega0, name, sem), m in series.items():
        ts[f"omega_{name.split('-')[1]}_{omega0:g}_{sem}_rad_s"] = m.omega
    run.csv("fig4_4_timeseries.csv", pd.DataFrame(ts).iloc[::5])  # every 5th sample (0.005 s)

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(SPEEDS), 1, figsize=(7, 6.5), sharex=True)
    for ax, omega0, label in zip(axes, SPEEDS, "ab"):
        for k, (name, wob) in enumerate(WEIGHTS.items()):
            m = series[(omega0, name, "surface")]
            tag = f"sim {name[-1]}" if omega0 == SPEEDS[0] else f"sim {name[-1]}'s WOB"
            ax.plot(m.t, m.omega, color=f"C{k}", lw=0.7, label=f"{tag}: WOB$_o$ = {wob / 1e3:g} kN")
        ax.axhline(omega0, color="k", lw=0.6, ls=":")
        ax.set_ylabel(r"$\Omega$ (rad/s)")
        common.panel_label(ax, f"({label}) $\\Omega_o$ = {omega0:g} rad/s")
        ax.legend(loc="lower left", ncol=2)
    axes[-1].set_xlabel("Time (s)")
    fig.suptitle("Fig. 4.4: influence of WOB$_o$ (Table 4.1, steady start, surface semantics)")
    run.png("fig4_4_wob_effect.png", fig)

    cols = ["sim", "semantics", "omega0_rad_s", "wob0_n", "rop_m_s", "tob_nm", "severity_first_2s", "severity_last_2s",
            "growth_last_over_first", "stick_fraction", "bit_bounce_fraction", "regime",
            "max_abs_omega_surface_minus_delay_rad_s"]
    print(common.markdown_table(summary[cols]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
