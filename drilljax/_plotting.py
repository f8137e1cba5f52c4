"""Plots users look at: axes labelled with units, the analysis window shaded."""

from __future__ import annotations

# No matplotlib.use() here: a library must not switch a notebook's backend. On a
# machine without a display matplotlib picks Agg by itself; the CLI saves files only.
import matplotlib.pyplot as plt
import numpy as np


def plot_trajectory(trajectory, *, omega0_rad_s: float, window_start_s: float, title: str = ""):
    """The trajectory against time, the analysis window shaded. Returns the Figure.

    Variant 1 (field string): Omega [rad/s], V [mm/s], d [mm/rev], WOB [kN], TOB [N m].
    Variant 2 (lab rig, Omega imposed, so no Omega panel): the bit's V and the head's V_top
    [mm/s], d [mm/rev], the tool deflection x [um], WOB [N], TOB [N m].
    """
    t = np.asarray(trajectory.t)
    lab = trajectory.tool_compression is not None
    if lab:
        panels = [("v", "velocity [mm/s]", 1e3), ("depth_of_cut", "d [mm/rev]", 1e3),
                  ("tool_compression", "tool deflection x [µm]", 1e6), ("wob", "WOB [N]", 1.0),
                  ("tob", "TOB [N·m]", 1.0)]
    else:
        panels = [("omega", "Ω [rad/s]", 1.0), ("v", "V [mm/s]", 1e3), ("depth_of_cut", "d [mm/rev]", 1e3),
                  ("wob", "WOB [kN]", 1e-3), ("tob", "TOB [N·m]", 1.0)]
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 10), sharex=True)
    for ax, (name, label, scale) in zip(axes, panels):
        ax.plot(t, np.asarray(getattr(trajectory, name)) * scale, lw=0.8, color="C0",
                label="bit V" if (lab and name == "v") else None)
        ax.set_ylabel(label)
        ax.axvspan(window_start_s, t[-1] if t.size else window_start_s, color="0.85", zorder=0,
                   label="analysis window" if ax is axes[0] else None)
        ax.grid(alpha=0.3)
        # plain numbers: no "1e3" offset or "+1.835e3" ticks on a narrow range
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
    d_axis = axes[1] if lab else axes[2]
    d_axis.axhline(0.0, color="k", lw=0.6)
    if lab:
        axes[0].plot(t, np.asarray(trajectory.v_top) * 1e3, lw=0.8, color="C1", alpha=0.8, label="head V_top")
        axes[0].axhline(0.0, color="k", lw=0.6)
        axes[0].legend(loc="upper left", fontsize=8, ncol=3)
    else:
        axes[0].axhline(omega0_rad_s, color="C3", lw=0.8, ls="--", label="Ω_o imposed")
        axes[0].axhline(0.05 * omega0_rad_s, color="C1", lw=0.8, ls=":", label="stick threshold 0.05 Ω_o")
        # Omega sits near Omega_o, at 0 in a stick, anywhere in stick-slip: let matplotlib choose
        axes[0].legend(loc="best", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]")
    if title:
        axes[0].set_title(title)
    fig.tight_layout()
    return fig


def close(fig):
    plt.close(fig)
