"""Figures 5.15-5.20: bit axial displacement, eq. 5.6 detrending, FFT for the three tools, rotor unbalance.

Simulation (Figs. 5.15-5.17): the lab rig at Table 5.7's 2127.37 N, 135 psi, 24.602 rad/s row
(Omega_o/2 pi = 3.92 Hz, the "minimum frequency related to the angular velocity" of §5.4.2)
and, for comparison, the 1894.302 N, 120 psi, 24.874 rad/s row; tools single strong, double
strong and rigid; steady start; both semantics. Sampled at 1 kHz like the DAQ; the first 10 s
(the vibration grows from the 1 % kick) are discarded and the FFT is taken over the next 5 s,
so the resolution is 1/5 s = 0.2 Hz (the thesis's "maximum resolution"). U_vib = t ROP_avg - U
(eq. 5.6, ``axial_vibration``).

Unbalance (Figs. 5.18-5.20): the thesis's measured spectra peak at 1x, 2x and 3x Omega, also
off bottom (rotor unbalance). The records are not printed; the synthetic unbalance model of
``identification.synthetic.SensorNoise`` is used (1x, 2x, 3x Omega in its 30:12:6 ratio, random
phases, plus the position-sensor noise), scaled so that the 1x peak is ten times the simulated
double-strong peak as the thesis reports (its default 30 um is below our simulated peak): an
off-bottom record (unbalance + noise only, Fig. 5.19), an on-bottom record (the simulated
double-strong U_vib + unbalance + noise, Fig. 5.18b) and two ways of removing the unbalance
(Fig. 5.20): the on-bottom amplitude spectrum minus the off-bottom one (clipped at 0), and a
least-squares fit of 1x/2x/3x Omega subtracted in time.

Writes results/fig5_15_20_summary.csv (peaks, resolution, harmonics per case),
results/fig5_15_16_displacement.csv, results/fig5_17_20_spectra.csv and
results/fig5_15_16_axial_displacement.png, fig5_17_fft_simulated.png, fig5_18_20_unbalance.png.

    python experiments/fig5_15_20_frequency.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from drilljax import TOOL_CONSTANTS, amplitude_spectrum, axial_vibration
from experiments import common
from identification.synthetic import SensorNoise

TOOLS = ("single-strong", "double-strong", "rigid")
ROWS = ((2127.37, 135.0, 24.602), (1894.302, 120.0, 24.874))
MIN_HZ = 1.0
THESIS_FUNDAMENTAL_HZ, THESIS_RESOLUTION_HZ = 3.92, 0.2  # §5.4.2
SETTLE_S = 10.0  # the axial vibration grows from the 1 % kick for several seconds (fig5_11_14_duration.csv)


def peak(freq, amp, lo=MIN_HZ, hi=np.inf):
    m = (freq >= lo) & (freq <= hi)
    k = int(np.argmax(np.where(m, amp, -np.inf)))
    return float(freq[k]), float(amp[k])


def at(freq, amp, f0):
    """Amplitude of the bin nearest f0 and of its neighbours (the largest of the three)."""
    k = int(np.argmin(np.abs(freq - f0)))
    return float(amp[max(k - 1, 0):k + 2].max())


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("fig5_15_20_frequency", args)
    common.style()
    settle, record = (0.5, 1.0) if run.quick else (SETTLE_S, 5.0)
    duration = settle + record
    weights = np.repeat([r[0] for r in ROWS], len(TOOLS))
    bhps = np.repeat([r[1] for r in ROWS], len(TOOLS))
    omegas = np.repeat([r[2] for r in ROWS], len(TOOLS))
    ks = np.tile([TOOL_CONSTANTS[t][0] for t in TOOLS], len(ROWS))
    tools = list(TOOLS) * len(ROWS)

    rows, spectra, keep = [], {}, {}
    for sem in common.SEMANTICS:
        cfg = common.config("lab-rigid", {"numerics.duration_s": duration, "contact.depth_of_cut": sem,
                                          "numerics.save_every": 100, "analysis.window_start_s": settle})
        dt_sample = cfg.settings.save_every * cfg.dt_s
        tr = common.run_batch(cfg, len(tools), tool_stiffness_n_m=ks, applied_weight_n=weights, bhp_psi=bhps,
                              omega_rad_s=omegas)
        for i, tool in enumerate(tools):
            m = common.member(tr, i)
            w = m.t >= settle - 1e-12
            t, u = m.t[w], m.u[w]
            vib = axial_vibration(t, u)
            freq, amp = amplitude_spectrum(vib, dt_sample)
            f1 = omegas[i] / (2 * np.pi)
            fd, ad = peak(freq, amp)
            row = {"case": "simulated", "tool": tool, "semantics": sem, "total_applied_weight_n": weights[i],
                   "bhp_psi": bhps[i], "omega_rad_s": omegas[i], "one_x_hz": f1, "two_x_hz": 2 * f1,
                   "record_s": float(t[-1] - t[0] + dt_sample), "sample_rate_hz": 1 / dt_sample,
                   "resolution_hz": float(freq[1] - freq[0]), "dominant_hz": fd, "dominant_amplitude_um": ad * 1e6,
                   "dominant_over_two_x": fd / (2 * f1),
                   "dominant_minus_two_x_hz": fd - 2 * f1,
                   "vib_rms_um": float(np.sqrt(np.mean(vib**2)) * 1e6),
                   "bit_bounce_fraction": float(m.summary.bit_bounce_fraction),
                   "rop_mm_s": float(m.summary.rop_m_s) * 1e3}
            for k in (1, 2, 3, 4, 6):
                row[f"amp_{k}x_um"] = at(freq, amp, k * f1) * 1e6
            rows.append(row)
            spectra[(tool, sem, weights[i])] = (freq, amp)
            keep[(tool, sem, weights[i])] = (t, u, vib)

    # ---- rotor unbalance (synthetic): off bottom, on bottom, and on minus off
    noise = SensorNoise()
    rng = np.random.default_rng(0)
    w0, _, om0 = ROWS[0]
    t, u, vib = keep[("double-strong", "surface", w0)]
    dt_sample = float(t[1] - t[0])
    sensor = np.hypot(noise.head_position_m, noise.tool_deflection_m)

    # The thesis: the measured main peak (1x) is "ten times greater than those observed in
    # simulations". SensorNoise's 30:12:6 um is kept as the shape and scaled so that the 1x
    # amplitude is ten times the simulated double-strong peak; the default scale is reported.
    f_sim, a_sim = spectra[("double-strong", "surface", w0)]
    sim_peak = peak(f_sim, a_sim)[1]
    scale = 10.0 * sim_peak / noise.unbalance_m[0]
    amplitudes = [scale * a for a in noise.unbalance_m]

    def unbalance(tt):
        return sum(a * np.sin((k + 1) * om0 * tt + rng.uniform(0, 2 * np.pi)) for k, a in enumerate(amplitudes))

    off = unbalance(t) + rng.normal(0, sensor, t.size)
    on = vib + unbalance(t) + rng.normal(0, sensor, t.size)
    f_off, a_off = amplitude_spectrum(off, dt_sample)
    f_on, a_on = amplitude_spectrum(on, dt_sample)
    a_clean = np.clip(a_on - a_off, 0.0, None)
    # Synchronous removal: least-squares fit of 1x, 2x, 3x Omega (the rig knows its rotation
    # from the grooved disc) subtracted in the time domain.
    basis = np.column_stack([np.ones_like(t)] + [f(k * om0 * t) for k in (1, 2, 3) for f in (np.cos, np.sin)])
    coef, *_ = np.linalg.lstsq(basis, on, rcond=None)
    f_sync, a_sync = amplitude_spectrum(on - basis @ coef, dt_sample)
    f1 = om0 / (2 * np.pi)
    for case, (ff, aa) in (("off-bottom unbalance (Fig. 5.19)", (f_off, a_off)),
                           ("on-bottom + unbalance (Fig. 5.18b)", (f_on, a_on)),
                           ("on-bottom minus off-bottom spectrum (Fig. 5.20)", (f_on, a_clean)),
                           ("on-bottom, 1x/2x/3x fitted out (Fig. 5.20)", (f_sync, a_sync))):
        fd, ad = peak(ff, aa)
        row = {"case": case, "tool": "double-strong", "semantics": "surface", "total_applied_weight_n": w0,
               "bhp_psi": ROWS[0][1], "omega_rad_s": om0, "one_x_hz": f1, "two_x_hz": 2 * f1,
               "record_s": float(t[-1] - t[0] + dt_sample), "sample_rate_hz": 1 / dt_sample,
               "resolution_hz": float(ff[1] - ff[0]), "dominant_hz": fd, "dominant_amplitude_um": ad * 1e6,
               "dominant_over_two_x": fd / (2 * f1), "dominant_minus_two_x_hz": fd - 2 * f1,
               "dominant_over_simulated_peak": ad / sim_peak,
               "unbalance_1x_2x_3x_um": "/".join(f"{a * 1e6:.4g}" for a in amplitudes),
               "default_sensornoise_1x_over_simulated_peak": noise.unbalance_m[0] / sim_peak}
        for k in (1, 2, 3, 4, 6):
            row[f"amp_{k}x_um"] = at(ff, aa, k * f1) * 1e6
        rows.append(row)
    summary = pd.DataFrame(rows)
    # §5.4.2's printed numbers: the 3.92 Hz fundamental, the 0.2 Hz resolution, the peak at 2x Omega.
    summary["thesis_fundamental_hz"] = THESIS_FUNDAMENTAL_HZ
    summary["pct_one_x_vs_thesis_fundamental"] = common.pct(summary.one_x_hz, THESIS_FUNDAMENTAL_HZ)
    summary["thesis_resolution_hz"] = THESIS_RESOLUTION_HZ
    summary["pct_resolution_vs_thesis"] = common.pct(summary.resolution_hz, THESIS_RESOLUTION_HZ)
    summary["pct_dominant_vs_two_x"] = common.pct(summary.dominant_hz, summary.two_x_hz)
    summary["dominant_minus_two_x_in_bins"] = summary.dominant_minus_two_x_hz / summary.resolution_hz
    run.csv("fig5_15_20_summary.csv", summary)

    t, u, vib = keep[("single-strong", "surface", w0)]
    run.csv("fig5_15_16_displacement.csv", pd.DataFrame({"time_s": t, "u_m": u, "u_vib_m": vib}))
    frames = [pd.DataFrame({"case": "simulated", "tool": tool, "semantics": sem, "total_applied_weight_n": w,
                            "frequency_hz": ff, "amplitude_m": aa}) for (tool, sem, w), (ff, aa) in spectra.items()]
    for case, aa in (("off-bottom", a_off), ("on-bottom+unbalance", a_on), ("on-minus-off", a_clean),
                     ("on-harmonics-fitted-out", a_sync)):
        frames.append(pd.DataFrame({"case": case, "tool": "double-strong", "semantics": "surface",
                                    "total_applied_weight_n": w0, "frequency_hz": f_on, "amplitude_m": aa}))
    spec = pd.concat(frames, ignore_index=True)
    run.csv("fig5_17_20_spectra.csv", spec[spec.frequency_hz <= 100.0])

    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    axes[0].plot(t, u * 1e3, lw=0.8)
    axes[0].set_ylabel("Bit axial displacement U (mm)")
    common.panel_label(axes[0], "Fig. 5.15")
    axes[1].plot(t, vib * 1e6, lw=0.6)
    axes[1].set_ylabel(r"$U_{vib}$ = t ROP$_{avg}$ − U (µm)")
    axes[1].set_xlabel("Time (s)")
    common.panel_label(axes[1], "Fig. 5.16")
    fig.suptitle(f"Single strong tool, {w0:g} N, {ROWS[0][1]:g} psi, {om0:g} rad/s (surface)")
    run.png("fig5_15_16_axial_displacement.png", fig)

    fmax = 50.0
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for ax, tool, label in zip(axes, TOOLS, "abc"):
        for sem in common.SEMANTICS:
            ff, aa = spectra[(tool, sem, w0)]
            m = ff <= fmax
            ax.plot(ff[m], aa[m] * 1e6, common.LINESTYLES[sem], lw=0.8, label=sem, zorder=common.ZORDER[sem])
        for k in range(1, int(fmax / f1) + 1):
            ax.axvline(k * f1, color="0.7", lw=0.5, ls=":", zorder=0)
        ax.axvline(2 * f1, color="C3", lw=0.7, ls=":", label=r"$2\Omega_o/2\pi$")
        ax.set_ylabel("Amplitude (µm)")
        common.panel_label(ax, f"({label}) {tool}")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("Frequency (Hz)")
    fig.suptitle(f"Fig. 5.17: FFT of the simulated bit axial vibration (0.2 Hz resolution; dotted: multiples of "
                 f"{f1:.2f} Hz)")
    run.png("fig5_17_fft_simulated.png", fig)

    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    m = f_on <= fmax
    for ax, aa, title in ((axes[0], a_on, "Fig. 5.18b analogue: double strong on bottom + rotor unbalance"),
                          (axes[1], a_off, "Fig. 5.19 analogue: off bottom (unbalance and sensor noise only)"),
                          (axes[2], a_sync, "Fig. 5.20 analogue: unbalance removed")):
        ax.plot(f_on[m], aa[m] * 1e6, lw=0.8, color="C0",
                label="1x/2x/3x fitted out" if aa is a_sync else "synthetic record")
        for k in range(1, int(fmax / f1) + 1):
            ax.axvline(k * f1, color="0.7", lw=0.5, ls=":", zorder=0)
        ax.set_ylabel("Amplitude (µm)")
        ax.set_title(title, fontsize=9)
    axes[2].plot(f_on[m], a_clean[m] * 1e6, ":", lw=0.8, color="C2", label="on-bottom minus off-bottom spectrum")
    ms = f_sim <= fmax
    axes[2].plot(f_sim[ms], a_sim[ms] * 1e6, "--", color="C1", lw=0.8, label="simulation alone (Fig. 5.17b)")
    axes[2].legend(loc="upper right")
    axes[-1].set_xlabel("Frequency (Hz)")
    fig.tight_layout()
    run.png("fig5_18_20_unbalance.png", fig)

    print(common.markdown_table(summary[["case", "tool", "semantics", "total_applied_weight_n", "one_x_hz", "two_x_hz",
                                         "resolution_hz", "dominant_hz", "dominant_amplitude_um",
                                         "dominant_minus_two_x_hz", "amp_1x_um", "amp_2x_um", "bit_bounce_fraction"]]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
