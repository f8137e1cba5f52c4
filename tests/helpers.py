"""Helpers shared by the tests (a plain module: ``conftest`` is not importable by name
once the notebooks' configuration is collected too)."""

from drilljax.config import load_config


def preset_config(name, **overrides):
    """A validated Config from a preset with overrides (numerics__dt_s -> numerics.dt_s)."""
    return load_config({"preset": name}, overrides={k.replace("__", "."): v for k, v in overrides.items()})
