"""drilljax: a differentiable JAX simulator of rotary drilling with a PDC bit.

Importing drilljax enables float64 in JAX (``jax_enable_x64``): the simulator
accumulates the bit angle and position without bound, and the tests are float64.
"""

from drilljax import _settings  # noqa: I001  (first: XLA flags before JAX's backend starts)

_settings.apply()

from drilljax._analysis import amplitude_spectrum, axial_vibration, dominant_frequency, trajectory_frame  # noqa: E402
from drilljax._batch import batch_params, map_over_devices, simulate_batch  # noqa: E402
from drilljax._bit_rock import (  # noqa: E402
    StaticLines,
    backward_rotation_factor,
    bit_rock_forces,
    contact_sigmoid,
    friction_line,
    parameters_from_lines,
    specific_energy,
    static_lines,
    steady_depth_of_cut,
)
from drilljax._drops import DROP_KINDS, simulate_drop  # noqa: E402
from drilljax._history import History, history_from_path  # noqa: E402
from drilljax._lab_rig import LabRigState, friction_band_dt_limit_s  # noqa: E402
from drilljax._lab_rig import steady_state as lab_steady_state  # noqa: E402
from drilljax._parameters import FieldStringParams, LabRigParams, Settings  # noqa: E402
from drilljax._presets import (  # noqa: E402
    PRESETS,
    TOOL_CONSTANTS,
    TOOLS,
    applied_weight_from_plates,
    hydraulic_force_n,
    plates_weight_n,
)
from drilljax._simulation import (  # noqa: E402
    REGIMES,
    SimulationError,
    State,
    Trajectory,
    simulate,
    summary_dict,
)
from drilljax.config import Config, ConfigError, load_config  # noqa: E402
from drilljax.maps import map_grid, stability_map  # noqa: E402

__all__ = [
    "Config",
    "ConfigError",
    "load_config",
    "simulate_batch",
    "batch_params",
    "simulate_drop",
    "DROP_KINDS",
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
    # for identification, experiments and the notebooks (issue 12): what they used from the modules
    "StaticLines",
    "TOOLS",
    "TOOL_CONSTANTS",
    "amplitude_spectrum",
    "axial_vibration",
    "dominant_frequency",
    "friction_band_dt_limit_s",
    "map_over_devices",
    "plot_trajectory",
    # a start other than the configured one (simulate(initial=...)): identification's record starts
    "History",
    "LabRigState",
    "State",
    "history_from_path",
    "lab_steady_state",
]


def __getattr__(name):
    # plot_trajectory imports matplotlib.pyplot: loaded when first asked for, so that importing
    # drilljax (the CLI, the fit, a batch job) does not import pyplot
    if name == "plot_trajectory":
        from drilljax._plotting import plot_trajectory

        globals()[name] = plot_trajectory
        return plot_trajectory
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
