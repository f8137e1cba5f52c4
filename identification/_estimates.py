"""One estimate type for the regression and the fit, and their parameter tables.

``regression.parameters["epsilon_pa"].value`` and ``fit.parameters["epsilon_pa"].value`` read
alike; ``estimate["value"]`` works too (the JSON files' shape). Each result's ``to_frame()``
gives the table: one row per parameter, one column per field, in SI units.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Optional


def _num(x) -> Optional[float]:
    x = float(x)
    return x if math.isfinite(x) else None


@dataclasses.dataclass(frozen=True, eq=False)
class Estimate(Mapping):
    """A value and its standard error (NaN when it cannot be estimated, e.g. n = 2), SI units.

    The fit's estimates carry more (``start``, ``stderr_gauss_newton``, ``stderr_jackknife``,
    ``stderr_valley``;
    NaN where the method gives none, and then not among the keys). A read-only mapping of
    its keys too: ``est["value"]``, ``dict(est)``, ``est == {"value": ..., "stderr": ...}``.
    """

    value: float
    stderr: float
    start: float = math.nan
    stderr_gauss_newton: float = math.nan
    stderr_jackknife: float = math.nan
    stderr_valley: float = math.nan

    def __getitem__(self, key: str) -> float:
        if key not in self.fields():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(self.fields())

    def __len__(self) -> int:
        return len(self.fields())

    def fields(self) -> tuple:
        """The fields that hold a value: always value and stderr, then those given."""
        return ("value", "stderr") + tuple(f.name for f in dataclasses.fields(self)[2:]
                                           if not math.isnan(getattr(self, f.name)))

    def to_json(self) -> dict:
        return {k: _num(getattr(self, k)) for k in self.fields() if k != "start"}


def parameter_frame(parameters: dict):
    """A pandas DataFrame of ``{name: Estimate}``: index ``parameter``, columns the estimates' fields."""
    import pandas as pd

    rows = {name: {k: est[k] for k in est.fields()} for name, est in parameters.items()}
    frame = pd.DataFrame.from_dict(rows, orient="index")
    frame.index.name = "parameter"
    return frame
