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

The batch axis is split over ``jax.devices()`` with ``shard_map`` in both cases;
results do not depend on the number of devices.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from drilljax.parameters import Settings
from drilljax.simulation import SimulationError, _simulate_pure, raise_on_fault

STRATEGIES = ("map", "vmap")


def default_strategy(devices=None) -> str:
    """``"map"`` on CPU devices, ``"vmap"`` elsewhere."""
    devices = devices or jax.devices()
    return "map" if devices[0].platform == "cpu" else "vmap"


@functools.lru_cache(maxsize=64)
def _compiled(settings: Settings, summary_only: bool, strategy: str, n_devices: int):
    def one(params):
        trajectory = _simulate_pure(params, settings)
        return (trajectory.summary, trajectory.fault) if summary_only else trajectory

    per_device = (lambda b: jax.lax.map(one, b)) if strategy == "map" else jax.vmap(one)
    mesh = Mesh(np.array(jax.devices()[:n_devices]), ("batch",))
    # check_vma=False: the per-trajectory integer counters start as constants.
    sharded = jax.shard_map(per_device, mesh=mesh, in_specs=P("batch"), out_specs=P("batch"),
                            check_vma=False)
    return jax.jit(sharded), mesh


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
    strategy = strategy or default_strategy()
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}, got {strategy!r}")
    n = batch_size(params)
    n_devices = min(devices or len(jax.devices()), len(jax.devices()), n)
    fn, mesh = _compiled(settings, summary_only, strategy, n_devices)
    padded = -(-n // n_devices) * n_devices
    # Pad with copies of the last member so each device gets an equal share.
    arrays = jax.tree_util.tree_map(
        lambda x: jnp.concatenate([jnp.asarray(x, jnp.float64),
                                   jnp.repeat(jnp.asarray(x, jnp.float64)[-1:], padded - n)]), params)
    arrays = jax.device_put(arrays, NamedSharding(mesh, P("batch")))
    out = jax.tree_util.tree_map(lambda x: x[:n], fn(arrays))
    if check:
        fault = out[1] if summary_only else out.fault
        steps = np.asarray(fault.step)
        bad = np.flatnonzero(steps >= 0)
        if bad.size:
            i = int(bad[0])
            member = jax.tree_util.tree_map(lambda x: x[i], out)
            try:
                if summary_only:
                    raise_on_fault_summary(member[1], settings)
                else:
                    raise_on_fault(member, settings)
            except SimulationError as err:
                raise SimulationError(f"batch member {i} of {n}: {err}") from None
    return out


def raise_on_fault_summary(fault, settings: Settings) -> None:
    """Like ``raise_on_fault`` for summary-only results (no samples to show)."""
    from drilljax.simulation import FAULTS

    step = int(fault.step)
    if step < 0:
        return
    state = ", ".join(f"{k}={float(v):.6g}" for k, v in fault.state._asdict().items())
    raise SimulationError(f"simulation faulted at t = {step * settings.dt_s:.6g} s (step {step}): "
                          f"{FAULTS[int(fault.code)]}. State after the step: {state}.")
