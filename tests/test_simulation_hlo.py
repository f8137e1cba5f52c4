"""The compiled blocks update the history ring in place: no copy of it inside a loop.

A copy of the ring (f64[K]) inside the scan's body costs a K-element memcpy per step or
per sample. It happened at save_every = 2, where a block of a first step and a loop of one
trip put two steps in one loop body (XLA inlines a one-trip loop): two copies per block,
+40 % per step on the lab rig. These tests read the optimised HLO, as
``experiments/bench_simulate.py`` does for the field string's default.
"""

import re

import pytest
from helpers import preset_config

import drilljax._simulation as simulation


def _computations(hlo_text: str) -> dict:
    """{name: body text} of each HLO computation; the entry computation's name starts with ENTRY."""
    out, name, lines = {}, None, []
    for line in hlo_text.splitlines():
        if line and not line.startswith(" ") and line.rstrip().endswith("{"):
            name, lines = line.split("(")[0].strip(), []
        elif line.startswith("}") and name is not None:
            out[name] = "\n".join(lines)
            name = None
        elif name is not None:
            lines.append(line)
    return out


def ring_copies_in_loops(hlo_text: str, cells: int) -> int:
    """Copies of an f64[cells] buffer outside the entry computation (in loop bodies, conds)."""
    pattern = re.compile(rf"=\s*f64\[{cells}\](?:\{{[^}}]*\}})?\s+copy(?:-start)?\(")
    return sum(len(pattern.findall(body)) for name, body in _computations(hlo_text).items()
               if not name.startswith("ENTRY"))


@pytest.mark.parametrize("preset,method", [("lab-single-strong", "imex-switch"), ("lab-single-strong", "euler"),
                                           ("table4.1-sim2", "euler")])
@pytest.mark.parametrize("save_every", [1, 2, 3])
def test_no_copy_of_the_history_ring_inside_the_loops(preset, method, save_every):
    cfg = preset_config(preset, numerics__duration_s=0.01, numerics__save_every=save_every,
                        numerics__method=method)
    cells = cfg.settings.history_cells
    params = simulation._as_arrays(cfg.params)  # as simulate() passes them
    carry, d0 = simulation._init_jit(params, cfg.settings)
    text = simulation._blocks_jit.lower(params, carry, d0, cfg.settings, 7).compile().as_text()
    assert f"f64[{cells}]" in text  # the pattern names the ring's shape as the HLO spells it
    assert ring_copies_in_loops(text, cells) == 0


def test_the_copy_counter_sees_a_copy_in_a_loop_body():
    text = ("%body (p: f64[8]) -> f64[8] {\n  %c = f64[8]{0} copy(%p)\n}\n"
            "ENTRY %main (a: f64[8]) -> f64[8] {\n  %d = f64[8]{0} copy(%a)\n}\n")
    assert ring_copies_in_loops(text, 8) == 1
