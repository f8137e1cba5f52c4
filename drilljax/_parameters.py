"""Parameter pytrees and static settings.

Two kinds of inputs reach the simulator:

* ``FieldStringParams`` / ``LabRigParams``: NamedTuples of floats (SI units). They
  are pytrees, so ``jax.vmap``, ``jax.jacfwd`` and ``jax.grad`` see every physical
  parameter. Field names are the config keys of SPEC §4 without their section.
* ``Settings``: a frozen, hashable dataclass of sizes, step counts and flags. It
  is a static argument of ``jit``; changing it recompiles, changing a parameter
  value never does.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Optional, Union

import numpy as np


class FieldStringParams(NamedTuple):
    """Variant 1: torsionally compliant, axially rigid field string (Table 4.1/4.2)."""

    # bit-rock law, eq. 3.3-3.11
    epsilon_pa: float
    zeta: float
    sigma_pa: float
    gamma_mu: float
    radius_m: float
    wearflat_length_m: float  # total wearflat length l = n * l_n
    c1: float
    c2: float
    c3: float
    c4: float
    # operation and string
    omega_rad_s: float  # imposed top-drive speed Omega_o
    wob_n: float  # applied weight WOB_o
    mass_kg: float
    inertia_kgm2: float
    torsional_stiffness_nm_rad: float
    perturbation: float  # relative kick on Omega(0), SPEC §3


class LabRigParams(NamedTuple):
    """Variant 2: torsionally rigid lab rig with an axially compliant tool (Table 5.1/5.2)."""

    epsilon_pa: float
    zeta: float
    sigma_pa: float
    gamma_mu: float
    radius_m: float
    wearflat_length_m: float
    c1: float
    c2: float
    c3: float
    c4: float
    omega_rad_s: float
    applied_weight_n: float  # W_top + W_bot ("total applied weight", Table 5.7)
    bhp_psi: float
    flow_gpm: float
    mass_top_kg: float
    mass_bottom_kg: float
    weight_bottom_n: float
    inertia_kgm2: float
    tool_stiffness_n_m: float
    tool_damping_ns_m: float
    rack_pinion_ns_m: float
    seal_ns_m: float
    parasitic_stiffness_nm_rad: float
    parasitic_damping_nms_rad: float
    perturbation: float  # relative kick on V(0), SPEC §3
    # Last, so positional construction above is unchanged. Drop tests only (SPEC §5):
    # the weight W_top a drop falls under (Table 5.1's WOB_TOP); drilling's W_top is
    # applied_weight_n - weight_bottom_n.
    weight_top_n: float = 362.47
    # [hydraulics], F_hyd = F_p + F_bhp (SPEC §3, the thesis's Fig. 5.10 fits in N):
    # F_p = pump_off_force_n exp(pump_off_rate_per_gpm Q), F_bhp = c2 P^2 + c1 P + c0 (P in psi).
    pump_off_force_n: float = 0.00444822
    pump_off_rate_per_gpm: float = 0.339
    bhp_quadratic_n_per_psi2: float = 0.003113754
    bhp_linear_n_per_psi: float = -0.032916828
    bhp_constant_n: float = 0.417243036


Params = Union[FieldStringParams, LabRigParams]

DEPTH_OF_CUT_SEMANTICS = ("surface", "delay")
STARTS = ("steady", "rest")
METHODS = ("euler", "imex-euler", "imex-switch")
DTYPES = ("float64", "float32")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Static simulation settings (hashable; a ``jit`` static argument).

    Attributes:
      variant: 1 (field string) or 2 (lab rig).
      blades: number of blades n.
      rigid_coupling: variant 2 only; tool "none": top and bottom move as one mass.
      depth_of_cut: "surface" (default) or "delay", SPEC §2.
      dt_s: Euler step [s].
      n_steps: number of Euler steps.
      history_cells: K, cells per blade sector 2*pi/n of the angular history.
      save_every: decimation of the returned time series (steps per sample).
      window_start_step: first step of the analysis window of the summary metrics.
      start: "steady" or "rest".
      method: integrator, "euler".
      interval_mean_forces: sample WOB and TOB as their means over each sample's
        ``save_every`` steps (a DAQ's anti-alias averaging) instead of the value at
        the sample instant. Bit-bounce impacts last less than a 1 kHz sample; point
        samples catch or miss them at random, which makes the sampled mean WOB a
        noisy (and, on a bouncing bit, initial-condition-sensitive) estimate.
    """

    variant: int
    blades: int
    rigid_coupling: bool = False
    depth_of_cut: str = "surface"
    dt_s: float = 1e-5
    n_steps: int = 100_000
    history_cells: int = 1024
    save_every: int = 100
    window_start_step: int = 50_000
    start: str = "steady"
    method: str = "euler"
    interval_mean_forces: bool = False

    def __post_init__(self):
        # Programmer errors only; user input is validated in drilljax.config first.
        if self.variant not in (1, 2):
            raise ValueError(f"Settings.variant must be 1 or 2, got {self.variant!r}")
        if self.depth_of_cut not in DEPTH_OF_CUT_SEMANTICS:
            raise ValueError(f"Settings.depth_of_cut must be one of {DEPTH_OF_CUT_SEMANTICS}")
        if self.start not in STARTS:
            raise ValueError(f"Settings.start must be one of {STARTS}")
        if self.method not in METHODS:
            raise ValueError(f"Settings.method must be one of {METHODS}")
        if self.n_steps < self.save_every or self.save_every < 1:
            raise ValueError("Settings needs n_steps >= save_every >= 1")
        if not 0 <= self.window_start_step < self.n_steps:
            raise ValueError("Settings.window_start_step must lie in [0, n_steps)")

    @property
    def n_samples(self) -> int:
        """Number of samples in the returned time series."""
        return self.n_steps // self.save_every

    @property
    def sector_rad(self) -> float:
        """Blade sector 2*pi/n [rad]."""
        return 2.0 * math.pi / self.blades

    @property
    def cell_width_rad(self) -> float:
        """Angular width of one history cell, 2*pi/(n K) [rad]."""
        return self.sector_rad / self.history_cells

    def replace(self, **changes) -> "Settings":
        return dataclasses.replace(self, **changes)


def params_class(variant: int):
    """The parameter NamedTuple class of a variant."""
    return {1: FieldStringParams, 2: LabRigParams}[variant]


def params_problem(params, *, skip=lambda value: False) -> Optional[str]:
    """What is wrong with the first field of ``params`` that no rig can have, in words; None if none.

    Each field must be a real scalar, finite and inside its config key's range (SPEC §4, the
    bounds ``drilljax.load_config`` applies: masses, inertias and stiffnesses > 0, dampings >= 0,
    Ω > 0 ...). ``skip(value)``: fields to leave unchecked (traced values under ``jit``).
    """
    from drilljax.config._schema import key_spec, param_key  # the config package imports this module

    variant = 1 if isinstance(params, FieldStringParams) else 2
    for name, value in zip(params._fields, params, strict=True):
        if skip(value):
            continue
        key = param_key(name, variant)
        spec = key_spec(key)
        label = f"params.{name} ({key}, {spec.description} [{spec.unit}])"
        if value is None:
            return f"{label} is None; give a number"
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            return f"{label} = {value!r} is not a real number"
        if array.shape != ():
            return (f"{label} has shape {array.shape}; simulate takes one parameter set, every field a scalar "
                    "(batch them with drilljax.simulate_batch or jax.vmap)")
        x = float(array)
        if not math.isfinite(x):
            return f"{label} = {x} is not a finite number"
        below = spec.lo is not None and (x <= spec.lo if spec.lo_open else x < spec.lo)
        above = spec.hi is not None and (x >= spec.hi if spec.hi_open else x > spec.hi)
        if below or above:
            return f"{label} = {x:.6g} must be {spec.range_text}"
    return None
