"""Figure 5.5: drill-off regression (average TOB and WOB against d, thesis eq. 5.1-5.4) on synthetic lab data.

The thesis's preliminary drill-off data are not printed, only the parameters they gave
(Table 5.1). Here the lab rig is simulated with Table 5.1's parameters as the truth
(``identification.synthetic.make_lab_dataset``: 1 kHz records with load-cell, motor-current,
position and speed noise and the 1x/2x/3x rotor unbalance, or without any noise), the records
are reduced to their steady averages by ``identification.data.load_drilloff_series`` and
regressed by ``identification.regression.regress``. Tests: 8 applied weights over Table 5.5's
range 1223.21-2295.37 N at Table 5.5's nominal 31.41 rad/s, 100 psi and 23.95 gpm, 4 s each
from the steady start, for the single-strong, double-strong and rigid tools (surface
semantics: no test of the compliant tools loses contact, so delay gives the same averages).

The regression assumes full contact at all times; where the rig vibrates the averages leave
the static lines (the contact switches S(V), S(d) turn the wearflat friction off whenever the
bit moves up), and the recovered parameters carry that bias, which the noise-free datasets
separate from the sensor noise.

Writes results/fig5_5_regression.csv (parameter, truth, estimate, stderr, percent error),
results/fig5_5_tests.csv (the averages of every test) and results/fig5_5_drilloff_regression.png.

    python experiments/fig5_5_drilloff_regression.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from experiments import common
from identification.data import load_drilloff_series
from identification.regression import DERIVED_NAMES, PARAMETER_NAMES, RegressionError, regress
from identification.synthetic import SensorNoise, make_lab_dataset

TOOLS = ("single-strong", "double-strong", "rigid")
NOISES = {"sensors+unbalance": SensorNoise(), "none": SensorNoise.none()}
TABLE_5_5 = {"operation.omega_rad_s": 31.41, "operation.bhp_psi": 100.0, "operation.flow_gpm": 23.95}


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig5_5_drilloff_regression", args)
    common.style()
    n_tests, duration = (3, 1.0) if run.quick else (8, 4.0)
    tools = TOOLS[:1] if run.quick else TOOLS
    weights = np.linspace(1223.21, 2295.37, n_tests)

    rows, tests, results = [], [], {}
    for tool in tools:
        truth_cfg = common.config(f"lab-{tool}", TABLE_5_5)
        truth = truth_cfg.params
        a, l = truth.radius_m, truth.wearflat_length_m
        truth_values = {"epsilon_pa": truth.epsilon_pa, "zeta": truth.zeta, "sigma_pa": truth.sigma_pa,
                        "gamma_mu": truth.gamma_mu, "E0_pa": (1 - truth.gamma_mu * truth.zeta) * truth.epsilon_pa,
                        "beta": truth.gamma_mu * truth.zeta}
        for noise_name, noise in NOISES.items():
            with tempfile.TemporaryDirectory() as tmp:
                make_lab_dataset(truth_cfg, tmp, applied_weights_n=weights, duration_s=duration, noise=noise,
                                 seed=0, progress=False)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    data = load_drilloff_series(Path(tmp) / "drilloff.csv")
                frame = data.summary_frame()
            try:
                res, refusal = regress(frame, a, l), ""
            except RegressionError as err:
                # Where the bit bounces (the rigid tool) the averages need not even rise with d:
                # the regression refuses, and that refusal is this tool's result.
                res, refusal = None, str(err)
            results[(tool, noise_name)] = (res, frame)
            for name in PARAMETER_NAMES + DERIVED_NAMES:
                est = res.parameters[name] if res else None
                rows.append({"tool": tool, "noise": noise_name, "parameter": name,
                             "truth_table_5_1": truth_values[name],
                             "estimate": est.value if est else np.nan, "stderr": est.stderr if est else np.nan,
                             "pct_error": float(common.pct(est.value, truth_values[name])) if est else np.nan,
                             "error_in_stderr": (est.value - truth_values[name]) / est.stderr
                             if est and est.stderr and np.isfinite(est.stderr) else np.nan,
                             "r2_wob": res.wob_line.r2 if res else np.nan,
                             "r2_tob": res.tob_line.r2 if res else np.nan,
                             "n_tests": res.n_tests if res else len(frame), "refused": refusal})
            # The same tests straight from the simulator (no sensors): contact loss per test.
            sim = common.run_batch(truth_cfg.replace({"numerics.duration_s": duration}), len(weights),
                                   summary_only=True, applied_weight_n=weights)
            for i, w in enumerate(weights):
                tests.append({"tool": tool, "noise": noise_name, "test_id": frame.test_id.iloc[i],
                              "applied_weight_n": w, "d_mm": frame.depth_of_cut_m.iloc[i] * 1e3,
                              "wob_n": frame.wob_n.iloc[i], "tob_nm": frame.tob_nm.iloc[i],
                              "rop_mm_s": frame.rop_m_s.iloc[i] * 1e3, "steady_start_s": frame.steady_start_s.iloc[i],
                              "static_wob_n": res.wob_line.predict(frame.depth_of_cut_m.iloc[i]) if res else np.nan,
                              "simulated_bounce_fraction": float(sim[0].bit_bounce_fraction[i]),
                              "simulated_regime_code": int(sim[0].regime_code[i])})
    table = pd.DataFrame(rows)
    run.csv("fig5_5_regression.csv", table)
    run.csv("fig5_5_tests.csv", pd.DataFrame(tests))

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    for k, tool in enumerate(tools):
        res, frame = results[(tool, "sensors+unbalance")]
        d = frame.depth_of_cut_m.values
        grid = np.linspace(0, max(d.max(), 1e-4) * 1.1, 50)
        for ax, y, line in ((axes[0], frame.tob_nm.values, res.tob_line if res else None),
                            (axes[1], frame.wob_n.values, res.wob_line if res else None)):
            ax.plot(d * 1e3, y, "o", ms=4, color=f"C{k}",
                    label=f"{tool}: test averages" + ("" if res else " (regression refused)"))
            if res:
                ax.plot(grid * 1e3, line.predict(grid), "-", color=f"C{k}", lw=0.9,
                        label=f"{tool}: y = {line.slope * 1e-3:.4g} d[mm] + {line.intercept:.4g}, R² = {line.r2:.3f}")
    truth = common.config("lab-single-strong").params
    grid = np.linspace(0, 1.2e-3, 50)
    from drilljax import static_lines
    lines = static_lines(truth)
    axes[0].plot(grid * 1e3, lines.m2 * grid + lines.b2, "k:", lw=1, label="Table 5.1 (truth)")
    axes[1].plot(grid * 1e3, lines.m1 * grid + lines.b1, "k:", lw=1, label="Table 5.1 (truth)")
    axes[0].set_ylabel("Average TOB (N·m)")
    axes[1].set_ylabel("Average WOB (N)")
    for ax, label in zip(axes, "ab"):
        ax.set_xlabel("Depth of cut d (mm/rev)")
        common.panel_label(ax, f"({label})")
        ax.legend(fontsize=6.5, loc="lower right")
    fig.suptitle("Fig. 5.5: drill-off regression on synthetic lab tests (Table 5.1 parameters as truth)")
    fig.tight_layout()
    run.png("fig5_5_drilloff_regression.png", fig)

    print(common.markdown_table(table[["tool", "noise", "parameter", "truth_table_5_1", "estimate", "stderr",
                                       "pct_error"]]))
    for (tool, noise_name), (res, _) in results.items():
        if res is None:
            print(f"{tool}, {noise_name}: regression refused: "
                  f"{table[(table.tool == tool) & (table.noise == noise_name)].refused.iloc[0]}")
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
