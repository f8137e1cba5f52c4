"""Appendix C riser: the cost of 200 s simulated, and how it grows with the number of segments n.

Per n in (10, 20, 40): the Table 1 preset at k_tension 1.1 (diffrax Kvaerno5, rtol 1e-6),
one call to compile and a timed second call (``jax.block_until_ready``); the solver's
accepted and rejected steps. Beside it the thesis's 20-sim figure: 12.24 s for 200 s with
242,799 model evaluations (BDF, tolerance 1e-6). diffrax counts steps, not right-hand-side
evaluations (Kvaerno5: 7 stages a step, each with a few simplified-Newton iterations).

Writes results/riser_cost.csv.

    python experiments/riser_cost.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import pandas as pd

import drilljax  # noqa: E402, F401
from drilljax.riser import load_riser_config, solve
from experiments import common

THESIS = {"segments": "20-sim (thesis)", "duration_s": 200.0, "wall_s": 12.24, "model_evaluations": 242_799}


def measure(n: int, duration_s: float) -> dict:
    cfg = load_riser_config({"preset": "appendix-c-table1"},
                            overrides={"riser.segments": n, "numerics.duration_s": duration_s})
    p, settings = cfg.params, cfg.settings
    t0 = time.perf_counter()
    jax.block_until_ready(solve(p, n, settings, jnp.zeros(6 * n)).q)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = solve(p, n, settings, jnp.zeros(6 * n))
    jax.block_until_ready(sol.q)
    wall = time.perf_counter() - t0
    return {"segments": n, "duration_s": duration_s, "wall_s": wall, "first_call_s": first,
            "steps": int(sol.steps), "rejected_steps": int(sol.rejected), "ok": bool(sol.ok)}


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("riser_cost", args)
    sizes, duration = ((4, 8), 5.0) if run.quick else ((10, 20, 40), 200.0)
    rows = []
    for n in sizes:
        rows.append(measure(n, duration))
        print(f"  n = {n:3d}: {rows[-1]['wall_s']:.2f} s for {duration:g} s simulated, {rows[-1]['steps']} steps "
              f"({rows[-1]['rejected_steps']} rejected), first call {rows[-1]['first_call_s']:.1f} s", flush=True)
    frame = pd.DataFrame(rows)
    base = frame.wall_s.iloc[0]
    frame["wall_relative_to_smallest_n"] = frame.wall_s / base
    frame = pd.concat([frame, pd.DataFrame([THESIS])], ignore_index=True)
    run.csv("riser_cost.csv", frame)
    with pd.option_context("display.width", 200):
        print(frame.to_string(index=False))
    run.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main())
