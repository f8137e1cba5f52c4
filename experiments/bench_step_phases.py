"""ns per step of explicit Euler and imex-switch second by second along one lab run, and the float64 tanh's cost.

A lab run starts in steady drilling, with the bit's axial velocity V far outside the wearflat
friction's band, and settles within a few seconds into an axial limit cycle that spends most
of its steps inside it. imex-switch's step costs more there: its root's sigmoids are tanh
calls, and XLA's float64 tanh is cheap only where its argument is saturated. This benchmark
shows both:

1. One ``--duration`` s run (whole seconds, default 12) of ``--preset`` (default
   lab-single-strong) per method, explicit Euler and imex-switch, each at the preset's
   default numerics and cut into 1 s pieces: each piece is the simulator's loop of blocks
   (``drilljax._simulation._run_blocks``, AOT-compiled once per method) started from the
   state that method's run reached there. Each piece is timed ``--rounds`` times (default 5),
   the two methods interleaved, each round's fastest of three calls; medians.
2. A chain of 10^6 dependent float64 calls y <- f(y) * 0.999999 + c in a ``fori_loop``, for
   tanh, exp and the identity, with c = 30 (tanh's argument settles at ~31: saturated) and
   c = 0.3 (at ~1.1: not). The identity's row is the chain's own multiply-add, to subtract.

Writes ``bench_step_phases.csv`` (1) and ``bench_step_phases_chain.csv`` (2) to ``--out``
(default ``results/``, overwritten), each with the date, commit and load average of the run,
and prints both.

    python experiments/bench_step_phases.py [--preset NAME] [--duration S] [--rounds N] [--out DIR]
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import drilljax  # noqa: E402,F401,I001  (first: float64 and the XLA flags)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import drilljax._simulation as simulation  # noqa: E402  (private: the simulator's compiled loop, timed)
from drilljax import outputs  # noqa: E402
from drilljax.config import ConfigError  # noqa: E402
from experiments.common import REPO, RESULTS, config  # noqa: E402

METHODS = ("euler", "imex-switch")


def _pieces(preset: str, method: str, duration_s: int):
    """(compiled 1 s loop, params, the carries at 0, 1, ... s, d0, steps per piece)."""
    cfg = config(preset, {"numerics.duration_s": duration_s, "numerics.method": method})
    params, settings = simulation._as_arrays(cfg.params), cfg.settings
    samples = round(1.0 / (settings.dt_s * settings.save_every))
    carry, d0 = simulation._init_jit(params, settings)
    loop = jax.jit(simulation._run_blocks, static_argnums=(3, 4)).lower(params, carry, d0, settings,
                                                                         samples).compile()
    carries = [carry]
    for _ in range(duration_s - 1):
        carry, _ = loop(params, carry, d0)
        carries.append(carry)
    jax.block_until_ready(carries)
    return loop, params, carries, d0, samples * settings.save_every


def by_second(preset: str, duration_s: int, rounds: int) -> pd.DataFrame:
    runs = {m: _pieces(preset, m, duration_s) for m in METHODS}
    n_pieces = len(runs["euler"][2])
    best = {m: np.zeros((n_pieces, rounds)) for m in METHODS}
    for r in range(rounds):
        for m, (loop, params, carries, d0, steps) in runs.items():
            for k, carry in enumerate(carries):
                walls = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    jax.block_until_ready(loop(params, carry, d0))
                    walls.append(time.perf_counter() - t0)
                best[m][k, r] = 1e9 * min(walls) / steps
    euler, switch = np.median(best["euler"], axis=1), np.median(best["imex-switch"], axis=1)
    return pd.DataFrame({"preset": preset, "from_s": np.arange(n_pieces, dtype=float),
                         "euler_ns_per_step": euler, "imex_switch_ns_per_step": switch,
                         "ratio": switch / euler})


def transcendental_chain(n: int = 1_000_000) -> pd.DataFrame:
    rows = []
    for name, f in (("tanh", jnp.tanh), ("exp", lambda x: jnp.exp(-jnp.abs(x))), ("identity", lambda x: 0.5 * x)):
        for c in (0.3, 30.0):
            def chain(x, f=f):  # each call depends on the last: latency, as in Newton's iterations
                return jax.lax.fori_loop(0, n, lambda _, y: f(y) * 0.999999 + x, x)

            compiled = jax.jit(chain).lower(jnp.float64(c)).compile()
            settled = float(compiled(jnp.float64(c)))  # the argument the calls settle at
            walls = []
            for _ in range(5):
                t0 = time.perf_counter()
                compiled(jnp.float64(c)).block_until_ready()
                walls.append(time.perf_counter() - t0)
            rows.append({"function": name, "offset_c": c, "argument_settled": settled,
                         "ns_per_call": 1e9 * min(walls) / n})
    return pd.DataFrame(rows)


def _run_info() -> dict:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=REPO)
    return {"date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "commit": commit.stdout.strip() or "unknown", "load_average_1min": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="lab-single-strong", help="a preset (default lab-single-strong)")
    ap.add_argument("--duration", type=int, default=12, help="simulated seconds, whole, at least 1 (default 12)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds, at least 1 (default 5)")
    ap.add_argument("--out", type=Path, default=RESULTS,
                    help="output folder (default results/, whose CSV files this overwrites)")
    args = ap.parse_args(argv)
    if args.duration < 1:
        ap.error(f"--duration must be a whole number of seconds, at least 1, got {args.duration}")
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {args.rounds}")
    try:
        config(args.preset, {})
    except ConfigError as exc:
        ap.error(f"--preset: {exc}")
    info = _run_info()
    phases = by_second(args.preset, args.duration, args.rounds).assign(**info)
    chain = transcendental_chain().assign(**info)
    args.out.mkdir(parents=True, exist_ok=True)
    outputs.write_csv(args.out / "bench_step_phases.csv", phases)
    outputs.write_csv(args.out / "bench_step_phases_chain.csv", chain)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(phases.to_string(index=False))
        print(chain.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
