"""Appendix C, Table 2 and Fig. 11: max Y_G at x = 414 m and ω_n1 for four top tension factors.

Table 2 prints the third k_tension as "1." (a digit lost). We run 1.4: linear interpolation
of both of the thesis's columns between its rows 1.1 and 1.6 puts the third row at
k = 1.44 (ω_n1) and 1.46 (max Y_G); in our model, the k whose ω_n1 sits at the thesis's
fraction of the way from ω_n1(1.1) to ω_n1(1.6) is 1.41; and 1.4 is the top of the
practical range 0.8-1.4 the paper quotes from its reference [3]. (1.3 or 1.5 would sit at
0.48 or 0.84 of that way, against the thesis's 0.68.)

Per k: the preset (Table 1, n = 10, 200 s, diffrax Kvaerno5 at rtol 1e-6), the maximum
|Y| at 414 m, ω_n1 from the linearised model and from the FFT of a free response. Then,
with the fixed-step SDIRK3, the four runs at once (jax.vmap) and d(max Y)/d k_tension by
reverse mode against a central difference.

Writes results/riser_table2.csv, results/riser_table2_gradient.csv, results/riser_fig11.png.

    python experiments/riser_table2.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import drilljax  # noqa: E402, F401
from drilljax.riser import lateral_at, load_riser_config, simulate_riser, solve
from experiments import common

THESIS = pd.DataFrame({"k_tension": [1.0, 1.1, 1.4, 1.6],
                       "thesis_k_printed": ["1", "1.1", "1.", "1.6"],
                       "thesis_max_y_414_m": [1.018, 0.879, 0.631, 0.535],
                       "thesis_omega_n1_rad_s": [0.0758, 0.1036, 0.1452, 0.1646]})


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("riser_table2", args)
    common.style()
    if run.quick:
        base = {"riser.segments": 4, "numerics.duration_s": 20.0, "numerics.save_dt_s": 0.5,
                "numerics.solver": "sdirk3", "numerics.step_s": 0.1}
    else:
        base = {}
    rows, series = [], {}
    for k in THESIS.k_tension:
        cfg = load_riser_config({"preset": "appendix-c-table1"}, {**base, "riser.top_tension_factor": float(k)})
        res = simulate_riser(cfg)
        s = res["summary"]
        rows.append({"k_tension": k, "max_y_414_m": s["max_lateral_displacement_m"],
                     "omega_n1_rad_s": s["omega_n1_rad_s"], "omega_n1_fft_rad_s": s["omega_n1_fft_rad_s"],
                     "max_normal_stress_414_pa": s["max_normal_stress_pa"],
                     "top_tension_n": s["top_tension_n"], "bottom_tension_n": s["bottom_tension_n"],
                     "solver": s["solver"], "solver_steps": s["solver_steps"], "solve_wall_s": s["solve_wall_s"],
                     "segments": s["segments"], "duration_s": s["duration_s"]})
        series[k] = (res["t"], res["y_depth"])
    table = THESIS.merge(pd.DataFrame(rows), on="k_tension")
    table["pct_max_y_vs_thesis"] = common.pct(table.max_y_414_m, table.thesis_max_y_414_m)
    table["pct_omega_vs_thesis"] = common.pct(table.omega_n1_rad_s, table.thesis_omega_n1_rad_s)

    # The same four runs at once with the fixed-step SDIRK3 (jax.vmap), and a gradient.
    cfg = load_riser_config({"preset": "appendix-c-table1"},
                            {**base, "numerics.solver": "sdirk3",
                             "numerics.step_s": 0.1 if run.quick else 0.05})
    p, n, settings, depth = cfg.params, cfg.segments, cfg.settings, cfg.depth_m

    def peak(k):
        pk = p._replace(top_tension_factor=k)
        sol = solve(pk, n, settings, jnp.zeros(6 * n))
        return jnp.max(jnp.abs(jax.vmap(lambda q: lateral_at(q, depth, pk, n))(sol.q)))

    ks = jnp.asarray(THESIS.k_tension.to_numpy(), float)
    table["max_y_414_m_sdirk3_vmap"] = np.asarray(jax.jit(jax.vmap(peak))(ks))
    h = 1e-4
    grad = float(jax.jit(jax.grad(peak))(1.1))
    fd = float((peak(1.1 + h) - peak(1.1 - h)) / (2 * h))
    gradient = pd.DataFrame([{"k_tension": 1.1, "solver": "sdirk3", "step_s": settings.step_s,
                              "dmax_y_dk_reverse_mode_m": grad, "dmax_y_dk_central_difference_m": fd, "h": h,
                              "relative_difference": grad / fd - 1}])

    run.csv("riser_table2.csv", table)
    run.csv("riser_table2_gradient.csv", gradient)
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, (t, y) in series.items():
        ax.plot(t, y, label=f"k_tension = {k:g}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("Y at x = 414 m [m]")
    ax.set_title("Lateral displacement at x = 414 m for different k_tension (Appendix C, Fig. 11)")
    ax.legend()
    run.png("riser_fig11.png", fig)
    print(common.markdown_table(table[["k_tension", "thesis_max_y_414_m", "max_y_414_m", "pct_max_y_vs_thesis",
                                       "thesis_omega_n1_rad_s", "omega_n1_rad_s", "omega_n1_fft_rad_s",
                                       "pct_omega_vs_thesis", "max_y_414_m_sdirk3_vmap"]]))
    print(common.markdown_table(gradient))
    run.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
