"""Gradients of the lab rig's window means under both imex methods (issue: stiff-aware integration).

Measures, side by side in one run:

1. on the axial limit cycle (the bit's V passes zero every cycle) of a 150 kN/m tool at
   1500 N and 2200 N and on the rigid tool's chatter at 1800 N, 31.41 rad/s, 12 s, window
   8-12 s: the relative sensitivity d ln m / d ln epsilon of the window-mean ROP and TOB m by
   forward mode (``jax.jacfwd``) and by central differences of the same method's runs
   (h = 1e-3, 1e-4) and of converged runs (``experiments/lab_reference.py``: explicit Euler
   at 2.5e-7 s, the independent implementation; h = 1e-3, 1e-4);
2. on every lab preset at its default operating point, 4 s and 12 s: whether the forward-mode
   Jacobian of the window-mean ROP, WOB and TOB with respect to every parameter is finite,
   its largest relative sensitivity, and the sensitivity to the start kick. Finite is not
   meaningful: at lab-rigid's default (Table 5.7's 1894.302 N at 24.874 rad/s) the bit
   bounces (V down to -2.5 m/s) and the continuous model is chaotic (window means of twin
   runs of the converged reference differ by 20-90 % for kicks 1e-7 apart), so every
   sensitivity grows like exp(lambda t): ~1e5 over 4 s, ~1e60 over 12 s, under either method.

A response is taken as smooth where the converged differences at the two h agree to 1e-3;
there the issue's target is the tangent within 1e-3 of them.

Writes stiff_integration_gradients.csv and stiff_integration_gradients_presets.csv.

    python experiments/stiff_integration_gradients.py [--quick]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from drilljax import PRESETS, simulate
from experiments.common import Run, config, parser
from experiments.lab_reference import reference_run

SOFT = {"rig.tool": "custom", "rig.tool_stiffness_n_m": 150e3, "rig.tool_damping_ns_m": 1500.0}
CASES = {
    "150 kN/m 1500 N": ("lab-single-strong", {**SOFT, "operation.applied_weight_n": 1500.0}),
    "150 kN/m 2200 N": ("lab-single-strong", {**SOFT, "operation.applied_weight_n": 2200.0}),
    "lab-rigid 1800 N": ("lab-rigid", {"operation.applied_weight_n": 1800.0}),
}
METHODS = ("imex-euler", "imex-switch")
MEANS = ("rop_m_s", "tob_nm")
STEPS = (1e-3, 1e-4)
SMOOTH = 1e-3  # converged differences at the two steps agree this well: the response is smooth


def _means(cfg):
    def f(eps):
        s = simulate(cfg.params._replace(epsilon_pa=eps), cfg.settings).summary
        return jnp.stack([getattr(s, q) for q in MEANS])

    return jax.jit(f)


def _reference_means(cfg, eps, duration, window):
    p = cfg.params._replace(epsilon_pa=eps)._asdict()
    r = reference_run(p, dt_s=2.5e-7, duration_s=duration, window_start_s=window, kick=float(cfg.params.perturbation),
                      rigid_coupling=cfg.settings.rigid_coupling)
    return np.array([r[q] for q in MEANS])


def limit_cycle(quick: bool) -> pd.DataFrame:
    duration, window = (0.3, 0.2) if quick else (12.0, 8.0)
    cases = dict(list(CASES.items())[:1]) if quick else CASES
    rows = []
    for name, (preset, overrides) in cases.items():
        base = config(preset, {**overrides, "operation.omega_rad_s": 31.41, "numerics.duration_s": duration,
                               "analysis.window_start_s": window, "numerics.save_every": 1000})
        x0 = float(base.params.epsilon_pa)
        m0 = _reference_means(base, x0, duration, window)
        converged = {h: (_reference_means(base, x0 * (1 + h), duration, window)
                         - _reference_means(base, x0 * (1 - h), duration, window)) / (2 * h) / m0 for h in STEPS}
        for method in METHODS:
            cfg = base.replace({"numerics.method": method})
            f = _means(cfg)
            t0 = time.perf_counter()
            value = np.asarray(f(x0))
            tangent = np.asarray(jax.jit(jax.jacfwd(f))(jnp.asarray(x0))) * x0 / value
            tangent_s = time.perf_counter() - t0
            own = {h: (np.asarray(f(x0 * (1 + h))) - np.asarray(f(x0 * (1 - h)))) / (2 * h) / value for h in STEPS}
            for k, q in enumerate(MEANS):
                fine = converged[STEPS[-1]][k]
                smooth = abs(converged[STEPS[0]][k] / fine - 1) < SMOOTH
                rows.append({
                    "case": name, "method": method, "mean": q, "duration_s": duration,
                    "window_start_s": window, "tangent": tangent[k],
                    **{f"own_cd_h{h:g}": own[h][k] for h in STEPS},
                    **{f"converged_cd_h{h:g}": converged[h][k] for h in STEPS},
                    "smooth": bool(smooth), "tangent_rel_error": abs(tangent[k] / fine - 1),
                    "meets_1e-3": bool(np.isfinite(tangent[k]) and abs(tangent[k] / fine - 1) <= 1e-3),
                    "tangent_wall_s": tangent_s,
                })
            print(f"  {name:18s} {method:12s} d ln ROP / d ln eps: tangent {tangent[0]:+.5f}, converged "
                  f"{converged[STEPS[0]][0]:+.5f} / {converged[STEPS[-1]][0]:+.5f}", flush=True)
    return pd.DataFrame(rows)


def presets(quick: bool) -> pd.DataFrame:
    names = [n for n in PRESETS if n.startswith("lab")]
    durations = (0.3,) if quick else (4.0, 12.0)
    if quick:
        names = names[:1]
    rows = []
    for name in names:
        for duration in durations:
            for method in METHODS:
                cfg = config(name, {"numerics.duration_s": duration, "numerics.method": method,
                                    "numerics.save_every": 1000})

                def means(p):
                    s = simulate(p, cfg.settings).summary
                    return jnp.stack([s.rop_m_s, s.wob_n, s.tob_nm])

                value = np.asarray(jax.jit(means)(cfg.params))
                jac = jax.jit(jax.jacfwd(means))(cfg.params)
                rel = {k: np.asarray(j) * float(getattr(cfg.params, k)) / value
                       for k, j in jac._asdict().items() if np.ndim(j) == 1}
                every = np.stack(list(rel.values()))
                rows.append({"preset": name, "duration_s": duration, "method": method,
                             "applied_weight_n": float(cfg.params.applied_weight_n),
                             "omega_rad_s": float(cfg.params.omega_rad_s),
                             "finite": bool(np.all(np.isfinite(every))),
                             "largest_relative_sensitivity": float(np.nanmax(np.abs(every))),
                             # d ln m / d ln kick: grows like exp(lambda t) where the motion is chaotic
                             "kick_relative_sensitivity": float(np.nanmax(np.abs(rel["perturbation"])))})
                print(f"  {name:18s} {duration:4.0f} s {method:12s} finite {rows[-1]['finite']}", flush=True)
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    args = parser(__doc__.splitlines()[0]).parse_args(argv)
    run = Run("stiff_integration_gradients", args)
    print("sensitivities on the limit cycle:")
    lc = limit_cycle(run.quick)
    run.csv("stiff_integration_gradients.csv", lc)
    print("forward-mode Jacobians on the lab presets:")
    pr = presets(run.quick)
    run.csv("stiff_integration_gradients_presets.csv", pr)
    with pd.option_context("display.width", 220, "display.max_columns", 20):
        print(lc.to_string(index=False))
        print(pr.to_string(index=False))
    run.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
