"""``plot_map``: the regime map beside a heatmap of one metric, axes in readable units."""

from __future__ import annotations

import numpy as np
import pandas as pd

from drilljax import _presets
from drilljax.maps._grid import map_metrics

# Regime colours: fixed per SPEC §6 name, so maps compare at a glance, and all distinct
# (tab10: the former "steady" and "axial-oscillation" were two greens); grey for a faulted cell.
REGIME_COLOURS = {
    "steady": "#2ca02c",  # tab:green
    "torsional-oscillation": "#ff7f0e",  # tab:orange
    "stick-slip": "#d62728",  # tab:red
    "bit-bounce": "#1f77b4",  # tab:blue
    "stick-slip+bit-bounce": "#9467bd",  # tab:purple
    "axial-stick-slip": "#8c564b",  # tab:brown
    "axial-oscillation": "#17becf",  # tab:cyan
    "fault": "#7f7f7f",  # tab:gray
}

_LABELS = {
    "operation.wob_n": "WOB_o", "operation.omega_rad_s": "Ω_o",
    "operation.applied_weight_n": "applied weight",
    "operation.bhp_psi": "bottom-hole pressure", "operation.flow_gpm": "flow rate",
    "rock.epsilon_pa": "ε", "rock.sigma_pa": "σ", "rock.zeta": "ζ", "rock.gamma_mu": "γμ",
    "bit.radius_m": "bit radius a", "bit.wearflat_length_m": "wearflat length l",
    "string.mass_kg": "string mass M", "string.inertia_kgm2": "string inertia J",
    "string.torsional_stiffness_nm_rad": "torsional stiffness k_t",
    "rig.tool_stiffness_n_m": "tool stiffness k_s", "rig.tool_damping_ns_m": "tool damping R_d",
    "numerics.perturbation": "perturbation",
}

# Key suffix -> (unit shown, factor from SI). Longest suffix first: "_n_m" before "_m".
_UNITS = (
    ("_nms_rad", "N·m·s/rad", 1.0), ("_nm_rad", "N·m/rad", 1.0), ("_ns_m", "N·s/m", 1.0),
    ("_n_m", "kN/m", 1e-3), ("_rad_s", "rad/s", 1.0), ("_kgm2", "kg·m²", 1.0), ("_kg", "kg", 1.0),
    ("_pa", "MPa", 1e-6), ("_psi", "psi", 1.0), ("_gpm", "gpm", 1.0), ("_n", "kN", 1e-3),
    ("_m", "mm", 1e3),
)
_FORCE_IN_KN_FROM_N = 1e4  # a force axis is in kN from 10 kN up, in N below (axis_unit)


def axis_unit(key: str, values=None) -> tuple:
    """``(label with unit, factor from SI)`` of an axis from its key suffix (``_n``: kN, ``_pa``: MPa).

    With ``values`` (SI), a force axis whose values all lie below 10 kN is in N (the lab rig's
    weights of 1-2 kN), not in kN.
    """
    name = key.rpartition(".")[2]
    label = _LABELS.get(key, key)
    for suffix, unit, factor in _UNITS:
        if name.endswith(suffix):
            if suffix == "_n" and values is not None and np.size(values) \
                    and float(np.nanmax(np.abs(values))) < _FORCE_IN_KN_FROM_N:
                unit, factor = "N", 1.0
            return f"{label} [{unit}]", factor
    return f"{label} [-]", 1.0


def table41_points() -> dict:
    """Table 4.1's operating points ``{"sim k": (WOB_o [N], Omega_o [rad/s])}``, sims 1-6."""
    out = {}
    for k in range(1, 7):
        op = _presets.PRESETS[f"table4.1-sim{k}"]["operation"]
        out[f"sim {k}"] = (op["wob_n"], op["omega_rad_s"])
    return out


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres: the midpoints, and the simulated range's ends.

    The first and last cells are half cells, so no colour is painted beyond the simulated
    values. A single value gets a cell of ±5 % (±0.5 at zero) around it.
    """
    if values.size == 1:
        half = 0.05 * abs(values[0]) or 0.5
        return np.array([values[0] - half, values[0] + half])
    mid = 0.5 * (values[1:] + values[:-1])
    return np.concatenate([[values[0]], mid, [values[-1]]])


METRIC_LABELS = {
    "stick_slip_severity": "stick-slip severity (Ω_max − Ω_min)/(2 Ω_o) [-]",
    "axial_severity": "axial severity (V_max − V_min)/(2 V0) [-]",
    "axial_stick_fraction": "axial stick fraction (V ≤ 0.05 V0, d > 0) [-]",
    "stick_fraction": "stick fraction (Ω ≤ 0.05 Ω_o) [-]",
    "bit_bounce_fraction": "bit-bounce fraction (d ≤ 0) [-]",
}


_SI_SUFFIXES = (("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_nm", "N·m"), ("_pa", "Pa"), ("_n", "N"),
                ("_m", "m"), ("_s", "s"))


def _metric_label(metric: str) -> str:
    """The heatmap's colour-bar label, in the column's own SI unit (the values are not rescaled)."""
    if metric in METRIC_LABELS:
        return METRIC_LABELS[metric]
    unit = next((u for suffix, u in _SI_SUFFIXES if metric.endswith(suffix)), "-")
    return f"{metric} [{unit}]"


def plot_map(frame: pd.DataFrame, x_key: str, y_key: str, *, title: str = "", mark_table41: bool = True,
             metric: str = "stick_slip_severity"):
    """Regime map (categorical colours, legend) beside a heatmap of ``metric`` (default the
    stick-slip severity, with contours; any ``map_metrics()`` column).

    Axes are labelled with units from the key suffix (WOB in kN, a lab rig's weights below
    10 kN in N, stresses in MPa, lengths in mm). Each cell spans the midpoints to its
    neighbours, clipped to the simulated range (the edge cells are half cells), and on a grid of
    up to 400 cells the simulated points are marked +. When the map is WOB_o x Omega_o of
    variant 1 (either way round), Table 4.1's operating points (sims 1-6) that fall inside are
    marked.
    Cells not (yet) in ``frame`` are left blank. Returns the Figure.
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    from drilljax import _plotting  # noqa: F401  (selects the headless backend)

    xs = np.unique(frame[x_key].to_numpy(float))
    ys = np.unique(frame[y_key].to_numpy(float))
    xi = np.searchsorted(xs, frame[x_key].to_numpy(float))
    yi = np.searchsorted(ys, frame[y_key].to_numpy(float))
    names = list(REGIME_COLOURS)
    regime = frame["regime"].fillna("").astype(str).to_numpy()
    # An all-empty fault column reads back as float NaN: map it to "" without fillna's dtype clash.
    faults = (np.where(frame["fault"].isna(), "", frame["fault"].astype(str)) if "fault" in frame
              else np.full(len(frame), ""))
    codes = np.array([names.index("fault") if f else names.index(r) if r in names else -1
                      for r, f in zip(regime, faults, strict=True)])
    grid = np.full((ys.size, xs.size), np.nan)
    grid[yi, xi] = np.where(codes >= 0, codes, np.nan)
    if metric not in map_metrics():
        raise ValueError(f"metric {metric!r}: expected one of {', '.join(map_metrics())}")
    severity = np.full((ys.size, xs.size), np.nan)
    severity[yi, xi] = frame[metric].to_numpy(float)

    xlabel, xf = axis_unit(x_key, xs)
    ylabel, yf = axis_unit(y_key, ys)
    xe, ye = _edges(xs) * xf, _edges(ys) * yf

    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(13, 5.2), constrained_layout=True)
    cmap = ListedColormap([REGIME_COLOURS[n] for n in names])
    norm = BoundaryNorm(np.arange(len(names) + 1) - 0.5, cmap.N)
    ax_r.pcolormesh(xe, ye, np.ma.masked_invalid(grid), cmap=cmap, norm=norm)
    present = {names[int(c)] for c in codes if c >= 0}
    shown = [n for n in names if n != "fault" or "fault" in present]
    ax_r.legend(handles=[Patch(facecolor=REGIME_COLOURS[n], edgecolor="k", lw=0.5,
                               label=n + ("" if n in present else " (none)")) for n in shown],
                loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="regime (SPEC §6)",
                title_fontsize=8, frameon=False)
    if xs.size * ys.size <= 400:
        gx, gy = np.meshgrid(xs * xf, ys * yf)
        ax_r.plot(gx.ravel(), gy.ravel(), "+", ms=5, mew=0.8, color="k", alpha=0.7, clip_on=False,
                  label="simulated point")
    ax_r.set_xlim(xe[0], xe[-1])
    ax_r.set_ylim(ye[0], ye[-1])
    ax_r.set_title("regime (+: the simulated points)" if xs.size * ys.size <= 400 else "regime")

    sev = np.ma.masked_invalid(severity)
    if metric in ("stick_slip_severity", "axial_severity"):
        # Cap the colour scale at 2 (Omega or V swinging over twice its mean): runaway cells
        # reach 10-20 and would wash out the boundary region, which is what users read.
        top = float(np.nanmax(severity)) if np.isfinite(severity).any() else 1.0
        vmax, vmin = max(min(top, 2.0), 0.1), 0.0
    else:
        finite = severity[np.isfinite(severity)]
        top = vmax = float(finite.max()) if finite.size else 1.0
        vmin = float(finite.min()) if finite.size else 0.0
    mesh = ax_s.pcolormesh(xe, ye, sev, cmap="magma", shading="flat", vmin=vmin, vmax=vmax)
    fig.colorbar(mesh, ax=ax_s, extend="max" if top > vmax else "neither", label=_metric_label(metric))
    levels = []
    if metric in ("stick_slip_severity", "axial_severity") and xs.size >= 2 and ys.size >= 2 \
            and np.isfinite(severity).sum() >= 4:
        lo, hi = np.nanmin(severity), np.nanmax(severity)
        levels = [v for v in (0.05, 0.25, 0.5, 1.0, 1.5, 2.0) if lo < v < hi]
        if levels:
            cs = ax_s.contour(xs * xf, ys * yf, severity, levels=levels, colors="w", linewidths=0.8)
            ax_s.clabel(cs, fmt="%g", fontsize=7)
    # the title names the threshold contour only where it is drawn (every cell on one side: not)
    finite = severity[np.isfinite(severity)]
    threshold = ("; contour 0.05: the oscillation threshold" if 0.05 in levels else
                 "" if not finite.size else
                 "; every cell above the 0.05 threshold" if finite.min() >= 0.05 else
                 "; every cell below the 0.05 threshold" if finite.max() <= 0.05 else "")
    if metric == "stick_slip_severity":
        ax_s.set_title("stick-slip severity" + threshold, fontsize=9)
    elif metric == "axial_severity":
        ax_s.set_title("axial severity" + threshold, fontsize=9)
    else:
        ax_s.set_title(metric, fontsize=9)

    wob_omega = {x_key, y_key} == {"operation.wob_n", "operation.omega_rad_s"}
    variant_1 = "variant" not in frame or (frame["variant"] == 1).all()
    if mark_table41 and wob_omega and variant_1:
        points = {}
        for label, (wob, omega) in table41_points().items():
            px, py = (wob, omega) if x_key == "operation.wob_n" else (omega, wob)
            px, py = px * xf, py * yf
            if min(xe) <= px <= max(xe) and min(ye) <= py <= max(ye):
                points[label] = (px, py)
        span_x, span_y = max(xe) - min(xe), max(ye) - min(ye)
        for label, (px, py) in points.items():
            # Label to the right, unless another point sits just right of this one (sims 2 and 3
            # share WOB_o 2 rad/s apart) or the axes end there: then to the left.
            crowded = max(xe) - px < 0.1 * span_x or any(
                0 < qx - px < 0.1 * span_x and abs(qy - py) < 0.04 * span_y
                for other, (qx, qy) in points.items() if other != label)
            offset, align = ((-4, 4), "right") if crowded else ((4, 4), "left")
            # on the top edge (the grid ends at a Table 4.1 weight): below the point, inside the axes
            top = max(ye) - py < 0.06 * span_y
            offset, vertical = ((offset[0], -4), "top") if top else (offset, "baseline")
            for ax in (ax_r, ax_s):
                ax.plot(px, py, "o", ms=6, mfc="w", mec="k", mew=1.0, clip_on=False)
                ax.annotate(label, (px, py), xytext=offset, textcoords="offset points", fontsize=7, ha=align,
                            va=vertical, color="k",
                            bbox=dict(boxstyle="round,pad=0.1", fc="w", ec="none", alpha=0.7))
    for ax in (ax_r, ax_s):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
    if title:
        fig.suptitle(title)
    return fig

