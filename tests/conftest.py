"""Shared fixtures. Every test runs in float64 (drilljax enables x64 on import)."""

import jax
import pytest

import drilljax  # noqa: F401
from drilljax.config import load_config

assert jax.config.jax_enable_x64


def preset_config(name, **overrides):
    """A validated Config from a preset with dotted-key overrides (numerics_dt_s -> numerics.dt_s)."""
    return load_config({"preset": name}, overrides={k.replace("__", "."): v for k, v in overrides.items()})


@pytest.fixture
def sim2():
    return preset_config("table4.1-sim2")


@pytest.fixture
def lab():
    return preset_config("lab-single-strong")
