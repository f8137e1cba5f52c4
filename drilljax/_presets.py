"""Named parameter sets from the thesis (SPEC §4).

Each preset is a nested dict in the TOML layout of SPEC §4 (SI units). A config
file's ``preset = "<name>"`` starts from one of these; every key it gives
overrides the preset. Without a preset, variant 1 starts from ``table4.1-sim2``
and variant 2 from ``lab-single-strong``.

Sources: Table 4.1 (sims 1-6), Table 4.2 (sims 7-10), Table 5.1 (lab rig),
Table 5.2 (tool constants), Table 5.7 (the 1894.302 N, 120 psi, 24.874 rad/s
operating point), Appendix A (c1..c4; l = n * l_n).
"""

from __future__ import annotations

import copy

import jax.numpy as jnp

CONTACT_DEFAULTS = {"c1": -2.0e5, "c2": -1.5, "c3": 7.0e4, "c4": 2.0, "depth_of_cut": "surface"}

NUMERICS_DEFAULTS = {
    "dt_s": 1.0e-5,
    "duration_s": 20.0,
    "history_cells": 1024,
    "perturbation": 0.01,
    "start": "steady",
    "save_every": 100,
    "dtype": "float64",
    "method": "euler",
}

# Table 5.2: compliant-tool stiffness [N/m] and damping [N s/m] by configuration.
TOOL_CONSTANTS = {
    "rigid": (3.0e7, 2500.0),
    "single-strong": (277_984.99, 2500.0),
    "double-strong": (662_428.95, 2500.0),
}
TOOLS = ("rigid", "single-strong", "double-strong", "none", "custom")


def _table41(omega, wob):
    return {
        "variant": 1,
        "bit": {"radius_m": 0.108, "blades": 6, "wearflat_length_m": 6 * 0.005},
        "rock": {"epsilon_pa": 60e6, "zeta": 1.1, "sigma_pa": 2.67e6, "gamma_mu": 1.0 * 0.25},
        "operation": {"omega_rad_s": omega, "wob_n": wob},
        "string": {"mass_kg": 25_000.0, "inertia_kgm2": 103.8, "torsional_stiffness_nm_rad": 470.0},
        "contact": dict(CONTACT_DEFAULTS),
        "numerics": dict(NUMERICS_DEFAULTS),
    }


def _table42(omega, epsilon, sigma):
    # Table 4.2 prints "l" for 0.002 m; Appendix A enters every table value as
    # the per-cutter Flat_lenght and multiplies by n, so the total is 6 * 0.002.
    return {
        "variant": 1,
        "bit": {"radius_m": 0.22, "blades": 6, "wearflat_length_m": 6 * 0.002},
        "rock": {"epsilon_pa": epsilon, "zeta": 1.5, "sigma_pa": sigma, "gamma_mu": 1.0 * 0.06},
        "operation": {"omega_rad_s": omega, "wob_n": 100_000.0},
        "string": {"mass_kg": 87_000.0, "inertia_kgm2": 415.0, "torsional_stiffness_nm_rad": 708.0},
        "contact": dict(CONTACT_DEFAULTS),
        "numerics": {**NUMERICS_DEFAULTS, "duration_s": 60.0},
    }


HYDRAULICS_DEFAULTS = {  # the thesis's Fig. 5.10 fits, in N (0.001 x 4.44822 N per unit of the fits)
    "pump_off_force_n": 0.00444822,
    "pump_off_rate_per_gpm": 0.339,
    "bhp_quadratic_n_per_psi2": 0.003113754,
    "bhp_linear_n_per_psi": -0.032916828,
    "bhp_constant_n": 0.417243036,
}


def _lab(tool):
    k, r = TOOL_CONSTANTS.get(tool, TOOL_CONSTANTS["rigid"])
    return {
        "variant": 2,
        "bit": {"radius_m": 0.0156, "blades": 2, "wearflat_length_m": 0.00488},
        "rock": {
            "epsilon_pa": 116.729e6,
            "zeta": 0.8269,
            "sigma_pa": 11.682e6,
            "gamma_mu": 7.4473 * 0.25,
        },
        "operation": {
            "omega_rad_s": 24.874,
            "applied_weight_n": 1894.302,
            "bhp_psi": 120.0,
            "flow_gpm": 23.95,
        },
        "rig": {
            "mass_top_kg": 36.95,
            "mass_bottom_kg": 8.57,
            "weight_bottom_n": 84.06,
            "inertia_kgm2": 0.0176,
            "weight_top_n": 362.47,  # Table 5.1's WOB_TOP: what a drop test falls under (SPEC §5)
            "tool": tool,
            "tool_stiffness_n_m": k,
            "tool_damping_ns_m": r,
            "rack_pinion_ns_m": 170.0,
            "seal_ns_m": 750.0,
            "parasitic_stiffness_nm_rad": 1000.0,
            "parasitic_damping_nms_rad": 8.4,
        },
        "contact": dict(CONTACT_DEFAULTS),
        "hydraulics": dict(HYDRAULICS_DEFAULTS),
        # Appendix B eq. B.4, the thesis rig's motor: used by regress/fit on motor-current data
        "calibration": {"intercept_nm": 59.985, "per_rpm_nm": -0.295, "per_amp_nm": 26.48},
        "numerics": {**NUMERICS_DEFAULTS, "duration_s": 4.0, "method": "imex-switch"},
    }


PRESETS: dict[str, dict] = {
    "table4.1-sim1": _table41(63.83, 76_900.0),
    "table4.1-sim2": _table41(21.28, 76_900.0),
    "table4.1-sim3": _table41(19.15, 76_900.0),
    "table4.1-sim4": _table41(21.28, 30_000.0),
    "table4.1-sim5": _table41(21.28, 50_000.0),
    "table4.1-sim6": _table41(21.28, 90_000.0),
    "table4.2-sim7": _table42(11.6, 303.03e6, 30.3e6),
    "table4.2-sim8": _table42(14.7, 303.03e6, 30.3e6),
    "table4.2-sim9": _table42(11.6, 151.52e6, 11.15e6),
    "table4.2-sim10": _table42(35.0, 151.52e6, 11.15e6),
    "lab-rigid": _lab("rigid"),
    "lab-single-strong": _lab("single-strong"),
    "lab-double-strong": _lab("double-strong"),
    "lab-none": _lab("none"),
}

DEFAULT_PRESET = {1: "table4.1-sim2", 2: "lab-single-strong"}


def preset(name: str) -> dict:
    """A deep copy of the named preset (nested dict, SPEC §4 layout)."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
    return copy.deepcopy(PRESETS[name])


def plates_weight_n(plates: float) -> float:
    """Applied weight of the suspended plates (Appendix A) [N].

    m = 2.2 + 1.5 * plates [kg];  W_plates = 1.0456 m^3 - 27.147 m^2 + 291.05 m [N].
    """
    m = 2.2 + 1.5 * plates
    return 1.0456 * m**3 - 27.147 * m**2 + 291.05 * m


def applied_weight_from_plates(plates: float, head_weight_n: float = 362.47,
                               bottom_weight_n: float = 84.06) -> float:
    """Total applied weight W_top + W_bot for a number of plates (Appendix A) [N].

    W_top = 362.47 N + W_plates (motor head, swivel, top of tool) and W_bot = 84.06 N.
    This is Table 5.7's "total applied weight" and the ``operation.applied_weight_n``
    config key.
    """
    return head_weight_n + plates_weight_n(plates) + bottom_weight_n


def hydraulic_force_n(bhp_psi, flow_gpm, params=None):
    """Upward hydraulic force on the bit F_hyd = F_p + F_bhp [N] (Fig. 5.10, Appendix A).

    F_p = pump_off_force_n exp(pump_off_rate_per_gpm Q), Q in gpm (pump-off force);
    F_bhp = bhp_quadratic_n_per_psi2 P^2 + bhp_linear_n_per_psi P + bhp_constant_n, P in psi
    (bottom-hole pressure). The coefficients come from ``params`` (``LabRigParams``, the
    config's ``[hydraulics]``), else the thesis's fits: 0.001 exp(0.339 Q) 4.44822 and
    0.001 (0.7 P^2 - 7.4 P + 93.8) 4.44822. Works on floats and on JAX arrays.
    """
    h = HYDRAULICS_DEFAULTS if params is None else {k: getattr(params, k) for k in HYDRAULICS_DEFAULTS}
    pump_off = h["pump_off_force_n"] * jnp.exp(h["pump_off_rate_per_gpm"] * flow_gpm)
    pressure = (h["bhp_quadratic_n_per_psi2"] * bhp_psi**2 + h["bhp_linear_n_per_psi"] * bhp_psi
                + h["bhp_constant_n"])
    return pump_off + pressure
