"""``stability_map``: the cells of a grid in chunks over every device (and host), to a frame and map.csv."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

import numpy as np
import pandas as pd

from drilljax.config import Config
from drilljax.maps._grid import TWIN_KICK, map_columns, settled_motion, start_spread, validate_grid
from drilljax.maps._store import (
    MapResumeError,
    _append,
    _cell_rows,
    _fingerprint_record,
    _fmt,
    _frame_from_text,
    _prepare_output,
    _rows_text,
)

# Cells per chunk by strategy. "map" (CPU): a chunk costs O(chunk) floats, so the
# size only trades progress/crash granularity against per-call overhead (~ms,
# against ~0.1-0.2 s per 30 s trajectory); 256 cells = 16 chunks for 64 x 64.
# "vmap" (GPU): a scan iteration costs microseconds whatever the batch, so the
# batch must be large (SPEC §2); 16384 cells hold ~0.3 GiB of running state.
DEFAULT_CHUNK_CELLS = {"map": 256, "vmap": 16384}


def stability_map(config: Config, x, y, *, chunk_cells: Optional[int] = None, out_csv=None,
                  progress: bool = True, devices: Optional[int] = None, strategy: Optional[str] = None,
                  on_chunk: Optional[Callable[[int, int], None]] = None, starts=()) -> pd.DataFrame:
    """Simulate every cell of a two-parameter grid and label its regime (SPEC §6).

    Args:
      config: validated base ``Config``; every cell is it with the two swept keys
        replaced. Its numerics (duration, dt, history cells, window) apply to all.
      x, y: ``(key, values)``: a config key that is a physical parameter
        (``operation.wob_n`` [N], ``operation.omega_rad_s`` [rad/s],
        ``rock.epsilon_pa`` [Pa], ``bit.wearflat_length_m`` [m], ...; see
        ``sweepable_keys``) and its distinct, finite values in the key's SI unit.
      chunk_cells: cells per call of ``simulate_batch`` (default by strategy,
        ``DEFAULT_CHUNK_CELLS``); rounded so that chunks are equal and a multiple
        of the device count. Results do not depend on it.
      out_csv: path of map.csv. Rows are appended chunk by chunk (a crash loses
        at most one chunk) and a rerun with the same config and grid resumes;
        ``<stem>.meta.json`` holds the fingerprint. None: nothing is written.
      progress: a tqdm bar counting cells.
      devices: how many of ``jax.devices()`` to shard over (default: all).
      strategy: ``"map"`` (sequential per device, the CPU default) or ``"vmap"``
        (the GPU default); see ``drilljax._batch``.
      on_chunk: called as ``on_chunk(cells_done, cells_total)`` after each chunk
        is written (progress hooks; tests use it to simulate a crash).
      starts: other start kicks (``numerics.perturbation`` values: V(0) = (1 + p) V0 on the lab rig,
        Omega(0) = (1 + p) Omega_o on the field string) to run every cell from as well, plus a twin
        of the configured kick changed by ``TWIN_KICK``. Adds the columns ``start_spread`` (the
        largest relative distance of the window metrics between the configured start and the others,
        ``drilljax.maps.start_spread``), ``twin_spread`` (the same under the twin kick) and
        ``settled_motion`` (``unique``, ``coexisting`` where another start settles elsewhere, or
        ``chaotic`` where the twin kick alone moves them). Costs len(starts) + 2 runs per cell.

    Multi-host: after ``jax.distributed.initialize()`` every process makes the
    same call; the chunks are sharded over all global devices and process 0
    writes ``out_csv`` (docs/maps.md). Processes other than 0 return only the
    cells computed in this call.

    Returns:
      DataFrame, one row per cell (y outer, x inner): ``map_columns(xkey, ykey)``.
      Summary metrics in SI units as in summary.json, ``first_stick_time_s`` NaN
      where the bit never sticks, ``mse_pa`` [Pa] NaN where ROP <= 0, ``fault``
      empty or the fault kind (``FAULTS`` of ``drilljax/_faults.py``); a faulted cell
      has empty metrics and regime, and does not stop the map.

    Raises:
      ConfigError: a key that is unknown, of the other variant or not a
        parameter, or a value out of range (checked before any compute).
      MapResumeError: ``out_csv`` exists but belongs to another map.
    """
    import jax
    from tqdm.auto import tqdm

    from drilljax._batch import default_strategy, simulate_batch

    base, (xkey, xs, xfield), (ykey, ys, yfield) = validate_grid(config, x, y)
    strategy = strategy or default_strategy()
    starts = tuple(float(k) for k in starts)
    columns = map_columns(xkey, ykey, starts=bool(starts))
    nx, ny = len(xs), len(ys)
    n_cells = nx * ny
    n_dev = min(devices or len(jax.devices()), len(jax.devices()))

    requested = int(chunk_cells) if chunk_cells is not None else DEFAULT_CHUNK_CELLS.get(strategy, 256)
    if requested < 1:
        raise ValueError(f"chunk_cells must be >= 1, got {chunk_cells}")
    # Equal chunks, each a multiple of the device count: one compiled shape for the
    # whole map (a smaller last chunk would recompile) and no idle device.
    n_chunks = -(-n_cells // requested)
    chunk = -(-n_cells // n_chunks)
    chunk = -(-chunk // n_dev) * n_dev
    # At least two cells per device: XLA simplifies a lax.map of length 1, and the
    # differently fused program rounds differently (~1e-15 relative); in stick-slip
    # the dynamics are chaotic and amplify that to O(1) within tens of seconds.
    # With >= 2 per device every cell gets the same bits whatever the chunk, the
    # device count or a resume ("map" strategy; "vmap" rounding depends on the
    # vector width, i.e. on the per-device batch).
    chunk = max(chunk, 2 * n_dev)

    # Multi-host (jax.distributed.initialize): every process runs this same call
    # (SPMD); chunks are sharded over all global devices, the results gathered to
    # every process, and process 0 alone writes the CSV and tells the others where
    # to resume.
    multi = jax.process_count() > 1
    writer = jax.process_index() == 0
    done = 0
    out_path = None
    if out_csv is not None:
        out_path = Path(out_csv)
        record = _fingerprint_record(base, xkey, xs, ykey, ys, columns)
        record["note"] = ("drilljax stability map; rows are cells y-outer x-inner; the fingerprint covers "
                          "format, axes, columns and config_toml")
        refusal = None
        if writer:
            try:
                done = _prepare_output(out_path, record, columns, xs, ys)
            except MapResumeError as err:
                refusal, done = err, -1
        if multi:
            from jax.experimental import multihost_utils

            done = int(multihost_utils.broadcast_one_to_all(np.int64(done)))
        if refusal is not None:
            raise refusal
        if done < 0:
            raise MapResumeError(f"process 0 refused to resume {out_path} (see its error)")

    settings = base.settings
    params0 = base.params
    cell_x = np.tile(xs, ny)
    cell_y = np.repeat(ys, nx)
    meta = {"variant": base.variant, "duration_s": base.duration_s, "window_start_s": base.window_start_s}
    fields = {name: np.full(n_cells, float(v)) for name, v in params0._asdict().items()}
    fields[xfield] = cell_x
    fields[yfield] = cell_y
    cls = type(params0)

    # Deal a chunk's cells to the devices round-robin (device d gets cells d, d + n_dev,
    # ...): neighbouring cells share a regime and stick-slip steps cost up to ~1.4x
    # steady ones, so contiguous blocks would leave one device idle at the end.
    deal = np.arange(chunk).reshape(chunk // n_dev, n_dev).T.ravel()
    undeal = np.argsort(deal)

    texts = []
    with tqdm(total=n_cells, initial=done, unit="cell", desc="map", disable=not (progress and writer)) as bar:
        start = done
        while start < n_cells:
            stop = min(start + chunk, n_cells)
            idx = np.arange(start, start + chunk).clip(max=n_cells - 1)  # pad with the last cell
            params = cls(**{name: arr[idx[deal]] for name, arr in fields.items()})
            keep = undeal[: stop - start]

            def run(p):
                summary, fault = simulate_batch(p, settings, summary_only=True, check=False, devices=n_dev,
                                                strategy=strategy)
                return jax.tree_util.tree_map(lambda a, k=keep: np.asarray(a)[k], _fetch((summary, fault)))

            summary, fault = run(params)
            rows = _cell_rows(summary, fault, cell_x[start:stop], cell_y[start:stop],
                              fields["radius_m"][start:stop], fields["omega_rad_s"][start:stop], meta)
            if starts:
                kick = params.perturbation
                others = [run(params._replace(perturbation=np.full_like(kick, k))) for k in starts]
                twin, twin_fault = run(params._replace(perturbation=kick * (1 + TWIN_KICK) + TWIN_KICK))
                spread = np.max([start_spread(summary, o) for o, _ in others], axis=0)
                twin_spread = start_spread(summary, twin)
                faulted = (fault.step >= 0) | (twin_fault.step >= 0) | np.any([f.step >= 0 for _, f in others],
                                                                                  axis=0)
                motion = settled_motion(spread, twin_spread)
                for i, row in enumerate(rows):
                    row += (["", "", ""] if faulted[i] else [_fmt(spread[i]), _fmt(twin_spread[i]), str(motion[i])])
            text = _rows_text(rows)
            if out_path is not None and writer:
                _append(out_path, text)
            else:
                texts.append(text)
            if stop < n_cells:
                bar.update(stop - start)
            else:  # the bar's close draws the final line; an update would draw it too (twice in a log)
                bar.n = n_cells
            start = stop
            if on_chunk is not None:
                on_chunk(start, n_cells)

    if out_path is not None and writer:
        text = out_path.read_text(encoding="utf-8")
    else:  # on processes other than 0: the cells computed in this call
        text = _rows_text([columns]) + "".join(texts)
    return _frame_from_text(text, columns)


def _fetch(tree):
    """Device results to NumPy; gathered from every process when they span several hosts."""
    import jax

    if all(getattr(leaf, "is_fully_addressable", True) for leaf in jax.tree_util.tree_leaves(tree)):
        return jax.device_get(tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)
