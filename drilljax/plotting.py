"""Plots users look at: axes labelled with units, the analysis window shaded."""

from __future__ import annotations

# No matplotlib.use() here: a library must not switch a notebook's backend. On a
# machine without a display matplotlib picks Agg by itself; the CLI saves files only.
import matplotlib.pyplot as plt
import numpy as np


def plot_trajectory(trajectory, *, omega0_rad_s: float, window_start_s: float, title: str = ""):
    """Omega, V, d, WOB and TOB against time; the analysis window shaded. Returns the Figure."""
    t = np.asarray(trajectory.t)
    panels = [
        ("omega", "Ω [rad/s]", 1.0),
        ("v", "V [mm/s]", 1e3),
        ("depth_of_cut", "d [mm/rev]", 1e3),
        ("wob", "WOB [kN]", 1e-3),
        ("tob", "TOB [N·m]", 1.0),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 10), sharex=True)
    for ax, (name, label, scale) in zip(axes, panels):
        ax.plot(t, np.asarray(getattr(trajectory, name)) * scale, lw=0.8, color="C0")
        ax.set_ylabel(label)
        ax.axvspan(window_start_s, t[-1] if t.size else window_start_s, color="0.85", zorder=0,
                   label="analysis window")
        ax.grid(alpha=0.3)
    axes[0].axhline(omega0_rad_s, color="C3", lw=0.8, ls="--", label="Ω_o imposed")
    axes[0].axhline(0.05 * omega0_rad_s, color="C1", lw=0.8, ls=":", label="stick threshold 0.05 Ω_o")
    axes[2].axhline(0.0, color="k", lw=0.6)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig


def close(fig):
    plt.close(fig)
