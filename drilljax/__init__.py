"""drilljax: a differentiable JAX simulator of rotary drilling with a PDC bit.

Importing drilljax enables float64 in JAX (``jax_enable_x64``): the simulator
accumulates the bit angle and position without bound, and the tests are float64.
"""

import os

# XLA:CPU runs each fusion of a while-loop body as a separate thunk (~30 ns
# apiece) unless the loop is "small"; the default 1 KiB threshold excludes a
# history of 1024 cells, and the step then costs ~1 us instead of ~40 ns.
# XLA parses its flags lazily, so this holds if set before the first compile.
_SMALL_LOOP_FLAG = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000"
if "xla_cpu_small_while_loop_byte_threshold" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _SMALL_LOOP_FLAG).strip()

# One XLA CPU device per core, so batches and maps run trajectories in parallel
# (drilljax.batch). Set XLA_FLAGS yourself before importing drilljax to choose
# another count; DRILLJAX_CPU_DEVICES=1 keeps JAX's default single CPU device.
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    _value = os.environ.get("DRILLJAX_CPU_DEVICES", "")
    try:
        _n = int(_value) if _value.strip() else (os.cpu_count() or 1)
        if _n < 1:
            raise ValueError
    except ValueError:
        raise SystemExit(f"drilljax: DRILLJAX_CPU_DEVICES = {_value!r}: expected a whole number of CPU devices "
                         "(1 or more); unset it to use one per core") from None
    if _n > 1:
        os.environ["XLA_FLAGS"] += f" --xla_force_host_platform_device_count={_n}"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from drilljax.analysis import trajectory_frame  # noqa: E402
from drilljax.batch import batch_params, simulate_batch  # noqa: E402
from drilljax.bit_rock import (  # noqa: E402
    backward_rotation_factor,
    bit_rock_forces,
    contact_sigmoid,
    friction_line,
    parameters_from_lines,
    specific_energy,
    static_lines,
    steady_depth_of_cut,
)
from drilljax.config import Config, ConfigError, load_config  # noqa: E402
from drilljax.drops import simulate_drop  # noqa: E402
from drilljax.maps import map_grid, stability_map  # noqa: E402
from drilljax.parameters import FieldStringParams, LabRigParams, Settings  # noqa: E402
from drilljax.presets import (  # noqa: E402
    PRESETS,
    applied_weight_from_plates,
    hydraulic_force_n,
    plates_weight_n,
)
from drilljax.simulation import (  # noqa: E402
    REGIMES,
    SimulationError,
    Trajectory,
    simulate,
    summary_dict,
)

__all__ = [
    "Config",
    "ConfigError",
    "load_config",
    "simulate_batch",
    "batch_params",
    "simulate_drop",
    "stability_map",
    "map_grid",
    "trajectory_frame",
    "FieldStringParams",
    "LabRigParams",
    "PRESETS",
    "REGIMES",
    "Settings",
    "SimulationError",
    "Trajectory",
    "applied_weight_from_plates",
    "backward_rotation_factor",
    "bit_rock_forces",
    "contact_sigmoid",
    "friction_line",
    "hydraulic_force_n",
    "parameters_from_lines",
    "plates_weight_n",
    "simulate",
    "specific_energy",
    "static_lines",
    "steady_depth_of_cut",
    "summary_dict",
]
