"""Design with gradients: the compliant tool's k_s and R_d for the largest margin over Table 5.5 (issue 32).

The lab rig at Table 5.5's operating point (31.41 rad/s, 100 psi, 23.95 gpm) over its range of
applied weight, 1223-2295 N. Objective: the worst margin over WEIGHTS (a soft minimum, so that
the gradient sees every weight), maximised with optax's Adam over log k_s and log R_d from the
single-strong tool (Table 5.2). Every step differentiates the rightmost root through the implicit
function theorem (``drilljax.stability.rightmost_root``).

Then the result is confirmed by simulation: the kick transient's growth rate at the worst weight,
before and after, measured as in ``experiments/stability_verification.py``.

    python experiments/stability_design.py [--steps N] [--quick]

Writes results/stability_design.{csv,md,png}.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
import optax

import drilljax as dj
from drilljax.stability import linearise, rightmost_root

RESULTS = Path(__file__).resolve().parents[1] / "results"
OPERATING_POINT = {"operation.omega_rad_s": 31.41, "operation.bhp_psi": 100.0, "operation.flow_gpm": 23.95,
                   "rig.tool": "custom"}
WEIGHTS = np.linspace(1223.21, 2295.37, 5)  # Table 5.5's range of applied weight [N]
SOFTNESS = 0.5  # [1/s]: the soft minimum's temperature


def base_config():
    single = dj.TOOL_CONSTANTS["single-strong"]
    overrides = {**OPERATING_POINT, "rig.tool_stiffness_n_m": single[0], "rig.tool_damping_ns_m": single[1]}
    return dj.load_config({"preset": "lab-single-strong"}, [f"{k}={v}" for k, v in overrides.items()])


def margins(log_design, params, settings):
    """The margin [1/s] at every weight of WEIGHTS for the tool exp(log_design) = (k_s, R_d)."""
    k_s, r_d = jnp.exp(log_design[0]), jnp.exp(log_design[1])

    def one(weight):
        p = params._replace(applied_weight_n=weight, tool_stiffness_n_m=k_s, tool_damping_ns_m=r_d)
        return rightmost_root(linearise(p, settings)).margin_1_s

    return jax.vmap(one)(jnp.asarray(WEIGHTS))


def objective(log_design, params, settings):
    """Minus the soft minimum of the margins: -(-s log sum exp(-m/s))."""
    m = margins(log_design, params, settings)
    return SOFTNESS * jax.scipy.special.logsumexp(-m / SOFTNESS)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=80)
    parser.add_argument("--quick", action="store_true", help="a few steps, no simulation (a smoke test)")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import pandas as pd

    config = base_config()
    params, settings = config.params, config.settings
    x = jnp.log(jnp.array([params.tool_stiffness_n_m, params.tool_damping_ns_m]))
    value_and_grad = jax.jit(jax.value_and_grad(objective), static_argnums=2)
    optimiser = optax.adam(0.08)
    state = optimiser.init(x)
    steps = 3 if args.quick else args.steps
    rows = []
    t0 = time.perf_counter()
    for i in range(steps + 1):
        loss, grad = value_and_grad(x, params, settings)
        m = np.asarray(margins(x, params, settings))
        rows.append({"step": i, "tool_stiffness_n_m": float(jnp.exp(x[0])), "tool_damping_ns_m": float(jnp.exp(x[1])),
                     "soft_min_margin_1_s": -float(loss), "worst_margin_1_s": float(m.min()),
                     **{f"margin_at_{w:.0f}_n": float(v) for w, v in zip(WEIGHTS, m, strict=True)}})
        if i < steps:
            updates, state = optimiser.update(grad, state)
            x = optax.apply_updates(x, updates)
    seconds = time.perf_counter() - t0
    table = pd.DataFrame(rows)
    table.to_csv(out / "stability_design.csv", index=False)
    first, last = rows[0], rows[-1]
    lines = ["# Tool design for the largest margin over Table 5.5 (`experiments/stability_design.py`)", "",
             f"Adam (optax, rate 0.08) on log k_s, log R_d, {steps} steps, {seconds:.1f} s; the objective is the "
             f"soft minimum (temperature {SOFTNESS} 1/s) of the margin over {len(WEIGHTS)} applied weights "
             f"{WEIGHTS[0]:.0f}-{WEIGHTS[-1]:.0f} N at 31.41 rad/s, 100 psi, 23.95 gpm.", "",
             "| | k_s [kN/m] | R_d [N·s/m] | worst margin [1/s] | " +
             " | ".join(f"margin at {w:.0f} N" for w in WEIGHTS) + " |",
             "|---|---|---|---|" + "---|" * len(WEIGHTS)]
    for label, r in (("start (single strong)", first), ("optimum", last)):
        lines.append(f"| {label} | {r['tool_stiffness_n_m'] / 1e3:.1f} | {r['tool_damping_ns_m']:.0f} | "
                     f"{r['worst_margin_1_s']:.3f} | " +
                     " | ".join(f"{r[f'margin_at_{w:.0f}_n']:.3f}" for w in WEIGHTS) + " |")
    if not args.quick:
        import experiments.stability_verification as sv

        worst = WEIGHTS[int(np.argmin([first[f"margin_at_{w:.0f}_n"] for w in WEIGHTS]))]
        lines += ["", f"Confirmed by simulation at the worst weight, {worst:.0f} N (explicit Euler at 1e-7 s, "
                  "kick 1e-7, growth rate of the demodulated transient):", "",
                  "| tool | root growth rate [1/s] | simulated [1/s] | error |", "|---|---|---|---|"]
        for label, r in (("start", first), ("optimum", last)):
            overrides = {**OPERATING_POINT, "operation.applied_weight_n": float(worst),
                         "rig.tool_stiffness_n_m": r["tool_stiffness_n_m"],
                         "rig.tool_damping_ns_m": r["tool_damping_ns_m"]}
            got = sv.measure(label, "lab-single-strong", overrides, "v", 3.0, 1e-7)
            lines.append(f"| {label} | {got['root_growth_rate_1_s']:.4g} | {got['simulated_growth_rate_1_s']:.4g} | "
                         f"{100 * got['growth_error']:+.2f} % |")
    (out / "stability_design.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for w in WEIGHTS:
        ax1.plot(table["step"], table[f"margin_at_{w:.0f}_n"], label=f"{w:.0f} N")
    ax1.plot(table["step"], table["soft_min_margin_1_s"], "k--", label="soft minimum (objective)")
    ax1.set_xlabel("Adam step")
    ax1.set_ylabel("margin −Re λ [1/s]")
    ax1.legend(fontsize=7)
    ax1.set_title("margin over Table 5.5's weights")
    ax2.plot(table["tool_stiffness_n_m"] / 1e3, table["tool_damping_ns_m"], "o-", ms=2)
    ax2.plot(first["tool_stiffness_n_m"] / 1e3, first["tool_damping_ns_m"], "gs", label="single strong (start)")
    ax2.plot(last["tool_stiffness_n_m"] / 1e3, last["tool_damping_ns_m"], "r*", ms=10, label="optimum")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.set_xlabel("tool stiffness k_s [kN/m]")
    ax2.set_ylabel("tool damping R_d [N·s/m]")
    ax2.legend(fontsize=7)
    ax2.set_title("the design's path")
    fig.savefig(out / "stability_design.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
