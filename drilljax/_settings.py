"""drilljax's process-wide settings, applied once on import and only before JAX's backend starts.

- ``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000``: XLA:CPU
  runs each fusion of a while-loop body as a separate thunk (~30 ns apiece) unless the loop is
  "small"; the default 1 KiB threshold excludes a history of 1024 cells, and a step then costs
  ~1 us instead of ~40 ns.
- ``--xla_force_host_platform_device_count=N``: one XLA CPU device per core (N = os.cpu_count(),
  or ``DRILLJAX_CPU_DEVICES``; 1 keeps JAX's default), so batches and maps run trajectories in
  parallel (``drilljax._batch``). Set XLA_FLAGS yourself before importing drilljax to choose.
- ``jax_enable_x64``: the simulator accumulates the bit angle and position without bound, and
  the tests are float64.

XLA reads its flags when JAX starts its backend (the first device query or computation). If
that has already happened when drilljax is imported, changing XLA_FLAGS would do nothing but
mislead: they are left alone and a warning says what is lost and how to get it.
"""

from __future__ import annotations

import os
import sys
import warnings

SMALL_LOOP_FLAG = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000"


def _backend_started() -> bool:
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge
    except ImportError:  # a JAX without this module: assume not started
        return False
    return bool(xla_bridge.backends_are_initialized())


def _flags() -> list:
    flags = os.environ.get("XLA_FLAGS", "")
    new = []
    if "xla_cpu_small_while_loop_byte_threshold" not in flags:
        new.append(SMALL_LOOP_FLAG)
    if "xla_force_host_platform_device_count" not in flags:
        value = os.environ.get("DRILLJAX_CPU_DEVICES", "")
        try:
            n = int(value) if value.strip() else (os.cpu_count() or 1)
            if n < 1:
                raise ValueError
        except ValueError:
            raise SystemExit(f"drilljax: DRILLJAX_CPU_DEVICES = {value!r}: expected a whole number of CPU "
                             "devices (1 or more); unset it to use one per core") from None
        if n > 1:
            new.append(f"--xla_force_host_platform_device_count={n}")
    return new


def apply() -> None:
    """Set the XLA flags (before JAX's backend starts; else warn) and float64."""
    new = _flags()
    if new and _backend_started():
        warnings.warn("drilljax was imported after JAX started its backend, so its XLA flags ("
                      + " ".join(new) + ") cannot take effect: a lab or field step may cost ~1 us instead of "
                      "~40 ns, and batches run on one CPU device. Import drilljax before any JAX computation.",
                      RuntimeWarning, stacklevel=3)
    elif new:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + " ".join(new)).strip()
    import jax

    jax.config.update("jax_enable_x64", True)
