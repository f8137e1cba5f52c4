"""Marine riser of thesis Appendix C (SPEC §8): a lumped-segment model in JAX.

    from drilljax.riser import load_riser_config, simulate_riser, solve, linear_modes
    cfg = load_riser_config({"preset": "appendix-c-table1"}, ["riser.top_tension_factor=1.6"])
    result = simulate_riser(cfg)            # arrays and the summary of SPEC §8

``solve(params, n, settings, initial)`` is pure JAX: ``jax.grad`` and ``jax.vmap`` go through
it (see docs/riser.md). The equations and every decision taken where Appendix C is ambiguous
are in ``drilljax.riser._model``'s docstring.
"""

from drilljax.riser._config import PRESETS, RiserConfig, load_riser_config
from drilljax.riser._model import RiserParams, derive, lateral_at, linear_modes, static_state, stresses_at
from drilljax.riser._run import RiserError, riser_modes, run_riser, run_riser_modes, simulate_riser
from drilljax.riser._solve import SolverSettings, solve, solve_in_chunks, total_energy

__all__ = [
    "PRESETS",
    "RiserConfig",
    "RiserError",
    "RiserParams",
    "SolverSettings",
    "derive",
    "lateral_at",
    "linear_modes",
    "load_riser_config",
    "riser_modes",
    "run_riser",
    "run_riser_modes",
    "simulate_riser",
    "solve",
    "solve_in_chunks",
    "static_state",
    "stresses_at",
    "total_energy",
]
