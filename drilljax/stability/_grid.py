"""Linear stability over a grid of two parameters: one row per cell (``stability.csv``).

The cells are the map's (``drilljax.maps.validate_grid``: the same sweepable keys, checks and
cell order, y outer and x inner), so a stability grid and a simulated map of the same axes line
up row by row.
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pandas as pd

from drilljax._parameters import Settings
from drilljax.config import Config
from drilljax.stability._linearise import linearise
from drilljax.stability._roots import MODES, rightmost_root

# stability.csv, after the two swept keys (SI units)
STABILITY_COLUMNS = (
    "rightmost_real_1_s",  # Re of the rightmost root [1/s]
    "rightmost_frequency_rad_s",  # |Im| of the rightmost root [rad/s]
    "frequency_hz",
    "margin_1_s",  # -Re [1/s]: > 0 stable
    "stable",  # margin > 0
    "mode",  # axial | torsional | coupled (MODES)
    "torsional_share",  # the rotation's share of the mode's kinetic energy [-]
    "delay_s",  # tau0 = 2 pi/(n Omega_o) [s]
    "depth_of_cut_m",  # d0 of the steady state [m]
    "rop_m_s",  # V0 [m/s]
    "residual",  # |q| at the root (roots of B that d cannot reach: not small)
    "roots_found",  # distinct roots Newton reached from the seeds
)


CHUNK_CELLS = 8192  # cells per compiled call (the last chunk is padded: one compilation per grid)


@functools.lru_cache(maxsize=16)
def _chunk_function(settings: Settings):
    def one(params):
        lin = linearise(params, settings)
        return rightmost_root(lin), lin.delay_s, lin.depth_of_cut_m, lin.rop_m_s

    return jax.jit(jax.vmap(one))


def rightmost_roots(params, settings: Settings, *, chunk_cells: int = CHUNK_CELLS):
    """The rightmost root of every parameter set of a batch (leading axis), in chunks on the CPU.

    One jitted ``vmap`` per chunk, on the host CPU whatever the default backend: the root finder
    uses the complex Schur form, which JAX computes on the CPU only (LAPACK). It is not sharded
    over the CPU devices: under ``shard_map`` on two CPU devices the batched Schur factorisation
    hung from 2048 members per call (jax 0.7, measured), and XLA already spreads the vmapped
    elementwise work. Returns (Root, delay_s, depth_of_cut_m, rop_m_s) as NumPy arrays.
    """
    from drilljax._batch import batch_size

    n = batch_size(params)
    chunk = min(chunk_cells, n)
    compiled = _chunk_function(settings)
    pieces = []
    with jax.default_device(jax.devices("cpu")[0]):
        for start in range(0, n, chunk):
            idx = np.arange(start, start + chunk).clip(max=n - 1)
            member = jax.tree_util.tree_map(lambda a, i=idx: np.asarray(a)[i], params)
            out = jax.tree_util.tree_map(np.asarray, compiled(member))
            pieces.append(jax.tree_util.tree_map(lambda a, k=min(chunk, n - start): a[:k], out))
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *pieces)


def stability_grid(config: Config, x, y) -> pd.DataFrame:
    """The rightmost characteristic root of every cell of a two-parameter grid (SPEC §9).

    Args:
      config: validated base ``Config``; every cell is it with the two swept keys replaced.
      x, y: ``(key, values)`` as for ``drilljax.maps.stability_map`` (physical-parameter keys,
        SI units); checked before any compute.

    Returns:
      DataFrame, one row per cell (y outer, x inner): the two keys, then ``STABILITY_COLUMNS``.

    Raises:
      ConfigError: a key or value the map would refuse.
    """
    from drilljax.maps import validate_grid

    base, (xkey, xs, xfield), (ykey, ys, yfield) = validate_grid(config, x, y)
    nx, ny = len(xs), len(ys)
    n_cells = nx * ny
    fields = {name: np.full(n_cells, float(v)) for name, v in base.params._asdict().items()}
    fields[xfield] = np.tile(xs, ny)
    fields[yfield] = np.repeat(ys, nx)
    params = type(base.params)(**fields)
    root, delay, depth, rop = rightmost_roots(params, base.settings)
    return pd.DataFrame({
        xkey: fields[xfield],
        ykey: fields[yfield],
        "rightmost_real_1_s": root.growth_rate_1_s,
        "rightmost_frequency_rad_s": root.frequency_rad_s,
        "frequency_hz": root.frequency_rad_s / (2 * np.pi),
        "margin_1_s": root.margin_1_s,
        "stable": root.margin_1_s > 0,
        "mode": np.asarray(MODES)[root.mode_code],
        "torsional_share": root.torsional_share,
        "delay_s": delay,
        "depth_of_cut_m": depth,
        "rop_m_s": rop,
        "residual": root.residual,
        "roots_found": root.roots_found,
    })
