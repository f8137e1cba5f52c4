"""Plots in the style of Appendix C's Figs. 8-13 (axes labelled with units)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np


def _pick(n: int, k: int = 5) -> list[int]:
    return sorted(set(np.round(np.linspace(0, n - 1, min(k, n))).astype(int).tolist()))


def figures(result: dict, title: str = "") -> dict:
    t, centres = result["t"], result["centres_m"]
    chosen = _pick(centres.size)
    s = result["summary"]
    d = s["depth_m"]
    figs = {}

    # Fig. 8: axial normal stress at depths, about each depth's mean: the waves move it by ~10 kPa
    # on a mean of 20-130 MPa, which on an absolute axis read "0.0085" under a "+1.312e2" offset.
    fig, axes = plt.subplots(len(chosen), 1, figsize=(8, 1.7 * len(chosen) + 0.8), sharex=True,
                             constrained_layout=True)
    for ax, i in zip(np.atleast_1d(axes), chosen):
        sigma = result["axial_centres"][:, i]
        mean = float(np.mean(sigma))
        ax.plot(t, (sigma - mean) / 1e3, lw=0.8)
        ax.set_ylabel("σ_axial − mean [kPa]", fontsize=9)
        ax.set_title(f"x = {centres[i]:.1f} m: mean σ_axial = {mean / 1e6:.2f} MPa", fontsize=9, loc="left")
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.suptitle("Axial normal stress N/A_p at depths, about its mean over the run (tension positive)"
                 f"{chr(10) + title if title else ''}", fontsize=10)
    figs["axial_stress.png"] = fig

    # Fig. 9: lateral displacement at the same depths.
    fig, axes = plt.subplots(len(chosen), 1, figsize=(8, 1.7 * len(chosen) + 0.6), sharex=True)
    for ax, i in zip(np.atleast_1d(axes), chosen):
        ax.plot(t, result["y_centres"][:, i], lw=0.8, color="C2")
        ax.set_ylabel("Y_G [m]")
        ax.set_title(f"x = {centres[i]:.1f} m", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.suptitle("Lateral displacement at depths", fontsize=10)
    fig.tight_layout()
    figs["lateral_displacement.png"] = fig

    # Fig. 10: shape at three times and the envelope.
    fig, ax = plt.subplots(figsize=(5.5, 7))
    joints, yj = result["joints_m"], result["y_joints"]
    for frac, style in ((1 / 3, "-"), (2 / 3, "--"), (1.0, ":")):
        k = min(int(round(frac * (t.size - 1))), t.size - 1)
        ax.plot(yj[k], joints, style, lw=1.2, label=f"t = {t[k]:.0f} s")
    ax.plot(np.max(yj, axis=0), joints, color="C3", lw=1.0, label="max (extreme)")
    ax.plot(np.min(yj, axis=0), joints, color="C3", lw=1.0, ls="-.", label="min (extreme)")
    ax.axhline(d, color="0.5", lw=0.6, ls=":")
    ax.invert_yaxis()
    ax.set_xlabel("lateral displacement y [m]")
    ax.set_ylabel("depth x [m]")
    ax.set_title("Riser shape at three times and its envelope", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    figs["shape.png"] = fig

    # Fig. 12: total normal stress and shear stress at depth.
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].plot(t, result["smax_depth"] / 1e6, lw=0.8, label="max fibre")
    axes[0].plot(t, result["smin_depth"] / 1e6, lw=0.8, label="min fibre")
    axes[0].set_ylabel("normal stress [MPa]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, result["shear_depth"] / 1e3, lw=0.8, color="C4")
    axes[1].set_ylabel("shear stress V/A_p [kPa]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"Total normal stress (axial + bending, tension positive) and shear stress at x = {d:g} m",
                 fontsize=10)
    fig.tight_layout()
    figs["stress_at_depth.png"] = fig

    # Fig. 13: FFT of the normal stress at depth.
    omega, amp = result["stress_spectrum"]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    keep = omega <= max(3.0, 4 * 2 * np.pi / 8)
    ax.plot(omega[keep], amp[keep] / 1e6, lw=0.9)
    if s.get("omega_n1_rad_s"):
        ax.axvline(s["omega_n1_rad_s"], color="C3", lw=0.7, ls="--", label=f"ω_n1 = {s['omega_n1_rad_s']:.4f} rad/s")
        ax.legend(fontsize=8)
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("amplitude [MPa]")
    ax.set_title(f"FFT of the total normal stress (max fibre) at x = {d:g} m (Hann window)", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    figs["stress_fft.png"] = fig

    if "free_y_mid" in result:
        from drilljax.riser._run import spectrum

        fig, axes = plt.subplots(2, 1, figsize=(8, 5))
        axes[0].plot(t, result["free_y_mid"], lw=0.8)
        axes[0].set_xlabel("time [s]")
        axes[0].set_ylabel("y at mid-depth [m]")
        axes[0].set_title("Free response (no drag, no damping, half-sine start)", fontsize=10)
        w, a = spectrum(t, result["free_y_mid"])
        keep = w <= 8 * (s.get("omega_n1_rad_s") or 0.2)
        axes[1].plot(w[keep], a[keep], lw=0.9)
        if s.get("omega_n1_rad_s"):
            axes[1].axvline(s["omega_n1_rad_s"], color="C3", ls="--", lw=0.8,
                            label=f"linearised ω_n1 = {s['omega_n1_rad_s']:.4f} rad/s")
        if s.get("omega_n1_fft_rad_s"):
            axes[1].axvline(s["omega_n1_fft_rad_s"], color="C2", ls=":", lw=1.2,
                            label=f"FFT peak = {s['omega_n1_fft_rad_s']:.4f} rad/s")
        axes[1].legend(fontsize=8)
        axes[1].set_xlabel("ω [rad/s]")
        axes[1].set_ylabel("amplitude [m]")
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        figs["free_response.png"] = fig
    return figs


def close(fig):
    plt.close(fig)


def mode_shapes_figure(result: dict, title: str = ""):
    """The lateral mode shapes against depth (``drilljax riser --modes``)."""
    shapes, modes = result["shapes"], result["modes"]
    lateral = modes[modes["kind"] == "lateral"]
    fig, ax = plt.subplots(figsize=(6.5, 7), constrained_layout=True)
    for k, row in enumerate(lateral.itertuples()):
        ax.plot(shapes[f"mode_{k + 1}"], shapes["depth_m"], marker="o", ms=2.5, lw=1.2,
                label=f"mode {row.mode}: ω = {row.omega_rad_s:.4g} rad/s (T = {row.period_s:.4g} s)")
    ax.axvline(0, color="k", lw=0.6)
    ax.invert_yaxis()
    ax.set_xlabel("lateral displacement y_G (scaled to a largest |y_G| of 1) [-]")
    ax.set_ylabel("depth along the riser [m]")
    n = result["summary"]["segments"]
    ax.set_title(f"{title}\nlateral modes of the linearisation about the static state ({n} segments)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2)
    ax.grid(alpha=0.3)
    return fig
