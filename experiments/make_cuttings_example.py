"""Make the shipped cuttings example, data/examples/cuttings/ (SPEC §7 formats).

Eight samples of a grey-shale section drilled at WOB 40-90 kN, after Appendix D §4.3.1: the
cuttings grow coarser with WOB up to a threshold (here 72 kN, inside the paper's 70-75 kN)
and finer above it, where the bit regrinds cuttings before the fluid removes them, while
the ROP keeps rising. Each sample's true size distribution is a Rosin-Rammler law
R(x) = exp(-(x/d')^m) with

    d'(W) = 600 µm + 14 µm/kN (W - 40 kN)            for W <= 72 kN
            d'(72 kN) - 28 µm/kN (W - 72 kN)         above,
    m(W)  = 1.15, falling by 0.012 per kN above 72 kN (the reground fines widen it),

sieved on Appendix D §4.1's set (2.36, 1.18, 0.850, 0.425, 0.300, 0.100 mm and the pan;
2.36 mm as Table 1 has it, the text's "2300 µm" read as the standard 2.36 mm sieve): the
true mass on each sieve of a ~100 g portion (the paper sieves 100 g), plus weighing noise
(N(0, 0.3 g) per fraction: balance and sieve losses, floored at 0, rounded to the 0.01 g of the balance). ROP rises
linearly with WOB (9 to 24 m/h) and the rotary speed wanders (90-110 rpm), which
ROP_n = ROP·100/rpm (eq. 1) takes out. Depths 39.3-63.6 m as Section 1 of §4.3.1.

Writes sieves.csv, samples.csv and truth.csv (the true d', m of every sample).

    python experiments/make_cuttings_example.py [--out data/examples/cuttings] [--seed 15]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from drilljax import outputs
from identification.cuttings import rosin_rammler_retained

SIEVES_UM = (2360.0, 1180.0, 850.0, 425.0, 300.0, 100.0)
THRESHOLD_KN = 72.0
WEIGHING_SD_G = 0.3


def true_distribution(wob_kn):
    """(d' [µm], m) of the example's Rosin-Rammler law at WOB ``wob_kn`` [kN]."""
    wob_kn = np.asarray(wob_kn, dtype=float)
    rise = 600.0 + 14.0 * (np.minimum(wob_kn, THRESHOLD_KN) - 40.0)
    dprime = rise - 28.0 * np.maximum(wob_kn - THRESHOLD_KN, 0.0)
    m = 1.15 - 0.012 * np.maximum(wob_kn - THRESHOLD_KN, 0.0)
    return dprime, m


def sieve_masses(dprime_um, m, total_g, rng, sieves_um=SIEVES_UM, sd_g=WEIGHING_SD_G):
    """Masses on each sieve and the pan of a ``total_g`` portion with weighing noise (0.01 g balance)."""
    retained = rosin_rammler_retained(np.asarray(sieves_um), dprime_um, m)  # cumulative, coarsest first
    fractions = np.diff(np.concatenate([[0.0], retained, [1.0]]))
    mass = total_g * fractions + rng.normal(0.0, sd_g, fractions.size)
    return np.round(np.maximum(mass, 0.0), 2)


def make(seed: int = 15):
    rng = np.random.default_rng(seed)
    wob_kn = np.linspace(40.0, 90.0, 8)
    dprime, m = true_distribution(wob_kn)
    ids = [f"S{12 + i:02d}" for i in range(wob_kn.size)]
    sieve_rows, sample_rows, truth_rows = [], [], []
    for i, sample in enumerate(ids):
        total = 100.0 + rng.uniform(-1.0, 1.0)  # "a hundred grams" as weighed out
        mass = sieve_masses(dprime[i], m[i], total, rng)
        for mesh, g in zip((*SIEVES_UM, 0.0), mass, strict=True):
            sieve_rows.append({"sample_id": sample, "mesh_um": mesh, "retained_g": g})
        rpm = float(np.round(100.0 + rng.uniform(-10.0, 10.0), 1))
        rop_100 = 9.0 + 15.0 * (wob_kn[i] - 40.0) / 50.0
        sample_rows.append({"sample_id": sample, "depth_m": round(39.3 + i * (63.6 - 39.3) / 7, 2),
                            "wob_n": wob_kn[i] * 1e3, "rop_m_h": round(rop_100 * rpm / 100.0, 3), "rpm": rpm,
                            "bit": "roller-cone", "tool": "none", "formation": "grey shale"})
        truth_rows.append({"sample_id": sample, "wob_n": wob_kn[i] * 1e3, "dprime_um": dprime[i], "m": m[i],
                           "rop_n_m_h": rop_100, "total_g": total})
    return pd.DataFrame(sieve_rows), pd.DataFrame(sample_rows), pd.DataFrame(truth_rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=REPO / "data" / "examples" / "cuttings")
    p.add_argument("--seed", type=int, default=15)
    args = p.parse_args(argv)
    sieves, samples, truth = make(args.seed)
    outputs.write_csv(args.out / "sieves.csv", sieves)
    outputs.write_csv(args.out / "samples.csv", samples)
    outputs.write_csv(args.out / "truth.csv", truth)
    print(f"wrote {args.out}/sieves.csv ({len(samples)} samples x {len(SIEVES_UM) + 1} fractions), "
          "samples.csv, truth.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
