"""Regression against the gradient fit on synthetic lab data from three tools (issue 3).

For each tool (rigid 3e7 N/m, double strong 662 kN/m, soft 150 kN/m) a synthetic dataset
is made with known parameters (``identification.synthetic``), reduced and regressed
(thesis eq. 5.1-5.4), then fitted through the simulator starting from the regression.
Writes results/identification_study.csv (one row per tool and parameter: truth, regression,
fit, errors in percent, fit stderr) and prints the table; with several ``--seeds`` (one
noise draw each) results/identification_study_seeds.csv instead.

    python experiments/identification_study.py [--quick] [--tools T1,T2] [--seeds 11,12] [--out results]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

import drilljax
import drilljax.io
from identification.data import load_drilloff_series, load_drop_tests
from identification.fitting import FitError, FitOptions, fit
from identification.regression import regress
from identification.synthetic import make_lab_dataset

ROCK = ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu")
TOOLS = {  # name: (nominal config overrides, true stiffness, weights, record length [s])
    # The rigid tool chatters at ~300 Hz and its bit vibrates through V = 0 every cycle. At the
    # thesis's dt = 1e-5 s explicit Euler is unstable inside the friction contact band there
    # (drilljax.lab_rig.friction_band_dt_limit_s: 3.9e-7 s) and the runs are chaotic, so
    # the rigid tool is simulated at 5e-7 s, where its runs are regular (twin-run spreads
    # shrink with the kick; tests/test_fitting.py). Above ~2000 N it bounces chaotically even
    # then (results/README.md), so its tests stop below.
    # Its constants (3e7 N/m, 2500 N s/m) stand in for a stiff connection: they are the truth and
    # are not fitted (identification.fitting.default_free).
    "rigid": ({"rig.tool": "rigid", "numerics.dt_s": 5e-7}, None, (1200.0, 1900.0), 4.0),
    "double-strong": ({"rig.tool": "double-strong"}, 1.08 * 662_428.95, (1300.0, 2300.0), 4.0),
    # The soft tool's axial vibration grows from the start kick until the bit starts to bounce
    # at ~2.8 s (which biases the regression); there, at dt = 1e-5 s, the runs turn chaotic (the
    # friction band again), so it too is simulated at 5e-7 s.
    "soft-150kN/m": ({"rig.tool": "custom", "rig.tool_stiffness_n_m": 150e3, "rig.tool_damping_ns_m": 2500.0,
                      "numerics.dt_s": 5e-7}, 1.08 * 150e3, (1300.0, 2300.0), 4.0),
}
TRUE_ROCK = {"rock.epsilon_pa": 1.10 * 116.729e6, "rock.zeta": 0.95 * 0.8269, "rock.sigma_pa": 1.05 * 11.682e6,
             "rock.gamma_mu": 1.10 * 7.4473 * 0.25}
TRUE_RIG = {"rig.tool_damping_ns_m": 2200.0, "rig.rack_pinion_ns_m": 190.0, "rig.seal_ns_m": 700.0,
            "operation.applied_weight_n": 362.47 + 84.06}


def study_tool(name, nominal_over, k_true, weights, *, n_tests, duration_s, seed, progress=False):
    nominal = drilljax.load_config({"preset": "lab-double-strong"},
                                   overrides={**nominal_over, "operation.applied_weight_n": 362.47 + 84.06})
    if k_true is None:  # the rigid tool: Table 5.2's stand-in constants are the truth, and stay fixed
        true = nominal.replace({**TRUE_ROCK, **{k: v for k, v in TRUE_RIG.items() if "tool" not in k}})
    else:
        true = nominal.replace({**TRUE_ROCK, **TRUE_RIG, "rig.tool": "custom", "rig.tool_stiffness_n_m": k_true})
    with tempfile.TemporaryDirectory() as tmp:
        make_lab_dataset(true, tmp, applied_weights_n=np.linspace(*weights, n_tests), duration_s=duration_s,
                         seed=seed, tool_label=nominal.tool)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dataset = load_drilloff_series(Path(tmp) / "drilloff.csv")
        drops = load_drop_tests(Path(tmp) / "drops.csv")
        reg = regress(dataset.summary_frame(), nominal.params.radius_m, nominal.params.wearflat_length_m)
        start = {k: reg.parameters[k].value for k in ROCK}
        t0 = time.perf_counter()
        try:
            result = fit(nominal, dataset, drops, start=start, options=FitOptions(), progress=progress)
        except FitError as err:  # refused: e.g. every test chaotic
            print(f"  fit refused: {err}")
            result = None
        seconds = time.perf_counter() - t0
    rows = []
    truth = true.params._asdict()
    if result is None:
        for pname in ROCK:
            reg_value = reg.parameters[pname].value
            rows.append({"tool": name, "parameter": pname, "true": truth[pname], "regression": reg_value,
                         "regression_error_pct": 100 * (reg_value / truth[pname] - 1), "fit": np.nan,
                         "fit_error_pct": np.nan, "fit_stderr": np.nan, "fit_error_in_stderr": np.nan,
                         "converged": "refused (chaotic)", "reliable": False, "rough_tests": 0,
                         "fit_seconds": seconds, "secant_tests": 0,
                         "dt_s": nominal.dt_s})
        return rows
    for pname, est in result.parameters.items():
        reg_value = reg.parameters[pname].value if pname in ROCK else np.nan
        rows.append({
            "tool": name, "parameter": pname, "true": truth[pname],
            "regression": reg_value, "regression_error_pct": 100 * (reg_value / truth[pname] - 1),
            "fit": est["value"], "fit_error_pct": 100 * (est["value"] / truth[pname] - 1),
            "fit_stderr": est["stderr"], "fit_error_in_stderr": (est["value"] - truth[pname]) / est["stderr"],
            "converged": result.converged, "reliable": result.reliable,
            "rough_tests": len(result.rough_tests), "fit_seconds": seconds,
            "secant_tests": sum(t["jacobian"] != "forward-mode" for t in result.tests),
            "excluded_tests": len(result.excluded), "dt_s": nominal.dt_s,
        })
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes for CI (numbers not meaningful)")
    ap.add_argument("--out", default="results")
    ap.add_argument("--progress", action="store_true", help="print every fit iteration")
    ap.add_argument("--tools", default=",".join(TOOLS), help=f"comma-separated subset of {', '.join(TOOLS)}")
    ap.add_argument("--seeds", default="11", help="comma-separated noise seeds, one dataset per tool and seed "
                    "(default 11); with several, the CSV is identification_study_seeds.csv")
    args = ap.parse_args(argv)
    seeds = [int(x) for x in args.seeds.split(",")]
    n_tests = 4 if args.quick else 8
    rows = []
    for name in args.tools.split(","):
        over, k, weights, duration = TOOLS[name]
        duration = 1.0 if args.quick else duration
        for seed in seeds:
            print(f"== {name}, seed {seed}", flush=True)
            rows += [{"seed": seed, **row} for row in
                     study_tool(name, over, k, weights, n_tests=n_tests, duration_s=duration, seed=seed,
                                progress=args.progress)]
    frame = pd.DataFrame(rows)
    out = Path(args.out)
    name = "identification_study.csv" if len(seeds) == 1 else "identification_study_seeds.csv"
    drilljax.io.write_csv(out / name, frame if len(seeds) > 1 else frame.drop(columns="seed"))
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        columns = ["tool", "parameter", "true", "regression_error_pct", "fit_error_pct", "fit_error_in_stderr",
                   "converged", "reliable", "secant_tests", "fit_seconds"]
        print(frame[(["seed"] if len(seeds) > 1 else []) + columns].to_string(index=False, float_format="%.4g"))
    print(f"wrote {out / name}")


if __name__ == "__main__":
    main()
