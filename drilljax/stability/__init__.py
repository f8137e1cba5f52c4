"""Linear stability of steady drilling (SPEC §9, docs/stability.md).

``linearise(params, settings)`` gives the linear delay equation about exact steady drilling,
``rightmost_root(lin)`` its rightmost characteristic root (growth rate, frequency, mode; batched
with ``jax.vmap`` and differentiable), ``spectral_roots(lin, order)`` every root by spectral
collocation (the reference), and ``stability_grid(config, x, y)`` a grid of rightmost roots over
two keys, as ``drilljax stability`` writes it (``plot_stability`` draws it).
"""

from drilljax.stability._grid import STABILITY_COLUMNS, rightmost_roots, stability_grid
from drilljax.stability._linearise import Linearisation, linearise, state_fields
from drilljax.stability._plot import plot_stability
from drilljax.stability._roots import (
    MODES,
    Root,
    characteristic_function,
    generator_matrix,
    rightmost_root,
    spectral_roots,
)

__all__ = [
    "Linearisation",
    "MODES",
    "Root",
    "STABILITY_COLUMNS",
    "characteristic_function",
    "generator_matrix",
    "linearise",
    "plot_stability",
    "rightmost_root",
    "rightmost_roots",
    "spectral_roots",
    "stability_grid",
    "state_fields",
]
