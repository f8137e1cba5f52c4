"""Many parameter sets at once: ``simulate_batch``, sharded over every device.

``simulate`` is written for one parameter set and ``jax.vmap`` of it is exact, but
the fastest way to run a batch depends on the backend (SPEC §2, measured in
``experiments/bench_simulate.py``):

* CPU: under ``vmap`` the per-trajectory history read and write become a gather
  and a scatter, ~6x slower per trajectory-step than one trajectory alone. So
  each device runs its share of the batch one trajectory after another
  (``lax.map``) at the single-trajectory speed, and the devices (one per core,
  see ``drilljax/__init__.py``) run in parallel.
* GPU/TPU: a scan iteration costs microseconds whatever the batch, so ``vmap``
  over a large batch per device.

The batch axis is split over ``jax.devices()`` with ``shard_map`` in both cases, with
at least two members per device; results then do not depend on the number of devices.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from drilljax._faults import describe_fault
from drilljax._parameters import Settings
from drilljax._simulation import SimulationError, _simulate_pure

STRATEGIES = ("map", "vmap")


def default_strategy(devices=None) -> str:
    """``"map"`` on CPU devices, ``"vmap"`` elsewhere."""
    devices = devices or jax.devices()
    return "map" if devices[0].platform == "cpu" else "vmap"


@functools.lru_cache(maxsize=64)
def _sharded(fn, strategy: str, n_devices: int):
    """jit(shard_map(per-device map or vmap of ``fn``)) over the first ``n_devices`` devices."""
    per_device = (lambda b, shared: jax.lax.map(lambda x: fn(x, shared), b)) if strategy == "map" \
        else jax.vmap(fn, in_axes=(0, None))
    mesh = Mesh(np.array(jax.devices()[:n_devices]), ("batch",))
    # check_vma=False: the per-trajectory integer counters start as constants.
    sharded = jax.shard_map(per_device, mesh=mesh, in_specs=(P("batch"), P()), out_specs=P("batch"),
                            check_vma=False)
    return jax.jit(sharded), mesh


def map_over_devices(fn, batched, shared=None, *, strategy: str | None = None, devices: int | None = None):
    """``fn(member, shared)`` for every member of ``batched`` (leading axis), sharded over devices.

    The building block of ``simulate_batch`` and of fitting: on CPU each device
    maps over its share sequentially, elsewhere it vmaps. ``fn`` must be hashable
    and stable (a module-level function or a cached partial): it keys the
    compilation cache, so one function compiles once per shape.
    """
    strategy = strategy or default_strategy()
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    n = batch_size(batched)
    # At least two members per device: XLA compiles a lax.map of length 1 differently,
    # and in chaotic cells that round-off difference grows to O(1).
    n_devices = max(1, min(devices or len(jax.devices()), len(jax.devices()), n // 2))
    compiled, mesh = _sharded(fn, strategy, n_devices)
    padded = -(-n // n_devices) * n_devices
    # Pad with copies of the last member so each device gets an equal share.
    arrays = jax.tree_util.tree_map(
        lambda x: jnp.concatenate([jnp.asarray(x), jnp.repeat(jnp.asarray(x)[-1:], padded - n, axis=0)]), batched)
    arrays = jax.device_put(arrays, NamedSharding(mesh, P("batch")))
    return jax.tree_util.tree_map(lambda x: x[:n], compiled(arrays, shared))


@functools.lru_cache(maxsize=64)
def _one_simulation(settings: Settings, summary_only: bool):
    def one(params, _):
        trajectory = _simulate_pure(params, settings)
        return (trajectory.summary, trajectory.fault) if summary_only else trajectory
    return one


def batch_params(params, **arrays):
    """A batch of parameter sets: the fields named in ``arrays`` vary, every other is ``params``'s.

    ``batch_params(cfg.params, applied_weight_n=jnp.linspace(1400, 2200, 8))`` gives 8 sets for
    ``simulate_batch`` (every field with the leading axis 8). The arrays are 1-D and of one length.
    """
    unknown = sorted(set(arrays) - set(params._fields))
    if unknown:
        raise ValueError(f"{type(params).__name__} has no field {', '.join(unknown)}")
    if not arrays:
        raise ValueError("batch_params needs at least one field to vary, e.g. applied_weight_n=[...]")
    values = {k: jnp.asarray(v, jnp.float64) for k, v in arrays.items()}
    lengths = {k: v.shape for k, v in values.items()}
    if any(len(shape) != 1 for shape in lengths.values()) or len({shape[0] for shape in lengths.values()}) != 1:
        raise ValueError(f"batch_params needs 1-D arrays of one length, got shapes {lengths}")
    n = next(iter(values.values())).shape[0]
    full = {k: jnp.full(n, jnp.asarray(getattr(params, k), jnp.float64)) for k in params._fields}
    return type(params)(**{**full, **values})


def batch_size(params) -> int:
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in jax.tree_util.tree_leaves(params)}
    if None in sizes or len(sizes) != 1:
        raise ValueError("simulate_batch needs every parameter field to have the same leading batch axis")
    return sizes.pop()


def simulate_batch(params, settings: Settings, *, summary_only: bool = False, strategy: str | None = None,
                   devices: int | None = None, check: bool = True):
    """Simulate a batch of parameter sets (leading axis on every field).

    Args:
      params: FieldStringParams/LabRigParams whose fields are arrays of shape (B,).
      settings: static Settings shared by the batch.
      summary_only: return ``(summary, fault)`` (batched) instead of whole
        trajectories; stability maps use it to keep memory at O(B).
      strategy: ``"map"`` (sequential per device) or ``"vmap"``; default by backend.
      devices: how many of ``jax.devices()`` to shard over (default: all).
      check: raise ``SimulationError`` naming the first member that faulted.

    Returns:
      A batched ``Trajectory`` (or ``(Summary, Fault)``), leading axis B.
    """
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), params)
    out = map_over_devices(_one_simulation(settings, summary_only), params, None,
                           strategy=strategy, devices=devices)
    n = batch_size(params)
    if check:
        fault = out[1] if summary_only else out.fault
        bad = np.flatnonzero(np.asarray(fault.step) >= 0)
        if bad.size:
            i = int(bad[0])
            one = jax.tree_util.tree_map(lambda x: x[i], out)
            fault, trajectory = (one[1], None) if summary_only else (one.fault, one)
            raise SimulationError(describe_fault(fault, settings, trajectory=trajectory, member=(i, n, int(bad.size))))
    return out
