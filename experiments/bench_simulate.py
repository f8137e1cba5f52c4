"""Benchmark of ``drilljax.simulate`` (variant 1, Table 4.1 sim 2): ns per Euler step.

    python experiments/bench_simulate.py [--quick] [--out results/bench_simulate.json]

Measures, all in one process so that the ratios compare like with like:

1. one trajectory, ``drilljax.simulate`` compiled once (only the second and later
   calls are timed, ``jax.block_until_ready``), at K = 256 cells (dt 1e-5 and
   5e-6) and K = 4096 (dt 5e-6: the config refuses 1e-5 there), 1e6 steps; the
   K comparison is at equal dt, and ns/step should not depend on K (SPEC §2);
2. the plain NumPy oracle (``tests/oracle.py``, full history) on the same run,
   and its slowdown oracle/drilljax;
3. a numba ``@njit`` loop of the same ring-buffer algorithm
   (``experiments/numba_ring.py``), first checked against drilljax's final
   state and history (1e5 steps, asserted to 1e-9 relative), then timed;
4. batched throughput, ``drilljax.simulate_batch(..., summary_only=True)`` for
   batches of 64 (1e6 steps) and 1024 (1e5 steps) with wob_n varied across the
   batch, strategies "map" and "vmap", in ns per trajectory-step, and the
   throughput ratio against one trajectory of the same settings;
5. the compiled HLO of the single-trajectory program at K = 256 and 4096 (and
   of the batched "map"/"vmap" programs at K = 256): how many ``copy``
   instructions produce the history buffer's shape f64[K] (0 means XLA updates
   it in place), and whether the while loops were hoisted as small calls
   (``xla_cpu_small_call="true"``, see ``drilljax/__init__.py``).

Writes a table to stdout and every figure with the machine's details (CPU count,
load average before and after, versions, date) to JSON. ``--quick`` runs tiny
sizes (2e4 steps, batches of 8 and 16, one repeat) so that CI can exercise it.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import drilljax  # first: it sets XLA_FLAGS (small-loop threshold, one CPU device per core)

# isort: split
import jax
import numpy as np

from drilljax import _batch as dj_batch  # private: this benchmark times and inspects the compiled blocks
from drilljax import _simulation as dj_sim

ROOT = Path(__file__).resolve().parents[1]

from experiments.machine import cpu_busy_fraction, wait_until_idle
from experiments.numba_ring import STATE_FIELDS, simulate_ring

PRESET = "table4.1-sim2"
WOB_RANGE_N = (70_000.0, 84_000.0)  # wob_n spread across a batch (preset: 76 900 N)


def load_oracle():
    """``oracle_simulate`` from tests/oracle.py (tests/ is not a package)."""
    spec = importlib.util.spec_from_file_location("drilljax_tests_oracle", ROOT / "tests" / "oracle.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.oracle_simulate


def make_config(cells: int, dt: float, n_steps: int):
    cfg = drilljax.load_config(
        {"preset": PRESET},
        overrides={"numerics.history_cells": cells, "numerics.dt_s": dt, "numerics.duration_s": n_steps * dt},
    )
    assert cfg.settings.n_steps == n_steps, (cfg.settings.n_steps, n_steps)
    assert cfg.settings.history_cells == cells and cfg.settings.dt_s == dt
    return cfg


RETRY = {"retries": 0, "wait_s": 30.0}  # set by main(): reruns of a contended measurement


def time_calls(fn, repeats: int, expected_cpu: float = 1.0):
    """Time ``fn``: (seconds of the first call, which compiles; seconds of the next ``repeats``; info).

    info["cpu_over_wall"] is this process's CPU time over the wall time per timed
    call: ~1 for one trajectory, ~n_devices for a batch, when no other process
    takes the cores. A measurement with any repeat under 0.85 * expected_cpu is
    contended: it is repeated (after waiting for idle CPUs) up to RETRY["retries"]
    times, and the least contended attempt (highest minimum) is kept.
    """
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    best = None
    for attempt in range(1 + RETRY["retries"]):
        if attempt:
            wait_until_idle(RETRY["wait_s"], quiet=True)
        times, ratios = [], []
        for _ in range(repeats):
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall = time.perf_counter() - t0
            times.append(wall)
            ratios.append((time.process_time() - c0) / wall)
        if np.median(times) < 0.2:
            # a call of milliseconds (--quick) is dominated by its serial dispatch: expect one core
            expected_cpu = min(expected_cpu, 1.0)
        score = float(np.min(ratios))
        if best is None or score > best[0]:
            best = (score, times, ratios)
        if score >= 0.85 * expected_cpu:
            break
    score, times, ratios = best
    info = {"cpu_over_wall": [round(float(x), 3) for x in ratios], "expected_cpu_over_wall": expected_cpu,
            "attempts": attempt + 1, "contended": score < 0.85 * expected_cpu}
    return first, times, info


def stats_ns(times, steps: int, info: dict | None = None) -> dict:
    ns = np.asarray(times) / steps * 1e9
    return {"ns_median": float(np.median(ns)), "ns_min": float(ns.min()), "ns_max": float(ns.max()),
            "ns_all": [float(x) for x in ns], **(info or {}), "load_avg_1min": os.getloadavg()[0]}






def single_run(cells: int, dt: float, n_steps: int, repeats: int) -> dict:
    cfg = make_config(cells, dt, n_steps)

    def run():
        jax.block_until_ready(drilljax.simulate(cfg.params, cfg.settings))

    first, times, info = time_calls(run, repeats)
    return {"name": f"drilljax single K={cells} dt={dt:g}", "kind": "drilljax", "history_cells": cells,
            "dt_s": dt, "n_steps": n_steps, "repeats": repeats, "first_call_s": first,
            **stats_ns(times, n_steps, info)}


def oracle_run(oracle_simulate, dt: float, n_steps: int, repeats: int, reference: dict | None) -> dict:
    cfg = make_config(256, dt, n_steps)
    params = {k: float(v) for k, v in cfg.params._asdict().items()}
    out = None
    times, ratios = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        out = oracle_simulate(1, params, dt=dt, n_steps=n_steps, blades=cfg.settings.blades,
                              perturbation=params["perturbation"], semantics="surface",
                              save_every=cfg.settings.save_every)
        times.append(time.perf_counter() - t0)
        ratios.append((time.process_time() - c0) / times[-1])
    info = {"cpu_over_wall": [round(float(x), 3) for x in ratios], "expected_cpu_over_wall": 1.0,
            "attempts": 1, "contended": float(np.median(ratios)) < 0.85}
    row = {"name": f"numpy oracle dt={dt:g}", "kind": "oracle", "dt_s": dt, "n_steps": n_steps,
           "repeats": repeats, **stats_ns(times, n_steps, info)}
    # Agreement with drilljax (K = 256): the oracle keeps the full history, so the
    # difference is drilljax's 1/K interpolation error, not round-off.
    trajectory = drilljax.simulate(cfg.params, cfg.settings)
    omega = np.asarray(trajectory.omega)
    n = min(omega.size, out["omega"].size)
    row["max_abs_omega_diff_vs_drilljax_k256_rad_s"] = float(np.max(np.abs(omega[:n] - out["omega"][:n])))
    if reference:
        row["ratio"] = row["ns_median"] / reference["ns_median"]
        row["ratio_of"] = f"oracle / {reference['name']}"
    return row


def numba_check(n_steps: int, cells: int = 256, dt: float = 1e-5, rtol: float = 1e-9) -> dict:
    """Numba ring vs drilljax: final state, history and samples after ``n_steps``; asserted."""
    cfg = make_config(cells, dt, n_steps)
    settings = cfg.settings
    params = dj_sim._as_arrays(cfg.params)
    carry, d0 = dj_sim._init_jit(params, settings)
    carry, samples = dj_sim._blocks_jit(params, carry, d0, settings, settings.n_samples)
    state = carry[0]
    ring = simulate_ring(cfg.params._asdict(), blades=settings.blades, history_cells=cells, dt=dt,
                         n_steps=n_steps, save_every=settings.save_every, surface=True)
    jax_state = np.array([float(getattr(state.mech, f)) for f in STATE_FIELDS])
    state_rel = np.abs(ring["state"] - jax_state) / np.maximum(np.abs(jax_state), 1e-300)
    cells_jax = np.asarray(state.history.cells)
    cells_rel = float(np.max(np.abs(ring["cells"] - cells_jax)) / np.max(np.abs(cells_jax)))
    hist = state.history
    ring_jax = np.array([float(hist.behind), float(hist.ahead), float(hist.written)])
    ring_rel = float(np.max(np.abs(ring["ring"] - ring_jax)) / np.max(np.abs(ring_jax)))
    omega_rel = float(np.max(np.abs(ring["samples"][:, 1] - np.asarray(samples["omega"])))
                      / np.max(np.abs(np.asarray(samples["omega"]))))
    result = {
        "n_steps": n_steps, "history_cells": cells, "dt_s": dt, "rtol": rtol,
        "final_state_max_rel_diff": float(state_rel.max()),
        "final_state_rel_diff": dict(zip(STATE_FIELDS, (float(x) for x in state_rel), strict=True)),
        "history_cells_max_rel_diff": cells_rel, "ring_scalars_max_rel_diff": ring_rel,
        "sampled_omega_max_rel_diff": omega_rel,
        "index_equal": int(state.history.index) == int(ring["index"]),
        "max_crossings": int(ring["max_crossings"]),
    }
    ok = (result["final_state_max_rel_diff"] < rtol and cells_rel < rtol and ring_rel < rtol
          and omega_rel < rtol and result["index_equal"] and result["max_crossings"] <= 1)
    assert ok, f"numba ring does not match drilljax: {result}"
    return result


def numba_run(cells: int, dt: float, n_steps: int, repeats: int, reference: dict | None) -> dict:
    cfg = make_config(cells, dt, n_steps)
    p = cfg.params._asdict()

    def run():
        simulate_ring(p, blades=cfg.settings.blades, history_cells=cells, dt=dt, n_steps=n_steps,
                      save_every=cfg.settings.save_every, surface=True)

    first, times, info = time_calls(run, repeats)
    row = {"name": f"numba ring K={cells} dt={dt:g}", "kind": "numba", "history_cells": cells, "dt_s": dt,
           "n_steps": n_steps, "repeats": repeats, "first_call_s": first, **stats_ns(times, n_steps, info)}
    if reference:
        row["ratio"] = row["ns_median"] / reference["ns_median"]
        row["ratio_of"] = f"numba / {reference['name']}"
    return row


def batch_params(params, size: int):
    fields = {k: np.full(size, float(v)) for k, v in params._asdict().items()}
    fields["wob_n"] = np.linspace(*WOB_RANGE_N, size)
    return type(params)(**fields)


def batch_run(size: int, strategy: str, cells: int, dt: float, n_steps: int, repeats: int,
              reference: dict) -> dict:
    cfg = make_config(cells, dt, n_steps)
    params = batch_params(cfg.params, size)

    def run():
        jax.block_until_ready(drilljax.simulate_batch(params, cfg.settings, summary_only=True,
                                                      strategy=strategy))

    first, times, info = time_calls(run, repeats, expected_cpu=float(min(len(jax.devices()), size)))
    row = {"name": f"batch {size} {strategy} K={cells} dt={dt:g}", "kind": "batch", "batch": size,
           "strategy": strategy, "history_cells": cells, "dt_s": dt, "n_steps": n_steps, "repeats": repeats,
           "first_call_s": first, "wall_s_median": float(np.median(times)),
           **stats_ns(times, n_steps * size, info)}
    # throughput ratio: single-trajectory ns/step over batched ns per trajectory-step
    row["ratio"] = reference["ns_median"] / row["ns_median"]
    row["ratio_of"] = f"throughput vs {reference['name']} ({reference['n_steps']:g} steps)"
    return row


def count_copies(hlo_text: str, cells: int) -> dict:
    shape = re.escape(f"f64[{cells}]")
    buffer_copies = re.findall(rf"=\s*{shape}(?:\{{[^}}]*\}})?\s+copy(?:-start)?\(", hlo_text)
    return {
        "history_buffer_copies": len(buffer_copies),
        "all_copy_instructions": len(re.findall(r"\scopy(?:-start)?\(", hlo_text)),
        "small_call_hoisted": 'xla_cpu_small_call="true"' in hlo_text,
        "small_calls": hlo_text.count('xla_cpu_small_call="true"'),
        "hlo_chars": len(hlo_text),
    }


def hlo_check(cells: int, dt: float, n_steps: int, hlo_dir: Path | None) -> dict:
    cfg = make_config(cells, dt, n_steps)
    params = dj_sim._as_arrays(cfg.params)
    # the blocks stage is the loop an eager simulate() runs (start and summary are stages of their own)
    carry, d0 = dj_sim._init_jit(params, cfg.settings)
    text = dj_sim._blocks_jit.lower(params, carry, d0, cfg.settings, cfg.settings.n_samples).compile().as_text()
    if hlo_dir:
        (hlo_dir / f"simulate_K{cells}.hlo.txt").write_text(text)
    return {"program": "simulate (single)", "history_cells": cells, "dt_s": dt, "n_steps": n_steps,
            **count_copies(text, cells)}


def hlo_check_batch(strategy: str, size: int, cells: int, dt: float, n_steps: int,
                    hlo_dir: Path | None) -> dict:
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    cfg = make_config(cells, dt, n_steps)
    n_devices = min(len(jax.devices()), size)
    # drilljax._batch's private program cache (its layout has changed before: try both).
    if hasattr(dj_batch, "_sharded") and hasattr(dj_batch, "_one_simulation"):
        fn, mesh = dj_batch._sharded(dj_batch._one_simulation(cfg.settings, True), strategy, n_devices)
        extra = (None,)
    elif hasattr(dj_batch, "_compiled"):
        fn, mesh = dj_batch._compiled(cfg.settings, True, strategy, n_devices)
        extra = ()
    else:
        return {"program": f"simulate_batch {strategy} (batch {size})", "history_cells": cells,
                "skipped": "drilljax._batch has neither _sharded nor _compiled"}
    params = batch_params(cfg.params, size)
    arrays = jax.device_put(jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), params),
                            NamedSharding(mesh, P("batch")))
    text = fn.lower(arrays, *extra).compile().as_text()
    if hlo_dir:
        (hlo_dir / f"simulate_batch_{strategy}_K{cells}.hlo.txt").write_text(text)
    return {"program": f"simulate_batch {strategy} (batch {size})", "history_cells": cells, "dt_s": dt,
            "n_steps": n_steps, **count_copies(text, cells)}


def machine_info() -> dict:
    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=False).stdout.strip() or None
    except OSError:
        commit = None
    import jaxlib
    import numba

    devices = jax.devices()
    return {
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu_count": os.cpu_count(),
        "cpu_model": model,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "jax_backend": jax.default_backend(),
        "jax_devices": len(devices),
        "jax_device_kinds": sorted({d.device_kind for d in devices}),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "git_commit": commit,
    }


def print_table(rows) -> None:
    head = (f"{'name':<46} {'ns/step med':>11} {'min':>8} {'max':>8} {'ratio':>7} {'cpu/wall':>8}"
            "  ratio of")
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = f"{r['ratio']:7.3g}" if "ratio" in r else " " * 7
        cpu = f"{np.median(r['cpu_over_wall']):8.2f}" if r.get("cpu_over_wall") else " " * 8
        flag = "*" if r.get("contended") else " "
        print(f"{r['name']:<45}{flag} {r['ns_median']:11.4g} {r['ns_min']:8.4g} {r['ns_max']:8.4g} {ratio} "
              f"{cpu}  {r.get('ratio_of', '')}")
    if any(r.get("contended") for r in rows):
        print("* contended: this process got under 85 % of the CPU time it should have (cpu/wall), "
              "other processes were running")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, one repeat (CI smoke run)")
    parser.add_argument("--out", default="results/bench_simulate.json", help="JSON output path")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats (default 5, quick 1)")
    parser.add_argument("--save-hlo", action="store_true",
                        help="also write the compiled HLO text next to the JSON")
    parser.add_argument("--wait-idle", type=float, default=0.0, metavar="SECONDS",
                        help="first wait up to SECONDS until other processes leave the CPUs idle")
    parser.add_argument("--retries", type=int, default=None,
                        help="reruns of a measurement that other processes slowed (default 3, quick 0)")
    args = parser.parse_args(argv)
    RETRY["retries"] = args.retries if args.retries is not None else (0 if args.quick else 3)

    quick = args.quick
    n_long = 20_000 if quick else 1_000_000  # single trajectories, numba, oracle, batch 64
    n_short = 20_000 if quick else 100_000  # batch 1024 and the numba check
    batches = (8, 16) if quick else (64, 1024)
    repeats = args.repeats or (1 if quick else 5)
    oracle_repeats = 1 if quick else 2

    out_path = Path(args.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    hlo_dir = out_path.parent if args.save_hlo else None
    idle = wait_until_idle(args.wait_idle) if args.wait_idle > 0 else {"waited_s": 0.0}
    idle["cpu_busy_fraction_before"] = cpu_busy_fraction(1.0)
    load_before = os.getloadavg()
    t_start = time.perf_counter()
    print(f"len(jax.devices()) = {len(jax.devices())} ({jax.default_backend()}), "
          f"os.cpu_count() = {os.cpu_count()}")
    print(f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}")

    rows = []
    # 1. single trajectories
    s256 = single_run(256, 1e-5, n_long, repeats)
    s256h = single_run(256, 5e-6, n_long, repeats)
    s4096 = single_run(4096, 5e-6, n_long, repeats)
    s4096["ratio"] = s4096["ns_median"] / s256h["ns_median"]
    s4096["ratio_of"] = f"K=4096 / K=256 at dt=5e-06 ({s256h['name']})"
    s256s = single_run(256, 1e-5, n_short, repeats) if n_short != n_long else s256
    rows += [s256, s256h, s4096] + ([s256s] if s256s is not s256 else [])
    if s256s is not s256:
        s256s["name"] += f" ({n_short:g} steps)"
    print(f"single trajectories done ({time.perf_counter() - t_start:.0f} s)")

    # 2. oracle
    oracle_simulate = load_oracle()
    rows.append(oracle_run(oracle_simulate, 1e-5, n_long, oracle_repeats, s256))
    print(f"oracle done ({time.perf_counter() - t_start:.0f} s)")

    # 3. numba: check, then time
    check = numba_check(n_short)
    print(f"numba check passed: final state max rel diff {check['final_state_max_rel_diff']:.2e}, "
          f"history {check['history_cells_max_rel_diff']:.2e} ({check['n_steps']} steps)")
    rows.append(numba_run(256, 1e-5, n_long, repeats, s256))
    rows.append(numba_run(256, 5e-6, n_long, repeats, s256h))
    rows.append(numba_run(4096, 5e-6, n_long, repeats, s4096))
    print(f"numba done ({time.perf_counter() - t_start:.0f} s)")

    # 4. batches
    # The reference is the 1e6-step single trajectory (its per-step cost, the call
    # overhead amortised); the ratio to a single run of the batch's own length is kept too.
    for size, n_steps in ((batches[0], n_long), (batches[1], n_short)):
        for strategy in ("map", "vmap"):
            row = batch_run(size, strategy, 256, 1e-5, n_steps, repeats, s256)
            same = s256 if n_steps == n_long else s256s
            row["ratio_vs_same_steps_single"] = same["ns_median"] / row["ns_median"]
            row["same_steps_single"] = same["name"]
            rows.append(row)
            print(f"batch {size} {strategy} done ({time.perf_counter() - t_start:.0f} s)")

    # 5. HLO
    hlo = [hlo_check(256, 5e-6, n_long, hlo_dir), hlo_check(4096, 5e-6, n_long, hlo_dir),
           hlo_check_batch("map", batches[0], 256, 1e-5, n_long, hlo_dir),
           hlo_check_batch("vmap", batches[0], 256, 1e-5, n_long, hlo_dir)]

    load_after = os.getloadavg()
    idle["cpu_busy_fraction_after"] = cpu_busy_fraction(1.0)
    elapsed = time.perf_counter() - t_start
    print()
    print_table(rows)
    print()
    print(f"{'HLO program':<40} {'K':>6} {'f64[K] copies':>14} {'all copies':>11} {'small_call':>11}")
    for h in hlo:
        if "skipped" in h:
            print(f"{h['program']:<40} {h['history_cells']:>6}  skipped: {h['skipped']}")
            continue
        print(f"{h['program']:<40} {h['history_cells']:>6} {h['history_buffer_copies']:>14} "
              f"{h['all_copy_instructions']:>11} {str(h['small_call_hoisted']):>11}")
    print()
    print(f"load average after: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}; "
          f"total {elapsed:.0f} s")
    # Our own run keeps up to every core busy, so the load average after it says little;
    # the 1-min load before, and the other processes' CPU use just after, tell.
    ncpu = os.cpu_count() or 1
    busy_after = idle.get("cpu_busy_fraction_after")
    contended = [r["name"] for r in rows if r.get("contended")]
    idle_at_start = idle.get("cpu_busy_fraction_at_start")
    idle_confirmed = idle_at_start is not None and idle_at_start < 0.15
    busy = ((load_before[0] > 0.5 * ncpu and not idle_confirmed)
            or (busy_after is not None and busy_after > 0.25) or bool(contended))
    if busy:
        print("WARNING: other processes were using the CPUs (1-min load before "
              f"{load_before[0]:.2f}, CPUs {100 * (busy_after or 0):.0f} % busy just after, "
              f"{len(contended)} contended rows); "
              "timings may be inflated: rerun on an idle machine (--wait-idle 600).")

    result = {
        "benchmark": "experiments/bench_simulate.py",
        "quick": quick,
        "preset": PRESET,
        "machine": machine_info(),
        "load_average_before": list(load_before),
        "load_average_after": list(load_after),
        "load_warning": busy,
        "contended_rows": contended,
        "idle_check": idle,
        "elapsed_s": elapsed,
        "rows": rows,
        "numba_check": check,
        "hlo": hlo,
        "batch_wob_range_n": list(WOB_RANGE_N),
        "notes": {
            "ns_per_step": "wall time of one call / steps (batches: / (batch * steps)); median, min, max of "
                           "the repeats after a first, compiling call",
            "ratio": "see ratio_of per row: oracle and numba rows are ns ratios to drilljax "
                     "(>1 slower); batch rows are throughput ratios single/batch (>1 faster); the K=4096 "
                     "row is ns(K=4096)/ns(K=256) at equal dt. Batch ratios are against the 1e6-step single "
                     "trajectory; ratio_vs_same_steps_single uses a single run as long as the batch's (it "
                     "carries simulate()'s fixed per-call cost, ~1 ms, over fewer steps)",
            "cpu_over_wall": "process CPU time / wall time per timed call; a row is 'contended' when any "
                             "repeat got under 0.85 of the expected value (1, or the devices a batch uses)",
            "history_buffer_copies": "copy instructions producing f64[K] in the compiled HLO (0: in-place)",
        },
    }
    out_path.write_text(json.dumps(result, indent=2))
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
