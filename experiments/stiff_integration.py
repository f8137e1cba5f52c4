"""Stiff-aware integration (issue: the lab rig converged at the thesis's time step).

Measures, side by side in one run:

1. accuracy: ROP, WOB and TOB means and the tool deflection's spread over 8-12 s of a
   12 s run against the dt -> 0 limit of the independent reference
   (``experiments/lab_reference.py``: explicit Euler at 1e-7 s, checked at 5e-8 s), for
   explicit Euler, imex-euler and imex-switch over a sweep of dt, on the three verification cases;
2. cost: the wall time of each run, the largest dt at which each method is within
   0.3 % on all three cases, and what reaching it costs;
3. ns per step of the three methods on the lab rig and the field string (12 s runs, interleaved,
   the median over five rounds of each round's fastest of three calls);
4. integration-induced chaos: twin runs with the kick changed by 1e-7 and by 1e-6 (the
   rigid tool at 1200-1900 N and a 150 kN/m tool at 1250-2250 N, 31.41 rad/s) at the
   default dt and at finer steps of both methods: a regular run's spread shrinks with
   the change, and chaos that stays as dt -> 0 is the model's, not the integrator's;
5. the field string (Table 4.1 sim 2, 20 s): accuracy per wall time of the three methods
   against the same methods at 2.5e-7 s.

Writes stiff_integration_accuracy.csv, stiff_integration_cost.csv,
stiff_integration_twins.csv, stiff_integration_field.csv and stiff_integration.png.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from drilljax import simulate, simulate_batch
from experiments.common import Run, config, parser, style
from experiments.lab_reference import reference_run

CASES = {
    "lab-rigid 1600 N": ("lab-rigid", {"operation.applied_weight_n": 1600.0, "operation.omega_rad_s": 24.874,
                                        "operation.bhp_psi": 120.0}),
    "lab-single-strong 2000 N": ("lab-single-strong", {"operation.applied_weight_n": 2000.0}),
    "150 kN/m tool 2200 N": ("lab-single-strong", {"rig.tool": "custom", "rig.tool_stiffness_n_m": 150e3,
                                                    "rig.tool_damping_ns_m": 1500.0,
                                                    "operation.applied_weight_n": 2200.0,
                                                    "operation.omega_rad_s": 28.0, "operation.bhp_psi": 100.0}),
}
QUANTITIES = ("rop_m_s", "wob_n", "tob_nm", "tool_deflection_std_m")
TOLERANCE = 3e-3  # the 0.3 % on the means
TIMED_CALLS = 3  # each accuracy run's wall time: the median of this many calls after the compiling one


def _detrended_std(t, x):
    coef = np.polyfit(t - t[0], x, 1)
    return float(np.std(x - np.polyval(coef, t - t[0])))


def _ours(cfg, method, dt, sample_dt):
    cfg = cfg.replace({"numerics.method": method, "numerics.dt_s": dt,
                       "numerics.save_every": max(1, round(sample_dt / dt))})
    simulate(cfg.params, cfg.settings)  # compile
    walls = []
    for _ in range(TIMED_CALLS):
        t0 = time.perf_counter()
        tr = simulate(cfg.params, cfg.settings)
        jax.block_until_ready(tr.summary.rop_m_s)
        walls.append(time.perf_counter() - t0)
    wall = float(np.median(walls))
    t, x = np.asarray(tr.t), np.asarray(tr.tool_compression)
    win = t >= cfg.window_start_s
    s = tr.summary
    return {"rop_m_s": float(s.rop_m_s), "wob_n": float(s.wob_n), "tob_nm": float(s.tob_nm),
            "tool_deflection_std_m": _detrended_std(t[win], x[win]), "wall_s": wall,
            "ns_per_step": 1e9 * wall / cfg.settings.n_steps}


def _reference(cfg, dt, sample_dt):
    r = reference_run(cfg.params._asdict(), dt_s=dt, duration_s=cfg.duration_s, window_start_s=cfg.window_start_s,
                      kick=float(cfg.params.perturbation), rigid_coupling=cfg.settings.rigid_coupling,
                      sample_every_s=sample_dt)
    smp = r["samples"]
    win = smp["time_s"] >= cfg.window_start_s
    return {"rop_m_s": r["rop_m_s"], "wob_n": r["wob_n"], "tob_nm": r["tob_nm"],
            "tool_deflection_std_m": _detrended_std(smp["time_s"][win], smp["tool_deflection_m"][win]),
            "wall_s": r["wall_s"]}


def accuracy(quick: bool):
    duration, window = (1.0, 0.5) if quick else (12.0, 8.0)
    ref_dts = (1e-6, 5e-7) if quick else (1e-7, 5e-8)
    # Steps between the powers of two around each method's 0.3 % step, so that the cost to
    # reach it is measured near that step, not at the next finer one of a coarse grid
    # (8e-5 s is too large for 1024 history cells at the 150 kN/m case's 28 rad/s).
    sweeps = {"euler": (1e-5,) if quick else (1e-5, 5e-6, 2.5e-6, 2e-6, 1.5e-6, 1e-6, 5e-7),
              "imex-euler": (1e-5,) if quick else (6e-5, 5e-5, 4e-5, 2e-5, 1e-5, 5e-6),
              "imex-switch": (1e-5,) if quick else (6e-5, 5e-5, 4e-5, 2e-5, 1e-5, 5e-6)}
    sample_dt = 1e-4
    rows = []
    for case, (preset, overrides) in CASES.items():
        cfg = config(preset, {**overrides, "numerics.duration_s": duration, "analysis.window_start_s": window})
        refs = [_reference(cfg, dt, sample_dt) for dt in ref_dts]
        for dt, ref in zip(ref_dts, refs):
            rows.append({"case": case, "method": "reference", "dt_s": dt, **ref,
                         **{f"err_{q}": ref[q] / refs[-1][q] - 1 for q in QUANTITIES}})
        for method, dts in sweeps.items():
            for dt in dts:
                ours = _ours(cfg, method, dt, sample_dt)
                rows.append({"case": case, "method": method, "dt_s": dt, **ours,
                             **{f"err_{q}": ours[q] / refs[-1][q] - 1 for q in QUANTITIES}})
                print(f"  {case:26s} {method:10s} dt={dt:.1e}  ROP {100 * rows[-1]['err_rop_m_s']:+.3f} %  "
                      f"TOB {100 * rows[-1]['err_tob_nm']:+.3f} %  wall {ours['wall_s']:.2f} s", flush=True)
    return pd.DataFrame(rows)


def cost_to_tolerance(acc: pd.DataFrame) -> pd.DataFrame:
    """Per method: the largest dt within 0.3 % (ROP, WOB, TOB) on every case, and its wall time."""
    rows = []
    for method, group in acc[acc.method != "reference"].groupby("method"):
        worst = group.assign(err=group[[f"err_{q}" for q in QUANTITIES[:3]]].abs().max(axis=1))
        by_dt = worst.groupby("dt_s").agg(err=("err", "max"), wall_s=("wall_s", "sum"))
        ok = by_dt[by_dt.err <= TOLERANCE]
        if len(ok):
            dt = ok.index.max()
            rows.append({"method": method, "largest_dt_within_0.3pct": dt, "worst_error": ok.loc[dt, "err"],
                         "wall_s_three_cases": ok.loc[dt, "wall_s"]})
        else:
            rows.append({"method": method, "largest_dt_within_0.3pct": np.nan,
                         "worst_error": by_dt.err.min(), "wall_s_three_cases": np.nan})
    return pd.DataFrame(rows)


def ns_per_step(quick: bool) -> pd.DataFrame:
    """ns per step of each method at each model's default dt and sampling, 12 s runs.

    The methods' runs are interleaved, five rounds of three calls each, and each method's
    figure is the median over rounds of its fastest call in a round: a slow spell of the
    machine then slows every method's round alike instead of one method's figure.
    """
    duration, rounds = (0.5, 1) if quick else (12.0, 5)
    rows = []
    for label, preset in (("lab rig", "lab-single-strong"), ("field string", "table4.1-sim2")):
        cfg = config(preset, {"numerics.duration_s": duration})
        runs = {m: cfg.replace({"numerics.method": m}) for m in ("euler", "imex-euler", "imex-switch")}
        for c in runs.values():
            simulate(c.params, c.settings)  # compile
        best = {m: [] for m in runs}
        for _ in range(rounds):
            for m, c in runs.items():
                walls = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    jax.block_until_ready(simulate(c.params, c.settings).summary.rop_m_s)
                    walls.append(time.perf_counter() - t0)
                best[m].append(min(walls))
        for m, c in runs.items():
            rows.append({"model": label, "method": m, "dt_s": c.settings.dt_s,
                         "ns_per_step": 1e9 * float(np.median(best[m])) / c.settings.n_steps})
    frame = pd.DataFrame(rows)
    for label in frame.model.unique():
        sel = frame.model == label
        euler = float(frame[sel & (frame.method == "euler")].ns_per_step.iloc[0])
        frame.loc[sel, "ratio_to_euler"] = frame[sel].ns_per_step / euler
    return frame


TWIN_SCHEMES = (("imex-euler", 1e-5), ("imex-switch", 1e-5), ("imex-euler", 2.5e-6), ("euler", 2.5e-7))


def twins(quick: bool) -> pd.DataFrame:
    """Twin runs at the default dt and at two finer steps of either method.

    A regular run's window means move in proportion to the kick's change; where they
    move as much for 1e-7 as for 1e-6 the run is chaotic. The finer steps say whether
    that chaos is the integrator's (it goes away as dt -> 0) or the model's (it stays).
    Explicit Euler at 2.5e-7 s is below the friction-band limit (~3.9e-7 s).
    """
    duration, window = (1.0, 0.5) if quick else (12.0, 8.0)
    schemes = TWIN_SCHEMES[:2] if quick else TWIN_SCHEMES
    sets = {"rigid": ("lab-rigid", {}, (1200.0, 1900.0) if quick else (1200.0, 1350.0, 1500.0, 1650.0, 1800.0, 1900.0)),
            "150 kN/m": ("lab-single-strong", {"rig.tool": "custom", "rig.tool_stiffness_n_m": 150e3,
                                               "rig.tool_damping_ns_m": 1500.0},
                         (1250.0, 2250.0) if quick else (1250.0, 1500.0, 1750.0, 2000.0, 2250.0))}
    rows = []
    for method, dt in schemes:
        for tool, (preset, overrides, weights) in sets.items():
            cfg = config(preset, {**overrides, "operation.omega_rad_s": 31.41, "numerics.duration_s": duration,
                                  "analysis.window_start_s": window, "numerics.method": method,
                                  "numerics.dt_s": dt, "numerics.save_every": max(1, round(1e-3 / dt))})
            members = [cfg.params._replace(applied_weight_n=w, perturbation=0.01 + dk)
                       for w in weights for dk in (0.0, 1e-7, 1e-6)]
            batch = jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs), *members)
            s, _ = simulate_batch(batch, cfg.settings, summary_only=True)
            for i, w in enumerate(weights):
                k = 3 * i
                means = {q: np.asarray(getattr(s, q))[k:k + 3] for q in ("rop_m_s", "wob_n", "tob_nm")}
                spread = {dk: max(abs(means[q][j] / means[q][0] - 1) for q in means)
                          for j, dk in ((1, 1e-7), (2, 1e-6))}
                rows.append({"tool": tool, "applied_weight_n": w, "method": method, "dt_s": dt,
                             "rop_m_s": float(means["rop_m_s"][0]), "spread_kick_1e-7": spread[1e-7],
                             "spread_kick_1e-6": spread[1e-6],
                             "shrinks_with_kick": bool(spread[1e-7] < spread[1e-6] / 3)})
            print(f"  twins {tool:9s} {method:10s} dt={dt:.1e} done", flush=True)
    return pd.DataFrame(rows)


def field(quick: bool) -> pd.DataFrame:
    duration = 1.0 if quick else 20.0
    cfg = config("table4.1-sim2", {"numerics.duration_s": duration})
    ref_dt = 1e-6 if quick else 2.5e-7
    rows = []
    refs = {m: _field_run(cfg, m, ref_dt) for m in ("euler", "imex-euler")}
    limit = refs["euler"]
    for method in ("euler", "imex-euler", "imex-switch"):
        for dt in ((1e-5,) if quick else (1e-5, 5e-6, 2.5e-6)):
            r = _field_run(cfg, method, dt)
            rows.append({"method": method, "dt_s": dt, **r,
                         "err_rop": r["rop_m_s"] / limit["rop_m_s"] - 1, "err_tob": r["tob_nm"] / limit["tob_nm"] - 1,
                         "err_severity": r["severity"] - limit["severity"]})
    rows.append({"method": "both at the reference dt", "dt_s": ref_dt,
                 "err_rop": refs["imex-euler"]["rop_m_s"] / limit["rop_m_s"] - 1,
                 "err_tob": refs["imex-euler"]["tob_nm"] / limit["tob_nm"] - 1})
    return pd.DataFrame(rows)


def _field_run(cfg, method, dt):
    c = cfg.replace({"numerics.method": method, "numerics.dt_s": dt, "numerics.save_every": max(1, round(1e-3 / dt))})
    simulate(c.params, c.settings)
    t0 = time.perf_counter()
    s = simulate(c.params, c.settings).summary
    jax.block_until_ready(s.rop_m_s)
    return {"rop_m_s": float(s.rop_m_s), "tob_nm": float(s.tob_nm), "severity": float(s.stick_slip_severity),
            "wall_s": time.perf_counter() - t0}


def plot(acc: pd.DataFrame):
    style()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, (case, group) in zip(axes, acc.groupby("case", sort=False)):
        for method, g in group[group.method != "reference"].groupby("method"):
            ax.loglog(g.dt_s, 100 * g.err_rop_m_s.abs().clip(lower=1e-6), "o-", label=f"{method}: |ROP error|")
            ax.loglog(g.dt_s, 100 * g.err_tob_nm.abs().clip(lower=1e-6), "s--", alpha=0.6,
                      label=f"{method}: |TOB error|")
        ax.axhline(100 * TOLERANCE, color="k", lw=0.8, ls=":", label="0.3 %")
        ax.set_title(case)
        ax.set_xlabel("time step dt [s]")
    axes[0].set_ylabel("error against the dt → 0 reference [%]")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    run = Run("stiff_integration", args)
    print("accuracy against the dt -> 0 reference:")
    acc = accuracy(run.quick)
    run.csv("stiff_integration_accuracy.csv", acc)
    cost = pd.concat([cost_to_tolerance(acc).assign(table="to 0.3 %"), ns_per_step(run.quick).assign(table="per step")])
    run.csv("stiff_integration_cost.csv", cost)
    tw = twins(run.quick)
    run.csv("stiff_integration_twins.csv", tw)
    fl = field(run.quick)
    run.csv("stiff_integration_field.csv", fl)
    run.png("stiff_integration.png", plot(acc))
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(cost.to_string(index=False))
        print(tw.to_string(index=False))
        print(fl.to_string(index=False))
    run.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
