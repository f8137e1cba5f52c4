"""drilljax: a differentiable JAX simulator of rotary drilling with a PDC bit.

Importing drilljax enables float64 in JAX (``jax_enable_x64``): the simulator
accumulates the bit angle and position without bound, and the tests are float64.
"""

from drilljax import _settings  # noqa: I001  (first: XLA flags before JAX's backend starts)

_settings.apply()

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
