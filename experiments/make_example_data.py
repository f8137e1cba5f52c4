"""Regenerate data/examples: a lab dataset made as a real rig would make it, by nothing the fit shares.

* The rig is integrated by ``experiments.lab_reference`` (an independent numba explicit
  Euler, not drilljax's integrator) at a converged step, dt = 2.5e-7 s, from its ``"lab"``
  start (d0 without the rig friction) with a seeded random kick of 0.5-3 % (random sign):
  every record begins with a transient of a few seconds before its limit cycle.
* 6 drill-off tests of 12 s at 1300-2300 N, sampled at 1 kHz; 4 drop tests (2 head,
  2 string) under the rig's own weight W_top = ``rig.weight_top_n`` = 362.47 N (SPEC §5),
  written with the manifest column ``weight_n``.
* The sensor model of ``identification.synthetic`` (its ``SensorNoise`` and the Appendix B
  torque calibration), through ``experiments.identification_study.simulate_lab_data``,
  the generator of the identification study.

True parameters deviate from Table 5.1/5.2 (rock 5-10 % off, tool stiffness +8 %, damping
2200 N s/m, R_rp 190, R_seal 700 N s/m) so that a fit has something to find; the manifest
names the tool "double-strong" as a lab would. ``data/examples/rig.toml`` is the NOMINAL
rig a user starts from: the ``lab-double-strong`` preset and nothing else. ``truth.json``
holds the true values, the seeds and how the data were made.

    python experiments/make_example_data.py [--out DIR]   # ~1-3 min on 2 cores
"""

from __future__ import annotations  # noqa: I001  (drilljax before jax: it sets the XLA flags)

import argparse
import dataclasses
import shutil
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import drilljax
import drilljax.outputs as dio
from experiments import identification_study as study
from identification.data import TorqueCalibration
from identification.synthetic import SAMPLE_RATE_HZ, SensorNoise

OUT = Path(__file__).resolve().parents[1] / "data" / "examples"
PRESET = "lab-double-strong"

TRUE = {
    "rig.tool": "custom", "rig.tool_stiffness_n_m": 1.08 * 662_428.95, "rig.tool_damping_ns_m": 2200.0,
    "rig.rack_pinion_ns_m": 190.0, "rig.seal_ns_m": 700.0,
    "rock.epsilon_pa": 1.10 * 116.729e6, "rock.zeta": 0.95 * 0.8269, "rock.sigma_pa": 1.05 * 11.682e6,
    "rock.gamma_mu": 1.10 * 7.4473 * 0.25,
}
WEIGHTS_N = np.linspace(1300.0, 2300.0, 6)
DURATION_S = 12.0
DT_S = 2.5e-7
SEED = 2017

# Digits written: far below each sensor's noise (SensorNoise: 5 N, 0.05 rad/s, 0.01 A, 2 um head,
# 0.5 um laser, 0.2 mm drop), so the files stay small (~5 MB) and lose nothing the fit can see.
DECIMALS = {"wob_n": 3, "omega_rad_s": 5, "motor_current_a": 6, "bit_position_m": 9, "head_position_m": 9,
            "tool_deflection_m": 9, "position_m": 7}

RIG_TOML = f'''\
# The NOMINAL lab rig a user starts from before fitting data/examples: Table 5.1 with the
# double-strong tool of Table 5.2 (662 428.95 N/m, 2500 N s/m), R_rp 170 and R_seal 750 N s/m,
# the rig's own weights (rig.weight_top_n 362.47 N for the drops) and the preset's numerics.
# Nothing differs from the preset: the true values (truth.json) are what a fit must find.
variant = 2
preset = "{PRESET}"
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT, help=f"output folder (default: {OUT})")
    out = ap.parse_args(argv).out
    t0 = time.perf_counter()
    truth = drilljax.load_config({"preset": PRESET}, overrides=TRUE)
    kick_seeds = [study._seed_int(SEED, 7, i) for i in range(len(WEIGHTS_N))]
    noise, calibration = SensorNoise(), TorqueCalibration()
    rng = np.random.default_rng([SEED, 11])
    with ThreadPoolExecutor(max_workers=2) as pool:
        data = study.simulate_lab_data(truth, WEIGHTS_N, kick_seeds, rng, dt_s=DT_S, duration_s=DURATION_S,
                                 tool_label="double-strong", pool=pool, noise=noise, calibration=calibration)
    p = truth.params
    record = {
        "source": "experiments/make_example_data.py: experiments/lab_reference.py explicit Euler at 2.5e-7 s, "
                  "lab start (d0 without the rig friction) with a seeded random kick of 0.5-3 %; "
                  "sensor noise of identification/synthetic.py",
        "integrator": "experiments.lab_reference (numba explicit Euler)",
        "dt_s": DT_S,
        "start": "lab",
        "seed": SEED,
        "kick_seeds": kick_seeds,
        "noise_seed": [SEED, 11],
        "parameters": {k: float(v) for k, v in p._asdict().items() if k not in ("perturbation", "applied_weight_n")},
        "tool": "custom (manifest: double-strong)",
        "nominal_config": f"rig.toml: preset {PRESET!r}",
        "applied_weights_n": [float(w) for w in WEIGHTS_N],
        "duration_s": DURATION_S,
        "sample_rate_hz": SAMPLE_RATE_HZ,
        # per test: its kick, start and the reference's late-half statistics (no timings: the file is reproducible)
        "tests": [{k: v for k, v in t.items() if k != "reference_wall_s"} for t in data["tests"]],
        "drop_kinds": list(study.DROP_KINDS),
        "drop_duration_s": study.DROP_DURATION_S,
        "drop_weights_n": data["drop_weights_n"],
        "noise": dataclasses.asdict(noise),
        "torque_calibration": dataclasses.asdict(calibration),
        "decimals_written": DECIMALS,
    }
    for sub in ("drilloff", "drops"):  # no stale files of an older, larger set
        shutil.rmtree(out / sub, ignore_errors=True)
    study.write_lab_data(out, data, record, decimals=DECIMALS)
    dio.write_text(out / "rig.toml", RIG_TOML)
    kicks = ", ".join(f"{t['kick']:+.3f}" for t in data["tests"])
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s (kicks {kicks})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
