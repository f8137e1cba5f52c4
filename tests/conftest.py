"""Shared fixtures. Every test runs in float64 (drilljax enables x64 on import)."""

import jax
import pytest
from helpers import preset_config
from hypothesis import settings

import drilljax  # noqa: F401

assert jax.config.jax_enable_x64

# No per-example deadline: the first example of a JAX property test includes its compile
# (0.35 s for the contact sigmoid on a busy 2-core machine), which made the suite flaky.
settings.register_profile("drilljax", deadline=None)
settings.load_profile("drilljax")


@pytest.fixture
def sim2():
    return preset_config("table4.1-sim2")


@pytest.fixture
def lab():
    return preset_config("lab-single-strong")
