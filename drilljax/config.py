"""Configuration: the TOML schema of SPEC §4, its validation, and the derived inputs.

One table, :data:`SCHEMA`, is the single source of truth for every key: its
section, type, unit, allowed range or choices, the variants it applies to and a
one-line description. Validation, error messages, the TOML writer and the
Markdown reference (:func:`config_reference_markdown`) are all generated from it.

Resolution order (later wins)::

    the variant's default preset (presets.DEFAULT_PRESET) or the named ``preset``
      -> the file's (or dict's) keys
        -> overrides (CLI ``--set section.key=value``, or a dict)

Every refusal is a :class:`ConfigError` (a ``ValueError``) raised while loading,
before anything is computed. Its message names the file (when the config came
from one), the full key (``numerics.dt_s``) and the allowed range or choices.

Typical use::

    cfg = load_config("run.toml", ["numerics.duration_s=5", "numerics.start=rest"])
    params, settings = cfg.params, cfg.settings     # simulator inputs
    sweep = cfg.replace({"operation.wob_n": 50_000.0})
    text = cfg.to_toml()                            # complete, explicit, re-loadable
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Optional

from drilljax import presets as _presets
from drilljax.outputs import write_text
from drilljax.parameters import FieldStringParams, LabRigParams, Params, Settings, params_class

__all__ = [
    "ConfigError",
    "KeySpec",
    "SCHEMA",
    "SECTIONS",
    "TOP_LEVEL_KEYS",
    "FLOAT32_REASON",
    "Config",
    "load_config",
    "parse_overrides",
    "param_key",
    "schema_for",
    "key_spec",
    "history_limits",
    "config_reference_markdown",
]


class ConfigError(ValueError):
    """A configuration was refused (bad TOML, unknown key, wrong type, out of range...)."""


# --------------------------------------------------------------------------- schema

_INF = math.inf


@dataclasses.dataclass(frozen=True)
class KeySpec:
    """One configuration key.

    Attributes:
      section: TOML table ("" for the top-level ``variant`` and ``preset``).
      key: key name inside the section (for params keys, also the NamedTuple field).
      type: "float", "int", "str" or "bool".
      unit: SI unit (or field unit named in the key suffix), "-" if dimensionless.
      variants: the variants (1, 2) the key applies to.
      description: one line.
      lo, hi: numeric bounds (None: unbounded); ``lo_open``/``hi_open``: strict.
      choices: allowed values of a "str" key (or of ``variant``).
      default_note: how the default is derived when it is not the preset's value.
      range_note: extra range text for ranges that depend on other keys.
    """

    section: str
    key: str
    type: str
    unit: str
    variants: tuple
    description: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    lo_open: bool = False
    hi_open: bool = False
    choices: Optional[tuple] = None
    default_note: Optional[str] = None
    range_note: Optional[str] = None

    @property
    def full(self) -> str:
        """The full key, ``section.key`` (or ``key`` at top level)."""
        return f"{self.section}.{self.key}" if self.section else self.key

    def applies_to(self, variant: int) -> bool:
        return variant in self.variants

    @property
    def range_text(self) -> str:
        """Allowed range or choices in words, e.g. ``in (0, 0.001]`` or ``one of "a", "b"``."""
        if self.choices is not None:
            text = "one of " + ", ".join(_toml_value(c) for c in self.choices)
        elif self.lo is None and self.hi is None:
            text = "any finite number" if self.type == "float" else "any value"
        else:
            prefix = "an integer " if self.type == "int" else ""
            if self.lo is not None and self.hi is not None:
                left = "(" if self.lo_open else "["
                right = ")" if self.hi_open else "]"
                text = f"{prefix}in {left}{_fmt(self.lo)}, {_fmt(self.hi)}{right}"
            elif self.lo is not None:
                text = f"{prefix}{'>' if self.lo_open else '>='} {_fmt(self.lo)}"
            else:
                text = f"{prefix}{'<' if self.hi_open else '<='} {_fmt(self.hi)}"
        if self.range_note:
            text = f"{text} {self.range_note}"
        return text

    def default(self, variant: int) -> Any:
        """Default value in ``variant``: the default preset's, or None if derived/absent."""
        if not self.section:
            return variant if self.key == "variant" else None
        tree = _presets.PRESETS[_presets.DEFAULT_PRESET[variant]]
        return tree.get(self.section, {}).get(self.key)

    def default_text(self, variant: int) -> str:
        """The default for the docs (the default preset's value, or how it is derived)."""
        if not self.applies_to(variant):
            return "—"
        if self.default_note:
            return self.default_note
        value = self.default(variant)
        return "—" if value is None else _toml_value(value)


def _k(section, key, type_, unit, variants, description, **kw) -> KeySpec:
    return KeySpec(section, key, type_, unit, tuple(variants), description, **kw)


_BOTH = (1, 2)
_V1 = (1,)
_V2 = (2,)
_POS = dict(lo=0.0, lo_open=True)  # > 0
_NONNEG = dict(lo=0.0)  # >= 0

SCHEMA: tuple = (
    # top level
    _k("", "variant", "int", "-", _BOTH,
       "drillstring model: 1 field string (Tables 4.1/4.2), 2 lab rig (Tables 5.1/5.2); "
       "optional when a preset is named", choices=(1, 2)),
    _k("", "preset", "str", "-", _BOTH,
       "named base parameter set; every key given overrides it",
       choices=tuple(_presets.PRESETS), default_note="variant's default preset"),
    # [bit]
    _k("bit", "radius_m", "float", "m", _BOTH, "bit radius a", lo=0.0, lo_open=True, hi=1.0,
       range_note="(a radius over 1 m is a unit error)"),
    _k("bit", "blades", "int", "-", _BOTH, "number of blades n", lo=1, hi=64),
    _k("bit", "wearflat_length_m", "float", "m", _BOTH,
       "total wearflat length l = n * l_n (all blades together)", lo=0.0, lo_open=True, hi=1.0),
    # [rock]
    _k("rock", "epsilon_pa", "float", "Pa", _BOTH, "intrinsic specific energy epsilon", **_POS),
    _k("rock", "zeta", "float", "-", _BOTH, "cutting-force orientation zeta", **_POS),
    _k("rock", "sigma_pa", "float", "Pa", _BOTH, "wearflat contact stress sigma", **_NONNEG),
    _k("rock", "gamma_mu", "float", "-", _BOTH,
       "friction product gamma*mu (gamma and mu never appear apart)", **_NONNEG),
    # [operation]
    _k("operation", "omega_rad_s", "float", "rad/s", _BOTH, "imposed rotary speed Omega_o", **_POS),
    _k("operation", "wob_n", "float", "N", _V1, "applied weight on bit WOB_o", **_NONNEG),
    _k("operation", "applied_weight_n", "float", "N", _V2,
       "total applied weight W_top + W_bot (Table 5.7)", **_NONNEG,
       range_note="and >= rig.weight_bottom_n (W_top cannot be negative)"),
    _k("operation", "bhp_psi", "float", "psi", _V2, "bottom-hole pressure P (hydraulic force)",
       **_NONNEG),
    _k("operation", "flow_gpm", "float", "gpm", _V2, "pump flow rate Q (hydraulic force)", **_NONNEG),
    # [string] (variant 1)
    _k("string", "mass_kg", "float", "kg", _V1, "drillstring mass M", **_POS),
    _k("string", "inertia_kgm2", "float", "kg m^2", _V1, "drillstring moment of inertia J", **_POS),
    _k("string", "torsional_stiffness_nm_rad", "float", "N m/rad", _V1,
       "torsional stiffness k_t", **_POS),
    # [rig] (variant 2)
    _k("rig", "mass_top_kg", "float", "kg", _V2, "top mass M_top (motor head, swivel, plates)", **_POS),
    _k("rig", "mass_bottom_kg", "float", "kg", _V2, "bottom mass M_bot (below the tool)", **_POS),
    _k("rig", "weight_bottom_n", "float", "N", _V2, "bottom weight W_bot", **_NONNEG),
    _k("rig", "inertia_kgm2", "float", "kg m^2", _V2, "rotating inertia J", **_POS),
    _k("rig", "weight_top_n", "float", "N", _V2,
       "top weight W_top of a drop test (Table 5.1's WOB_TOP: motor head, swivel, top of the tool); "
       "drilling uses operation.applied_weight_n - rig.weight_bottom_n", **_POS),
    _k("rig", "tool", "str", "-", _V2,
       "compliant tool configuration (Table 5.2); 'none': top and bottom move as one mass",
       choices=tuple(_presets.TOOLS)),
    _k("rig", "tool_stiffness_n_m", "float", "N/m", _V2, "tool stiffness k_s", **_POS,
       default_note="from rig.tool (Table 5.2)"),
    _k("rig", "tool_damping_ns_m", "float", "N s/m", _V2, "tool damping R_d", **_NONNEG,
       default_note="from rig.tool (Table 5.2)"),
    _k("rig", "rack_pinion_ns_m", "float", "N s/m", _V2, "rack-and-pinion resistance R_rp",
       **_NONNEG),
    _k("rig", "seal_ns_m", "float", "N s/m", _V2, "cell-seal resistance R_seal", **_NONNEG),
    _k("rig", "parasitic_stiffness_nm_rad", "float", "N m/rad", _V2,
       "parasitic torsional stiffness k_p (Fig. 3.4b)", **_POS),
    _k("rig", "parasitic_damping_nms_rad", "float", "N m s/rad", _V2,
       "parasitic torsional damping r_p (Fig. 3.4b)", **_NONNEG),
    # [contact]
    _k("contact", "c1", "float", "1/[x]", _BOTH,
       "slope of the contact switch S(x) = 1/(1 + exp(c1 x + c2)), x = d [m], Omega [rad/s], V [m/s]",
       hi=0.0, hi_open=True),
    _k("contact", "c2", "float", "-", _BOTH, "offset of the contact switch S(x)"),
    _k("contact", "c3", "float", "s/rad", _BOTH,
       "slope of the friction direction F(Omega) = tanh(c3 Omega + c4)", **_POS),
    _k("contact", "c4", "float", "-", _BOTH, "offset of the friction direction F(Omega)"),
    _k("contact", "depth_of_cut", "str", "-", _BOTH,
       "U_prev semantics: rock 'surface' (default) or previous blade 'delay' (SPEC §2)",
       choices=("surface", "delay")),
    # [numerics]
    _k("numerics", "dt_s", "float", "s", _BOTH, "time step of numerics.method", lo=0.0, lo_open=True, hi=1e-3,
       range_note="and small enough for the history cells (see rules)"),
    _k("numerics", "duration_s", "float", "s", _BOTH, "simulated time", **_POS,
       range_note="and >= dt_s * save_every"),
    _k("numerics", "history_cells", "int", "-", _BOTH,
       "K, cells per blade sector 2 pi/n of the angular history", lo=4, hi=2**20),
    _k("numerics", "perturbation", "float", "-", _BOTH,
       "relative kick on the steady start: Omega(0) (variant 1) or V(0) (variant 2)",
       lo=-0.5, hi=0.5),
    _k("numerics", "start", "str", "-", _BOTH,
       "'steady': exact steady drilling plus the perturbation; 'rest': everything at zero",
       choices=("steady", "rest")),
    _k("numerics", "save_every", "int", "-", _BOTH,
       "decimation of the saved time series (steps per sample)", lo=1),
    _k("numerics", "dtype", "str", "-", _BOTH,
       "floating-point type; only 'float64' is accepted (see rules)",
       choices=("float64", "float32")),
    _k("numerics", "method", "str", "-", _BOTH,
       "integrator: 'imex-euler' (bit-rock forces linearly implicit), 'imex-switch' (the same, with the "
       "wearflat switch S(V) solved at the step's end) or 'euler' (explicit, the thesis's)",
       choices=("euler", "imex-euler", "imex-switch")),
    # [hydraulics] (variant 2): F_hyd = F_p + F_bhp, SPEC §3 (defaults: the thesis's Fig. 5.10 fits)
    _k("hydraulics", "pump_off_force_n", "float", "N", _V2,
       "F_p = pump_off_force_n * exp(pump_off_rate_per_gpm * Q): the pump-off force's scale", lo=0.0),
    _k("hydraulics", "pump_off_rate_per_gpm", "float", "1/gpm", _V2, "F_p's growth rate with the flow Q"),
    _k("hydraulics", "bhp_quadratic_n_per_psi2", "float", "N/psi^2", _V2,
       "F_bhp = bhp_quadratic_n_per_psi2 P^2 + bhp_linear_n_per_psi P + bhp_constant_n (P in psi)"),
    _k("hydraulics", "bhp_linear_n_per_psi", "float", "N/psi", _V2, "F_bhp's linear coefficient"),
    _k("hydraulics", "bhp_constant_n", "float", "N", _V2, "F_bhp's constant term"),
    # [calibration] (variant 2): motor current -> torque, thesis Appendix B eq. B.4
    _k("calibration", "intercept_nm", "float", "N m", _V2,
       "eq. B.4 intercept: T = intercept_nm + per_rpm_nm * rpm + per_amp_nm * i_rms"),
    _k("calibration", "per_rpm_nm", "float", "N m/rpm", _V2, "eq. B.4 speed coefficient (per rev/min)"),
    _k("calibration", "per_amp_nm", "float", "N m/A", _V2, "eq. B.4 current coefficient (per A RMS)", lo=0.0,
       lo_open=True),
    # [analysis]
    _k("analysis", "window_start_s", "float", "s", _BOTH,
       "start of the analysis window of the summary metrics", lo=0.0,
       range_note="and < numerics.duration_s", default_note="numerics.duration_s / 2"),
)

SECTIONS: tuple = ("bit", "rock", "operation", "string", "rig", "contact", "hydraulics", "calibration", "numerics",
                   "analysis")
TOP_LEVEL_KEYS: tuple = ("variant", "preset")

_BY_FULL: dict = {spec.full: spec for spec in SCHEMA}
assert len(_BY_FULL) == len(SCHEMA), "duplicate key in SCHEMA"
assert all(spec.section in SECTIONS for spec in SCHEMA if spec.section)

_TOOL_KEYS = ("rig.tool_stiffness_n_m", "rig.tool_damping_ns_m")


def schema_for(variant: int) -> tuple:
    """The section keys (``KeySpec``) of a variant, in file order (no top-level keys)."""
    return tuple(s for s in SCHEMA if s.section and s.applies_to(variant))


def key_spec(full_key: str) -> KeySpec:
    """The ``KeySpec`` of ``section.key`` (KeyError if unknown)."""
    return _BY_FULL[full_key]


def _sections_of(variant: int) -> tuple:
    return tuple(sec for sec in SECTIONS if any(s.section == sec for s in schema_for(variant)))


def _build_param_keys() -> dict:
    table = {}
    for variant, cls in ((1, FieldStringParams), (2, LabRigParams)):
        mapping = {}
        for name in cls._fields:
            hits = [s.full for s in schema_for(variant) if s.key == name and s.type == "float"]
            assert len(hits) == 1, (variant, name, hits)
            mapping[name] = hits[0]
        table[variant] = mapping
    return table


_PARAM_KEYS = _build_param_keys()


def param_key(name: str, variant: int) -> str:
    """The config key ``section.key`` of a params field of ``variant``.

    >>> param_key("tool_stiffness_n_m", 2)
    'rig.tool_stiffness_n_m'
    """
    try:
        return _PARAM_KEYS[variant][name]
    except KeyError:
        fields = ", ".join(_PARAM_KEYS.get(variant, {}))
        raise KeyError(f"{name!r} is not a parameter of variant {variant}; parameters: {fields}") from None


FLOAT32_REASON = (
    "the simulator accumulates the absolute bit angle theta and the axial position U without "
    "bound: after 60 s of table4.1-sim2, theta is about 1277 rad, where float32's spacing is "
    "1.2e-4 rad, comparable to one step's rotation Omega*dt = 2.1e-4 rad and to the history "
    "cell width 2*pi/(n K) = 1.0e-3 rad, so the increment theta += Omega*dt and the depth of "
    "cut lose most of their digits; use float64"
)

# Headroom of the history check: the bit's peak speed in stick-slip exceeds Omega_o.
_SPEED_FACTOR = 1.5


def history_limits(omega_rad_s: float, dt_s: float, blades: int, history_cells: int) -> dict:
    """The "at most one history-cell crossing per step" rule (SPEC §2).

    A step rotates at most about ``1.5 * omega_rad_s * dt_s`` [rad]; one cell is
    ``2 pi/(blades * history_cells)`` [rad] wide. Returns a dict with ``ok`` (the
    rule holds), ``max_history_cells`` (largest K accepted at this dt, 0 if none)
    and ``max_dt_s`` (largest dt accepted at this K) [s].
    """
    def ok(dt, k):
        return not (_SPEED_FACTOR * omega_rad_s * dt > 2.0 * math.pi / (blades * k))

    k_max = int(math.floor(2.0 * math.pi / (blades * _SPEED_FACTOR * omega_rad_s * dt_s)))
    while k_max > 0 and not ok(dt_s, k_max):  # guard the floor against round-off
        k_max -= 1
    while ok(dt_s, k_max + 1):
        k_max += 1
    dt_max = 2.0 * math.pi / (blades * history_cells * _SPEED_FACTOR * omega_rad_s)
    while not ok(dt_max, history_cells):
        dt_max = math.nextafter(dt_max, 0.0)
    return {"ok": ok(dt_s, history_cells), "max_history_cells": k_max, "max_dt_s": dt_max}


# --------------------------------------------------------------------------- formatting helpers

def _fmt(x) -> str:
    """A number for messages: integers without a decimal point, floats by repr."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, numbers.Integral):
        return str(int(x))
    x = float(x)
    if x.is_integer() and abs(x) < 1e16:
        return str(int(x))
    return repr(x)


def _floor_sig(x: float, digits: int = 3) -> str:
    """x rounded *down* to ``digits`` significant digits, so the printed limit is accepted."""
    if x <= 0 or not math.isfinite(x):
        return _fmt(x)
    exponent = math.floor(math.log10(x)) - (digits - 1)
    scaled = math.floor(x / 10.0**exponent)
    value = scaled * 10.0**exponent
    if value > x:  # round-off in the power of ten
        value = (scaled - 1) * 10.0**exponent
    return f"{value:.{digits}g}"


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value) -> str:
    """A scalar as TOML (also used in messages, so users see what they would write)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest repr round-trips exactly and is valid TOML
    if isinstance(value, str):
        return _toml_string(value)
    return repr(value)


def _type_name(value) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, numbers.Integral):
        return "integer"
    if isinstance(value, numbers.Real):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, Mapping):
        return "table"
    if isinstance(value, (list, tuple)):
        return "array"
    return type(value).__name__


def _show(value) -> str:
    return f"{_type_name(value)} {_toml_value(value)}"


# --------------------------------------------------------------------------- origins and errors

@dataclasses.dataclass(frozen=True)
class _Origin:
    """Where a value came from, for messages."""

    kind: str  # "file", "override", "preset"
    text: str = ""

    def suffix(self) -> str:
        if self.kind == "override":
            return f" (from {self.text})"
        if self.kind == "preset":
            return f" (from preset {self.text!r})"
        return ""


_FILE = _Origin("file")


class _Context:
    def __init__(self, path: Optional[Path]):
        self.path = path

    def error(self, message: str) -> ConfigError:
        where = str(self.path) if self.path is not None else "config"
        return ConfigError(f"{where}: {message}")


# The keys that play the same role in the other variant.
_COUNTERPARTS = {"operation.wob_n": "operation.applied_weight_n",
                 "operation.applied_weight_n": "operation.wob_n"}


def _suggest(full: str, variant: Optional[int]) -> Optional[str]:
    """The closest valid key to a misspelt ``full`` (same name in another section first)."""
    counterpart = _COUNTERPARTS.get(full)
    if counterpart and (variant is None or _BY_FULL[counterpart].applies_to(variant)):
        return counterpart
    pool = [s for s in SCHEMA if s.section and (variant is None or s.applies_to(variant))]
    section, _, key = full.rpartition(".")
    same_name = [s.full for s in pool if s.key == key and s.section != section]
    if same_name:
        return same_name[0]
    hit = difflib.get_close_matches(full, [s.full for s in pool], n=1, cutoff=0.6)
    if hit:
        return hit[0]
    in_section = [s for s in pool if s.section == section]
    hit = difflib.get_close_matches(key, [s.key for s in in_section], n=1, cutoff=0.5)
    if hit:
        return f"{section}.{hit[0]}"
    hit = difflib.get_close_matches(key, [s.key for s in pool], n=1, cutoff=0.6)
    if hit:
        return next(s.full for s in pool if s.key == hit[0])
    return None


# --------------------------------------------------------------------------- value checks

def _unwrap(value):
    """numpy/JAX scalars (0-d arrays) -> Python scalars, so sweeps and fits can pass them."""
    if isinstance(value, (bool, int, float, str)):
        return value
    shape = getattr(value, "shape", None)
    if shape == () and hasattr(value, "item"):
        return value.item()
    return value


def _check_value(spec: KeySpec, value, origin: _Origin, ctx: _Context):
    """Type-check, convert and range-check one value; returns the clean Python value."""
    value = _unwrap(value)
    name = spec.full
    at = origin.suffix()
    if spec.type == "float":
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ctx.error(f"{name}{at} must be a number [{spec.unit}], got {_show(value)}; "
                            f"allowed: {spec.range_text}")
        value = float(value)  # integers where a float is expected are fine
        if not math.isfinite(value):
            raise ctx.error(f"{name} = {_toml_value(value)}{at} must be finite; "
                            f"allowed: {spec.range_text}")
    elif spec.type == "int":
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ctx.error(f"{name}{at} must be an integer, got {_show(value)}; "
                            f"allowed: {spec.range_text}")
        if not isinstance(value, numbers.Integral):
            if not (math.isfinite(value) and float(value).is_integer()):
                raise ctx.error(f"{name} = {_toml_value(float(value))}{at} must be an integer; "
                                f"allowed: {spec.range_text}")
        value = int(value)
    elif spec.type == "str":
        if not isinstance(value, str):
            raise ctx.error(f"{name}{at} must be a string, got {_show(value)}; "
                            f"allowed: {spec.range_text}")
    elif spec.type == "bool":
        if not isinstance(value, bool):
            raise ctx.error(f"{name}{at} must be true or false, got {_show(value)}")
    else:  # pragma: no cover - schema bug
        raise AssertionError(spec.type)

    # Choices, with the two refusals that need a reason rather than a list.
    if spec.full == "numerics.dtype" and value == "float32":
        raise ctx.error(f'numerics.dtype = "float32"{at} is refused: {FLOAT32_REASON}')
    if spec.full == "preset" and value not in spec.choices:
        raise ctx.error(f"unknown preset {_toml_value(value)}{at}; known presets: "
                        + ", ".join(spec.choices))
    if spec.choices is not None and value not in spec.choices:
        raise ctx.error(f"{name} = {_toml_value(value)}{at} is not allowed: must be {spec.range_text}")

    if spec.type in ("float", "int"):
        bad = (
            (spec.lo is not None and (value <= spec.lo if spec.lo_open else value < spec.lo))
            or (spec.hi is not None and (value >= spec.hi if spec.hi_open else value > spec.hi))
        )
        if bad:
            unit = "" if spec.unit == "-" else f" {spec.unit}"
            raise ctx.error(f"{name} = {_fmt(value)}{unit}{at} is out of range: "
                            f"must be {spec.range_text}")
    return value


# --------------------------------------------------------------------------- overrides

def _parse_scalar(text: str):
    """A --set value as TOML (``1e-5``, ``"rest"``, ``true``), else the bare string."""
    text = text.strip()
    try:
        parsed = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    if set(parsed) != {"v"}:  # e.g. a value with a newline that smuggles in a second key
        return text
    return parsed["v"]


def parse_overrides(overrides) -> list:
    """Normalise overrides to a list of ``(key, value, description)``.

    Accepts None, a dict ``{"section.key": value}`` (values used as given), a list
    of ``"section.key=value"`` strings (values parsed as TOML, falling back to a
    bare string, so ``numerics.start=rest`` and ``numerics.start="rest"`` agree),
    or a single such string.
    """
    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        return [(str(k).strip(), v, f"override {str(k).strip()}") for k, v in overrides.items()]
    if isinstance(overrides, str):
        overrides = [overrides]
    if not isinstance(overrides, Iterable):
        raise TypeError(f"overrides must be a dict or a list of 'section.key=value', got {overrides!r}")
    out = []
    for item in overrides:
        if not isinstance(item, str):
            raise TypeError(f"override {item!r} is not a 'section.key=value' string")
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE with KEY as section.key "
                              f"(e.g. numerics.dt_s=1e-6)")
        out.append((key, _parse_scalar(raw), f"--set {key}={raw.strip()}"))
    return out


# --------------------------------------------------------------------------- loading

def _read_toml(path: Path) -> dict:
    ctx = _Context(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
        if raw.startswith(b"\xef\xbb\xbf"):
            # Windows editors save "UTF-8 with BOM"; TOML forbids it, tomllib says only
            # "Invalid statement". Name it rather than guess.
            raise ctx.error("invalid TOML: the file starts with a UTF-8 byte-order mark (BOM), which TOML "
                            "does not allow; save it as plain UTF-8 (\"UTF-8 without BOM\")")
        return tomllib.loads(raw.decode("utf-8"))
    except RecursionError:
        raise ctx.error("invalid TOML: arrays or tables nested too deeply to read") from None
    except FileNotFoundError:
        raise ctx.error("config file not found") from None
    except OSError as exc:
        raise ctx.error(f"cannot read config file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ctx.error(f"invalid TOML: the file is not UTF-8 ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ctx.error(f"invalid TOML: {exc}") from None


def _nest_dotted(tree: Mapping) -> dict:
    """A dict source may use ``{"numerics.dt_s": 1e-5}`` at top level, as TOML dotted keys do."""
    out: dict = {}
    for name, value in tree.items():
        name = str(name)
        if "." in name:
            section, _, key = name.partition(".")
            out.setdefault(section, {})
            if isinstance(out[section], dict):
                out[section][key] = value
                continue
        if isinstance(value, Mapping) and isinstance(out.get(name), dict):
            out[name].update({str(k): v for k, v in value.items()})
        else:
            out[name] = dict(value) if isinstance(value, Mapping) else value
    return out


def load_config(source, overrides=None) -> "Config":
    """Load, resolve and validate a configuration.

    Args:
      source: path (str or ``os.PathLike``) of a TOML file; or a dict in the same
        nested layout (``{"variant": 1, "numerics": {"dt_s": 1e-5}}``); or a
        ``Config`` (then this is ``source.replace(overrides)``).
      overrides: ``["section.key=value", ...]`` (CLI ``--set``) or
        ``{"section.key": value}``; applied after the file. ``variant`` and
        ``preset`` may be overridden too.

    Returns:
      A validated :class:`Config`.

    Raises:
      ConfigError: anything wrong with the file, a key or a value.
    """
    if isinstance(source, Config):
        return source.replace(overrides or {})
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        tree = _read_toml(path)
    elif isinstance(source, Mapping):
        path = None
        tree = source
    else:
        raise TypeError(f"load_config source must be a path, a dict or a Config, got {type(source).__name__}")
    file_tree = _nest_dotted(tree)
    return _resolve(file_tree, tuple(parse_overrides(overrides)), path)


def _resolve(file_tree: dict, overrides: tuple, path: Optional[Path]) -> "Config":
    ctx = _Context(path)

    # 1. Layers, flattened to full keys. Unknown sections are caught here.
    top: dict = {}
    explicit: dict = {}
    sections_given: list = []
    for name, value in file_tree.items():
        if name in TOP_LEVEL_KEYS:
            top[name] = (value, _FILE)
        elif name in SECTIONS:
            if not isinstance(value, Mapping):
                raise ctx.error(f"[{name}] must be a table of keys, got {_show(value)}")
            sections_given.append(name)
            for key, item in value.items():
                explicit[f"{name}.{key}"] = (item, _FILE)
        else:
            hit = _suggest(name, None) if "." in name else None
            close = difflib.get_close_matches(name, SECTIONS, n=1, cutoff=0.6)
            bare = [s.full for s in SCHEMA if s.section and s.key == name]
            hint = (f"; did you mean [{close[0]}]?" if close
                    else f"; did you mean {bare[0]}?" if bare
                    else f"; did you mean {hit}?" if hit else "")
            raise ctx.error(f"unknown section or top-level key {name!r}{hint} Sections: "
                            f"{', '.join(SECTIONS)}; top-level keys: {', '.join(TOP_LEVEL_KEYS)}")
    for key, value, text in overrides:
        origin = _Origin("override", text)
        if key in TOP_LEVEL_KEYS:
            top[key] = (value, origin)
        else:
            explicit[key] = (value, origin)

    # 2. Variant and base preset.
    variant = preset_name = None
    if "preset" in top:
        preset_name = _check_value(_BY_FULL["preset"], top["preset"][0], top["preset"][1], ctx)
    if "variant" in top:
        variant = _check_value(_BY_FULL["variant"], top["variant"][0], top["variant"][1], ctx)
    if preset_name is not None:
        preset_variant = _presets.PRESETS[preset_name]["variant"]
        if variant is not None and variant != preset_variant:
            raise ctx.error(f"preset {preset_name!r} is a variant-{preset_variant} preset but "
                            f"variant = {variant}; drop one or make them agree")
        variant = preset_variant
    if variant is None:
        raise ctx.error("no variant: give variant = 1 (field string) or 2 (lab rig), "
                        "or a preset (" + ", ".join(_presets.PRESETS) + ")")
    base_name = preset_name if preset_name is not None else _presets.DEFAULT_PRESET[variant]
    base = _presets.PRESETS[base_name]

    # 3. Every explicit key must exist and belong to this variant.
    my_sections = _sections_of(variant)
    for section in sections_given:  # even an empty [rig] in a variant-1 file is a mistake
        if section not in my_sections:
            others = [v for v in (1, 2) if section in _sections_of(v)]
            raise ctx.error(f"section [{section}] applies to variant {others[0]} only; "
                            f"this config is variant {variant}")
    for full in explicit:
        section, dot, key = full.partition(".")
        origin = explicit[full][1]
        at = origin.suffix()
        if not dot or "." in key or section not in SECTIONS:
            hit = _suggest(full, variant)
            hint = f"; did you mean {hit}?" if hit else ""
            raise ctx.error(f"unknown key {full!r}{at}{hint} Keys are section.key with sections "
                            + ", ".join(my_sections))
        if section not in my_sections:
            others = [v for v in (1, 2) if section in _sections_of(v)]
            raise ctx.error(f"section [{section}] ({full}){at} applies to variant "
                            f"{others[0]} only; this config is variant {variant}")
        spec = _BY_FULL.get(full)
        if spec is None:
            hit = _suggest(full, variant)
            hint = f"; did you mean {hit}?" if hit else ""
            keys = ", ".join(s.key for s in schema_for(variant) if s.section == section)
            raise ctx.error(f"unknown key {full}{at}{hint} Keys of [{section}]: {keys}")
        if not spec.applies_to(variant):
            same = [s.full for s in schema_for(variant) if s.section == section]
            hint = (f"; variant {variant} uses {_COUNTERPARTS[full]}" if full in _COUNTERPARTS
                    else "")
            raise ctx.error(f"{full}{at} applies to variant {spec.variants[0]} only; this config "
                            f"is variant {variant}{hint} (keys of [{section}] here: "
                            + ", ".join(same) + ")")

    # 4. Values: explicit over preset, each type- and range-checked.
    values: dict = {}
    origins: dict = {}
    for spec in schema_for(variant):
        if spec.full in explicit:
            raw, origin = explicit[spec.full]
        elif spec.key in base.get(spec.section, {}):
            raw, origin = base[spec.section][spec.key], _Origin("preset", base_name)
        else:
            continue  # derived below (analysis.window_start_s)
        values[spec.full] = _check_value(spec, raw, origin, ctx)
        origins[spec.full] = origin

    # 5. Tool constants (variant 2).
    if variant == 2:
        _resolve_tool(values, origins, explicit, preset_name, ctx)

    # 6. Cross-key checks.
    _cross_checks(variant, values, origins, explicit, ctx)

    tree: dict = {"variant": variant}
    for spec in schema_for(variant):
        tree.setdefault(spec.section, {})[spec.key] = values[spec.full]
    return Config(variant=variant, tree=tree, source=path, _file=file_tree, _overrides=overrides)


def _resolve_tool(values, origins, explicit, preset_name, ctx):
    tool = values["rig.tool"]
    tool_at = origins["rig.tool"].suffix()
    if tool in _presets.TOOL_CONSTANTS:
        table = dict(zip(_TOOL_KEYS, _presets.TOOL_CONSTANTS[tool], strict=True))
        for full in _TOOL_KEYS:
            if full in explicit and not math.isclose(values[full], table[full], rel_tol=1e-9):
                unit = _BY_FULL[full].unit
                raise ctx.error(
                    f"{full} = {_fmt(values[full])}{origins[full].suffix()} conflicts with "
                    f"rig.tool = {_toml_value(tool)}{tool_at}, whose Table 5.2 value is "
                    f"{_fmt(table[full])} {unit}; to give your own constants use "
                    f'rig.tool = "custom" with rig.tool_stiffness_n_m and rig.tool_damping_ns_m')
            values[full] = table[full]
            origins[full] = _Origin("preset", f"tool table for {tool}")
    elif tool == "custom":
        # A named preset's constants count as given; the implicit default preset's
        # (single-strong) do not: "custom" without constants is a mistake, not a wish.
        missing = [full for full in _TOOL_KEYS
                   if full not in explicit and preset_name is None]
        if missing:
            raise ctx.error(
                f'rig.tool = "custom"{tool_at} needs both rig.tool_stiffness_n_m (> 0 N/m) and '
                f"rig.tool_damping_ns_m (>= 0 N s/m); missing: {', '.join(missing)} "
                f"(give them in the file, with --set, or start from a named preset)")
    # tool "none": top and bottom move as one mass; the constants are kept but unused.


def _memory_budget_bytes() -> int:
    """Half of the machine's physical memory [bytes], or 0 where it cannot be read."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):
        return 0


def _cross_checks(variant, values, origins, explicit, ctx):
    dt = values["numerics.dt_s"]
    duration = values["numerics.duration_s"]
    save_every = values["numerics.save_every"]
    n_steps = round(duration / dt)
    if n_steps < save_every:
        raise ctx.error(
            f"numerics.duration_s = {_fmt(duration)} s is shorter than numerics.dt_s * "
            f"numerics.save_every = {_fmt(dt)} * {save_every} = {_fmt(dt * save_every)} s "
            f"(it gives {n_steps} steps, fewer than one saved sample); allowed: duration_s >= "
            f"dt_s * save_every")

    if "analysis.window_start_s" in explicit:
        window = values["analysis.window_start_s"]
        if window >= duration or round(window / dt) >= n_steps:
            raise ctx.error(
                f"analysis.window_start_s = {_fmt(window)} s{origins['analysis.window_start_s'].suffix()}"
                f" is out of range: must be in [0, numerics.duration_s) = [0, {_fmt(duration)}) s")
    else:
        values["analysis.window_start_s"] = duration / 2.0
        origins["analysis.window_start_s"] = _Origin("preset", "default: duration_s / 2")

    omega = values["operation.omega_rad_s"]
    blades = values["bit.blades"]
    cells = values["numerics.history_cells"]
    lim = history_limits(omega, dt, blades, cells)
    if not lim["ok"]:
        step = _SPEED_FACTOR * omega * dt
        width = 2.0 * math.pi / (blades * cells)
        k_max = lim["max_history_cells"]
        fix = (f"use numerics.history_cells <= {k_max} or numerics.dt_s <= {_floor_sig(lim['max_dt_s'])}"
               if k_max >= _BY_FULL["numerics.history_cells"].lo
               else f"use numerics.dt_s <= {_floor_sig(lim['max_dt_s'])}")
        raise ctx.error(
            f"numerics.dt_s = {_fmt(dt)} s is too large for numerics.history_cells = {cells}: the "
            f"angular history needs at most one cell crossing per step, i.e. 1.5 * "
            f"operation.omega_rad_s * numerics.dt_s <= 2*pi/(bit.blades * numerics.history_cells), "
            f"but 1.5 * {_fmt(omega)} * {_fmt(dt)} = {step:.6g} rad > 2*pi/({blades} * {cells}) = "
            f"{width:.6g} rad; {fix}")

    # Memory of the saved samples, checked before anything is allocated: ~12 float64 series.
    samples = n_steps // save_every
    need = samples * 12 * 8
    budget = _memory_budget_bytes()
    if budget and need > budget:
        fit_every = math.ceil(n_steps * 12 * 8 / budget)
        raise ctx.error(
            f"the run would save {samples:,} samples (numerics.duration_s / (numerics.dt_s * numerics.save_every)), "
            f"about {need / 2**30:.1f} GiB, more than half of this machine's memory ({2 * budget / 2**30:.1f} GiB); "
            f"use numerics.save_every >= {fit_every} or a shorter numerics.duration_s")

    if variant == 2:
        # The thesis's hydraulic fits (Fig. 5.10) are exponential in the flow: far outside the
        # lab's range they give forces no rig sees, and exp() overflows near Q = 2000 gpm.
        f_p = values["hydraulics.pump_off_force_n"] * math.exp(min(values["hydraulics.pump_off_rate_per_gpm"]
                                                                  * values["operation.flow_gpm"], 700.0))
        p_bhp = values["operation.bhp_psi"]
        f_bhp = (values["hydraulics.bhp_quadratic_n_per_psi2"] * p_bhp**2
                 + values["hydraulics.bhp_linear_n_per_psi"] * p_bhp + values["hydraulics.bhp_constant_n"])
        limit = 10.0 * max(values["operation.applied_weight_n"], values["rig.weight_top_n"])
        if not abs(f_p + f_bhp) <= limit:
            raise ctx.error(
                f"operation.flow_gpm = {_fmt(values['operation.flow_gpm'])} gpm and operation.bhp_psi = "
                f"{_fmt(p_bhp)} psi give a hydraulic force F_p + F_bhp = {f_p + f_bhp:.3g} N, over ten times "
                f"the applied weight ({limit / 10:.6g} N): the [hydraulics] fits (Fig. 5.10: F_p grows as "
                f"exp({_fmt(values['hydraulics.pump_off_rate_per_gpm'])} Q)) do not hold there; the thesis's "
                f"rig runs at 0-30 gpm and 0-150 psi")

    if variant == 2 and values["operation.applied_weight_n"] < values["rig.weight_bottom_n"]:
        raise ctx.error(
            f"operation.applied_weight_n = {_fmt(values['operation.applied_weight_n'])} N"
            f"{origins['operation.applied_weight_n'].suffix()} is out of range: must be >= "
            f"rig.weight_bottom_n = {_fmt(values['rig.weight_bottom_n'])} N (the total applied "
            f"weight is W_top + W_bot, and W_top cannot be negative)")


# --------------------------------------------------------------------------- Config

def _flat_items(tree: Mapping) -> tuple:
    items = []
    for name, value in tree.items():
        if isinstance(value, Mapping):
            items.extend((f"{name}.{k}", v) for k, v in value.items())
        else:
            items.append((name, value))
    return tuple(items)


@dataclasses.dataclass(frozen=True)
class Config:
    """A resolved, validated configuration (build it with :func:`load_config`).

    Attributes:
      variant: 1 (field string) or 2 (lab rig).
      tree: the fully resolved nested dict, SPEC §4 layout, every key of the
        variant present (plus ``variant``; no ``preset``). Floats are Python
        floats, ints Python ints. Do not mutate it: use :meth:`replace`.
      source: the TOML path it came from, or None. Not part of equality: a
        config and its ``to_toml`` round trip compare equal.
    """

    variant: int
    tree: dict
    source: Optional[Path] = dataclasses.field(default=None, compare=False)
    # The unresolved layers, so that replace() re-resolves as if the overrides had
    # been on the command line (derived defaults such as window_start_s follow).
    _file: Optional[dict] = dataclasses.field(default=None, compare=False, repr=False)
    _overrides: tuple = dataclasses.field(default=(), compare=False, repr=False)

    def __hash__(self):
        return hash((self.variant, _flat_items(self.tree)))

    # ---- access
    def get(self, key: str):
        """The value of ``section.key`` (or ``variant``)."""
        if key == "variant":
            return self.variant
        section, _, name = key.partition(".")
        try:
            return self.tree[section][name]
        except (KeyError, TypeError):
            hit = _suggest(key, self.variant)
            hint = f"; did you mean {hit}?" if hit else ""
            raise KeyError(f"{key!r} is not a key of this variant-{self.variant} config{hint}") from None

    @property
    def duration_s(self) -> float:
        """Simulated time [s]."""
        return self.tree["numerics"]["duration_s"]

    @property
    def dt_s(self) -> float:
        """Euler step [s]."""
        return self.tree["numerics"]["dt_s"]

    @property
    def window_start_s(self) -> float:
        """Start of the analysis window [s]."""
        return self.tree["analysis"]["window_start_s"]

    @property
    def tool(self) -> Optional[str]:
        """``rig.tool`` (variant 2), None for variant 1."""
        return self.tree["rig"]["tool"] if self.variant == 2 else None

    @property
    def params(self) -> Params:
        """The physical parameters (FieldStringParams or LabRigParams of Python floats, SI)."""
        cls = params_class(self.variant)
        return cls(**{name: float(self.get(key)) for name, key in _PARAM_KEYS[self.variant].items()})

    @property
    def settings(self) -> Settings:
        """The static simulation settings (a ``jit`` static argument)."""
        num = self.tree["numerics"]
        dt = num["dt_s"]
        return Settings(
            variant=self.variant,
            blades=self.tree["bit"]["blades"],
            rigid_coupling=self.variant == 2 and self.tool == "none",
            depth_of_cut=self.tree["contact"]["depth_of_cut"],
            dt_s=dt,
            n_steps=round(num["duration_s"] / dt),
            history_cells=num["history_cells"],
            save_every=num["save_every"],
            window_start_step=round(self.window_start_s / dt),
            start=num["start"],
            method=num["method"],
        )

    def param_key(self, name: str) -> str:
        """The config key ``section.key`` of params field ``name`` in this variant."""
        return param_key(name, self.variant)

    # ---- derived configs
    def replace(self, overrides) -> "Config":
        """A new Config with ``overrides`` (``{"section.key": value}`` or ``--set`` strings) applied.

        Re-validates everything; refusals raise ConfigError. Defaults that are
        derived (``analysis.window_start_s``, the tool constants) follow the new
        values unless they were given explicitly.
        """
        file_tree = self._file if self._file is not None else _nest_dotted(self.tree)
        new = []
        for key, value, text in parse_overrides(overrides):
            if text.startswith("override "):
                text = f"replace({key})"
            new.append((key, value, text))
        return _resolve(file_tree, self._overrides + tuple(new), self.source)

    def with_params(self, params) -> "Config":
        """Write a params NamedTuple (or a ``{field: value}`` dict) back into the config.

        Values may be floats, numpy or JAX scalars. In variant 2, if the tool
        constants differ from the Table 5.2 values of ``rig.tool``, the tool
        becomes "custom" (as fitted constants are), so the result stays valid.
        """
        if isinstance(params, tuple) and hasattr(params, "_fields"):
            expected = params_class(self.variant)
            if type(params) is not expected:
                raise TypeError(f"with_params on a variant-{self.variant} config needs "
                                f"{expected.__name__}, got {type(params).__name__}")
            items = dict(zip(params._fields, params, strict=True))
        elif isinstance(params, Mapping):
            items = dict(params)
        else:
            raise TypeError(f"with_params needs a params NamedTuple or a dict, got {type(params).__name__}")
        overrides = {self.param_key(name): float(_unwrap(value)) for name, value in items.items()}
        if self.variant == 2:
            tool = overrides.get("rig.tool", self.tool)
            if tool in _presets.TOOL_CONSTANTS:
                table = _presets.TOOL_CONSTANTS[tool]
                given = [overrides.get(k, self.get(k)) for k in _TOOL_KEYS]
                if not all(math.isclose(g, t, rel_tol=1e-9) for g, t in zip(given, table, strict=True)):
                    overrides["rig.tool"] = "custom"
                    for k, g in zip(_TOOL_KEYS, given, strict=True):
                        overrides[k] = g
        return self.replace(overrides)

    # ---- output
    def to_toml(self) -> str:
        """A complete TOML config: ``variant``, every key explicit, no ``preset``.

        ``load_config`` reads it back to an equal Config. A tool whose constants
        differ from Table 5.2 is written as "custom" (they cannot, once validated,
        but a hand-built Config might).
        """
        tree = {sec: dict(vals) for sec, vals in self.tree.items() if isinstance(vals, Mapping)}
        if self.variant == 2:
            rig = tree["rig"]
            table = _presets.TOOL_CONSTANTS.get(rig["tool"])
            if table is not None and (rig["tool_stiffness_n_m"], rig["tool_damping_ns_m"]) != table:
                rig["tool"] = "custom"
        lines = [
            f"# drilljax configuration, variant {self.variant} "
            f"({'field string' if self.variant == 1 else 'lab rig'}); every key explicit, SI units",
            f"variant = {self.variant}",
        ]
        for section in _sections_of(self.variant):
            lines.append("")
            lines.append(f"[{section}]")
            for spec in schema_for(self.variant):
                if spec.section == section:
                    value = tree[section][spec.key]
                    unit = "" if spec.unit == "-" else f"  # {spec.unit}"
                    lines.append(f"{spec.key} = {_toml_value(value)}{unit}")
        return "\n".join(lines) + "\n"

    def explicit_keys(self) -> tuple:
        """The ``section.key`` names the file or the overrides set (no ``variant``/``preset``)."""
        file_tree = self._file if self._file is not None else _nest_dotted(self.tree)
        keys = [f"{sec}.{k}" for sec, vals in file_tree.items() if sec in SECTIONS and isinstance(vals, Mapping)
                for k in vals]
        keys += [k for k, _, _ in self._overrides if k not in TOP_LEVEL_KEYS]
        return tuple(dict.fromkeys(keys))

    @property
    def preset(self) -> Optional[str]:
        """The preset the config names (file or override), or None (the variant's default base)."""
        file_tree = self._file if self._file is not None else {}
        name = file_tree.get("preset")
        for key, value, _ in self._overrides:
            if key == "preset":
                name = value
        return name

    def inheritance_note(self) -> Optional[str]:
        """One line naming the preset the keys the config did not set come from (None if it set all)."""
        n_keys = len([s for s in schema_for(self.variant) if s.section])
        n_set = len(self.explicit_keys())
        if n_set >= n_keys:
            return None
        where = f" from {self.source.name}" if self.source is not None else ""
        base = self.preset or _presets.DEFAULT_PRESET[self.variant]
        implicit = "" if self.preset else (f" (variant {self.variant}'s default base: name another with "
                                           f"preset = \"...\")")
        return (f"config: {n_set} of {n_keys} keys set{where}; the other {n_keys - n_set} come from the "
                f"preset {base!r}{implicit}")

    def to_user_toml(self, comments=()) -> str:
        """A TOML config of ``variant``, ``preset`` and only the keys that were set.

        What the file or the overrides (``replace``, ``with_params``: a fit's values)
        gave, nothing else: derived keys (``analysis.window_start_s``, a tool's Table 5.2
        constants) stay derived when the result is loaded and changed. ``comments``:
        lines written at the top (without ``#``). ``load_config`` reads it back to an
        equal Config.
        """
        explicit = set(self.explicit_keys())
        lines = [f"# {c}" for c in comments]
        lines.append(f"variant = {self.variant}")
        if self.preset is not None:
            lines.append(f"preset = {_toml_value(self.preset)}")
        for section in _sections_of(self.variant):
            specs = [spec for spec in schema_for(self.variant) if spec.section == section
                     and f"{section}.{spec.key}" in explicit]
            if not specs:
                continue
            lines.append("")
            lines.append(f"[{section}]")
            for spec in specs:
                unit = "" if spec.unit == "-" else f"  # {spec.unit}"
                lines.append(f"{spec.key} = {_toml_value(self.tree[section][spec.key])}{unit}")
        return "\n".join(lines) + "\n"

    def write_toml(self, path) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically (temporary file, then rename), readable as ``open()``
        would leave it (not the temporary file's private 0600)."""
        return write_text(path, self.to_toml())


# --------------------------------------------------------------------------- reference docs

def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def config_reference_markdown() -> str:
    """The configuration reference (Markdown), generated from :data:`SCHEMA` and the presets."""
    out = [
        "# drilljax configuration reference",
        "",
        "Generated by `drilljax.config.config_reference_markdown()` from the schema in "
        "`drilljax/config.py`; do not edit by hand.",
        "",
        "A configuration is a TOML file (SPEC §4). SI units everywhere, except the field units "
        "named in a key's suffix (`bhp_psi`, `flow_gpm`). Every command takes one; "
        "`--set section.key=value` overrides a key on the command line.",
        "",
        "## Example",
        "",
        "```toml",
        "variant = 2",
        'preset = "lab-double-strong"   # optional; every key below overrides it',
        "",
        "[operation]",
        "applied_weight_n = 2200.0",
        "",
        "[rig]",
        'tool = "custom"                # own constants; rigid/single-strong/double-strong use Table 5.2',
        "tool_stiffness_n_m = 4.0e5",
        "tool_damping_ns_m = 2500.0",
        "",
        "[numerics]",
        "duration_s = 2.0",
        "```",
        "",
        "`drilljax simulate run.toml --set numerics.start=rest --set operation.omega_rad_s=20`",
        "",
        "## Resolution order",
        "",
        "1. The base: the named `preset`, or else the variant's default preset "
        f"(variant 1: `{_presets.DEFAULT_PRESET[1]}`, variant 2: `{_presets.DEFAULT_PRESET[2]}`).",
        "2. The file's keys.",
        "3. Overrides (`--set`, or `Config.replace`), in order; `variant` and `preset` may be "
        "overridden too.",
        "",
        "`variant` may be omitted when a `preset` is named (it comes from the preset); if both "
        "are given they must agree. `--set` values are parsed as TOML values and fall back to a "
        "bare string, so `numerics.start=rest` and `numerics.start=\"rest\"` are the same; an "
        "integer is accepted where a float is expected (a float with a fractional part is not "
        "accepted where an integer is).",
        "",
        "Defaults below are those of the variant's default preset; a named preset changes them "
        "(see [Presets](#presets)). \"—\": the key does not apply to that variant, and giving it "
        "is refused.",
        "",
    ]
    top = [s for s in SCHEMA if not s.section]
    out += ["## Top level", "",
            "| Key | Type | Default (v1) | Default (v2) | Allowed | Description |",
            "|---|---|---|---|---|---|"]
    for s in top:
        allowed = ("`" + "`, `".join(s.choices) + "`") if s.key == "preset" else s.range_text
        out.append(f"| `{s.key}` | {s.type} | {s.default_text(1)} | {s.default_text(2)} | "
                   f"{_md_escape(allowed)} | {_md_escape(s.description)} |")
    out.append("")
    for section in SECTIONS:
        specs = [s for s in SCHEMA if s.section == section]
        variants = sorted({v for s in specs for v in s.variants})
        scope = "both variants" if variants == [1, 2] else f"variant {variants[0]} only"
        out += [f"## [{section}] ({scope})", "",
                "| Key | Type | Unit | Default (v1) | Default (v2) | Allowed | Variants | Description |",
                "|---|---|---|---|---|---|---|---|"]
        for s in specs:
            out.append(
                f"| `{s.key}` | {s.type} | {s.unit} | {_md_escape(s.default_text(1))} | "
                f"{_md_escape(s.default_text(2))} | {_md_escape(s.range_text)} | "
                f"{', '.join(map(str, s.variants))} | {_md_escape(s.description)} |")
        out.append("")

    out += [
        "## Rules",
        "",
        "- **Tool (variant 2).** `rig.tool` = `rigid`, `single-strong` or `double-strong` sets "
        "`rig.tool_stiffness_n_m` and `rig.tool_damping_ns_m` from Table 5.2:",
        "",
        "  | tool | tool_stiffness_n_m [N/m] | tool_damping_ns_m [N s/m] |",
        "  |---|---|---|",
    ]
    for tool, (k, r) in _presets.TOOL_CONSTANTS.items():
        out.append(f"  | `{tool}` | {_fmt(k)} | {_fmt(r)} |")
    out += [
        "",
        "  Giving either constant explicitly (file or `--set`) with one of these tools is refused "
        "unless it equals the table value: use `tool = \"custom\"` to give your own constants. "
        "`custom` needs both constants, from the file, `--set`, or a *named* preset (the implicit "
        "default preset's constants do not count). `none` means the top and bottom masses move "
        "as one (no tool spring or damper, Table 5.6; `Settings.rigid_coupling = True`); the "
        "constants are then kept but unused. `Config.with_params` switches the tool to `custom` "
        "when fitted constants differ from the table, and `to_toml` writes `custom` likewise.",
        "- **History cells.** The angular history needs at most one cell crossing per step: "
        "refused when `1.5 * operation.omega_rad_s * numerics.dt_s > 2*pi / (bit.blades * "
        "numerics.history_cells)`; the factor 1.5 is headroom for the bit's peak speed during "
        "slip. The message gives the largest `history_cells` and `dt_s` that would be accepted.",
        "- **Duration.** `numerics.duration_s >= numerics.dt_s * numerics.save_every` (at least one "
        "saved sample). The simulator runs `round(duration_s / dt_s)` steps.",
        "- **Analysis window.** `analysis.window_start_s` defaults to `numerics.duration_s / 2` "
        "(and follows it when the duration is overridden); if given it must lie in "
        "`[0, duration_s)`.",
        "- **Applied weight (variant 2).** `operation.applied_weight_n` is W_top + W_bot and must be "
        ">= `rig.weight_bottom_n`.",
        "- **Drop tests (variant 2).** A drop falls under the rig's own weights, never under the "
        "drilling load: W_top = `rig.weight_top_n` (Table 5.1's 362.47 N; a drop manifest's "
        "`weight_n` column replaces it per drop) and W_bot = `rig.weight_bottom_n`. "
        "`operation.applied_weight_n` plays no part in a drop (SPEC §5).",
        f"- **dtype.** `numerics.dtype = \"float32\"` is refused: {FLOAT32_REASON}.",
        "- **method.** `\"imex-euler\"` (the lab presets' default) takes the bit-rock forces "
        "linearly implicitly and the rig's springs and masses explicitly; `\"euler\"` (the field "
        "presets' default) is the thesis's explicit Euler. `\"imex-switch\"` is imex-euler with the "
        "wearflat friction's velocity switch S(V) solved at the step's end by a bracketed Newton "
        "iteration: it removes imex-euler's integration-induced chaos where V passes through zero, "
        "at 2.0-2.6x the cost of an Euler step (imex-euler: 1.5x). See docs/integration.md.",
        "- **Refusals.** Unknown sections and keys (with the closest valid key suggested), keys "
        "of the other variant (e.g. `operation.wob_n` in a variant-2 config), wrong types (a "
        "boolean is not a number; a quoted number is a string), non-finite numbers, out-of-range "
        "values, unknown presets and invalid TOML are refused before anything is computed, with "
        "the file, the full key and the allowed range or choices named.",
        "",
        "## Presets",
        "",
        "| Preset | Variant | omega_rad_s | wob_n / applied_weight_n | tool | duration_s | Source |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, tree in _presets.PRESETS.items():
        op = tree["operation"]
        weight = op.get("wob_n", op.get("applied_weight_n"))
        tool = tree.get("rig", {}).get("tool", "—")
        src = {"table4.1": "Table 4.1", "table4.2": "Table 4.2", "lab": "Tables 5.1, 5.2"}[
            name.split("-")[0]]
        out.append(f"| `{name}` | {tree['variant']} | {_fmt(op['omega_rad_s'])} | {_fmt(weight)} | "
                   f"{tool} | {_fmt(tree['numerics']['duration_s'])} | {src} |")
    out += ["", "The Table 4.1/4.2 presets store the total wearflat length l = n * l_n "
            "(6 * 0.005 m and 6 * 0.002 m); the lab presets use l = 0.00488 m (SPEC §3).", ""]
    return "\n".join(out)
