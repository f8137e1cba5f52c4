"""Figure 4.8: influence of zeta and beta on torsional and axial vibration.

The caption gives four cases, (a) zeta = 0.9, beta > 1; (b) zeta = 1.2, beta > 1; (c) zeta =
0.75, beta < 1; (d) zeta = 1, beta < 1, with beta = gamma mu zeta, but not gamma mu. Our
choice: beta = 1.2 for the two beta > 1 cases and beta = 0.8 for the two beta < 1 cases,
i.e. gamma mu = beta/zeta = 1.333, 1.0, 1.067, 0.8 (one beta on each side of 1, equally far
from it, so that zeta is the only other change within a pair). No single gamma mu fits the
caption: with Appendix A.1's gamma mu = 1.2 x 0.75 = 0.9, case (a) would have beta = 0.81.
Base: Table 4.1 at sim 3's 19.15 rad/s and 76.9 kN (the thesis's "favourable conditions (low
Omega and high WOB)"), plus the same four cases at 12 rad/s, where the base sticks. The
Table 4.1 reference (zeta = 1.1, gamma mu = 0.25, beta = 0.275) is run alongside. Steady
start, 60 s, both semantics.

Writes results/fig4_8_summary.csv, results/fig4_8_timeseries.csv and
results/fig4_8_zeta_beta.png.

    python experiments/fig4_8_zeta_beta.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from experiments import common

CASES = (  # label, zeta, beta
    ("a", 0.9, 1.2),
    ("b", 1.2, 1.2),
    ("c", 0.75, 0.8),
    ("d", 1.0, 0.8),
    ("Table 4.1", 1.1, 1.1 * 0.25),
)
SPEEDS = (19.15, 12.0)


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig4_8_zeta_beta", args)
    common.style()
    duration = 4.0 if run.quick else 60.0
    edge = 1.0 if run.quick else 2.0
    labels = [c[0] for c in CASES] * len(SPEEDS)
    zetas = np.array([c[1] for c in CASES] * len(SPEEDS))
    betas = np.array([c[2] for c in CASES] * len(SPEEDS))
    speeds = np.repeat(SPEEDS, len(CASES))

    rows, series = [], {}
    for sem in common.SEMANTICS:
        cfg = common.config("table4.1-sim3", {"numerics.duration_s": duration, "contact.depth_of_cut": sem})
        tr = common.run_batch(cfg, len(labels), zeta=zetas, gamma_mu=betas / zetas, omega_rad_s=speeds)
        for i, label in enumerate(labels):
            m = common.member(tr, i)
            row = {"case": label, "zeta": zetas[i], "gamma_mu": betas[i] / zetas[i], "beta": betas[i],
                   "E0_pa": (1 - betas[i]) * cfg.params.epsilon_pa, "omega0_rad_s": speeds[i], "semantics": sem,
                   "duration_s": duration}
            row.update(common.summary_row(m.summary, m.fault, cfg.settings))
            row["severity_first_2s"] = common.window_severity(m.t, m.omega, speeds[i], 0.0, edge)
            row["severity_last_2s"] = common.window_severity(m.t, m.omega, speeds[i], duration - edge, duration)
            w = m.t >= cfg.window_start_s
            row["d_std_mm"] = float(np.nanstd(m.depth_of_cut[w]) * 1e3)
            row["d_min_mm"] = float(np.nanmin(m.depth_of_cut[w]) * 1e3)
            rows.append(row)
            series[(label, speeds[i], sem)] = m
    summary = pd.DataFrame(rows)
    summary["max_abs_omega_surface_minus_delay_rad_s"] = [
        common.max_abs_diff(series[(r.case, r.omega0_rad_s, "surface")].omega,
                            series[(r.case, r.omega0_rad_s, "delay")].omega) for r in summary.itertuples()]
    run.csv("fig4_8_summary.csv", summary)

    ts = {"time_s": series[("a", SPEEDS[0], "surface")].t}
    for (label, omega0, sem), m in series.items():
        tag = label.replace(" ", "").replace(".", "")
        ts[f"omega_{tag}_{omega0:g}_{sem}_rad_s"] = m.omega
        ts[f"d_{tag}_{omega0:g}_{sem}_m"] = m.depth_of_cut
    run.csv("fig4_8_timeseries.csv", pd.DataFrame(ts).iloc[::20])  # every 20th sample (0.02 s)

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 4, figsize=(13, 9), sharex=True)
    for j, (label, zeta, beta) in enumerate(CASES[:4]):
        for k, omega0 in enumerate(SPEEDS):
            ax_w, ax_d = axes[2 * k, j], axes[2 * k + 1, j]
            for sem in common.SEMANTICS:
                m = series[(label, omega0, sem)]
                ax_w.plot(m.t, m.omega, common.LINESTYLES[sem],
                         lw=0.6, label=sem, zorder=common.ZORDER[sem])
                ax_d.plot(m.t, m.depth_of_cut * 1e3, common.LINESTYLES[sem],
                         lw=0.6, label=sem, zorder=common.ZORDER[sem])
            ax_w.axhline(omega0, color="k", ls=":", lw=0.6)
            ax_d.axhline(0, color="k", lw=0.5)
            ax_w.set_title(f"({label}) $\\zeta$ = {zeta:g}, $\\beta$ = {beta:g}, $\\Omega_o$ = {omega0:g} rad/s",
                           fontsize=9)
            if j == 0:
                ax_w.set_ylabel(r"$\Omega$ (rad/s)")
                ax_d.set_ylabel(r"$d$ (mm/rev)")
    for ax in axes[-1]:
        ax.set_xlabel("Time (s)")
    axes[0, 0].legend(loc="lower left")
    fig.suptitle("Fig. 4.8: influence of $\\zeta$ and $\\beta = \\gamma\\mu\\zeta$ (Table 4.1 base, "
                 "$\\gamma\\mu = \\beta/\\zeta$)")
    fig.tight_layout()
    run.png("fig4_8_zeta_beta.png", fig)

    cols = ["case", "zeta", "gamma_mu", "beta", "omega0_rad_s", "semantics", "rop_m_s", "tob_nm", "severity_first_2s",
            "severity_last_2s", "stick_fraction", "bit_bounce_fraction", "d_std_mm", "regime"]
    print(common.markdown_table(summary[cols]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
