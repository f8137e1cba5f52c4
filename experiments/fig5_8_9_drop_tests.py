"""Figures 5.8-5.9: drop tests of the lab rig (rack-pinion and cell-seal resistances).

Drop test 1 (Fig. 5.8): the motor head alone falls on the rack, M_top V' = W_top - R_rp V, with
Table 5.1's W_top = 362.47 N (head, swivel, top of the tool; no plates), M_top = 36.95 kg and
R_rp = 170 N s/m. Drop test 2 (Fig. 5.9): the whole string with the drill pipe in the cell seal
(variant-2 axial equations with WOB = 0, pump off), R_seal = 750 N s/m, for each tool of
Table 5.2. ``drilljax.simulate_drop``, dt = 1e-5 s, from rest.

The thesis plots the LPT record and the tuned simulation; the records are not printed. Shown
instead: the simulated curves at the tuned values, the same with R_rp or R_seal changed by
+-20 % (how sharply a record pins the value down), and one synthetic record with the
0.2 mm position noise of identification.synthetic. The summary compares the simulated
terminal speed and time constant with the closed forms W/R and M/R.

Writes results/fig5_8_9_drops.csv (time series), results/fig5_8_9_summary.csv and
results/fig5_8_9_drop_tests.png.

    python experiments/fig5_8_9_drop_tests.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from drilljax import simulate_drop
from experiments import common
from identification.synthetic import SensorNoise

W_TOP, W_BOT = 362.47, 84.06
SCALES = (0.8, 1.0, 1.2)


def drop(params, kind, duration, dt, save_every, rigid=False):
    t, x = simulate_drop(params, kind=kind, dt_s=dt, n_steps=round(duration / dt), save_every=save_every,
                         rigid_coupling=rigid)
    return np.asarray(t), np.asarray(x)


def fit_exponential(t, x):
    """Terminal speed and time constant of x = v_inf (t - tau (1 - exp(-t/tau))), from the late slope."""
    n = max(5, t.size // 10)
    v_inf = float(np.polyfit(t[-n:], x[-n:], 1)[0])
    intercept = float(np.polyfit(t[-n:], x[-n:], 1)[1])
    return v_inf, -intercept / v_inf


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig5_8_9_drop_tests", args)
    common.style()
    dt = 1e-5
    # Long enough for the closed-form terminal speed (7 and 10 time constants M/R).
    durations = {"head": 0.2, "string": 0.1} if run.quick else {"head": 1.5, "string": 0.5}
    save_every = 100
    rng = np.random.default_rng(0)
    noise = SensorNoise().drop_position_m

    series, rows = {}, []
    for tool in ("single-strong", "double-strong", "rigid", "none"):
        cfg = common.config(f"lab-{tool}", {"operation.applied_weight_n": W_TOP + W_BOT})
        p = cfg.params
        rigid = cfg.settings.rigid_coupling
        kinds = ("head", "string") if tool == "single-strong" else ("string",)
        for kind in kinds:
            name = "rack_pinion_ns_m" if kind == "head" else "seal_ns_m"
            for s in SCALES:
                q = p._replace(**{name: getattr(p, name) * s})
                duration = durations[kind]
                t, x = drop(q, kind, duration, dt, save_every, rigid)
                series[(kind, tool, s)] = (t, x)
                mass = q.mass_top_kg if kind == "head" else q.mass_top_kg + q.mass_bottom_kg
                weight = W_TOP if kind == "head" else W_TOP + W_BOT
                resistance = q.rack_pinion_ns_m if kind == "head" else q.rack_pinion_ns_m + q.seal_ns_m
                v_sim, tau_sim = fit_exponential(t, x)
                rows.append({"drop": "1 (head)" if kind == "head" else "2 (string)", "tool": tool, "kind": kind,
                             "resistance_scale": s, "rack_pinion_ns_m": q.rack_pinion_ns_m, "seal_ns_m": q.seal_ns_m,
                             "moving_mass_kg": mass, "weight_n": weight,
                             "terminal_speed_closed_form_m_s": weight / resistance,
                             "terminal_speed_simulated_m_s": v_sim,
                             "time_constant_closed_form_s": mass / resistance, "time_constant_simulated_s": tau_sim,
                             "position_at_end_mm": float(x[-1] * 1e3), "duration_s": duration})
    summary = pd.DataFrame(rows)
    base = summary[summary.resistance_scale == 1.0].set_index(["kind", "tool"])["position_at_end_mm"]
    summary["end_position_change_pct"] = [float(common.pct(r.position_at_end_mm, base[(r.kind, r.tool)]))
                                          for r in summary.itertuples()]
    summary["pct_terminal_speed_sim_vs_closed_form"] = common.pct(summary.terminal_speed_simulated_m_s,
                                                                  summary.terminal_speed_closed_form_m_s)
    summary["pct_time_constant_sim_vs_closed_form"] = common.pct(summary.time_constant_simulated_s,
                                                                 summary.time_constant_closed_form_s)
    run.csv("fig5_8_9_summary.csv", summary)

    frames = []
    for (kind, tool, s), (t, x) in series.items():
        frames.append(pd.DataFrame({"kind": kind, "tool": tool, "resistance_scale": s, "time_s": t,
                                    "position_m": x}))
    t, x = series[("head", "single-strong", 1.0)]
    synth_head = x + rng.normal(0, noise, x.size)
    t2, x2 = series[("string", "single-strong", 1.0)]
    synth_string = x2 + rng.normal(0, noise, x2.size)
    synth_head[0] = synth_string[0] = 0.0
    frames.append(pd.DataFrame({"kind": "head", "tool": "synthetic record", "resistance_scale": 1.0, "time_s": t,
                                "position_m": synth_head}))
    frames.append(pd.DataFrame({"kind": "string", "tool": "synthetic record", "resistance_scale": 1.0, "time_s": t2,
                                "position_m": synth_string}))
    run.csv("fig5_8_9_drops.csv", pd.concat(frames, ignore_index=True))

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, kind, rname, synth, title in (
            (axes[0], "head", "R$_{RP}$", synth_head, "Fig. 5.8: motor head, drop test 1"),
            (axes[1], "string", "R$_{seal}$", synth_string, "Fig. 5.9: bit, drop test 2 (single strong)")):
        tt, _ = series[(kind, "single-strong", 1.0)]
        ax.plot(tt, synth * 1e3, ".", ms=2, color="0.6", label="synthetic record (0.2 mm noise)")
        for s, style in zip(SCALES, (":", "-", "--")):
            tt, xx = series[(kind, "single-strong", s)]
            value = (170.0 if kind == "head" else 750.0) * s
            ax.plot(tt, xx * 1e3, style, color="C0" if s == 1 else "C3", lw=1.1 if s == 1 else 0.8,
                    label=f"simulation, {rname} = {value:g} N·s/m")
        if kind == "string":
            for tool, c in (("double-strong", "C2"), ("rigid", "C4")):
                tt, xx = series[(kind, tool, 1.0)]
                ax.plot(tt, xx * 1e3, "-", color=c, lw=0.6, label=f"simulation, {tool} tool")
        ax.set_xlabel("Time (s)")
        ax.set_ylabel("Position (mm, down positive)")
        ax.set_title(title)
        ax.legend(loc="upper left")
    fig.tight_layout()
    run.png("fig5_8_9_drop_tests.png", fig)

    print(common.markdown_table(summary[["drop", "tool", "resistance_scale", "terminal_speed_closed_form_m_s",
                                         "terminal_speed_simulated_m_s", "time_constant_closed_form_s",
                                         "time_constant_simulated_s", "position_at_end_mm",
                                         "end_position_change_pct"]]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
