"""Benchmark of ``drilljax.maps.stability_map``: a variant-1 WOB x Omega map against single runs.

    python experiments/bench_map.py [--quick] [--n 64] [--duration 30] [--dt 1e-5]
                                    [--strategies map,vmap] [--vmap-cells 128]
                                    [--chunk-cells N] [--out results/bench_map.json]

Measures, in one process so that the figures compare like with like:

1. the single-trajectory loop: ``drilljax.simulate`` (compiled once, then timed)
   on a sample of the map's own cells spread over the grid (stick-slip steps
   cost more than steady ones, so the baseline must have the same mix), before
   and after the map; ns per Euler step;
2. the map, ``stability_map(..., strategy="map")``: an ``n x n`` grid of
   WOB_o 20-100 kN x Omega_o 5-25 rad/s (Table 4.1's sims 2-6 inside), ``duration``
   s per cell; wall time (one compile included), trajectory-steps per second,
   ns per trajectory-step (overall, and in steady state: chunks after the first,
   which holds the compile), and the ratio single ns/step / map ns per
   trajectory-step. CPU target (issue 4): ratio >= 1.6 on the 2 cores;
3. the same API with ``strategy="vmap"`` on the first ``--vmap-cells`` cells
   (a full 64 x 64 vmap map takes 2-6x longer than the map strategy on the CPU),
   two chunks, the second timed as the steady state;
4. memory per chunk: XLA's ``memory_analysis`` of the compiled per-device
   program (``jit(lax.map(simulate))`` / ``jit(vmap(simulate))``, summary only)
   at several chunk sizes, and the process's peak RSS.

Writes a table to stdout and every figure with the machine's details (CPU count,
load average before and after, versions, date) to JSON. ``--quick`` runs a 4 x 4
map of 0.5 s so that CI can exercise it. The machine is shared: rerun when the
load average before the run is not ~0.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import drilljax  # first: it sets XLA_FLAGS (small-loop threshold, one CPU device per core)

# isort: split
import jax
import jax.numpy as jnp
import numpy as np

from drilljax.config import load_config
from drilljax.maps import stability_map
from experiments.machine import wait_until_idle

ROOT = Path(__file__).resolve().parents[1]
TARGET_RATIO = 1.6






def _cpu_seconds():
    """(own process CPU s, whole-machine busy CPU s) now; the machine's is None off Linux."""
    t = os.times()
    own = t.user + t.system
    try:
        fields = [float(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
        machine = (sum(fields) - idle) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        machine = None
    return own, machine


def _grid(n: int):
    wob = ("operation.wob_n", np.linspace(20e3, 100e3, n))
    omega = ("operation.omega_rad_s", np.linspace(5.0, 25.0, n))
    return omega, wob  # x = Omega (inner), y = WOB (outer): every chunk spans all speeds


def _single_loop(cfg, x, y, sample: int) -> dict:
    """ns/step of drilljax.simulate on ``sample`` cells spread over the grid (compile excluded)."""
    (xk, xs), (yk, ys) = x, y
    n_cells = len(xs) * len(ys)
    picks = np.unique(np.linspace(0, n_cells - 1, sample).round().astype(int))
    cells = [cfg.replace({xk: float(xs[i % len(xs)]), yk: float(ys[i // len(xs)])}) for i in picks]
    settings = cfg.settings
    jax.block_until_ready(drilljax.simulate(cells[0].params, settings).summary)  # compile
    times = []
    t_start, own0, machine0 = time.perf_counter(), *_cpu_seconds()
    for c in cells:
        t0 = time.perf_counter()
        jax.block_until_ready(drilljax.simulate(c.params, settings, check=False).summary)
        times.append(time.perf_counter() - t0)
    wall, (own1, machine1) = time.perf_counter() - t_start, _cpu_seconds()
    others = None if machine0 is None else \
        max(0.0, (machine1 - machine0) - (own1 - own0)) / (wall * (os.cpu_count() or 1))
    steps = settings.n_steps
    return {"cells": [int(i) for i in picks], "seconds": times, "others_cpu_fraction": others,
            "ns_per_step": 1e9 * sum(times) / (len(times) * steps)}


def _run_map(cfg, x, y, strategy: str, chunk_cells, progress: bool) -> dict:
    stamps = []
    chunks = []
    last = [time.perf_counter(), *_cpu_seconds()]

    def on_chunk(done, total):
        now, own, machine = time.perf_counter(), *_cpu_seconds()
        stamps.append((done, now))
        wall = now - last[0]
        # CPU time other processes took during this chunk, as a fraction of the machine.
        others = None if machine is None or last[2] is None else \
            max(0.0, (machine - last[2]) - (own - last[1])) / (wall * (os.cpu_count() or 1))
        chunks.append({"cells_done": done, "wall_s": wall, "others_cpu_fraction": others})
        last[:] = [now, own, machine]

    t0 = last[0]
    with tempfile.TemporaryDirectory() as tmp:
        frame = stability_map(cfg, x, y, strategy=strategy, chunk_cells=chunk_cells, progress=progress,
                              out_csv=Path(tmp) / "map.csv", on_chunk=on_chunk)
    wall = time.perf_counter() - t0
    steps = cfg.settings.n_steps
    cells = len(frame)
    out = {
        "strategy": strategy,
        "cells": cells,
        "chunks": len(stamps),
        "wall_s": wall,
        "traj_steps": cells * steps,
        "traj_steps_per_s": cells * steps / wall,
        "ns_per_traj_step": 1e9 * wall / (cells * steps),
        "regimes": {k: int(v) for k, v in frame["regime"].where(frame["fault"] == "", "fault")
                    .value_counts().items()},
    }
    out["chunk_log"] = chunks
    if len(stamps) >= 2:
        (d0, t_first), (d1, t_last) = stamps[0], stamps[-1]
        out["first_chunk_s"] = t_first - t0  # includes the compile
        out["steady_ns_per_traj_step"] = 1e9 * (t_last - t_first) / ((d1 - d0) * steps)
        # The same over the chunks (after the first) that other processes left alone (< 5 %
        # of the machine): the figure to trust on a shared machine.
        calm = [c for c in chunks[1:] if c["others_cpu_fraction"] is not None
                and c["others_cpu_fraction"] < 0.05]
        if calm:
            cells = sum(b["cells_done"] - a["cells_done"] for a, b in zip(chunks, chunks[1:], strict=False)
                        if b in calm)
            out["uncontended_chunks"] = len(calm)
            out["uncontended_ns_per_traj_step"] = 1e9 * sum(c["wall_s"] for c in calm) / (cells * steps)
        out["others_cpu_fraction_mean"] = float(np.mean([c["others_cpu_fraction"] or 0.0 for c in chunks]))
    return out


def _memory(cfg, per_device_sizes: dict) -> dict:
    """XLA's memory_analysis of the per-device summary-only program, by strategy and cells."""
    settings = cfg.settings

    def one(p):
        trajectory = drilljax.simulate(p, settings)
        return trajectory.summary, trajectory.fault

    programs = {"map": jax.jit(lambda b: jax.lax.map(one, b)), "vmap": jax.jit(jax.vmap(one))}
    out = []
    for strategy, sizes in per_device_sizes.items():
        for n in sizes:
            spec = type(cfg.params)(*[jax.ShapeDtypeStruct((n,), jnp.float64) for _ in cfg.params])
            m = programs[strategy].lower(spec).compile().memory_analysis()
            if m is None:
                continue
            out.append({"strategy": strategy, "cells_per_device": n,
                        "argument_bytes": int(m.argument_size_in_bytes),
                        "output_bytes": int(m.output_size_in_bytes),
                        "temp_bytes": int(m.temp_size_in_bytes),
                        "bytes_per_cell": (m.argument_size_in_bytes + m.output_size_in_bytes
                                           + m.temp_size_in_bytes) / n})
    return {"per_device_program": out, "history_cells": settings.history_cells}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="4 x 4 cells of 0.5 s (CI)")
    ap.add_argument("--n", type=int, default=64, help="grid is n x n (default 64)")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per cell (default 30)")
    ap.add_argument("--dt", type=float, default=1e-5, help="Euler step [s] (default 1e-5)")
    ap.add_argument("--strategies", default="map,vmap", help="comma list of map, vmap (default both)")
    ap.add_argument("--vmap-cells", type=int, default=128,
                    help="cells of the vmap run when the map strategy also runs (default 128; 0: all)")
    ap.add_argument("--chunk-cells", type=int, default=None, help="cells per chunk (default by backend)")
    ap.add_argument("--sample", type=int, default=8, help="cells of the single-trajectory baseline")
    ap.add_argument("--no-single", action="store_true", help="skip the single-trajectory baseline")
    ap.add_argument("--single-duration", type=float, default=None, metavar="S",
                    help="simulated seconds of each baseline trajectory (default: --duration; ns/step "
                         "does not depend on it beyond dispatch overhead)")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench_map.json"))
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    ap.add_argument("--wait-idle", type=float, default=0.0, metavar="SECONDS",
                    help="first wait up to SECONDS until other processes leave the CPUs idle")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.duration, args.vmap_cells, args.sample = 4, 0.5, 8, 2

    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    cfg = load_config({"preset": "table4.1-sim2"}, {"numerics.duration_s": args.duration,
                                                   "numerics.dt_s": args.dt})
    x, y = _grid(args.n)
    devices = jax.devices()
    idle = wait_until_idle(args.wait_idle) if args.wait_idle > 0 else {"waited_s": 0.0}
    record = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "devices": [str(d) for d in devices],
                    "backend": devices[0].platform, "loadavg_before": os.getloadavg(),
                    "idle_check": idle},
        "versions": {"python": sys.version.split()[0], "jax": jax.__version__, "numpy": np.__version__},
        "problem": {"preset": "table4.1-sim2", "grid": f"{args.n} x {args.n}",
                    "x": {"key": x[0], "lo": float(x[1][0]), "hi": float(x[1][-1])},
                    "y": {"key": y[0], "lo": float(y[1][0]), "hi": float(y[1][-1])},
                    "duration_s": args.duration, "dt_s": args.dt, "steps_per_cell": cfg.settings.n_steps,
                    "history_cells": cfg.settings.history_cells},
        "target_ratio": TARGET_RATIO,
    }
    print(f"{args.n} x {args.n} map, {args.duration:g} s per cell at dt = {args.dt:g} s "
          f"({cfg.settings.n_steps} steps), {len(devices)} {devices[0].platform} device(s)", flush=True)

    single = []
    cfg_single = cfg if args.single_duration is None else cfg.replace(
        {"numerics.duration_s": args.single_duration})
    if not args.no_single:
        single.append(_single_loop(cfg_single, x, y, args.sample))
        print(f"single trajectory (before): {single[-1]['ns_per_step']:.1f} ns/step", flush=True)

    runs = []
    for strategy in strategies:
        xs = x
        ys = y
        if strategy == "vmap" and "map" in strategies and args.vmap_cells:
            # A subset of whole rows (every speed), split into two chunks: compile, then steady state.
            rows = max(1, -(-args.vmap_cells // args.n))
            ys = (y[0], y[1][:rows])
            chunk = args.chunk_cells or max(1, rows * args.n // 2)
        else:
            chunk = args.chunk_cells
        run = _run_map(cfg, xs, ys, strategy, chunk, progress=not args.quiet)
        runs.append(run)
        print(f"{strategy:>5}: {run['cells']} cells in {run['wall_s']:.1f} s, "
              f"{run['traj_steps_per_s']:.3g} trajectory-steps/s, {run['ns_per_traj_step']:.1f} ns per "
              f"trajectory-step (steady state {run.get('steady_ns_per_traj_step', float('nan')):.1f})",
              flush=True)

    if not args.no_single:
        single.append(_single_loop(cfg_single, x, y, args.sample))
        print(f"single trajectory (after):  {single[-1]['ns_per_step']:.1f} ns/step", flush=True)
        ns_single = float(np.mean([s["ns_per_step"] for s in single]))
        record["single"] = {"runs": single, "ns_per_step": ns_single}
        for run in runs:
            run["ratio"] = ns_single / run["ns_per_traj_step"]
            if "steady_ns_per_traj_step" in run:
                run["steady_ratio"] = ns_single / run["steady_ns_per_traj_step"]
            if "uncontended_ns_per_traj_step" in run:
                run["uncontended_ratio"] = ns_single / run["uncontended_ns_per_traj_step"]
            run["meets_target"] = bool(run["ratio"] >= TARGET_RATIO)
    record["maps"] = runs

    n_dev = len(devices)
    default_chunk = 256 if devices[0].platform == "cpu" else 16384
    sizes = {"map": sorted({max(2, default_chunk // n_dev), 2048}),
             "vmap": [256, 16384 // n_dev] if args.quick is False else [8, 64]}
    record["memory"] = _memory(cfg, sizes)
    record["memory"]["peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    record["machine"]["loadavg_after"] = os.getloadavg()
    # Our own process runs n_dev threads flat out; anything above that load was someone else.
    record["machine"]["contended"] = bool(max(record["machine"]["loadavg_after"][:2]) > n_dev + 0.5)

    print("\nstrategy  cells   wall [s]  ns/traj-step  steady  ratio (target >= 1.6)")
    for run in runs:
        steady = run.get("steady_ns_per_traj_step", float("nan"))
        print(f"{run['strategy']:>8} {run['cells']:6d} {run['wall_s']:10.1f} {run['ns_per_traj_step']:13.1f} "
              f"{steady:7.1f}  {run.get('ratio', float('nan')):.2f}")
    if "single" in record:
        print(f"  single {1:6d} {'':>10} {record['single']['ns_per_step']:13.1f}")
    for m in record["memory"]["per_device_program"]:
        print(f"memory {m['strategy']:>4} {m['cells_per_device']:6d} cells/device: "
              f"args {m['argument_bytes']} B, out {m['output_bytes']} B, temp {m['temp_bytes']} B "
              f"({m['bytes_per_cell']:.0f} B/cell)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(tmp, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
