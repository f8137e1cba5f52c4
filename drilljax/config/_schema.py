"""The configuration schema of SPEC §4: one table, :data:`SCHEMA`, and its lookups.

Every key is one :class:`KeySpec`: its section, type, unit, allowed range or
choices, the variants it applies to and a one-line description. Validation,
error messages, the TOML writer and the Markdown reference are all generated
from it. The lookups: the keys of a variant (:func:`schema_for`), one key
(:func:`key_spec`), the config key of a params field (:func:`param_key`) and
the closest valid key to a misspelt one (``_suggest``).

:class:`ConfigError` lives here, below every other module of the package, so
that each can raise it.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Optional

from drilljax import _presets
from drilljax._parameters import FieldStringParams, LabRigParams
from drilljax.config._format import _fmt, _toml_value


class ConfigError(ValueError):
    """A configuration was refused (bad TOML, unknown key, wrong type, out of range...)."""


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
    _k("bit", "radius_m", "float", "m", _BOTH, "bit radius a", lo=1e-3, hi=1.0,
       range_note="(a radius below 1 mm or over 1 m is a unit error)"),
    _k("bit", "blades", "int", "-", _BOTH, "number of blades n", lo=1, hi=64),
    _k("bit", "wearflat_length_m", "float", "m", _BOTH,
       "total wearflat length l = n * l_n (all blades together)", lo=0.0, lo_open=True, hi=1.0),
    # [rock]
    _k("rock", "epsilon_pa", "float", "Pa", _BOTH, "intrinsic specific energy epsilon", lo=1e5,
       range_note="(below 0.1 MPa no rock: a unit error, MPa for Pa?)"),
    _k("rock", "zeta", "float", "-", _BOTH, "cutting-force orientation zeta", lo=1e-3,
       range_note="(Table 5.1's is 0.8; below 0.001 the cutting force has no vertical part)"),
    _k("rock", "sigma_pa", "float", "Pa", _BOTH, "wearflat contact stress sigma", **_NONNEG),
    _k("rock", "gamma_mu", "float", "-", _BOTH,
       "friction product gamma*mu (gamma and mu never appear apart)", **_NONNEG),
    # [operation]
    _k("operation", "omega_rad_s", "float", "rad/s", _BOTH, "imposed rotary speed Omega_o", lo=1e-2,
       range_note="(below 0.01 rad/s a turn takes over ten minutes: a unit error)"),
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
    _k("contact", "c2", "float", "-", _BOTH, "offset of the contact switch S(x)", lo=-1000.0, hi=1000.0,
       range_note="(the switch's centre -c2/c1 lies within 1000 of its widths 1/|c1| of zero)"),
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
       "integrator: 'imex-switch' (bit-rock forces linearly implicit, the wearflat switch S(V) solved "
       "at the step's end), 'imex-euler' (the same, S(V) linearised) or 'euler' (explicit, the thesis's)",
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
