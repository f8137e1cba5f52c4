#!/usr/bin/env bash
# A 256 x 256 variant-1 WOB x Omega stability map, 30 s per cell at dt = 1e-5 s, on one GPU,
# with the "vmap" strategy (docs/maps.md), and its timings.
#
# Setup on the GPU host (not run by this script; the default install is CPU-only):
#   python3 -m venv .venv && .venv/bin/pip install -e ".[dev]" "jax[cuda12]"
#
# Usage: experiments/bench_map_gpu.sh            # 256 x 256, 30 s, one chunk of 65536 cells
#        N=64 DURATION=5 experiments/bench_map_gpu.sh   # a smaller try first
# Environment: PYTHON (default .venv/bin/python), N, DURATION [s], CHUNK (cells per chunk),
#              OUT (JSON, default results/bench_map_gpu.json), TIMEOUT (s, default 540).
#
# Memory: vmap holds the running state of every cell of a chunk, ~8.4 KiB per cell at
# K = 1024 history cells (XLA memory_analysis), so one chunk of 65536 cells needs ~0.55 GiB.
# A GPU scan iteration costs microseconds whatever the batch, so the larger the chunk the better
# until the GPU saturates; drilljax's own default is 16384 cells per chunk.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-.venv/bin/python}
N=${N:-256}
DURATION=${DURATION:-30}
CHUNK=${CHUNK:-65536}
OUT=${OUT:-results/bench_map_gpu.json}
TIMEOUT=${TIMEOUT:-540}

if ! command -v nvidia-smi >/dev/null 2>&1; then
  echo "bench_map_gpu.sh: no nvidia-smi: this needs an NVIDIA GPU" >&2
  exit 2
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader

# Fail fast, before minutes of compute, if JAX does not see the GPU (CPU-only jaxlib installed).
"$PYTHON" - <<'EOF'
import drilljax  # noqa: F401  (x64 and XLA flags first)
import jax
backend = jax.default_backend()
print(f"jax {jax.__version__}, backend {backend}, devices {jax.devices()}")
if backend != "gpu":
    raise SystemExit("bench_map_gpu.sh: JAX has no GPU backend; install jax[cuda12] (see the header)")
EOF

# The GPU does not need to grab 75 % of its memory up front for a ~0.6 GiB map.
export XLA_PYTHON_CLIENT_PREALLOCATE=${XLA_PYTHON_CLIENT_PREALLOCATE:-false}

echo "map: ${N} x ${N} cells, ${DURATION} s each, chunks of ${CHUNK} cells, vmap"
start=$(date +%s)
# The single-trajectory baseline runs 1 s (1e5 steps): one GPU trajectory costs ~us per step.
timeout "$TIMEOUT" "$PYTHON" experiments/bench_map.py --n "$N" --duration "$DURATION" \
  --strategies vmap --vmap-cells 0 --chunk-cells "$CHUNK" --sample 2 --single-duration 1 \
  --out "$OUT"
echo "bench_map_gpu.sh: finished in $(( $(date +%s) - start )) s; figures in $OUT"
