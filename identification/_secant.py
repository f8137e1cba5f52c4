"""Secant slopes of window means, shared by the time-series fit and the fit from averages."""

from __future__ import annotations

import numpy as np

__all__ = ["combine_slopes"]


def combine_slopes(forward, backward, kind: str):
    """The secant slope from the one-sided slopes ``forward`` = (f(z + h) - f(z))/h and ``backward`` =
    (f(z) - f(z - h))/h (any shapes that broadcast), by ``kind`` (``FitOptions.secant``):

    - "robust": their mean where they agree within half their sizes, else the gentler one. A step
      that crosses a cliff of the loss (a simulation switched to another coexisting cycle on that
      side) makes that side's slope the jump over h; the other side's is the branch's own.
    - "central": their mean, (f(z + h) - f(z - h))/(2h);
    - "forward": ``forward``.
    """
    if kind == "forward":
        return np.asarray(forward)
    forward, backward = np.asarray(forward), np.asarray(backward)
    mean = 0.5 * (forward + backward)
    if kind == "central":
        return mean
    agree = np.abs(forward - backward) <= 0.5 * (np.abs(forward) + np.abs(backward))
    gentler = np.where(np.abs(forward) <= np.abs(backward), forward, backward)
    return np.where(agree, mean, gentler)
