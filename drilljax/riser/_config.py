"""Riser configuration (SPEC §8): ``kind = "riser"``, a preset, [riser], [numerics], [analysis].

Every key is checked before any compute: unknown sections and keys are refused with the
closest known one suggested, wrong types and values out of range with the key, its origin
(file or ``--set``) and the allowed range. Errors are ``drilljax.config.ConfigError``.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
from collections.abc import Mapping
from pathlib import Path

from drilljax.config import ConfigError, parse_overrides, read_toml
from drilljax.riser._model import RiserParams, derive
from drilljax.riser._solve import SOLVERS, SolverSettings

_INF = math.inf


@dataclasses.dataclass(frozen=True)
class Key:
    section: str
    key: str
    kind: type            # float, int, str or bool
    low: float = -_INF
    high: float = _INF
    low_open: bool = False  # (low, ...] rather than [low, ...]
    choices: tuple = ()
    doc: str = ""

    @property
    def full(self) -> str:
        return f"{self.section}.{self.key}" if self.section else self.key

    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is bool:
            return "true or false"
        left = "(" if self.low_open else "["
        return f"{left}{self.low:g}, {self.high:g}]"


KEYS = (
    Key("riser", "water_depth_m", float, 0, 1e4, True, doc="d: still water depth, the riser's length"),
    Key("riser", "wave_height_m", float, 0, 50, doc="H"),
    Key("riser", "wave_period_s", float, 0, 100, True, doc="T"),
    Key("riser", "wave_length_m", float, 0, 5000, True, doc="L"),
    Key("riser", "water_density_kg_m3", float, 0, 5000, True, doc="ρ_w"),
    Key("riser", "drag_coefficient", float, 0, 5, doc="C_D (0: no drag)"),
    Key("riser", "inertia_coefficient", float, 0, 5, doc="C_m of the added mass (Table 1 omits it; 1.0)"),
    Key("riser", "current_slope_1_s", float, 0, 0.1, doc="s of the current u_c(x) = s (d - x)"),
    Key("riser", "outer_diameter_m", float, 0, 5, True, doc="D_o"),
    Key("riser", "inner_diameter_m", float, 0, 5, doc="D_i (< D_o)"),
    Key("riser", "pipe_density_kg_m3", float, 0, 30000, True, doc="ρ_p"),
    Key("riser", "mud_density_kg_m3", float, 0, 5000, doc="ρ_m"),
    Key("riser", "youngs_modulus_pa", float, 0, 1e13, True, doc="E"),
    Key("riser", "shear_modulus_pa", float, 0, 1e13, True, doc="G"),
    Key("riser", "shear_coefficient", float, 0, 1, True, doc="κ (Table 1 omits it; Cowper's thin tube: 0.53)"),
    Key("riser", "segments", int, 2, 200, doc="n rigid segments"),
    Key("riser", "top_tension_factor", float, 0, 10, True, doc="k_tension of eq. 10"),
    Key("riser", "joint_stiffness_nm_rad", float, 0, 1e12, doc="rotary joints at the seabed and the top"),
    Key("riser", "damping_ratio", float, 0, 0.5, doc="Rayleigh damping ratio at ω_n1 and the first axial mode"),
    Key("numerics", "duration_s", float, 0, 1e5, True, doc="simulated time"),
    Key("numerics", "save_dt_s", float, 0, 100, True, doc="output sample interval"),
    Key("numerics", "solver", str, choices=SOLVERS, doc="kvaerno5 (diffrax, adaptive) or sdirk3 (fixed step)"),
    Key("numerics", "rtol", float, 0, 1e-2, True, doc="relative tolerance"),
    Key("numerics", "atol", float, 0, 1, True, doc="absolute tolerance [m, m/s, rad]"),
    Key("numerics", "max_steps", int, 10, 1e8, doc="adaptive solvers: step budget"),
    Key("numerics", "step_s", float, 0, 10, True, doc="sdirk3: fixed step (save_dt_s is a multiple of it)"),
    Key("numerics", "newton_iterations", int, 1, 50, doc="sdirk3: Newton iterations per stage"),
    Key("analysis", "depth_m", float, 0, 1e4, doc="depth of the stress and displacement outputs (Table 2: 414)"),
    Key("analysis", "free_response", bool, doc="also run a free response and take ω_n1 from its FFT"),
)
BY_FULL = {k.full: k for k in KEYS}
SECTIONS = ("riser", "numerics", "analysis")
TOP_LEVEL = ("kind", "preset")

PRESETS = {
    "appendix-c-table1": {
        "riser": {
            "water_depth_m": 920.5, "wave_height_m": 10.0, "wave_period_s": 8.0, "wave_length_m": 100.0,
            "water_density_kg_m3": 1025.0, "drag_coefficient": 0.7, "inertia_coefficient": 1.0,
            "current_slope_1_s": 0.0005, "outer_diameter_m": 0.406, "inner_diameter_m": 0.374,
            "pipe_density_kg_m3": 8200.0, "mud_density_kg_m3": 2214.0, "youngs_modulus_pa": 207e9,
            "shear_modulus_pa": 81.5e9, "shear_coefficient": 0.53, "segments": 10, "top_tension_factor": 1.1,
            "joint_stiffness_nm_rad": 50_000.0, "damping_ratio": 0.02,
        },
        "numerics": {"duration_s": 200.0, "save_dt_s": 0.1, "solver": "kvaerno5", "rtol": 1e-6, "atol": 1e-8,
                     "max_steps": 200_000, "step_s": 0.02, "newton_iterations": 4},
        "analysis": {"depth_m": 414.0, "free_response": True},
    },
}
DEFAULT_PRESET = "appendix-c-table1"
# What an empty riser config file is asked for (drilljax.config.read_toml refuses one).
_EMPTY_HINT = (f'give kind = "riser" and preset = "{DEFAULT_PRESET}" for the Table 1 case, with the [riser], '
               "[numerics] or [analysis] keys to change")


@dataclasses.dataclass(frozen=True)
class RiserConfig:
    """A validated riser configuration."""

    tree: dict
    source: Path | None = None

    @property
    def params(self) -> RiserParams:
        r = self.tree["riser"]
        return RiserParams(**{f: float(r[f]) for f in RiserParams._fields})

    @property
    def segments(self) -> int:
        return int(self.tree["riser"]["segments"])

    @property
    def settings(self) -> SolverSettings:
        nm = self.tree["numerics"]
        return SolverSettings(duration_s=float(nm["duration_s"]), save_dt_s=float(nm["save_dt_s"]),
                              rtol=float(nm["rtol"]), atol=float(nm["atol"]), max_steps=int(nm["max_steps"]),
                              solver=str(nm["solver"]), step_s=float(nm["step_s"]),
                              newton_iterations=int(nm["newton_iterations"]))

    @property
    def depth_m(self) -> float:
        return float(self.tree["analysis"]["depth_m"])

    @property
    def free_response(self) -> bool:
        return bool(self.tree["analysis"]["free_response"])

    def flat(self) -> dict:
        return {f"{s}.{k}": v for s in SECTIONS for k, v in self.tree[s].items()}


def _where(origin: str) -> str:
    return f" ({origin})" if origin else ""


def _check(spec: Key, value, origin: str):
    at = _where(origin)
    if spec.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{spec.full}{at}: expected true or false, got {value!r}")
        return value
    if spec.kind is str:
        if not isinstance(value, str) or value not in spec.choices:
            raise ConfigError(f"{spec.full}{at}: expected {spec.range_text()}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{spec.full}{at}: expected a number in {spec.range_text()}, got {value!r}")
    if spec.kind is int:
        if isinstance(value, float) and not value.is_integer():
            raise ConfigError(f"{spec.full}{at}: expected an integer in {spec.range_text()}, got {value!r}")
        value = int(value)
    if not math.isfinite(value):
        raise ConfigError(f"{spec.full}{at}: must be finite, got {value!r}")
    below = value <= spec.low if spec.low_open else value < spec.low
    if below or value > spec.high:
        raise ConfigError(f"{spec.full}{at} = {value!r} is out of range: allowed {spec.range_text()}")
    return float(value) if spec.kind is float else value


def _suggest(name: str) -> str:
    close = difflib.get_close_matches(name, list(BY_FULL) + [k.key for k in KEYS], n=1, cutoff=0.6)
    if not close:
        return ""
    hit = close[0] if "." in close[0] else next(k.full for k in KEYS if k.key == close[0])
    return f"; did you mean {hit}?"


def load_riser_config(source, overrides=None) -> RiserConfig:
    """Load and validate a riser config from a TOML path or a dict; ``overrides`` as for ``--set``."""
    path = None
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        tree = read_toml(path, _EMPTY_HINT)
    elif isinstance(source, Mapping):
        tree = dict(source)
    else:
        raise TypeError(f"source must be a path or a dict, got {type(source).__name__}")
    origin = str(path) if path else ""

    entries: dict = {}  # full key -> (value, origin)
    top: dict = {}
    for name, value in tree.items():
        if name in TOP_LEVEL:
            top[name] = value
        elif name in SECTIONS:
            if not isinstance(value, Mapping):
                raise ConfigError(f"[{name}]{_where(origin)} must be a table of keys, got {value!r}")
            for key, item in value.items():
                entries[f"{name}.{key}"] = (item, origin)
        elif "." in name:
            entries[name] = (value, origin)
        else:
            close = difflib.get_close_matches(name, SECTIONS, n=1, cutoff=0.6)
            hint = f"; did you mean [{close[0]}]?" if close else _suggest(name)
            raise ConfigError(f"unknown section or top-level key {name!r}{_where(origin)}{hint} Sections: "
                              f"{', '.join(SECTIONS)}; top-level keys: {', '.join(TOP_LEVEL)}")
    for key, value, text in parse_overrides(overrides):
        if key in TOP_LEVEL:
            top[key] = value
        else:
            entries[key] = (value, text)

    kind = top.get("kind", "riser")
    if kind != "riser":
        raise ConfigError(f"kind{_where(origin)}: a riser config has kind = \"riser\", got {kind!r}")
    preset = top.get("preset", DEFAULT_PRESET)
    if not isinstance(preset, str):  # before the lookup: a list is not hashable
        raise ConfigError(f"preset{_where(origin)}: expected the name of a riser preset (a string), got "
                          f"{preset!r}; presets: " + ", ".join(PRESETS))
    if preset not in PRESETS:
        raise ConfigError(f"preset{_where(origin)}: unknown riser preset {preset!r}; presets: "
                          + ", ".join(PRESETS))
    for full, (_, where) in entries.items():
        if full not in BY_FULL:
            section = full.partition(".")[0]
            keys = ", ".join(k.key for k in KEYS if k.section == section)
            listing = f" Keys of [{section}]: {keys}" if keys else f" Sections: {', '.join(SECTIONS)}"
            raise ConfigError(f"unknown key {full}{_where(where)}{_suggest(full)}{listing}")

    out = {s: {} for s in SECTIONS}
    for spec in KEYS:
        if spec.full in entries:
            value, where = entries[spec.full]
        else:
            value, where = PRESETS[preset][spec.section][spec.key], f"preset {preset}"
        out[spec.section][spec.key] = _check(spec, value, where)

    def origin_of(full):
        return entries[full][1] if full in entries else f"preset {preset}"

    r, nm, an = out["riser"], out["numerics"], out["analysis"]
    if r["inner_diameter_m"] >= r["outer_diameter_m"]:
        raise ConfigError(f"riser.inner_diameter_m{_where(origin_of('riser.inner_diameter_m'))} = "
                          f"{r['inner_diameter_m']:g} must be below riser.outer_diameter_m = {r['outer_diameter_m']:g}")
    if an["depth_m"] > r["water_depth_m"]:
        raise ConfigError(f"analysis.depth_m{_where(origin_of('analysis.depth_m'))} = {an['depth_m']:g} is out of "
                          f"range: allowed [0, riser.water_depth_m = {r['water_depth_m']:g}]")
    if nm["save_dt_s"] > nm["duration_s"]:
        raise ConfigError(f"numerics.save_dt_s{_where(origin_of('numerics.save_dt_s'))} = {nm['save_dt_s']:g} is "
                          f"out of range: allowed (0, numerics.duration_s = {nm['duration_s']:g}]")
    samples = nm["duration_s"] / nm["save_dt_s"]
    if samples > 2_000_000:
        raise ConfigError(f"numerics.save_dt_s{_where(origin_of('numerics.save_dt_s'))}: {samples:.3g} samples; "
                          "allowed at most 2e6 (raise save_dt_s or shorten duration_s)")
    if nm["solver"] == "sdirk3":
        # The fixed-step solver's budget is the adaptive one's: the most numerics.max_steps allows. Checked
        # first: a step of 5e-324 s made the multiple check below overflow (save_dt_s / step_s = inf).
        budget = BY_FULL["numerics.max_steps"].high
        if not nm["duration_s"] / nm["step_s"] <= budget:
            raise ConfigError(f"numerics.step_s{_where(origin_of('numerics.step_s'))} = {nm['step_s']:g} s is "
                              f"{nm['duration_s'] / nm['step_s']:.3g} steps over numerics.duration_s = "
                              f"{nm['duration_s']:g} s, more than {budget:.0e}: raise step_s to at least "
                              f"{nm['duration_s'] / budget:.3g} s or shorten duration_s")
        ratio = nm["save_dt_s"] / nm["step_s"]
        if nm["step_s"] > nm["save_dt_s"] or not math.isfinite(ratio) or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ConfigError(f"numerics.step_s{_where(origin_of('numerics.step_s'))} = {nm['step_s']:g}: "
                              f"numerics.save_dt_s = {nm['save_dt_s']:g} must be a whole multiple of it")
    config = RiserConfig(tree=out, source=path)
    _check_tension(config, origin_of("riser.top_tension_factor"))
    return config


def _check_tension(config: RiserConfig, origin: str) -> None:
    """The tension T(x) = T_top - (W_f - W_b)_total x/d must stay >= 0 along the riser (eq. 10).

    It is linear in x, so its two ends decide: T_top = k n (W_f - W_b) > 0 and the bottom's
    (k - 1) n (W_f - W_b) >= 0. A compressed riser still integrates (it buckles) and gives
    numbers, so it is refused here rather than reported. k = 1, Table 2's first column,
    leaves the bottom just tension-free and is accepted.
    """
    k = config.params.top_tension_factor
    c = derive(config.params, config.segments)
    net = config.segments * (float(c.weight_n) - float(c.buoyancy_n))  # the riser's weight in water [N]
    top = float(c.top_tension_n)
    bottom = top - net
    at = _where(origin)
    if not net > 0:
        raise ConfigError(
            f"riser.top_tension_factor{at} = {k:g}: the riser floats: its weight in water n (W_f - W_b) = {net:.4g} N "
            f"is not positive (riser.pipe_density_kg_m3 and riser.mud_density_kg_m3 against "
            f"riser.water_density_kg_m3), so T_top = k n (W_f - W_b) is no tension for any k; make the riser "
            f"heavier than the water it displaces")
    if bottom < -1e-12 * net:  # round-off at k = 1
        raise ConfigError(
            f"riser.top_tension_factor{at} = {k:g} is out of range: T_top = k n (W_f - W_b) = {top:.4g} N is less "
            f"than the riser's weight in water, {net:.4g} N, so the bottom tension is {bottom:.4g} N and the riser "
            f"is compressed; the tension must stay >= 0 along the riser: allowed [1, "
            f"{BY_FULL['riser.top_tension_factor'].high:g}] (Table 2: 1.0 to 1.6)")

