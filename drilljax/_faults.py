"""The fault table: the faults a run records, their names, and the one text that tells them.

A run records its first fault in the scan (``Fault``): the step, the code and
the state that step left. Code 1: the state went non-finite (NaN or inf; the
step is unstable there). Code 2: a step crossed more than one cell of
the angular history, which the history's layout cannot represent
(``drilljax._history``). ``FAULTS`` names each code as map.csv's ``fault``
column writes it; ``describe_fault`` is the message of every ``SimulationError``
a fault raises (an eager ``simulate``, ``simulate(throw=True)`` under ``jit``,
``simulate_batch``), and so what the command line prints.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import numpy as np

NO_FAULT, NON_FINITE, CROSSED_CELLS = 0, 1, 2

# Code -> (name, what to change). The name is what map.csv's fault column holds.
_KINDS = {
    NON_FINITE: ("non-finite state", "The {method} step is probably unstable here: reduce numerics.dt_s."),
    CROSSED_CELLS: ("step crossed more than one history cell", "Reduce numerics.dt_s or numerics.history_cells."),
}
FAULTS = {NO_FAULT: None, **{code: name for code, (name, _) in _KINDS.items()}}

# The sample fields searched for the last finite sample before a fault.
_SAMPLE_FIELDS = ("t", "theta", "omega", "u", "v", "depth_of_cut", "wob", "tob")


class Fault(NamedTuple):
    """First fault: step (-1 if none), code (see ``FAULTS``) and the state the step left."""

    step: jax.Array
    code: jax.Array
    state: NamedTuple


def describe_fault(fault: Fault, settings, *, trajectory=None, member: Optional[tuple] = None,
                   hint: bool = True) -> str:
    """The message of one run's fault: its time, its kind, what is known of the state, what to change.

    Args:
      fault: the ``Fault`` of one run (scalars), ``step >= 0``. ``state`` None when
        it is not at hand (``simulate(throw=True)``'s host callback gets the step
        and the code only): the message then says to run eagerly for it.
      settings: the run's ``Settings``: the time is ``step * dt_s`` [s].
      trajectory: the run's ``Trajectory`` when its samples are at hand (not for
        summary-only batches): the message then gives the last sample at or
        before the fault in which every field is finite.
      member: ``(index, size, faulted)``: the run is member ``index`` of a batch
        of ``size``, of which ``faulted`` members faulted.
      hint: end with what to change in the numerics; False where the cause is known to be
        elsewhere (a parameter out of its range, named beside it).

    Returns:
      ``"simulation faulted at t = T s (step N): KIND (non-finite: FIELDS) (member
      I of B; K faulted). State after the step: .... Last finite sample: ....
      HINT"``, each part present when known.
    """
    step, code = int(fault.step), int(fault.code)
    name, change = _KINDS[code]
    state = None if fault.state is None else {k: float(v) for k, v in fault.state._asdict().items()}
    bad = [k for k, v in (state or {}).items() if not np.isfinite(v)]
    detail = f" (non-finite: {', '.join(bad)})" if bad else ""
    where = f" (member {member[0]} of {member[1]}; {member[2]} faulted)" if member is not None else ""
    parts = [f"simulation faulted at t = {step * settings.dt_s:.6g} s (step {step}): {name}{detail}{where}.",
             "Run it eagerly (simulate without jit) for the state." if state is None
             else f"State after the step: {_fields_text(state)}."]
    if trajectory is not None:
        good = _last_finite_sample(trajectory, step, settings.save_every)
        parts.append(f"Last finite sample: {_fields_text(good)}." if good else "No sample before it is finite.")
    if hint:
        parts.append(change.format(method=settings.method))
    return " ".join(parts)


def _last_finite_sample(trajectory, step: int, save_every: int) -> dict:
    """The last sample up to the faulted step's in which every field is finite ({} if none).

    Sample k holds step k * save_every, the faulted step's own sample included; the
    forces of a sample can be non-finite one step before its state is.
    """
    columns = np.stack([np.asarray(getattr(trajectory, name), dtype=np.float64) for name in _SAMPLE_FIELDS])
    k = min(step // save_every, trajectory.t.shape[0] - 1)
    finite = np.flatnonzero(np.all(np.isfinite(columns[:, :k + 1]), axis=0))
    if not finite.size:
        return {}
    return {name: float(columns[i, finite[-1]]) for i, name in enumerate(_SAMPLE_FIELDS)}


def _fields_text(values: dict) -> str:
    return ", ".join(f"{k}={v:.6g}" for k, v in values.items())
