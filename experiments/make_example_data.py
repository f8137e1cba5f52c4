"""Regenerate data/examples: a synthetic lab dataset made by ``drilljax synth``'s generator.

True parameters deviate from Table 5.1/5.2 (rock +-5-10 %, tool stiffness +8 %, damping
2200 N s/m, R_rp 190, R_seal 700 N s/m) so that a fit has something to find; the manifest
names the tool "double-strong" as a lab would. ``data/examples/rig.toml`` is the NOMINAL
rig (Table 5.1/5.2) a user would start from; ``truth.json`` holds the true values.

    python experiments/make_example_data.py
"""

from pathlib import Path

import numpy as np

import drilljax
from identification.synthetic import make_lab_dataset

OUT = Path(__file__).resolve().parents[1] / "data" / "examples"

TRUE = {
    "rig.tool": "custom", "rig.tool_stiffness_n_m": 1.08 * 662_428.95, "rig.tool_damping_ns_m": 2200.0,
    "rig.rack_pinion_ns_m": 190.0, "rig.seal_ns_m": 700.0,
    "rock.epsilon_pa": 1.10 * 116.729e6, "rock.zeta": 0.95 * 0.8269, "rock.sigma_pa": 1.05 * 11.682e6,
    "rock.gamma_mu": 1.10 * 7.4473 * 0.25,
    # Drops run with the motor head and no plates: W_top = 362.47 N, W_bot = 84.06 N.
    "operation.applied_weight_n": 362.47 + 84.06,
}


def main():
    true = drilljax.load_config({"preset": "lab-double-strong"}, overrides=TRUE)
    make_lab_dataset(true, OUT, applied_weights_n=np.linspace(1300.0, 2300.0, 8), duration_s=4.0, seed=2017,
                     tool_label="double-strong")
    nominal = drilljax.load_config({"preset": "lab-double-strong"},
                                   overrides={"operation.applied_weight_n": 362.47 + 84.06})
    nominal.write_toml(OUT / "rig.toml")  # what the user knows before fitting
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
