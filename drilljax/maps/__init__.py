"""Stability maps: the drilling regime and its metrics over a grid of two parameters.

``stability_map(config, x=(key, values), y=(key, values))`` simulates every cell
of the grid ``values_y x values_x`` (cell ``i`` has ``x = values_x[i % nx]`` and
``y = values_y[i // nx]``: y outer, x inner) and returns one row per cell: the two
swept keys, every SPEC §6 ``summary.json`` key, the mechanical specific energy
``mse_pa`` and a ``fault`` column. ``plot_map`` draws the regime map beside a
stick-slip-severity heatmap. ``drilljax map`` (``drilljax._cli_map``) wraps both.

Any two config keys that are *physical parameters* (fields of
``FieldStringParams``/``LabRigParams``) can be swept: WOB x Omega, epsilon x
sigma, wearflat x zeta, tool stiffness x applied weight, ... Static settings
(``numerics.history_cells``, ``numerics.dt_s``, ``bit.blades``, ...) change the
compiled program and are refused. Every swept value is validated through
``Config.replace`` before anything is computed.

How the cells run (``drilljax.simulate_batch``, ``summary_only=True``):
on CPU each device (one per core) runs its share of a chunk one trajectory after
another (``lax.map``); a plain ``vmap`` is 2-6x slower per trajectory-step there
(gathers/scatters on the history). On GPU, ``vmap`` over 1e4+ cells per chunk.

Memory per chunk (summary-only; XLA's ``memory_analysis`` of the compiled
per-device program, variant 1, K = 1024, measured in ``experiments/bench_map.py``,
see docs/maps.md): inputs and outputs are O(chunk) floats, 128 B + ~140 B per
cell (16 parameters in; 12 summary values and the fault record out, float64).
The running state is O(K) per trajectory in flight: one per device with
``"map"`` (22.1 KiB per device, whatever the chunk), the whole chunk with
``"vmap"`` (~8.4 KiB per cell: the K-cell history dominates; 16384 cells ~
135 MiB). A 256 x 256 map therefore needs a few MiB per chunk on the CPU, plus
the returned DataFrame (~20 columns x 65536 rows, ~10 MiB).

Crash safety and resume (``out_csv``): a sidecar ``<name>.meta.json`` stores a
fingerprint of the config, the grid and the columns. Each chunk's rows are
appended with one write, then flushed and fsynced, so a crash loses at most
the chunk in flight. A rerun with the same arguments resumes after the last
complete row (a truncated last line is discarded); a rerun whose config, grid
or columns differ is refused with the difference named.
"""

from drilljax.maps._grid import (
    COLUMNS_AFTER_KEYS,
    MAX_AXIS_VALUES,
    MAX_MAP_CELLS,
    SUMMARY_KEYS,
    map_columns,
    map_grid,
    map_metrics,
    mse_pa,
    sweepable_keys,
    validate_grid,
)
from drilljax.maps._plot import axis_unit, plot_map, table41_points
from drilljax.maps._run import DEFAULT_CHUNK_CELLS, stability_map
from drilljax.maps._store import MapResumeError, sidecar_path

__all__ = [
    "COLUMNS_AFTER_KEYS",
    "DEFAULT_CHUNK_CELLS",
    "MAX_AXIS_VALUES",
    "MAX_MAP_CELLS",
    "MapResumeError",
    "SUMMARY_KEYS",
    "axis_unit",
    "map_columns",
    "map_grid",
    "map_metrics",
    "mse_pa",
    "plot_map",
    "sidecar_path",
    "stability_map",
    "sweepable_keys",
    "table41_points",
    "validate_grid",
]
