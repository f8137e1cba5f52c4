"""``plot_stability``: the linear stability boundary over a swept plane, a simulated map beside it."""

from __future__ import annotations

from typing import Optional

import numpy as np
import pandas as pd

from drilljax.stability._roots import MODES

MODE_COLOURS = {"axial": "#1f77b4", "torsional": "#ff7f0e", "coupled": "#9467bd"}


def _grid(frame: pd.DataFrame, x_key: str, y_key: str, column: str):
    xs = np.unique(frame[x_key].to_numpy(float))
    ys = np.unique(frame[y_key].to_numpy(float))
    grid = np.full((ys.size, xs.size), np.nan)
    grid[np.searchsorted(ys, frame[y_key].to_numpy(float)), np.searchsorted(xs, frame[x_key].to_numpy(float))] = \
        frame[column].to_numpy(float)
    return xs, ys, grid


def plot_stability(frame: pd.DataFrame, x_key: str, y_key: str, *, overlay: Optional[pd.DataFrame] = None,
                   title: str = ""):
    """Growth rate of the rightmost root with the boundary Re = 0 (left), its mode and frequency (right).

    ``overlay``: a ``drilljax map`` frame (map.csv) of the same two keys; its cells are marked on
    the left panel by simulated regime (``drilljax.maps.plot_map``'s colours): a circle where the
    simulation stayed steady, a cross elsewhere. Returns the Figure.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, TwoSlopeNorm
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from drilljax import _plotting  # noqa: F401  (selects the headless backend)
    from drilljax.maps import axis_unit
    from drilljax.maps._plot import REGIME_COLOURS, _edges

    xs, ys, growth = _grid(frame, x_key, y_key, "rightmost_real_1_s")
    modes = frame["mode"].map({m: i for i, m in enumerate(MODES)}).to_numpy(float)
    _, _, mode_grid = _grid(frame.assign(_mode=modes), x_key, y_key, "_mode")
    _, _, freq = _grid(frame, x_key, y_key, "frequency_hz")
    xlabel, xf = axis_unit(x_key, xs)
    ylabel, yf = axis_unit(y_key, ys)
    xe, ye = _edges(xs) * xf, _edges(ys) * yf

    fig, (ax_g, ax_m) = plt.subplots(1, 2, figsize=(13, 5.2), constrained_layout=True)
    finite = growth[np.isfinite(growth)]
    span = float(np.max(np.abs(finite))) if finite.size else 1.0
    span = span if span > 0 else 1.0
    lo = float(finite.min()) if finite.size else -span
    hi = float(finite.max()) if finite.size else span
    # One-signed maps get a symmetric scale: a half of the colour bar squeezed onto 1e-9 of the range had
    # no ticks (a new user's trial).
    lo, hi = (-hi, hi) if lo >= 0 else (lo, -lo) if hi <= 0 else (lo, hi)
    mesh = ax_g.pcolormesh(xe, ye, np.ma.masked_invalid(growth), cmap="RdBu_r",
                           norm=TwoSlopeNorm(vcenter=0.0, vmin=lo, vmax=hi), shading="flat")
    fig.colorbar(mesh, ax=ax_g, label="growth rate Re λ of the rightmost root [1/s]")
    crosses = finite.size and float(finite.min()) < 0 < float(finite.max())
    if xs.size >= 2 and ys.size >= 2 and crosses:
        ax_g.contour(xs * xf, ys * yf, growth, levels=[0.0], colors="k", linewidths=1.6)
        handles = [Line2D([], [], color="k", lw=1.6, label="linear boundary Re λ = 0")]
    else:  # no boundary to draw: say so instead of a legend entry for a line that is not there
        state = "unstable" if finite.size and float(finite.min()) >= 0 else "stable"
        handles = [Line2D([], [], ls="none", label=f"no boundary in this range: every cell {state}")]
    if overlay is not None and len(overlay):
        ox = overlay[x_key].to_numpy(float) * xf
        oy = overlay[y_key].to_numpy(float) * yf
        regime = overlay["regime"].fillna("").astype(str).replace("", "fault").to_numpy()  # a faulted cell: no regime
        for name in dict.fromkeys(regime):
            sel = regime == name
            colour = REGIME_COLOURS.get(name, REGIME_COLOURS["fault"])
            ax_g.plot(ox[sel], oy[sel], "o" if name == "steady" else "x", ms=5, mew=1.2, mfc="none",
                      color=colour, ls="none", clip_on=False)  # cells on the frame stay visible
            handles.append(Line2D([], [], marker="o" if name == "steady" else "x", mfc="none", color=colour,
                                  ls="none", label=f"simulated: {name}"))
    # below the panel: beside it, past the colour bar, it opened a wide gap between the two panels
    ax_g.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, fontsize=8, frameon=False)
    ax_g.set_title("linear stability of steady drilling (red: unstable)", fontsize=10)

    cmap = ListedColormap([MODE_COLOURS[m] for m in MODES])
    ax_m.pcolormesh(xe, ye, np.ma.masked_invalid(mode_grid), cmap=cmap, vmin=-0.5, vmax=len(MODES) - 0.5,
                    shading="flat")
    if xs.size >= 2 and ys.size >= 2 and np.isfinite(freq).sum() >= 4:
        cs = ax_m.contour(xs * xf, ys * yf, freq, levels=8, colors="w", linewidths=0.7)
        ax_m.clabel(cs, fmt="%.3g Hz", fontsize=7)
    ax_m.legend(handles=[Patch(facecolor=MODE_COLOURS[m], label=m) for m in MODES], loc="upper left",
                bbox_to_anchor=(1.01, 1.0), fontsize=8, title="mode of the rightmost root", title_fontsize=8,
                frameon=False)
    ax_m.set_title("its mode (colour) and frequency [Hz] (contours)", fontsize=10)
    for ax in (ax_g, ax_m):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
