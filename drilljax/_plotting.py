"""Plots users look at: axes labelled with units, the analysis window shaded."""

from __future__ import annotations

# No matplotlib.use() here: a library must not switch a notebook's backend. On a
# machine without a display matplotlib picks Agg by itself; the CLI saves files only.
import matplotlib.pyplot as plt
import numpy as np

# A force or depth-of-cut panel whose peak exceeds this many times its scale (the larger of
# its t = 0 value, which is the steady state, and its mean over the window) is drawn on a
# symmetric-log axis: stick-slip with bit-bounce hits WOB 1.6 MN against 77 kN nominal, and
# on a linear axis the nominal level and the zero (off bottom) phases merge into one line.
SPIKE_FACTOR = 5.0


def regime_line(trajectory, window_start_s: float) -> str:
    """The run's own regime (SPEC §6, from its summary) and severities, as a title line ("" if unknown)."""
    from drilljax._simulation import summary_dict

    summary = getattr(trajectory, "summary", None)
    if summary is None or np.ndim(summary.regime_code) != 0:
        return ""
    s = summary_dict(summary)
    return (f"regime over the window from {window_start_s:g} s: {s['regime']} "
            f"(stick-slip severity {s['stick_slip_severity']:.3g}, axial severity {s['axial_severity']:.3g}, "
            f"bit-bounce {100 * s['bit_bounce_fraction']:.0f} % of the window)")


def _plain(value: float) -> str:
    """Three significant digits without an exponent (3750, 77.2, 0.631)."""
    return np.format_float_positional(float(value), precision=3, unique=False, fractional=False, trim="-")


def _si(value: float, unit: str) -> str:
    """``value`` [unit] with an SI prefix (1.61e6 N -> "1.61 MN")."""
    for factor, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(value) >= factor:
            return f"{_plain(value / factor)} {prefix}{unit}"
    return f"{_plain(value)} {unit}"


def _symlog_ticks(transform, lin: float, lo: float, hi: float, min_gap: float = 0.13) -> list:
    """Round ticks on a symmetric-log axis, none closer than ``min_gap`` of the axis to another.

    Candidates by priority: 0, round numbers inside the linear range, decades, then 5 and 2
    times a decade beyond it; ``transform`` is the axis's scale transform (data -> axis units).
    """
    from matplotlib.ticker import MaxNLocator

    inside = [v for v in MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]).tick_values(-lin, lin)
              if 0 < abs(v) <= lin * 1.0001]
    top = max(abs(lo), abs(hi))
    powers = [10.0 ** k for k in range(int(np.floor(np.log10(lin))), int(np.ceil(np.log10(top))) + 1)]
    candidates = [0.0] + inside
    for m in (1, 5, 2):
        candidates += [s * m * p for p in powers for s in (1, -1) if m * p > lin * 1.05]
    pos = lambda v: float(np.ravel(transform.transform(np.array([[v]])))[0])  # noqa: E731
    span = pos(hi) - pos(lo)
    kept: list = []
    for v in candidates:
        if lo <= v <= hi and all(abs(pos(v) - pos(u)) >= min_gap * span for u in kept):
            kept.append(v)
    return sorted(kept)


def _spikes(ax, t, y, *, window, to_text) -> bool:
    """A symmetric-log y axis where the panel's peak is ``SPIKE_FACTOR`` x its steady level.

    Linear within the steady level (the larger of the t = 0 value and the window's mean), so
    the steady level and the zero phases read as on a linear axis, logarithmic beyond, so the
    spikes stay whole; the peak and the window mean are marked (``to_text`` writes a value of
    the panel with its unit). Returns whether the axis was changed.
    """
    from matplotlib.ticker import FixedLocator

    finite = np.isfinite(y)
    if not finite.any():
        return False
    y0 = abs(float(y[finite][0]))
    mean = float(np.mean(y[window & finite])) if (window & finite).any() else 0.0
    lin = max(y0, abs(mean))
    if lin == 0.0:
        lin = float(np.percentile(np.abs(y[finite]), 90))
    k = int(np.argmax(np.abs(np.where(finite, y, 0.0))))
    if not lin > 0 or abs(y[k]) <= SPIKE_FACTOR * lin:
        return False
    ax.set_yscale("symlog", linthresh=lin, linscale=1.5)
    lo, hi = float(np.min(y[finite])), float(np.max(y[finite]))
    # one-signed data (forces): no empty mirror half below zero
    lo = -0.05 * lin if lo >= -0.05 * lin else lo * 1.15
    hi = 0.05 * lin if hi <= 0.05 * lin else hi * 1.15
    ax.set_ylim(lo, hi)
    ax.yaxis.set_major_locator(FixedLocator(_symlog_ticks(ax.yaxis.get_transform(), lin, lo, hi)))
    ax.yaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: _plain(v) if v else "0"))
    ax.yaxis.set_minor_locator(FixedLocator([]))
    if window.any():
        ax.axhline(mean, color="C3", lw=0.8, ls="--", label=f"window mean {to_text(mean)}")
    up = y[k] > 0
    ax.annotate(f"peak {to_text(y[k])} at t = {t[k]:.3g} s", xy=(t[k], y[k]),
                xytext=(6, -2 if up else 2), textcoords="offset points", fontsize=7,
                va="top" if up else "bottom", color="C3",
                bbox=dict(boxstyle="round,pad=0.15", fc="w", ec="none", alpha=0.8))
    ax.text(0.995, 0.97 if not up else 0.03, f"symmetric-log axis: linear within ±{to_text(lin)}, logarithmic beyond",
            transform=ax.transAxes, ha="right", va="top" if not up else "bottom", fontsize=7, color="0.3",
            bbox=dict(boxstyle="round,pad=0.15", fc="w", ec="none", alpha=0.8))
    return True


def plot_trajectory(trajectory, *, omega0_rad_s: float, window_start_s: float, title: str = ""):
    """The trajectory against time, the analysis window shaded. Returns the Figure.

    The title's last line is the run's own regime (SPEC §6, from ``trajectory.summary``),
    never what a config or preset name promises.

    Variant 1 (field string): Omega [rad/s], V [mm/s], d [mm/rev], WOB [kN], TOB [N m].
    Variant 2 (lab rig): Omega [rad/s] (imposed at the motor; the bit's follows through the
    parasitic compliance), the bit's V and the head's V_top [mm/s], d [mm/rev], the tool
    deflection x about its window mean [um] (the mean in the label), WOB [N], TOB [N m].
    d, WOB and TOB panels whose peak is ``SPIKE_FACTOR`` times their steady level (stick-slip
    with bit-bounce) use a symmetric-log axis, linear about the steady level, with the peak marked.
    """
    t = np.asarray(trajectory.t)
    lab = trajectory.tool_compression is not None
    window = t >= window_start_s
    if lab:
        x = np.asarray(trajectory.tool_compression)
        x_mean = float(np.mean(x[window])) if window.any() else float(np.mean(x))
        panels = [("omega", "Ω [rad/s]", 1.0), ("v", "velocity [mm/s]", 1e3), ("depth_of_cut", "d [mm/rev]", 1e3),
                  ("tool_compression", f"tool deflection x − x̄ [µm]\nx̄ = {x_mean * 1e6:.0f} µm (window mean)",
                   1e6), ("wob", "WOB [N]", 1.0), ("tob", "TOB [N·m]", 1.0)]
    else:
        panels = [("omega", "Ω [rad/s]", 1.0), ("v", "V [mm/s]", 1e3), ("depth_of_cut", "d [mm/rev]", 1e3),
                  ("wob", "WOB [kN]", 1e-3), ("tob", "TOB [N·m]", 1.0)]
    # how a value of each spike-prone panel reads (in the panel's own scale)
    as_text = {"depth_of_cut": lambda v: f"{_plain(v)} mm/rev",
               "wob": (lambda v: _si(v, "N")) if lab else (lambda v: _si(v * 1e3, "N")),
               "tob": lambda v: _si(v, "N·m")}
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 1.9 * len(panels) + 0.9), sharex=True)
    for ax, (name, label, scale) in zip(axes, panels):
        y = np.asarray(getattr(trajectory, name), dtype=float)
        if name == "tool_compression":
            y = y - x_mean
        y = y * scale
        ax.plot(t, y, lw=0.8, color="C0", label="bit V" if (lab and name == "v") else None)
        ax.set_ylabel(label)
        ax.axvspan(window_start_s, t[-1] if t.size else window_start_s, color="0.85", zorder=0,
                   label="analysis window" if ax is axes[0] else None)
        ax.grid(alpha=0.3)
        spiky = False
        if name in as_text and t.size:
            spiky = _spikes(ax, t, y, window=window, to_text=as_text[name])
            if spiky:
                ax.legend(loc="upper left", fontsize=8)
        if not spiky:
            # plain numbers: no "1e3" offset or "+1.835e3" ticks on a narrow range
            ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    d_axis = axes[2]
    d = np.asarray(trajectory.depth_of_cut, dtype=float) * 1e3
    if d.size and (np.nanmin(d) <= 0.0 or np.nanmin(d) < 0.2 * np.nanmax(np.abs(d))):
        # d = 0 is bit-bounce's line: drawn where d comes near it, not to flatten a lab run's d of 0.6 mm/rev
        d_axis.axhline(0.0, color="k", lw=0.6)
    axes[0].axhline(omega0_rad_s, color="C3", lw=0.8, ls="--", label="Ω_o imposed")
    if lab:
        axes[1].plot(t, np.asarray(trajectory.v_top) * 1e3, lw=0.8, color="C1", alpha=0.8, label="head V_top")
        axes[1].axhline(0.0, color="k", lw=0.6)
        axes[1].legend(loc="upper left", fontsize=8, ncol=2)
        axes[0].legend(loc="best", fontsize=8, ncol=2)
    else:
        omega = np.asarray(trajectory.omega, dtype=float)
        if omega.size and np.nanmin(omega) < 0.3 * omega0_rad_s:
            # drawn where Omega comes near it: a line at 0.05 Omega_o under a small torsional
            # oscillation about Omega_o would stretch the axis to 0 and flatten the oscillation
            axes[0].axhline(0.05 * omega0_rad_s, color="C1", lw=0.8, ls=":", label="stick threshold 0.05 Ω_o")
        # Omega sits near Omega_o, at 0 in a stick, anywhere in stick-slip: let matplotlib choose
        axes[0].legend(loc="best", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]")
    regime = regime_line(trajectory, window_start_s)
    full = "\n".join(part for part in (title, regime) if part)
    if full:
        axes[0].set_title(full, fontsize=10)
    fig.tight_layout()
    return fig


def close(fig):
    plt.close(fig)
