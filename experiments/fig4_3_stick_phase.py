"""Figure 4.3: angular and axial velocity during stick phases.

The thesis zooms into the stick phases of Table 4.1 sim 3 (19.15 rad/s). In drilljax sim 3
does not reach stick-slip from the steady start (its oscillation saturates near 17 %, see
fig4_2 and fig4_9_10), so the zoom is taken on the Table 4.1 base at Omega_o = 10 rad/s, the
stick-slip case of the README, with sim 3 itself run alongside for reference. Both
depth-of-cut semantics.

Quantifies the thesis's description ("when the bit sticks all the energy from the torsional
motion is transferred to the axial motion and bit-bounce is developed"): the fraction of
stuck samples with d <= 0 against that of rolling samples, and the peak speed of each slip.

Writes results/fig4_3_summary.csv, results/fig4_3_zoom.csv (Omega, V, d, TOB in the zoom
window) and results/fig4_3_stick_phase.png.

    python experiments/fig4_3_stick_phase.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from experiments import common

CASES = (("table4.1-sim3", 19.15), ("stick-slip case", 10.0))
STICK = 0.05  # Omega <= 0.05 Omega_o (SPEC §6)


def zoom_window(t, omega, omega0, after_s, length_s):
    """[start, stop) around the first stick phase after ``after_s`` (or the last ``length_s``)."""
    stuck = np.flatnonzero((omega <= STICK * omega0) & (t >= after_s))
    if stuck.size == 0:
        return t[-1] - length_s, t[-1]
    start = max(t[stuck[0]] - 0.25 * length_s, 0.0)
    return start, start + length_s


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig4_3_stick_phase", args)
    common.style()
    duration = 8.0 if run.quick else 40.0
    after = 2.0 if run.quick else 20.0
    length = 2.0 if run.quick else 6.0

    rows, zooms = [], {}
    for sem in common.SEMANTICS:
        cfg = common.config("table4.1-sim3", {"numerics.duration_s": duration, "contact.depth_of_cut": sem,
                                              "numerics.save_every": 10})
        tr = common.run_batch(cfg, len(CASES), omega_rad_s=[o for _, o in CASES])
        for i, (name, omega0) in enumerate(CASES):
            m = common.member(tr, i)
            t, om, d, v = m.t, m.omega, m.depth_of_cut, m.v
            w = t >= cfg.window_start_s
            stuck = (om <= STICK * omega0) & w
            rolling = (om > STICK * omega0) & w
            row = {"case": name, "omega0_rad_s": omega0, "semantics": sem, "duration_s": duration}
            row.update(common.summary_row(m.summary, m.fault, cfg.settings))
            row["bounce_fraction_while_stuck"] = float((d[stuck] <= 0).mean()) if stuck.any() else np.nan
            row["bounce_fraction_while_rolling"] = float((d[rolling] <= 0).mean()) if rolling.any() else np.nan
            row["mean_abs_v_stuck_mm_s"] = float(np.abs(v[stuck]).mean() * 1e3) if stuck.any() else np.nan
            row["mean_abs_v_rolling_mm_s"] = float(np.abs(v[rolling]).mean() * 1e3) if rolling.any() else np.nan
            row["mean_tob_stuck_nm"] = float(m.tob[stuck].mean()) if stuck.any() else np.nan
            # Slip peaks: max Omega between consecutive stick phases in the window.
            edges = np.flatnonzero(np.diff(stuck.astype(int)) == -1)
            peaks = []
            for a, b in zip(edges[:-1], edges[1:]):
                peaks.append(float(om[a:b].max()))
            row["n_slips"] = len(peaks)
            row["slip_peak_mean_rad_s"] = float(np.mean(peaks)) if peaks else np.nan
            row["slip_peak_max_rad_s"] = float(np.max(peaks)) if peaks else np.nan
            start, stop = zoom_window(t, om, omega0, after, length)
            row["zoom_start_s"], row["zoom_stop_s"] = start, stop
            rows.append(row)
            z = (t >= start) & (t < stop)
            zooms[(name, sem)] = pd.DataFrame({"case": name, "semantics": sem, "time_s": t[z], "omega_rad_s": om[z],
                                               "v_m_s": v[z], "depth_of_cut_m": d[z], "tob_nm": m.tob[z],
                                               "wob_n": m.wob[z]})
    summary = pd.DataFrame(rows)
    run.csv("fig4_3_summary.csv", summary)
    run.csv("fig4_3_zoom.csv", pd.concat([z for (case, _), z in zooms.items() if case == CASES[1][0]],
                                         ignore_index=True).iloc[::5])  # the plotted case, every 5th sample

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex="col")
    for col, sem in enumerate(common.SEMANTICS):
        z = zooms[("stick-slip case", sem)]
        stuck = z.omega_rad_s.values <= STICK * CASES[1][1]
        axes[0, col].plot(z.time_s, z.omega_rad_s, color="C0")
        axes[0, col].set_ylabel(r"$\Omega$ (rad/s)")
        axes[1, col].plot(z.time_s, z.v_m_s * 1e3, color="C1")
        axes[1, col].set_ylabel(r"$V$ (mm/s)")
        axes[2, col].plot(z.time_s, z.depth_of_cut_m * 1e3, color="C2")
        axes[2, col].axhline(0, color="k", lw=0.5)
        axes[2, col].set_ylabel(r"$d$ (mm/rev)")
        axes[2, col].set_xlabel("Time (s)")
        for ax in axes[:, col]:
            ymin, ymax = ax.get_ylim()
            ax.fill_between(z.time_s, ymin, ymax, where=stuck, color="0.85", zorder=0, step="mid",
                            label="stuck ($\\Omega \\leq 0.05\\,\\Omega_o$)")
            ax.set_ylim(ymin, ymax)
        axes[0, col].set_title(f"{sem}: Table 4.1 base, $\\Omega_o$ = {CASES[1][1]:g} rad/s")
        axes[0, col].legend(loc="upper right")
    fig.suptitle("Fig. 4.3: angular and axial velocity during stick phases")
    fig.tight_layout()
    run.png("fig4_3_stick_phase.png", fig)

    cols = ["case", "semantics", "rop_m_s", "stick_fraction", "bit_bounce_fraction", "bounce_fraction_while_stuck",
            "bounce_fraction_while_rolling", "mean_abs_v_stuck_mm_s", "mean_abs_v_rolling_mm_s", "mean_tob_stuck_nm",
            "n_slips", "slip_peak_mean_rad_s", "slip_peak_max_rad_s"]
    print(common.markdown_table(summary[cols]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
