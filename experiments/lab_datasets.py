"""Independent lab datasets across the operating space: the identification study's and the holdout's (issue 30).

Made by nothing the fit shares: the lab rig integrated by ``experiments.lab_reference`` (numba
explicit Euler at 2.5e-7 s, converged to ~1e-5 in the window statistics), from its ``"lab"`` start
(d0 without the rig friction) with a kick drawn from -50 % to +30 % (so a record may settle on any of
the cycles that coexist at its operating point), sampled at 1 kHz through the sensor model of
``identification.synthetic`` (the same ``_sensors`` as ``experiments/identification_study.py``).

Per draw (tool x seed) of either set:

* the rock drawn around Table 5.1 (the holdout wider and softer: ε down to 0.65 x);
* R_rp, R_seal 5-15 % off the preset's; the tool's truth drawn around its nominal;
* 6 drill-off tests of 12 s at uneven weights over the tool's range, at two speeds (one low,
  24-26 rad/s, where the compliant tools are in axial stick-slip and cycles coexist; one at
  29-32 rad/s), each test's own Omega jittered by +-1.5 % and its BHP at 100 or 135 psi;
* the rigid tool's weights reach into its bit-bounce chatter (above ~1700 N), as a lab's would;
* 4 drops (2 head, 2 string) under the rig's own weight W_top (SPEC §5).

The user's config (``rig.toml``) is the nominal preset of the tool, never the truth.

The two sets differ only in their seed streams (``SETS``), so the holdout is drawn from the same
space but not from draws the fit was tuned on. Its fits are run once, at the end
(``experiments/identification_holdout.py``).

    python experiments/lab_datasets.py --set study|holdout [--tools T1,T2] [--draws 1,2,3] [--out DIR]
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import dataclasses
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

import drilljax
import drilljax.outputs as dio
from experiments.identification_study import DROP_DURATION_S, DROP_KINDS, _reference_params, _sensors, write_lab_data
from experiments.lab_reference import reference_drop, reference_run
from identification.data import TorqueCalibration
from identification.synthetic import SAMPLE_RATE_HZ, SensorNoise

ROCK = ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu")

# Seed streams: the sets' draws never share a generator state. "holdout" was fitted once and then
# read to diagnose its two misses (2026-12-24), so it is tuning data now; so is "holdout2", whose three
# misses were read (2026-12-25, third session) to find the start-sensitive windows; so is "holdout3", whose
# 600 kN/m draw 2 (a valley minimum) was read to build the valley probe. "holdout4" is the fresh one.
SETS = {"study": 3001, "holdout": 9001, "holdout2": 9002, "holdout3": 9003, "holdout4": 9004}

TOOLS = {
    # preset the user gives; the truth's tool (k_s range, R_d range) and the weights' range [N]
    "rigid": {"preset": "lab-rigid", "user": {}, "k_s": None, "r_d": None, "weights": (1150.0, 1950.0)},
    "soft-150kN/m": {"preset": "lab-double-strong",
                     "user": {"rig.tool": "custom", "rig.tool_stiffness_n_m": 165e3, "rig.tool_damping_ns_m": 2500.0},
                     "k_s": (135e3, 165e3), "r_d": (1300.0, 1900.0), "weights": (1300.0, 2300.0)},
    "single-300kN/m": {"preset": "lab-single-strong", "user": {},
                       "k_s": (260e3, 330e3), "r_d": (1800.0, 2700.0), "weights": (1250.0, 2200.0)},
    "double-600kN/m": {"preset": "lab-double-strong", "user": {},
                       "k_s": (560e3, 700e3), "r_d": (1900.0, 2700.0), "weights": (1300.0, 2300.0)},
}

SIZE = {"n_tests": 6, "duration_s": 12.0, "dt_s": 2.5e-7}
QUICK = {"n_tests": 2, "duration_s": 1.0, "dt_s": 2e-6}


def _draw_rng(set_name: str, tool: str, draw: int):
    return np.random.default_rng([SETS[set_name], list(TOOLS).index(tool), draw])


def draw_design(set_name: str, tool: str, draw: int, n_tests: int = 6) -> dict:
    """The draw's truth (config overrides), its tests' operating points and kicks, and the noise seed."""
    spec = TOOLS[tool]
    rng = _draw_rng(set_name, tool, draw)
    base = drilljax.load_config({"preset": spec["preset"]})
    p = base.params
    low = 0.65 if set_name in ("holdout", "holdout3", "holdout4") else 0.75  # the holdouts' rock wider and softer
    truth = {"rock.epsilon_pa": float(p.epsilon_pa) * rng.uniform(low, 1.12)}
    for k in ROCK[1:]:
        truth[f"rock.{k}"] = float(getattr(p, k)) * rng.uniform(0.9, 1.1)
    for k in ("rack_pinion_ns_m", "seal_ns_m"):
        truth[f"rig.{k}"] = float(getattr(p, k)) * (1 + rng.choice([-1, 1]) * rng.uniform(0.05, 0.15))
    if spec["k_s"] is not None:
        truth.update({"rig.tool": "custom", "rig.tool_stiffness_n_m": float(rng.uniform(*spec["k_s"])),
                      "rig.tool_damping_ns_m": float(rng.uniform(*spec["r_d"]))})
    weights = np.sort(rng.uniform(*spec["weights"], n_tests))
    omega_low, omega_high = rng.uniform(24.0, 26.0), rng.uniform(29.0, 32.0)
    speeds = np.where(np.arange(n_tests) % 2 == 0, omega_low, omega_high) * rng.uniform(0.985, 1.015, n_tests)
    pressures = rng.choice([100.0, 135.0], n_tests)
    kicks = rng.uniform(-0.5, 0.3, n_tests)
    tests = [{"test_id": f"T{i + 1:02d}", "applied_weight_n": round(float(w), 1), "omega_rad_s": round(float(o), 3),
              "bhp_psi": float(b), "kick": float(k)}
             for i, (w, o, b, k) in enumerate(zip(weights, speeds, pressures, kicks, strict=True))]
    return {"truth": truth, "tests": tests, "noise_seed": int(rng.integers(2**31)), "preset": spec["preset"]}


def make_dataset(set_name: str, tool: str, draw: int, folder: Path, size: dict, pool) -> dict:
    """Generate and write one draw: the SPEC §5 files, ``truth.json`` and the user's ``rig.toml``."""
    t0 = time.perf_counter()
    design = draw_design(set_name, tool, draw, size["n_tests"])
    truth = drilljax.load_config({"preset": design["preset"]}).replace(design["truth"])
    user = drilljax.load_config({"preset": design["preset"]}, overrides=dict(TOOLS[tool]["user"]))
    noise, calibration = SensorNoise(), TorqueCalibration()
    rng = np.random.default_rng(design["noise_seed"])

    def one(test):
        p = _reference_params(truth, test["applied_weight_n"])
        p.update(omega_rad_s=test["omega_rad_s"], bhp_psi=test["bhp_psi"])
        return reference_run(p, dt_s=size["dt_s"], duration_s=size["duration_s"],
                             window_start_s=0.5 * size["duration_s"], start="lab", kick=test["kick"],
                             sample_every_s=1.0 / SAMPLE_RATE_HZ)

    runs = list(pool.map(one, design["tests"]))
    files, manifest, rows = {}, [], []
    for i, (test, out) in enumerate(zip(design["tests"], runs, strict=True)):
        name = f"drilloff/test_{i + 1:02d}.csv"
        files[name] = _sensors(out["samples"], test["omega_rad_s"], rng, noise, calibration)
        manifest.append({"test_id": test["test_id"], "file": name, "applied_weight_n": test["applied_weight_n"],
                         "omega_rad_s": test["omega_rad_s"], "bhp_psi": test["bhp_psi"],
                         "flow_gpm": float(truth.params.flow_gpm), "tool": user.tool})
        rows.append({**test, "d0_m": out["d0_m"], "v0_m_s": out["v0_m_s"], "reference_wall_s": out["wall_s"],
                     "late_half_rop_m_s": out["rop_m_s"], "late_half_wob_n": out["wob_n"],
                     "late_half_tob_nm": out["tob_nm"], "late_half_deflection_std_m": out["tool_deflection_std_m"],
                     "v_min_m_s": out["v_min"]})
    drops = []
    w_top = float(truth.params.weight_top_n)
    for j, kind in enumerate(DROP_KINDS):
        t, pos = reference_drop(_reference_params(truth, truth.params.applied_weight_n), kind, dt_s=size["dt_s"],
                                duration_s=DROP_DURATION_S, weight_top_n=w_top, sample_every_s=1.0 / SAMPLE_RATE_HZ)
        pos = pos + rng.normal(0, noise.drop_position_m, t.size)
        pos[0] = 0.0
        name = f"drops/drop_{j + 1:02d}.csv"
        files[name] = pd.DataFrame({"time_s": t, "position_m": pos})
        drops.append({"test_id": f"D{j + 1:02d}", "file": name, "kind": kind, "weight_n": w_top})
    record = {
        "source": "experiments/lab_datasets.py with experiments.lab_reference (numba explicit Euler)",
        "set": set_name, "tool": tool, "draw": draw, "dt_s": size["dt_s"], "start": "lab",
        "duration_s": size["duration_s"], "sample_rate_hz": SAMPLE_RATE_HZ,
        "parameters": {k: float(v) for k, v in truth.params._asdict().items() if k != "perturbation"},
        "tests": rows, "drop_weights_n": [w_top] * len(DROP_KINDS),
        "noise": dataclasses.asdict(noise), "torque_calibration": dataclasses.asdict(calibration),
        "generate_seconds": time.perf_counter() - t0,
    }
    write_lab_data(folder, {"files": files, "manifest": manifest, "drops": drops}, record)
    dio.write_text(folder / "rig.toml", user.to_user_toml(["the nominal rig a user starts from (not the truth)"]))
    return record


def dataset_folder(root: Path, tool: str, draw: int) -> Path:
    return Path(root) / tool.replace("/", "_") / f"draw_{draw}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", required=True, choices=tuple(SETS))
    ap.add_argument("--tools", default=",".join(TOOLS))
    ap.add_argument("--draws", default="1,2,3,4,5")
    ap.add_argument("--out", default=None, help="default: results/lab_datasets/SET (regenerable, not committed)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="2 tests of 1 s at 2e-6 s (CI; numbers not meaningful)")
    args = ap.parse_args(argv)
    tools = args.tools.split(",")
    unknown = [t for t in tools if t not in TOOLS]
    if unknown:
        ap.error(f"unknown tools {unknown}; choose among {', '.join(TOOLS)}")
    draws = [int(d) for d in args.draws.split(",")]
    size = QUICK if args.quick else SIZE
    root = Path(args.out or Path("results") / "lab_datasets" / args.set)
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for draw in draws:
            for tool in tools:
                folder = dataset_folder(root, tool, draw)
                if (folder / "truth.json").exists() and not args.quick:
                    print(f"== {args.set} {tool} draw {draw}: exists, kept", flush=True)
                    continue
                record = make_dataset(args.set, tool, draw, folder, size, pool)
                print(f"== {args.set} {tool} draw {draw}: {record['generate_seconds']:.0f} s -> {folder}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
