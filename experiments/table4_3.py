"""Figure 4.7 and Table 4.3: wearflat length l_n against ROP.

The thesis prints average ROPs of 0.0303, 0.0242 and 0.0008 m/s for l_n = 0, 3.6 and 10.1 mm
(per cutter; total l = n l_n) but not the base parameters. Candidates run here: Table 4.1
sim 2 (21.28 rad/s), Table 4.1 sim 3 (19.15 rad/s) and the parameter block of Appendix A.1's
20-sim code (a = 0.10795 m, n = 3, eps = 70 MPa, zeta = 1.1, gamma mu = 0.9, sigma = 9 MPa,
M = 40 t, 19 rad/s, 60 kN). Each runs 20 s (the Table 4.1 preset duration) from the steady
start under both semantics, and sims 2/3 also from the rest start; l_n = 0 is run as
1e-9 m. ROP is taken two ways: over the second half (SPEC §6) and, as the thesis did ("from
the slope of the axial displacement in Figure 4.7b"), over the whole run. The static
columns are the closed form ROP = d0 Omega_o/2 pi with d0 = (WOB_o - a l sigma)/(zeta eps a),
and the l_n at which static drilling on that base gives the thesis's ROP.

Writes results/table4_3.csv (every candidate and l_n), results/table4_3_candidates.csv (the
mean absolute percent difference of each candidate) and results/fig4_7_wearflat.png (the
best candidate's Omega, U and d, as the thesis's Fig. 4.7 a-c).

    python experiments/table4_3.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from experiments import common

LN_MM = (0.0, 3.6, 10.1)
THESIS_ROP = (0.0303, 0.0242, 0.0008)
BASES = {
    "table4.1-sim2": ("table4.1-sim2", {}),
    "table4.1-sim3": ("table4.1-sim3", {}),
    "appendix-A.1": ("table4.1-sim2", common.APPENDIX_A1),
}


def static_rop(p, l_total):
    d0 = (p.wob_n - p.radius_m * l_total * p.sigma_pa) / (p.zeta * p.epsilon_pa * p.radius_m)
    return max(d0, 0.0) * p.omega_rad_s / (2 * np.pi)


def static_equivalent_ln_mm(p, blades, rop):
    d = 2 * np.pi * rop / p.omega_rad_s
    l_total = (p.wob_n - p.zeta * p.epsilon_pa * p.radius_m * d) / (p.radius_m * p.sigma_pa)
    return 1e3 * l_total / blades


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("table4_3", args)
    common.style()
    duration = 2.0 if run.quick else 20.0
    ln_m = np.maximum(np.asarray(LN_MM) * 1e-3, 1e-9)

    rows, series = [], {}
    for base, (preset, over) in BASES.items():
        starts = ("steady",) if base == "appendix-A.1" else ("steady", "rest")
        for start in starts:
            for sem in common.SEMANTICS:
                o = {**over, "numerics.duration_s": duration, "numerics.start": start, "contact.depth_of_cut": sem}
                if start == "rest":
                    o["numerics.history_cells"] = 256  # the rest start runs away (see fig4_2)
                cfg = common.config(preset, o)
                n = cfg.settings.blades
                tr = common.run_batch(cfg, len(ln_m), wearflat_length_m=n * ln_m)
                p = cfg.params
                for i, (ln, thesis) in enumerate(zip(LN_MM, THESIS_ROP)):
                    m = common.member(tr, i)
                    ok = np.isfinite(m.u)
                    whole = float(np.polyfit(m.t[ok], m.u[ok], 1)[0])
                    row = {"base": base, "start": start, "semantics": sem, "ln_mm": ln, "l_total_m": n * ln_m[i],
                           "omega0_rad_s": p.omega_rad_s, "wob0_n": p.wob_n, "duration_s": duration}
                    row.update(common.summary_row(m.summary, m.fault, cfg.settings))
                    row["rop_whole_run_m_s"] = whole
                    row["rop_static_m_s"] = static_rop(p, n * ln_m[i])
                    row["thesis_rop_m_s"] = thesis
                    row["pct_diff_window"] = float(common.pct(row["rop_m_s"], thesis))
                    row["pct_diff_whole_run"] = float(common.pct(whole, thesis))
                    row["pct_diff_static"] = float(common.pct(row["rop_static_m_s"], thesis))
                    row["static_equivalent_ln_mm"] = static_equivalent_ln_mm(p, n, thesis)
                    rows.append(row)
                    series[(base, start, sem, ln)] = m
    table = pd.DataFrame(rows)
    run.csv("table4_3.csv", table)

    # Ranking: the mean |% difference| over l_n = 0 and 3.6 mm. The 0.0008 m/s of l_n = 10.1 mm
    # is matched by no candidate (every steady run drills at 0.012-0.028 m/s there) and would
    # dominate any percentage; it is shown, with the RMS error in m/s over all three rows.
    cand = (table.assign(abs_window=table.pct_diff_window.abs(), abs_whole=table.pct_diff_whole_run.abs(),
                         abs_first_two=np.where(table.ln_mm < 10, table.pct_diff_whole_run.abs(), np.nan),
                         sq_err=(table.rop_whole_run_m_s - table.thesis_rop_m_s) ** 2)
            .groupby(["base", "start", "semantics"], sort=False)
            .agg(mean_abs_pct_whole_run_first_two=("abs_first_two", "mean"),
                 mean_abs_pct_whole_run=("abs_whole", "mean"), mean_abs_pct_window=("abs_window", "mean"),
                 rms_error_m_s=("sq_err", lambda s: float(np.sqrt(s.mean()))),
                 rop_0mm=("rop_whole_run_m_s", "first"), rop_10mm=("rop_whole_run_m_s", "last"),
                 faulted=("fault_time_s", lambda s: int(np.isfinite(s).sum())))
            .reset_index().sort_values("mean_abs_pct_whole_run_first_two", kind="stable"))
    run.csv("table4_3_candidates.csv", cand)
    best = cand.iloc[0]

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for k, ln in enumerate(LN_MM):
        m = series[(best.base, best.start, "surface", ln)]
        label = f"$l_n$ = {ln:g} mm"
        axes[0].plot(m.t, m.omega, color=f"C{k}", lw=0.7, label=label)
        axes[1].plot(m.t, m.u, color=f"C{k}", lw=0.9, label=label)
        axes[2].plot(m.t, m.depth_of_cut * 1e3, color=f"C{k}", lw=0.7, label=label)
    axes[0].set_ylabel(r"$\Omega$ (rad/s)")
    axes[1].set_ylabel(r"$U$ (m)")
    axes[2].set_ylabel(r"$d$ (mm/rev)")
    axes[2].set_xlabel("Time (s)")
    for ax, label in zip(axes, "abc"):
        common.panel_label(ax, f"({label})")
        ax.legend(loc="lower right")
    fig.suptitle(f"Fig. 4.7: bit wear on the {best.base} base ({best.start} start, surface)")
    run.png("fig4_7_wearflat.png", fig)

    show = table[(table.base == best.base) & (table.start == best.start)]
    print(common.markdown_table(show[["semantics", "ln_mm", "thesis_rop_m_s", "rop_m_s", "rop_whole_run_m_s",
                                      "rop_static_m_s", "pct_diff_whole_run", "stick_slip_severity",
                                      "static_equivalent_ln_mm"]]))
    print(common.markdown_table(cand))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
