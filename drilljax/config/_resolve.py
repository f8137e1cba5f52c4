"""Reading, resolving and validating a configuration: :func:`load_config` and :class:`Config`.

A TOML file (or a dict) and the overrides are layered over the base preset,
every key is checked against the schema (type, range, variant), then the
cross-key rules (tool constants, duration, analysis window, history cells,
memory, hydraulics, applied weight). Every refusal is a ``ConfigError`` raised
here, before anything is computed, naming the file, the full key and the
allowed range or choices.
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
from typing import Optional

from drilljax import _presets
from drilljax._parameters import Params, Settings, params_class
from drilljax.config._format import _brief, _ceil_sig, _floor_sig, _fmt, _show, _toml_value
from drilljax.config._numerics import _SPEED_FACTOR, FLOAT32_REASON, MAX_STEPS, history_limits
from drilljax.config._render import full_toml, user_toml
from drilljax.config._schema import (
    _BY_FULL,
    _COUNTERPARTS,
    _PARAM_KEYS,
    _TOOL_KEYS,
    SCHEMA,
    SECTIONS,
    TOP_LEVEL_KEYS,
    ConfigError,
    KeySpec,
    _sections_of,
    _suggest,
    param_key,
    schema_for,
)
from drilljax.inputs import NotRegularFileError, read_regular_file
from drilljax.outputs import write_text

# --------------------------------------------------------------------------- origins and errors

@dataclasses.dataclass(frozen=True)
class _Origin:
    """Where a value came from, for messages."""

    kind: str  # "file", "override", "preset"
    text: str = ""

    def suffix(self) -> str:
        if self.kind == "override":
            text = self.text if len(self.text) <= 120 else f"{self.text[:120]}... ({len(self.text)} characters)"
            return f" (from {text})"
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
        raise ctx.error(f"unknown preset {_brief(value)}{at}; known presets: "
                        + ", ".join(spec.choices))
    if spec.choices is not None and value not in spec.choices:
        raise ctx.error(f"{name} = {_brief(value)}{at} is not allowed: must be {spec.range_text}")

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

def read_toml(path, empty_hint: str) -> dict:
    """The table of the TOML config file ``path``, read as every command reads one.

    Refused with a ``ConfigError`` naming the file: a path that is not a regular file (a
    named pipe would block the read, :mod:`drilljax.inputs`), a byte-order mark, text that
    is not UTF-8 or not TOML, and a file with no keys at all (0 bytes, or only comments),
    which would otherwise run a default case the user never chose; ``empty_hint`` says what
    to give instead ("give variant = 1 or 2, or a preset").
    """
    path = Path(path)
    ctx = _Context(path)
    try:
        raw = read_regular_file(path)
        if raw.startswith(b"\xef\xbb\xbf"):
            # Windows editors save "UTF-8 with BOM"; TOML forbids it, tomllib says only
            # "Invalid statement". Name it rather than guess.
            raise ctx.error("invalid TOML: the file starts with a UTF-8 byte-order mark (BOM), which TOML "
                            "does not allow; save it as plain UTF-8 (\"UTF-8 without BOM\")")
        tree = tomllib.loads(raw.decode("utf-8"))
    except RecursionError:
        raise ctx.error("invalid TOML: arrays or tables nested too deeply to read") from None
    except FileNotFoundError:
        raise ctx.error("config file not found") from None
    except NotRegularFileError as exc:
        raise ctx.error(f"{exc.strerror}: a config is a TOML file") from None
    except OSError as exc:
        raise ctx.error(f"cannot read config file: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ctx.error(f"invalid TOML: the file is not UTF-8 ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ctx.error(f"invalid TOML: {exc}") from None
    if not tree:
        raise ctx.error(f"the config is empty (no keys); {empty_hint}")
    return tree


# What an empty drilljax config is asked for.
_EMPTY_HINT = ('give a preset (e.g. preset = "table4.1-sim2") or variant = 1 (field string) or 2 (lab rig); '
               'presets: ' + ", ".join(_presets.PRESETS))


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
        tree = read_toml(path, _EMPTY_HINT)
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
    steps = duration / dt  # a float: inf for duration_s = 1e308, so it is bounded before round()
    if not steps <= MAX_STEPS:
        raise ctx.error(
            f"numerics.duration_s = {_fmt(duration)} s{origins['numerics.duration_s'].suffix()} at "
            f"numerics.dt_s = {_fmt(dt)} s{origins['numerics.dt_s'].suffix()} is {steps:.3g} steps, more than "
            f"{MAX_STEPS:.0e}: check the units of both (seconds); use numerics.duration_s <= "
            f"{_floor_sig(MAX_STEPS * dt)} s or numerics.dt_s >= {_ceil_sig(duration / MAX_STEPS)} s")
    n_steps = round(steps)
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
        # p_bhp * p_bhp, not p_bhp**2: the float power raises OverflowError for 1e308 psi, a product gives
        # inf, which the check below refuses with the keys named.
        f_bhp = (values["hydraulics.bhp_quadratic_n_per_psi2"] * (p_bhp * p_bhp)
                 + values["hydraulics.bhp_linear_n_per_psi"] * p_bhp + values["hydraulics.bhp_constant_n"])
        limit = 10.0 * max(values["operation.applied_weight_n"], values["rig.weight_top_n"])
        if not abs(f_p + f_bhp) <= limit:
            # Name the keys of the largest term: a coefficient set in [hydraulics] as well as the operation.
            terms = {"F_p": (f_p, ("hydraulics.pump_off_force_n", "hydraulics.pump_off_rate_per_gpm",
                                   "operation.flow_gpm")),
                     "F_bhp's quadratic term": (values["hydraulics.bhp_quadratic_n_per_psi2"] * (p_bhp * p_bhp),
                                                ("hydraulics.bhp_quadratic_n_per_psi2", "operation.bhp_psi")),
                     "F_bhp's linear term": (values["hydraulics.bhp_linear_n_per_psi"] * p_bhp,
                                             ("hydraulics.bhp_linear_n_per_psi", "operation.bhp_psi")),
                     "F_bhp's constant": (values["hydraulics.bhp_constant_n"], ("hydraulics.bhp_constant_n",))}
            name, (term, keys) = max(terms.items(), key=lambda kv: abs(kv[1][0]) if kv[1][0] == kv[1][0] else math.inf)
            raise ctx.error(
                f"the hydraulic force F_p + F_bhp = {f_p + f_bhp:.3g} N is over ten times the applied weight "
                f"({limit / 10:.6g} N); its largest part, {name} = {term:.3g} N, comes from "
                + ", ".join(f"{k} = {_fmt(values[k])}{origins[k].suffix()}" for k in keys)
                + ": the [hydraulics] fits (Fig. 5.10: F_p grows as exp(0.339 Q)) do not hold there; the "
                "thesis's rig runs at 0-30 gpm and 0-150 psi")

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
        return full_toml(self.variant, tree)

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
        return user_toml(self.variant, self.preset, self.tree, self.explicit_keys(), comments)

    def write_toml(self, path) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically (temporary file, then rename), readable as ``open()``
        would leave it (not the temporary file's private 0600)."""
        return write_text(path, self.to_toml())
