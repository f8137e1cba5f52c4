"""Figures 4.5-4.6: Table 4.2 sims 7-10 (angular speed and depth of cut per revolution).

Sims 7/8: hard formation (eps = 303.03 MPa, sigma = 30.3 MPa) at 11.6 and 14.7 rad/s;
sims 9/10: softer formation (151.52 MPa, 11.15 MPa) at 11.6 and 35 rad/s. 60 s each from the
steady start (1 % kick), both depth-of-cut semantics. The thesis reports for sim 7 full
contact "for the first 33 seconds", then bit-bounce (d < 0); sim 8 mitigated; sim 9 stick-slip
with bit-bounce; sim 10 stick-slip delayed by the higher speed.

Writes results/fig4_5_6_summary.csv (SPEC §6 metrics over the second half, the first stick
and first bounce times over the whole run), results/fig4_5_6_timeseries.csv and
results/fig4_5_table42.png, results/fig4_6_table42.png.

    python experiments/fig4_5_6_table42.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from drilljax import steady_depth_of_cut
from experiments import common

SIMS = ("table4.2-sim7", "table4.2-sim8", "table4.2-sim9", "table4.2-sim10")
THESIS = {  # the thesis's words (§4.3.2), for the table
    "table4.2-sim7": "stick-slip; full contact for the first 33 s, then bit-bounce",
    "table4.2-sim8": "stick-slip and bit-bounce mitigated by the higher speed",
    "table4.2-sim9": "stick-slip with bit-bounce (softer formation)",
    "table4.2-sim10": "stick-slip delayed by the higher speed; bit-bounce not mitigated",
}


def first_time(t, mask) -> float:
    hit = np.flatnonzero(mask)
    return float(t[hit[0]]) if hit.size else np.nan


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig4_5_6_table42", args)
    common.style()
    duration = 4.0 if run.quick else 60.0
    params = [common.config(s).params for s in SIMS]

    rows, series = [], {}
    for sem in common.SEMANTICS:
        cfg = common.config("table4.2-sim7", {"numerics.duration_s": duration, "contact.depth_of_cut": sem})
        tr = common.run_batch(cfg, len(SIMS), omega_rad_s=[p.omega_rad_s for p in params],
                              epsilon_pa=[p.epsilon_pa for p in params], sigma_pa=[p.sigma_pa for p in params])
        for i, name in enumerate(SIMS):
            m = common.member(tr, i)
            p = params[i]
            row = {"sim": name, "omega0_rad_s": p.omega_rad_s, "epsilon_pa": p.epsilon_pa, "sigma_pa": p.sigma_pa,
                   "semantics": sem, "duration_s": duration}
            row.update(common.summary_row(m.summary, m.fault, cfg.settings))
            row["first_bounce_time_s"] = first_time(m.t, m.depth_of_cut <= 0)
            row["first_stick_time_whole_run_s"] = first_time(m.t, m.omega <= 0.05 * p.omega_rad_s)
            row["d_min_mm"] = float(np.nanmin(m.depth_of_cut) * 1e3)
            row["static_d0_mm"] = float(steady_depth_of_cut(p, p.wob_n)[0]) * 1e3
            row["wearflat_force_n"] = p.radius_m * p.wearflat_length_m * p.sigma_pa  # a l sigma
            row["thesis_description"] = THESIS[name]
            row["thesis_first_bounce_time_s"] = 33.0 if name == "table4.2-sim7" else np.nan
            row["pct_first_bounce_vs_thesis"] = float(common.pct(row["first_bounce_time_s"], 33.0)) \
                if name == "table4.2-sim7" else np.nan
            rows.append(row)
            series[(name, sem)] = m
    summary = pd.DataFrame(rows)
    summary["max_abs_omega_surface_minus_delay_rad_s"] = [
        common.max_abs_diff(series[(r.sim, "surface")].omega, series[(r.sim, "delay")].omega)
        for r in summary.itertuples()]
    run.csv("fig4_5_6_summary.csv", summary)

    ts = {"time_s": series[(SIMS[0], "surface")].t}
    for (name, sem), m in series.items():
        ts[f"omega_{name.split('-')[1]}_{sem}_rad_s"] = m.omega
        ts[f"d_{name.split('-')[1]}_{sem}_m"] = m.depth_of_cut
    run.csv("fig4_5_6_timeseries.csv", pd.DataFrame(ts).iloc[::5])  # every 5th sample (0.005 s)

    import matplotlib.pyplot as plt

    for fig_name, pair, captions in (
            ("fig4_5_table42.png", SIMS[:2], ("(a) sim 7: stick-slip", "(b) sim 8: higher $\\Omega_o$")),
            ("fig4_6_table42.png", SIMS[2:], ("(a) sim 9: softer formation", "(b) sim 10: higher $\\Omega_o$"))):
        fig, axes = plt.subplots(2, 2, figsize=(10, 5.5), sharex=True)
        for col, (name, caption) in enumerate(zip(pair, captions)):
            omega0 = common.config(name).params.omega_rad_s
            for sem in common.SEMANTICS:
                m = series[(name, sem)]
                axes[0, col].plot(m.t, m.omega, common.LINESTYLES[sem],
                         lw=0.6, label=sem, zorder=common.ZORDER[sem])
                axes[1, col].plot(m.t, m.depth_of_cut * 1e3, common.LINESTYLES[sem],
                         lw=0.6, label=sem, zorder=common.ZORDER[sem])
            axes[0, col].axhline(omega0, color="k", ls=":", lw=0.6, label=r"$\Omega_o$")
            axes[1, col].axhline(0, color="k", lw=0.5)
            axes[0, col].set_title(f"{caption}, $\\Omega_o$ = {omega0:g} rad/s")
            axes[0, col].set_ylabel(r"$\Omega$ (rad/s)")
            axes[1, col].set_ylabel(r"$d$ (mm/rev)")
            axes[1, col].set_xlabel("Time (s)")
            axes[0, col].legend(loc="upper left", ncol=3)
        fig.suptitle(f"Fig. 4.{fig_name[5]}: Table 4.2, steady start with a 1 % kick on $\\Omega$")
        fig.tight_layout()
        run.png(fig_name, fig)

    cols = ["sim", "semantics", "rop_m_s", "omega_min_rad_s", "omega_max_rad_s", "stick_fraction",
            "bit_bounce_fraction", "first_stick_time_whole_run_s", "first_bounce_time_s", "d_min_mm", "regime",
            "max_abs_omega_surface_minus_delay_rad_s"]
    print(common.markdown_table(summary[cols]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
