"""Rigid tool: how the fit's window makes its features smooth in the parameters.

On the rigid tool the axial vibration grows from the start kick to a limit cycle of
blade-locked axial stick-slip (the bit cuts once per blade pass and stands still between)
at ~1.5-2.5 s. This script makes the identification study's rigid dataset (8 tests of
4 s, 1200-1900 N, dt = 5e-7 s), scans ε over +-3 % with everything else at the truth,
and measures how rough the fit's window features (WOB, TOB, ROP) are: the RMS departure
of ln(feature) from a quadratic in ln ε. Three windows:

* ``whole record, flat``: every sample, equal weights (what the loader's detection gave
  before its tail block was fixed: the saturation transient lies inside);
* ``detected, flat``: the detected steady window (after the limit cycle sets in);
* ``detected, hann``: the same, Hann-weighted (``FitOptions.window_taper``, the default).

Writes results/fit_window_roughness.csv and results/fit_window_roughness.png.

    python experiments/fit_window_roughness.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import drilljax
from experiments import common
from identification.data import load_drilloff_series
from identification.fitting import FEATURES, FitOptions, FitProblem
from identification.synthetic import make_lab_dataset

# The true rig of the roughness study (the old identification study's; that study now draws its truths).
TRUE_ROCK = {"rock.epsilon_pa": 1.10 * 116.729e6, "rock.zeta": 0.95 * 0.8269, "rock.sigma_pa": 1.05 * 11.682e6,
             "rock.gamma_mu": 1.10 * 7.4473 * 0.25}
TRUE_RIG = {"rig.tool_damping_ns_m": 2200.0, "rig.rack_pinion_ns_m": 190.0, "rig.seal_ns_m": 700.0}

WINDOWS = {  # name: (steady_start_s override, window taper)
    "whole record, flat": (0.0, "none"),
    "detected, flat": (None, "none"),
    "detected, hann": (None, "hann"),
}


def scan(data_dir: Path, true, start_s, taper: str, z: np.ndarray):
    """Features of every test at epsilon = truth * exp(z): (tests, values of shape (len(z), tests, features))."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset = load_drilloff_series(data_dir / "drilloff.csv", steady_start_s=start_s)
    # The records are drilljax's own, from its own start: compare at their own times (settle_s 0),
    # so the scan sees the window's effect alone.
    options = FitOptions(window_taper=taper, start="steady", settle_s=0.0)
    problem = FitProblem(true, dataset, None, ("epsilon_pa",), options, {"epsilon_pa": float(true.params.epsilon_pa)})
    values = np.stack([problem.drilloff(jnp.asarray([zi]), jacobian=False)[0] for zi in z])
    return list(dataset), values


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fit_window_roughness", args)
    if run.quick:
        weights, duration, dt, z = (1500.0, 1800.0), 1.5, 1e-6, np.linspace(-0.03, 0.03, 5)
    else:
        weights, duration, dt, z = np.linspace(1200.0, 1900.0, 8), 4.0, 5e-7, np.linspace(-0.03, 0.03, 25)
    nominal = drilljax.load_config({"preset": "lab-double-strong"},
                                   overrides={"rig.tool": "rigid", "numerics.dt_s": dt,
                                              "operation.applied_weight_n": 362.47 + 84.06})
    true = nominal.replace({**TRUE_ROCK, **{k: v for k, v in TRUE_RIG.items() if "tool" not in k}})
    rows, curves = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        make_lab_dataset(true, tmp, applied_weights_n=weights, duration_s=duration, seed=11, tool_label="rigid",
                         progress=False)
        for name, (start_s, taper) in WINDOWS.items():
            tests, values = scan(Path(tmp), true, start_s, taper, z)
            for i, test in enumerate(tests):
                row = {"window": name, "test_id": test.test_id, "applied_weight_n": test.applied_weight_n,
                       "window_start_s": test.steady.start_s if start_s is None else start_s}
                for j, feat in enumerate(FEATURES[:3]):
                    y = np.log(values[:, i, j])
                    coef = np.polyfit(z, y, 2)
                    row[f"dln_{feat}_dln_eps"] = coef[1]
                    row[f"roughness_{feat}"] = float(np.std(y - np.polyval(coef, z)))
                rows.append(row)
            k = len(tests) // 2
            y = np.log(values[:, k, 2])
            curves[name] = (tests[k], y - np.polyval(np.polyfit(z, y, 2), z))
    table = pd.DataFrame(rows)
    run.csv("fit_window_roughness.csv", table)

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    shown = next(iter(curves.values()))[0]
    for name, (_, dev) in curves.items():
        ax1.plot(z * 100, dev * 100, "o-", ms=3, label=name)
    ax1.set_xlabel(f"ε change [%] ({shown.test_id}, {shown.applied_weight_n:.0f} N)")
    ax1.set_ylabel("ln ROP less its quadratic trend [%]")
    ax1.set_title("window ROP against ε: the wiggles a fit must not follow")
    ax1.legend(fontsize=8)
    for j, feat in enumerate(FEATURES[:3]):
        summary = table.groupby("window", sort=False)[f"roughness_{feat}"].median()
        ax2.bar(np.arange(len(summary)) + 0.27 * (j - 1), summary.values, width=0.27, label=feat)
    ax2.set_xticks(np.arange(len(WINDOWS)), list(WINDOWS), fontsize=8)
    ax2.set_yscale("log")
    ax2.set_ylabel("median roughness of ln(feature) [-]")
    ax2.set_title("roughness by window (median over tests)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    run.png("fit_window_roughness.png", fig)
    print(table.to_string(index=False, float_format="%.3g"))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
