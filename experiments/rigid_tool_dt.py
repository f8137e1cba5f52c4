"""Rigid tool: explicit Euler through the friction contact band, and the roughness of its means.

The rigid tool (Table 5.2, 3e7 N/m) chatters at ~300 Hz and its bit passes V = 0 every
cycle. Inside the friction band (|V| ~ 1/|c1|) explicit Euler is stable only for
dt < ``drilljax.friction_band_dt_limit_s`` (3.9e-7 s on the lab rig). This script
measures, on the ``lab-rigid`` preset (Table 5.1):

1. the window means over a range of dt, each twice with the start kick changed by 1e-5
   (relative): the spread says whether the run is chaotic, the trend how ROP converges;
   for explicit Euler (``numerics.method = "euler"``, the thesis's scheme, the subject of
   the study) and, beside it, the preset's default (``"imex-switch"``, column ``method``);
2. at dt below the limit, d ln(mean ROP)/d ln ε by forward mode (``jax.jacfwd``) against
   central differences of half-width h = 2e-2, 2e-3, 2e-4: the pathwise derivative follows
   fine wiggles, the wide secant the trend (why the fit checks each test for roughness);
   with explicit Euler at 2.5e-7 s, and with the default method at the default 1e-5 s.

Writes results/rigid_tool_dt.csv, results/rigid_tool_roughness.csv, results/rigid_tool_dt.png.

    python experiments/rigid_tool_dt.py [--quick] [--out results]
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

import drilljax
from drilljax import friction_band_dt_limit_s
from experiments import common

KICK = 0.01
DEFAULT = common.config("lab-rigid").settings.method  # the preset's own method, beside Euler


def means(cfg, kick):
    c = cfg.replace({"numerics.perturbation": kick})
    tr = drilljax.simulate(c.params, c.settings, check=False)
    s = tr.summary
    half = len(tr.v) // 2
    return {"rop_m_s": float(s.rop_m_s), "wob_n": float(s.wob_n), "tob_nm": float(s.tob_nm),
            "bit_bounce_fraction": float(s.bit_bounce_fraction), "v_std_m_s": float(np.std(np.asarray(tr.v)[half:]))}


def dt_table(weight, duration, dts, method="euler"):
    rows = []
    for dt in dts:
        cfg = common.config("lab-rigid", {"numerics.duration_s": duration, "operation.applied_weight_n": weight,
                                          "numerics.dt_s": dt, "numerics.save_every": max(1, round(1e-3 / dt)),
                                          "numerics.method": method})
        a, b = means(cfg, KICK), means(cfg, KICK * (1 + 1e-5))
        spread = max(abs(a[k] - b[k]) / abs(a[k]) for k in ("rop_m_s", "wob_n", "tob_nm"))
        rows.append({"method": method, "applied_weight_n": weight, "duration_s": duration, "dt_s": dt, **a,
                     "twin_relative_spread": spread,
                     "euler_band_factor": 2 * dt / friction_band_dt_limit_s(cfg.params, False)})
    return pd.DataFrame(rows)


def roughness(weights, duration, dt, steps, method="euler"):
    rows = []
    for w in weights:
        cfg = common.config("lab-rigid", {"numerics.duration_s": duration, "operation.applied_weight_n": w,
                                          "numerics.dt_s": dt, "numerics.save_every": round(1e-3 / dt),
                                          "numerics.method": method})
        p, settings = cfg.params, cfg.settings

        def rop(z, p=p, settings=settings):
            return drilljax.simulate(p._replace(epsilon_pa=p.epsilon_pa * jnp.exp(z)), settings).summary.rop_m_s

        f = jax.jit(rop)
        r0 = float(f(0.0))
        # (dROP/d ln eps) / ROP: ROP itself may be near zero or negative on a bouncing bit.
        rows.append({"integrator": method, "dt_s": dt, "applied_weight_n": w, "method": "forward mode", "h": 0.0,
                     "rop_m_s": r0,
                     "dlnrop_dlneps": float(jax.jit(jax.jacfwd(rop))(0.0)) / r0})  # forward mode: O(1) memory
        for h in steps:
            rows.append({"integrator": method, "dt_s": dt, "applied_weight_n": w, "method": "central difference",
                         "h": h, "rop_m_s": r0,
                         "dlnrop_dlneps": float((f(h) - f(-h)) / (2 * h)) / r0})
    return pd.DataFrame(rows)


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("rigid_tool_dt", args)
    if run.quick:
        table = pd.concat([dt_table(1500.0, 0.5, (1e-5, 1e-6)), dt_table(1500.0, 0.5, (1e-5,), DEFAULT)])
        rough = pd.concat([roughness((1600.0,), 0.5, 1e-6, (2e-2, 2e-4)),
                           roughness((1600.0,), 0.5, 1e-5, (2e-2, 2e-4), DEFAULT)])
    else:
        table = pd.concat([dt_table(1500.0, 2.0, (1e-5, 4e-6, 1e-6, 4e-7, 2e-7, 1e-7)),
                           dt_table(1500.0, 2.0, (2e-5, 1e-5, 4e-6, 1e-6), DEFAULT)])
        steps = (2e-2, 2e-3, 2e-4)
        rough = pd.concat([roughness((1300.0, 1600.0, 1900.0), 4.0, 2.5e-7, steps),
                           roughness((1300.0, 1600.0, 1900.0), 4.0, 1e-5, steps, DEFAULT)])
    run.csv("rigid_tool_dt.csv", table)
    run.csv("rigid_tool_roughness.csv", rough)

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for (method, g), c in zip(table.groupby("method", sort=False), ("C0", "C2")):
        ax1.semilogx(g.dt_s, g.rop_m_s * 1e3, "o-", color=c, label=f"{method}: mean ROP")
    limit = friction_band_dt_limit_s(common.config("lab-rigid").params, False)
    ax1.axvline(limit, color="k", ls="--", lw=1, label=f"friction-band limit {limit:.2g} s")
    ax1.set_xlabel("step dt [s]")
    ax1.set_ylabel("mean ROP [mm/s]")
    ax1.set_title("lab-rigid, 1500 N: mean ROP against dt")
    ax1.legend(loc="upper left")
    ax1b = ax1.twinx()
    for (_, g), m in zip(table.groupby("method", sort=False), ("s", "^")):
        ax1b.loglog(g.dt_s, g.twin_relative_spread, m + ":", color="C3")
    ax1b.set_ylabel(f"twin-run spread (kick × (1+1e-5)) [-]; ■ euler, ▲ {DEFAULT}", color="C3")
    for (integ, w), g in rough.groupby(["integrator", "applied_weight_n"], sort=False):
        fd = g[g.method == "central difference"]
        fm = g[g.method == "forward mode"].dlnrop_dlneps.iloc[0]
        ax2.semilogx(fd.h, fd.dlnrop_dlneps, "o-" if integ == "euler" else "^--",
                     label=f"{integ} {g.dt_s.iloc[0]:.2g} s, {w:.0f} N (forward mode {fm:.3g})")
    ax2.axhline(-1.0, color="k", lw=0.8, ls=":")
    ax2.set_xlabel("central-difference half-width h in ln ε [-]")
    ax2.set_ylabel("d ln ROP / d ln ε [-]")
    ax2.set_yscale("symlog", linthresh=2.0)
    ax2.set_title(f"roughness: euler below the limit, {DEFAULT} at 1e-5 s")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    run.png("rigid_tool_dt.png", fig)
    print(table.to_string(index=False, float_format="%.6g"))
    print(rough.to_string(index=False, float_format="%.4g"))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
