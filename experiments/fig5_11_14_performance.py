"""Figures 5.11-5.14 and Tables 5.6-5.7: ROP and d against applied weight for the three tools.

Every row of Tables 5.6/5.7 (total applied weight, BHP, measured Omega; 23.95 gpm) is
simulated for the tool "none" (one rigid mass, Table 5.6), "rigid" (3e7 N/m, Table 5.7),
"single-strong" and "double-strong" (Table 5.2), from the steady start and from the rest
start, under both semantics, 10 s with the metrics over the last 5 s. Beside each row: the
static depth of cut d0 of Table 5.1's parameters (``drilljax.steady_depth_of_cut``),
which is what a simulation that ends in steady drilling returns, and the d the thesis's own
simulated ROP implies (2 pi ROP/Omega), which its printed d does not always equal.

Curves (Figs. 5.11-5.13): 23 weights over Table 5.5's range 1223.21-2295.37 N at the
1894.302 N row's 120 psi and 24.874 rad/s, each tool. Fig. 5.14 compares the tools. The rigid
tool's contact loss: a finer sweep (900-2300 N, 25 N steps, 100 and 120 psi) finds the lowest
weight at which the bit bounces. Sensitivity of the Table 5.7 rows to what the thesis does not
print: dt (1e-5 against 5e-6 s), the parasitic torsional elements k_p, r_p (x0.5, x2), Appendix
A's wearflat length l_n n = 0.00976 m, and the run length (1-20 s; the axial vibration grows
from the 1 % kick, so the window means depend on it).

Writes results/table5_6.csv, results/table5_7.csv, results/fig5_11_14_rows.csv,
results/fig5_11_14_sweep.csv, results/fig5_11_14_rigid_bounce.csv,
results/fig5_11_14_sensitivity.csv, results/fig5_11_14_duration.csv (+ _summary),
results/table5_6_7_summary.csv (mean absolute percent differences per table and model) and
results/fig5_11_rigid.png, fig5_12_single_strong.png,
fig5_13_double_strong.png, fig5_14_comparison.png, fig5_11_14_rigid_bounce.png.

    python experiments/fig5_11_14_performance.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from drilljax import TOOL_CONSTANTS, bit_rock_forces, hydraulic_force_n, steady_depth_of_cut
from experiments import common

TOOLS = ("none", "rigid", "single-strong", "double-strong")
SPRING_TOOLS = TOOLS[1:]
FLOW = 23.95


@jax.jit
def _static_d0_batch(p, weight, bhp, omega):
    def one(w, b, o):
        q = p._replace(applied_weight_n=w, bhp_psi=b, omega_rad_s=o)
        load = w - hydraulic_force_n(b, q.flow_gpm)
        return steady_depth_of_cut(q, load, q.rack_pinion_ns_m + q.seal_ns_m)[0]
    return jax.vmap(one)(weight, bhp, omega)


def static_d0(p, weight, bhp, omega):
    """Static depth of cut d0 [m] of Table 5.1's parameters (steady_depth_of_cut), elementwise."""
    w, b, o = np.broadcast_arrays(*(np.asarray(x, float) for x in (weight, bhp, omega)))
    p = common.to_numpy(jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), p))
    d = np.asarray(_static_d0_batch(p, jnp.asarray(w.ravel()), jnp.asarray(b.ravel()), jnp.asarray(o.ravel())))
    return d.reshape(w.shape) if w.ndim else float(d[0])


def rest_kick(p, weight, bhp, tool):
    """Initial acceleration of the bit in a rest start [m/s^2, down positive]: the held d0 gives the
    steady WOB (times S(0) = 0.82 for Omega = 0 and V = 0) at once, while a tool spring is still
    unloaded (x = 0), so the bottom mass alone takes it; with tool "none" both masses do, with W_top."""
    d0 = static_d0(p, weight, bhp, p.omega_rad_s)
    wob, _ = bit_rock_forces(p, d0, 0.0, 0.0)
    f_hyd = float(hydraulic_force_n(bhp, p.flow_gpm))
    if tool == "none":
        return (weight - f_hyd - float(wob)) / (p.mass_top_kg + p.mass_bottom_kg)
    return (p.weight_bottom_n - f_hyd - float(wob)) / p.mass_bottom_kg


def simulate_points(tool_cfgs, weights, bhps, omegas, *, start, semantics, duration, extra=None):
    """Summaries of every (tool, point): dict tool -> list of summary rows."""
    out = {}
    spring = [t for t in tool_cfgs if t != "none"]
    over = {"numerics.duration_s": duration, "numerics.start": start, "contact.depth_of_cut": semantics,
            **(extra or {})}
    n = len(weights)
    if spring:
        cfg = common.config("lab-rigid", over)
        ks = np.repeat([TOOL_CONSTANTS[t][0] for t in spring], n)
        s, f = common.run_batch(cfg, ks.size, summary_only=True, tool_stiffness_n_m=ks,
                                applied_weight_n=np.tile(weights, len(spring)), bhp_psi=np.tile(bhps, len(spring)),
                                omega_rad_s=np.tile(omegas, len(spring)))
        for j, tool in enumerate(spring):
            out[tool] = [common.summary_row(s, f, cfg.settings, j * n + i) for i in range(n)]
    if "none" in tool_cfgs:
        cfg = common.config("lab-none", over)
        s, f = common.run_batch(cfg, n, summary_only=True, applied_weight_n=weights, bhp_psi=bhps, omega_rad_s=omegas)
        out["none"] = [common.summary_row(s, f, cfg.settings, i) for i in range(n)]
    return out


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig5_11_14_performance", args)
    common.style()
    duration = 1.0 if run.quick else 10.0
    t7 = common.read_thesis_table("table_5_7.csv")
    t6 = common.read_thesis_table("table_5_6.csv")
    W, P, O = (t7[c].to_numpy(float) for c in ("total_applied_weight_n", "bhp_psi", "omega_rad_s"))
    p = common.config("lab-rigid").params

    # ---- every table row, every tool, both starts and semantics
    # Quick mode (CI) skips the rest start and sizes every batch like the table's (6 points, or 18
    # for the rigid-only sweep) so that the compiled functions are reused.
    starts = ("steady",) if run.quick else ("steady", "rest")
    rows = []
    for start in starts:
        for sem in common.SEMANTICS:
            res = simulate_points(TOOLS, W, P, O, start=start, semantics=sem, duration=duration)
            for tool in TOOLS:
                for i in range(len(W)):
                    r = res[tool][i]
                    rows.append({"tool": tool, "start": start, "semantics": sem, "row": i + 1,
                                 "total_applied_weight_n": W[i], "bhp_psi": P[i], "omega_rad_s": O[i],
                                 "rop_mm_s": r["rop_m_s"] * 1e3, "d_mm": r["depth_of_cut_m"] * 1e3,
                                 "static_d0_mm": static_d0(p, W[i], P[i], O[i]) * 1e3,
                                 "static_rop_mm_s": static_d0(p, W[i], P[i], O[i]) * O[i] / (2 * np.pi) * 1e3,
                                 "bit_bounce_fraction": r["bit_bounce_fraction"], "regime": r["regime"],
                                 "wob_n": r["wob_n"], "tob_nm": r["tob_nm"],
                                 "rest_start_bit_accel_m_s2":
                                     rest_kick(p, W[i], P[i], tool) if start == "rest" else np.nan,
                                 "duration_s": duration})
    allrows = pd.DataFrame(rows)
    run.csv("fig5_11_14_rows.csv", allrows)

    def thesis_table(thesis, tool):
        out = []
        for _, t in thesis.iterrows():
            i = int(np.flatnonzero(np.isclose(W, t.total_applied_weight_n))[0])
            for start in starts:
                for sem in common.SEMANTICS:
                    r = allrows[(allrows.tool == tool) & (allrows.start == start) & (allrows.semantics == sem)
                                & (allrows.row == i + 1)].iloc[0]
                    out.append({
                        "total_applied_weight_n": t.total_applied_weight_n, "bhp_psi": t.bhp_psi,
                        "omega_rad_s": t.omega_rad_s, "tool": tool, "start": start, "semantics": sem,
                        "measured_rop_mm_s": t.measured_rop_mm_s, "measured_d_mm": t.measured_d_mm,
                        "thesis_sim_rop_mm_s": t.simulated_rop_mm_s, "thesis_sim_d_mm": t.simulated_d_mm,
                        "thesis_sim_d_from_rop_mm": 2 * np.pi * t.simulated_rop_mm_s / t.omega_rad_s,
                        "ours_rop_mm_s": r.rop_mm_s, "ours_d_mm": r.d_mm, "static_d0_mm": r.static_d0_mm,
                        "static_rop_mm_s": r.static_rop_mm_s, "bit_bounce_fraction": r.bit_bounce_fraction,
                        "regime": r.regime,
                        "pct_rop_vs_thesis_sim": float(common.pct(r.rop_mm_s, t.simulated_rop_mm_s)),
                        "pct_d_vs_thesis_sim": float(common.pct(r.d_mm, t.simulated_d_mm)),
                        "pct_static_d0_vs_thesis_sim": float(common.pct(r.static_d0_mm, t.simulated_d_mm)),
                        "pct_rop_vs_measured": float(common.pct(r.rop_mm_s, t.measured_rop_mm_s)),
                        "pct_d_vs_measured": float(common.pct(r.d_mm, t.measured_d_mm)),
                        "pct_thesis_sim_d_vs_measured": float(common.pct(t.simulated_d_mm, t.measured_d_mm)),
                    })
        return pd.DataFrame(out)

    tab6 = thesis_table(t6, "none")
    tab7 = thesis_table(t7, "rigid")
    run.csv("table5_6.csv", tab6)
    run.csv("table5_7.csv", tab7)

    # ---- curves over Table 5.5's weight range
    n_sweep = len(W) if run.quick else 23
    sw = np.linspace(1223.21, 2295.37, n_sweep)
    bhp_sweep, omega_sweep = 120.0, 24.874
    sweep_rows = []
    for sem in common.SEMANTICS:
        res = simulate_points(TOOLS, sw, np.full(n_sweep, bhp_sweep), np.full(n_sweep, omega_sweep), start="steady",
                              semantics=sem, duration=duration)
        for tool in TOOLS:
            for i, w in enumerate(sw):
                r = res[tool][i]
                sweep_rows.append({"tool": tool, "semantics": sem, "total_applied_weight_n": w, "bhp_psi": bhp_sweep,
                                   "omega_rad_s": omega_sweep, "rop_mm_s": r["rop_m_s"] * 1e3,
                                   "d_mm": r["depth_of_cut_m"] * 1e3,
                                   "static_d0_mm": static_d0(p, w, bhp_sweep, omega_sweep) * 1e3,
                                   "bit_bounce_fraction": r["bit_bounce_fraction"], "regime": r["regime"]})
    sweep = pd.DataFrame(sweep_rows)
    run.csv("fig5_11_14_sweep.csv", sweep)

    # ---- the rigid tool's contact loss
    fine = np.linspace(900.0, 2300.0, 3 * len(W)) if run.quick else np.arange(900.0, 2300.0 + 1, 25.0)
    bounce_rows = []
    for sem in common.SEMANTICS:
        for bhp in (100.0, 120.0):
            res = simulate_points(("rigid",), fine, np.full(fine.size, bhp), np.full(fine.size, 24.874), start="steady",
                                  semantics=sem, duration=duration)
            for i, w in enumerate(fine):
                r = res["rigid"][i]
                bounce_rows.append({"semantics": sem, "bhp_psi": bhp, "omega_rad_s": 24.874,
                                    "total_applied_weight_n": w, "rop_mm_s": r["rop_m_s"] * 1e3,
                                    "d_mm": r["depth_of_cut_m"] * 1e3,
                                    "static_d0_mm": static_d0(p, w, bhp, 24.874) * 1e3,
                                    "bit_bounce_fraction": r["bit_bounce_fraction"], "regime": r["regime"]})
    bounce = pd.DataFrame(bounce_rows)
    thresholds = []
    for (sem, bhp), g in bounce.groupby(["semantics", "bhp_psi"]):
        g = g.sort_values("total_applied_weight_n")
        cutting = g[g.static_d0_mm > 0]
        bouncing = g[g.bit_bounce_fraction > 0]
        thresholds.append({"semantics": sem, "bhp_psi": bhp,
                           "first_cutting_weight_n": float(cutting.total_applied_weight_n.min())
                           if len(cutting) else np.nan,
                           "first_bounce_weight_n": float(bouncing.total_applied_weight_n.min())
                           if len(bouncing) else np.nan,
                           "last_contact_weight_n": float(g[(g.bit_bounce_fraction == 0)
                                                            & (g.total_applied_weight_n
                                                               < (bouncing.total_applied_weight_n.min()
                                                                  if len(bouncing) else np.inf))]
                                                          .total_applied_weight_n.max()),
                           "bouncing_points": int(len(bouncing)), "points": int(len(g))})
    thresholds = pd.DataFrame(thresholds)
    bounce = bounce.merge(thresholds, on=["semantics", "bhp_psi"])
    run.csv("fig5_11_14_rigid_bounce.csv", bounce)

    # ---- sensitivity of the Table 5.7 rows to dt and the parasitic elements (rigid, steady, surface)
    sens_rows = []
    # dt below 3.9e-7 s resolves the friction contact band (drilljax.
    # friction_band_dt_limit_s): the rigid tool's 300 Hz chatter passes V = 0 every cycle.
    variants = [("reference", {}, {}), ("dt = 5e-6 s", {"numerics.dt_s": 5e-6}, {}),
                ("dt = 1e-6 s", {"numerics.dt_s": 1e-6, "numerics.save_every": 1000}, {}),
                ("dt = 2.5e-7 s", {"numerics.dt_s": 2.5e-7, "numerics.save_every": 4000}, {})]
    for name, field, scale in (("k_p", "parasitic_stiffness_nm_rad", 0.5), ("k_p", "parasitic_stiffness_nm_rad", 2.0),
                               ("r_p", "parasitic_damping_nms_rad", 0.5), ("r_p", "parasitic_damping_nms_rad", 2.0),
                               ("l (Appendix A's l_n n = 0.00976 m)", "wearflat_length_m", 2.0)):
        label = name if name.startswith("l ") else f"{name} x{scale:g}"
        variants.append((label, {}, {field: getattr(p, field) * scale}))
    for name, over, fields in variants:
        cfg = common.config("lab-rigid", {"numerics.duration_s": duration, **over})
        s, f = common.run_batch(cfg, len(W), summary_only=True, applied_weight_n=W, bhp_psi=P, omega_rad_s=O,
                                **{k: np.full(len(W), v) for k, v in fields.items()})
        for i in range(len(W)):
            r = common.summary_row(s, f, cfg.settings, i)
            sens_rows.append({"variant": name, "row": i + 1, "total_applied_weight_n": W[i],
                              "rop_mm_s": r["rop_m_s"] * 1e3, "d_mm": r["depth_of_cut_m"] * 1e3,
                              "bit_bounce_fraction": r["bit_bounce_fraction"], "regime": r["regime"]})
    sens = pd.DataFrame(sens_rows)
    ref = sens[sens.variant == "reference"].set_index("row")["d_mm"]
    sens["pct_d_vs_reference"] = [float(common.pct(r.d_mm, ref[r.row])) for r in sens.itertuples()]
    sens["thesis_sim_d_mm"] = [float(t7.simulated_d_mm.iloc[r.row - 1]) for r in sens.itertuples()]
    sens["pct_d_vs_thesis_sim"] = common.pct(sens.d_mm, sens.thesis_sim_d_mm)
    run.csv("fig5_11_14_sensitivity.csv", sens)

    # ---- how long the run is: the axial vibration grows from the 1 % kick, so the window means
    # depend on the duration (window = second half), which the thesis does not print.
    dur_rows = []
    for dur in ((0.5, 1.0) if run.quick else (0.5, 1.0, 2.0, 4.0, 6.0, 10.0, 20.0)):
        res = simulate_points(("none", "rigid"), W, P, O, start="steady", semantics="surface", duration=dur)
        for tool, thesis in (("none", t6), ("rigid", t7)):
            for i in range(len(W)):
                hit = np.flatnonzero(np.isclose(thesis.total_applied_weight_n, W[i]))
                r = res[tool][i]
                dur_rows.append({"tool": tool, "duration_s": dur, "row": i + 1, "total_applied_weight_n": W[i],
                                 "d_mm": r["depth_of_cut_m"] * 1e3, "rop_mm_s": r["rop_m_s"] * 1e3,
                                 "bit_bounce_fraction": r["bit_bounce_fraction"],
                                 "thesis_sim_d_mm": float(thesis.simulated_d_mm.iloc[hit[0]]) if hit.size else np.nan,
                                 "measured_d_mm": float(thesis.measured_d_mm.iloc[hit[0]]) if hit.size else np.nan})
    durs = pd.DataFrame(dur_rows)
    durs["pct_d_vs_thesis_sim"] = common.pct(durs.d_mm, durs.thesis_sim_d_mm)
    durs["abs_pct_d_vs_thesis_sim"] = durs.pct_d_vs_thesis_sim.abs()
    durs["pct_d_vs_measured"] = common.pct(durs.d_mm, durs.measured_d_mm)
    durs["abs_pct_d_vs_measured"] = durs.pct_d_vs_measured.abs()
    run.csv("fig5_11_14_duration.csv", durs)
    dur_summary = (durs.dropna(subset=["thesis_sim_d_mm"]).groupby(["tool", "duration_s"])
                   .agg(mean_abs_pct_d_vs_thesis_sim=("abs_pct_d_vs_thesis_sim", "mean"),
                        mean_abs_pct_d_vs_measured=("abs_pct_d_vs_measured", "mean"),
                        rows=("row", "size")).reset_index())
    run.csv("fig5_11_14_duration_summary.csv", dur_summary)

    # ---- Tables 5.6/5.7 in one line each: mean absolute percent differences over the rows
    summ = []
    for table, thesis, tab, tool in (("5.6", t6, tab6, "none"), ("5.7", t7, tab7, "rigid")):
        first = tab.drop_duplicates("total_applied_weight_n")
        meas_rop, meas_d = first.measured_rop_mm_s.values, first.measured_d_mm.values
        sim_rop, sim_d = first.thesis_sim_rop_mm_s.values, first.thesis_sim_d_mm.values
        models = [("thesis simulation (printed % column)", thesis.rop_abs_difference_pct.values,
                   thesis.d_abs_difference_pct.values, None, None),
                  ("thesis simulation (recomputed)", np.abs(common.pct(sim_rop, meas_rop)),
                   np.abs(common.pct(sim_d, meas_d)), np.zeros(len(first)), np.zeros(len(first))),
                  ("static drilling d0 (Table 5.1)", np.abs(common.pct(first.static_rop_mm_s, meas_rop)),
                   np.abs(common.pct(first.static_d0_mm, meas_d)),
                   np.abs(common.pct(first.static_rop_mm_s, sim_rop)), np.abs(common.pct(first.static_d0_mm, sim_d)))]
        for (start, sem), g in tab.groupby(["start", "semantics"], sort=False):
            models.append((f"drilljax {tool}, {start} start, {sem}, {duration:g} s",
                           np.abs(common.pct(g.ours_rop_mm_s, g.measured_rop_mm_s)),
                           np.abs(common.pct(g.ours_d_mm, g.measured_d_mm)),
                           np.abs(common.pct(g.ours_rop_mm_s, g.thesis_sim_rop_mm_s)),
                           np.abs(common.pct(g.ours_d_mm, g.thesis_sim_d_mm))))
        for dur, g in durs[(durs.tool == tool)].dropna(subset=["thesis_sim_d_mm"]).groupby("duration_s"):
            models.append((f"drilljax {tool}, steady start, surface, {dur:g} s", None,
                           np.abs(g.pct_d_vs_measured.values), None, np.abs(g.pct_d_vs_thesis_sim.values)))
        for name, rop_m, d_m, rop_s, d_s in models:
            mean = lambda x: float(np.mean(x)) if x is not None else np.nan  # noqa: E731
            summ.append({"table": table, "model": name, "rows": len(first),
                         "rop_mean_abs_pct_vs_measured": mean(rop_m), "d_mean_abs_pct_vs_measured": mean(d_m),
                         "rop_mean_abs_pct_vs_thesis_sim": mean(rop_s), "d_mean_abs_pct_vs_thesis_sim": mean(d_s)})
    summ = pd.DataFrame(summ)
    run.csv("table5_6_7_summary.csv", summ)

    # ---- figures
    import matplotlib.pyplot as plt

    measured = pd.concat([t6.assign(table="5.6"), t7.assign(table="5.7")]).drop_duplicates("total_applied_weight_n")
    for fig_name, tool, caption in (("fig5_11_rigid.png", "rigid", "Fig. 5.11: rigid configuration"),
                                    ("fig5_12_single_strong.png", "single-strong",
                                     "Fig. 5.12: single strong configuration"),
                                    ("fig5_13_double_strong.png", "double-strong",
                                     "Fig. 5.13: double strong configuration")):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        for ax, key, ylab, mkey, skey, ylim in ((axes[0], "d_mm", "Depth of cut d (mm/rev)", "measured_d_mm",
                                                 "simulated_d_mm", (-0.25, 1.6)),
                                                (axes[1], "rop_mm_s", "ROP (mm/s)", "measured_rop_mm_s",
                                                 "simulated_rop_mm_s", (-1.0, 6.5))):
            for sem, color in zip(common.SEMANTICS, ("C0", "C1")):
                g = sweep[(sweep.tool == tool) & (sweep.semantics == sem)]
                ax.plot(g.total_applied_weight_n, g[key], common.LINESTYLES[sem], marker="o", ms=3, lw=0.9,
                        color=color, label=f"drilljax, {sem} (120 psi, 24.874 rad/s)")
                rr = allrows[(allrows.tool == tool) & (allrows.semantics == sem) & (allrows.start == "steady")]
                ax.plot(rr.total_applied_weight_n, rr[key], "^" if sem == "surface" else "v", ms=6, mfc="none",
                        color=color, label=f"drilljax at the Table 5.7 conditions, {sem}")
                off = int(((g[key] < ylim[0]) | (g[key] > ylim[1])).sum())
                if off:
                    ax.text(0.98, 0.04 + 0.06 * (sem == "delay"), f"{sem}: {off} points off scale",
                            transform=ax.transAxes, ha="right", fontsize=7, color=color)
            g = sweep[(sweep.tool == tool) & (sweep.semantics == "surface")]
            stat = g.static_d0_mm if key == "d_mm" else g.static_d0_mm * g.omega_rad_s / (2 * np.pi)
            ax.plot(g.total_applied_weight_n, stat, "k:", lw=1, label="static drilling (Table 5.1)")
            if tool == "rigid":
                ax.plot(measured.total_applied_weight_n, measured[mkey], "ks", ms=5, label="measured (Tables 5.6-5.7)")
                ax.plot(t7.total_applied_weight_n, t7[skey], "rx", ms=6, label="thesis simulation (Table 5.7)")
            ax.set_ylim(*ylim)
            ax.set_xlabel("Total applied weight (N)")
            ax.set_ylabel(ylab)
        axes[0].legend(fontsize=6.5, loc="upper left")
        axes[0].set_title("(a) Depth of cut")
        axes[1].set_title("(b) ROP")
        note = "" if tool == "rigid" else " (the thesis's measured points for this tool are not printed)"
        fig.suptitle(caption + note)
        fig.tight_layout()
        run.png(fig_name, fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    axes[0].plot(measured.total_applied_weight_n, measured.measured_d_mm, "ks", label="rigid (Tables 5.6-5.7)")
    axes[0].set_title("(a) experimental: only the rigid tool's points are printed")
    for k, tool in enumerate(TOOLS):
        g = sweep[(sweep.tool == tool) & (sweep.semantics == "surface")]
        axes[1].plot(g.total_applied_weight_n, g.d_mm, "o-", ms=3, color=f"C{k}", label=f"{tool}")
    axes[1].set_ylim(-0.25, 1.6)
    g = sweep[(sweep.tool == "rigid") & (sweep.semantics == "surface")]
    axes[1].plot(g.total_applied_weight_n, g.static_d0_mm, "k:", label="static drilling")
    axes[1].set_title("(b) simulation (surface, 120 psi, 24.874 rad/s)")
    for ax in axes:
        ax.set_xlabel("Total applied weight (N)")
        ax.set_ylabel("Depth of cut d (mm/rev)")
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 5.14: comparison of the tool configurations")
    fig.tight_layout()
    run.png("fig5_14_comparison.png", fig)

    fig, axes = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for k, ((sem, bhp), g) in enumerate(bounce.groupby(["semantics", "bhp_psi"])):
        style = common.LINESTYLES[sem]
        axes[0].plot(g.total_applied_weight_n, g.d_mm, style, color=f"C{k}", label=f"{sem}, {bhp:g} psi")
        axes[1].plot(g.total_applied_weight_n, g.bit_bounce_fraction, style, color=f"C{k}",
                     label=f"{sem}, {bhp:g} psi")
    for _, g in bounce[bounce.semantics == "surface"].groupby("bhp_psi"):
        axes[0].plot(g.total_applied_weight_n, g.static_d0_mm, ":", color="k", lw=0.8)
    axes[0].set_ylabel("d (mm/rev)")
    axes[0].set_ylim(-1.0, 2.0)
    axes[1].set_ylabel("fraction of time with d ≤ 0")
    axes[1].set_xlabel("Total applied weight (N)")
    axes[0].legend(fontsize=7)
    fig.suptitle("Rigid tool (3e7 N/m): contact loss against applied weight (24.874 rad/s); dotted: static d0")
    run.png("fig5_11_14_rigid_bounce.png", fig)

    show = ["total_applied_weight_n", "start", "semantics", "measured_rop_mm_s", "thesis_sim_rop_mm_s", "ours_rop_mm_s",
            "pct_rop_vs_thesis_sim", "measured_d_mm", "thesis_sim_d_mm", "thesis_sim_d_from_rop_mm", "static_d0_mm",
            "ours_d_mm", "pct_d_vs_thesis_sim", "pct_static_d0_vs_thesis_sim", "bit_bounce_fraction"]
    print(common.markdown_table(tab6[show]))
    print(common.markdown_table(tab7[show]))
    print(common.markdown_table(thresholds))
    print(common.markdown_table(dur_summary))
    print(common.markdown_table(summ))
    print(common.markdown_table(sens.groupby("variant", sort=False).agg(
        mean_abs_pct_d_vs_reference=("pct_d_vs_reference", lambda x: float(np.abs(x).mean()))).reset_index()))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
