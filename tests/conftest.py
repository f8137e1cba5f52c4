"""Shared fixtures. Every test runs in float64 (drilljax enables x64 on import)."""

import jax
import pytest
from helpers import preset_config

import drilljax  # noqa: F401

assert jax.config.jax_enable_x64


@pytest.fixture
def sim2():
    return preset_config("table4.1-sim2")


@pytest.fixture
def lab():
    return preset_config("lab-single-strong")
