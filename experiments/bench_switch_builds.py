"""ns per step of euler, imex-euler and imex-switch, with both imex methods also at an earlier revision, side by side.

Each case (the 150 kN/m tool at 1500 N, the rigid tool, the field string) runs ``--duration`` s
(default 4) at dt = 1e-5 s, one trajectory, ``--repeats`` interleaved repetitions (default 9);
medians, and ratios to the Euler step of the same run. The earlier build is
``drilljax/_integrator.py`` (``drilljax/integrator.py`` before issue 12) at ``--baseline``
(``git show``), loaded as a second module: ``drilljax._simulation`` is pointed at it for its runs,
and its runs use a duration 1e-5 s longer so that the compiled-function cache keeps the builds apart.

    python experiments/bench_switch_builds.py [--baseline REV] [--repeats N] [--duration S]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import numpy as np

import drilljax._integrator as current  # noqa: E402  (private: this benchmark swaps the step's module)
import drilljax._simulation as simulation
from drilljax import simulate
from experiments.common import config

CASES = {"150 kN/m, 1500 N": ("lab-single-strong", {"rig.tool": "custom", "rig.tool_stiffness_n_m": 150e3,
                                                    "rig.tool_damping_ns_m": 1500.0,
                                                    "operation.applied_weight_n": 1500.0}),
         "lab-rigid": ("lab-rigid", {}), "field table4.1-sim2": ("table4.1-sim2", {})}


def _module_at(rev: str, folder: Path):
    for name in ("_integrator.py", "integrator.py"):  # the module's name from issue 12 on, and before
        shown = subprocess.run(["git", "show", f"{rev}:drilljax/{name}"], capture_output=True, text=True,
                               cwd=Path(__file__).resolve().parents[1])
        if shown.returncode == 0:
            break
    shown.check_returncode()
    source = shown.stdout
    path = folder / "integrator_baseline.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("integrator_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="ae07143", help="git revision of the earlier imex builds (default ae07143)")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per run (default 4)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        baseline = _module_at(args.baseline, Path(tmp))
        variants = (("euler", current, 0, "euler"), (f"imex-euler {args.baseline}", baseline, 4, "imex-euler"),
                    ("imex-euler", current, 1, "imex-euler"),
                    (f"imex-switch {args.baseline}", baseline, 2, "imex-switch"),
                    ("imex-switch", current, 3, "imex-switch"))
        for name, (preset, overrides) in CASES.items():
            runs = {}
            for label, module, extra, method in variants:
                cfg = config(preset, {**overrides, "numerics.duration_s": args.duration + extra * 1e-5,
                                      "numerics.method": method,
                                      "numerics.dt_s": 1e-5, "numerics.save_every": 100,
                                      "analysis.window_start_s": args.duration / 2})
                simulation._integrator = module
                jax.block_until_ready(simulate(cfg.params, cfg.settings).summary.rop_m_s)
                runs[label] = (cfg, module)
            walls = {label: [] for label in runs}
            for _ in range(args.repeats):
                for label, (cfg, module) in runs.items():
                    simulation._integrator = module
                    t0 = time.perf_counter()
                    jax.block_until_ready(simulate(cfg.params, cfg.settings).summary.rop_m_s)
                    walls[label].append(time.perf_counter() - t0)
            simulation._integrator = current
            euler = np.median(walls["euler"])
            for label, w in walls.items():
                n = runs[label][0].settings.n_steps
                print(f"{name:22s} {label:24s} {1e9 * np.median(w) / n:6.0f} ns/step  x{np.median(w) / euler:.2f}",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
