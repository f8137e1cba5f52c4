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

The modules: ``_schema`` (the key table, its lookups, ``ConfigError``),
``_resolve`` (reading, overrides, validation, :class:`Config`; :func:`read_toml`, the one
reader of config files, which the riser's config uses too), ``_render`` (the
TOML and Markdown writers), ``_numerics`` (the history-cell and float64 rules),
``_format`` (values as TOML and in messages).
"""

from drilljax.config._numerics import FLOAT32_REASON, history_limits
from drilljax.config._render import config_reference_markdown
from drilljax.config._resolve import Config, load_config, parse_overrides, read_toml
from drilljax.config._schema import (
    SCHEMA,
    SECTIONS,
    TOP_LEVEL_KEYS,
    ConfigError,
    KeySpec,
    key_spec,
    param_key,
    schema_for,
)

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
    "read_toml",
    "param_key",
    "schema_for",
    "key_spec",
    "history_limits",
    "config_reference_markdown",
]
