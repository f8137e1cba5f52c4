"""Figure 4.2: influence of the imposed speed Omega_o on torsional vibration (Table 4.1 sims 1-3).

Sims 1-3 differ only in Omega_o (63.83, 21.28, 19.15 rad/s). Each runs from the steady start
with the 1 % kick on Omega (drilljax's default) under both depth-of-cut semantics, and from
the thesis's rest start (numerics.start = "rest") as evidence of what that start does here.

Writes results/fig4_2_summary.csv (one row per sim, semantics and start: SPEC §6 metrics over
the second half, the oscillation amplitude in the first and last 2 s, the rest start's
held-sector evidence), results/fig4_2_timeseries.csv (Omega(t) of the steady runs) and
results/fig4_2_omega_effect.png (+ fig4_2_rest_start.png).

    python experiments/fig4_2_omega_effect.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pandas as pd

from drilljax import bit_rock_forces, steady_depth_of_cut
from experiments import common

SIMS = ("table4.1-sim1", "table4.1-sim2", "table4.1-sim3")


def run_case(start: str, semantics: str, duration: float):
    over = {"numerics.duration_s": duration, "numerics.start": start, "contact.depth_of_cut": semantics}
    if start == "rest":
        # The rest start runs away to |Omega| of 100-400 rad/s; 256 cells keep one cell per step.
        over["numerics.history_cells"] = 256
    base = common.config("table4.1-sim1", over)
    omegas = [common.config(s).params.omega_rad_s for s in SIMS]
    return base, common.run_batch(base, len(SIMS), omega_rad_s=omegas)


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig4_2_omega_effect", args)
    common.style()
    duration = 4.0 if run.quick else 60.0
    rest_duration = 2.0 if run.quick else 10.0
    edge = 1.0 if run.quick else 2.0

    rows, series, rest = [], {}, {}
    for start, dur in (("steady", duration), ("rest", rest_duration)):
        for sem in common.SEMANTICS:
            cfg, tr = run_case(start, sem, dur)
            for i, name in enumerate(SIMS):
                m = common.member(tr, i)
                omega0 = common.config(name).params.omega_rad_s
                row = {"sim": name, "omega0_rad_s": omega0, "semantics": sem, "start": start, "duration_s": dur}
                row.update(common.summary_row(m.summary, m.fault, cfg.settings))
                row["severity_first_2s"] = common.window_severity(m.t, m.omega, omega0, 0.0, edge)
                row["severity_last_2s"] = common.window_severity(m.t, m.omega, omega0, dur - edge, dur)
                if start == "rest":
                    row.update(common.rest_start_evidence(m, cfg.settings.blades))
                    # The WOB the held d0 gives while the bit is stuck (Omega = V = 0), over WOB_o.
                    q = cfg.params._replace(omega_rad_s=omega0)
                    d0, _ = steady_depth_of_cut(q, q.wob_n)
                    row["held_wob_over_wob0"] = float(bit_rock_forces(q, d0, 0.0, 0.0)[0]) / q.wob_n
                rows.append(row)
                if start == "steady":
                    series[(name, sem)] = m
                else:
                    rest[(name, sem)] = m
    summary = pd.DataFrame(rows)
    both = {"steady": series, "rest": rest}
    summary["max_abs_omega_surface_minus_delay_rad_s"] = [
        common.max_abs_diff(both[r.start][(r.sim, "surface")].omega, both[r.start][(r.sim, "delay")].omega)
        for r in summary.itertuples()]
    run.csv("fig4_2_summary.csv", summary)

    t = series[(SIMS[0], "surface")].t
    ts = {"time_s": t}
    for name in SIMS:
        for sem in common.SEMANTICS:
            ts[f"omega_{name.split('-')[1]}_{sem}_rad_s"] = series[(name, sem)].omega
    run.csv("fig4_2_timeseries.csv", pd.DataFrame(ts).iloc[::4])  # every 4th sample (0.004 s)

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, name, label in zip(axes, SIMS, "abc"):
        omega0 = common.config(name).params.omega_rad_s
        for sem in common.SEMANTICS:
            m = series[(name, sem)]
            ax.plot(m.t, m.omega, common.LINESTYLES[sem], lw=0.7, label=sem, zorder=common.ZORDER[sem])
        ax.axhline(omega0, color="k", lw=0.6, ls=":", label=r"$\Omega_o$")
        ax.set_ylabel(r"$\Omega$ (rad/s)")
        common.panel_label(ax, f"({label}) sim {name[-1]}: $\\Omega_o$ = {omega0:g} rad/s")
        ax.legend(loc="lower right", ncol=3)
    axes[-1].set_xlabel("Time (s)")
    fig.suptitle("Fig. 4.2: influence of $\\Omega_o$ (Table 4.1, steady start, 1 % kick on $\\Omega$)")
    run.png("fig4_2_omega_effect.png", fig)

    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for ax, name, label in zip(axes, SIMS, "abc"):
        for sem in common.SEMANTICS:
            m = rest[(name, sem)]
            ax.plot(m.t, m.omega, common.LINESTYLES[sem], lw=0.7, label=sem, zorder=common.ZORDER[sem])
        ax.set_ylabel(r"$\Omega$ (rad/s)")
        common.panel_label(ax, f"({label}) sim {name[-1]}, rest start")
        ax.legend(loc="lower right")
    axes[-1].set_xlabel("Time (s)")
    fig.suptitle("Sims 1-3 from the thesis's rest start (numerics.start = rest)")
    run.png("fig4_2_rest_start.png", fig)

    cols = ["sim", "semantics", "start", "rop_m_s", "tob_nm", "omega_min_rad_s", "omega_max_rad_s",
            "severity_first_2s", "severity_last_2s", "stick_fraction", "bit_bounce_fraction", "regime",
            "max_abs_omega_surface_minus_delay_rad_s", "hold_sink_m", "first_free_d_m"]
    print(common.markdown_table(summary[cols]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
