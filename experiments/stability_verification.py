"""Linear stability against simulation: the rightmost root beside a small kick's transient (issue 32).

For each operating point, the rightmost characteristic root (``drilljax.stability.rightmost_root``)
and the spectral reference's next roots are computed, then the nonlinear simulator is run from
steady drilling with a kick of 1e-7 (explicit Euler at a step small enough that its own growth
error, about w^2 dt/2 for a mode of frequency w, is below 0.5 % of the rate measured). The kick's
transient is band-passed about the root's frequency (half the distance to the next root of the
spectrum on either side), its envelope and phase taken from the analytic signal, and a straight
line fitted to log-envelope and to phase over the window where that mode dominates and the motion
is still linear (amplitude below 1e-3 of the steady value). Growth rate and frequency are the two
slopes.

Also writes the roots' convergence with the collocation order (the spectral method against the
Newton refinement), and, with ``--speed``, the cost of a 256 x 256 grid beside a simulated map.

    python experiments/stability_verification.py [--quick] [--speed]

Writes results/stability_verification.{csv,md}, results/stability_convergence.csv and
results/stability_transients.png (and results/stability_speed.json with --speed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

import drilljax as dj
from drilljax.stability import MODES, linearise, rightmost_root, spectral_roots

RESULTS = Path(__file__).resolve().parents[1] / "results"

# (label, preset, overrides, signal, simulated seconds, dt [s])
POINTS = (
    ("field Table 4.1 sim 1 (63.8 rad/s)", "table4.1-sim1", {}, "omega", 400.0, 2e-6),
    ("field Table 4.1 sim 2 (21.3 rad/s)", "table4.1-sim2", {}, "omega", 400.0, 2e-6),
    ("field Table 4.1 sim 3 (19.2 rad/s)", "table4.1-sim3", {}, "omega", 30.0, 1e-6),
    ("field sim 3 at 12 rad/s", "table4.1-sim3", {"operation.omega_rad_s": 12.0}, "omega", 3.0, 1e-6),
    ("lab rigid tool (Table 5.2)", "lab-rigid", {}, "v", 1.2, 1e-7),
    ("lab single strong (Table 5.2)", "lab-single-strong", {}, "v", 3.0, 1e-7),
    ("lab single strong, seal 3e4 N s/m", "lab-single-strong", {"rig.seal_ns_m": 3e4}, "v", 6.0, 2e-7),
    ("lab single strong, seal 1e5 N s/m", "lab-single-strong", {"rig.seal_ns_m": 1e5}, "v", 2.0, 2e-7),
)
KICK = 1e-7  # where the root grows: room for many e-folds before the motion leaves the linear range
STABLE_KICK = 3e-3  # where it decays or grows slowly: far above the round-off floor (a 1e-4 kick on the lab
# rig's decaying modes met it and biased the rate by 2-3 %), still in the linear range
WINDOW_PERIODS = 3  # the averaging window, in beat periods with the nearest other root
LINEAR_LIMIT = 1e-3  # relative amplitude above which the fit window ends


def _demodulate(signal, dt, omega, width):
    """The complex amplitude of ``signal`` about the frequency ``omega``: x(t) exp(-i omega t), averaged
    by a triangular window of total length 2 * width [s] (local, unlike an FFT band-pass, so a growing
    transient's end does not leak into its start; its nulls at multiples of 2 pi/width in frequency
    take out the neighbouring roots)."""
    t = np.arange(signal.size) * dt
    shifted = signal * np.exp(-1j * omega * t)
    half = max(1, int(round(width / dt)))
    box = np.ones(half) / half
    tri = np.convolve(box, box)
    return np.convolve(shifted, tri, mode="same"), tri.size // 2


def measure(label, preset, overrides, signal, duration, dt, quick=False):
    config = dj.load_config({"preset": preset}, [f"{k}={v}" for k, v in overrides.items()])
    lin = linearise(config.params, config.settings)
    root = rightmost_root(lin)
    lam = complex(float(root.growth_rate_1_s), float(root.frequency_rad_s))
    spectrum = np.asarray(spectral_roots(lin, 300))
    spectrum = spectrum[np.isfinite(spectrum) & (spectrum.imag >= 0)]
    others = spectrum[np.abs(spectrum - lam) > 1e-6 * abs(lam)]
    # the roots still alive beside this one in the fit window (5 1/s or less below it) set the averaging
    alive = others[others.real > lam.real - 5.0]
    if alive.size:
        nearest = alive[np.argmin(np.abs(alive.imag - lam.imag))]
        gap = max(abs(nearest.imag - lam.imag), 0.2 * lam.imag)
    else:
        gap = 0.5 * lam.imag
    gap = min(gap, 2 * lam.imag)  # the real signal's image at -Im lam lands 2 Im lam away after demodulation
    second = others[np.argmax(others.real)]
    if quick:
        duration = min(duration, 0.5)
        dt = max(dt, 1e-6)
    save_every = max(1, int(round(min(2 * np.pi / lam.imag / 40, 1e-3) / dt)))
    run = config.replace({"numerics.dt_s": dt, "numerics.duration_s": duration, "numerics.save_every": save_every,
                          # a kick that grows by less than e^5 in the run starts large, clear of round-off
                          "numerics.perturbation": KICK if lam.real * duration > 5 else STABLE_KICK,
                          "numerics.method": "euler",
                          "analysis.window_start_s": 0.0})
    t0 = time.perf_counter()
    traj = dj.simulate(run.params, run.settings)
    seconds = time.perf_counter() - t0
    t = np.asarray(traj.t)
    steady = float(config.params.omega_rad_s) if signal == "omega" else float(lin.rop_m_s)
    x = np.asarray(getattr(traj, signal)) - steady
    # the linear range: up to the first sample where the motion reaches LINEAR_LIMIT of the steady value
    kick = float(run.params.perturbation)
    beyond = np.flatnonzero(np.abs(x) >= max(LINEAR_LIMIT, 3 * kick) * abs(steady))
    n = int(beyond[0]) if beyond.size else t.size
    z, edge = _demodulate(x[:n], t[1] - t[0], lam.imag, WINDOW_PERIODS * 2 * np.pi / gap)
    amp = np.abs(z)
    # fit window: after the start's other modes have decayed (a fifth of the linear range), clear of the
    # averaging window's edges
    idx = np.arange(max(edge, n // 5), n - edge)
    if idx.size < 10:
        raise RuntimeError(f"{label}: no fit window (linear range {n} samples of {t.size}, averaging edge {edge}); "
                           "run longer or kick smaller")
    growth = np.polyfit(t[idx], np.log(amp[idx]), 1)[0]
    phase = np.unwrap(np.angle(z))
    freq = lam.imag + np.polyfit(t[idx], phase[idx], 1)[0]
    return {
        "point": label, "preset": preset, "overrides": json.dumps(overrides), "signal": signal,
        "root_growth_rate_1_s": lam.real, "root_frequency_rad_s": lam.imag, "mode": MODES[int(root.mode_code)],
        "next_root": f"{second.real:.4g}{second.imag:+.4g}j",
        "simulated_growth_rate_1_s": growth, "simulated_frequency_rad_s": abs(freq),
        "growth_error": (growth - lam.real) / abs(lam.real), "frequency_error": (abs(freq) - lam.imag) / lam.imag,
        "dt_s": dt, "duration_s": duration, "fit_from_s": t[idx[0]], "fit_to_s": t[idx[-1]],
        "euler_growth_bias_1_s": lam.imag**2 * dt / 2, "simulation_s": seconds,
        "_t": t, "_x": x, "_amp": amp, "_idx": idx,
    }


def convergence(orders=(10, 20, 40, 80, 160, 320)):
    rows = []
    for preset in ("table4.1-sim3", "lab-single-strong", "lab-rigid"):
        config = dj.load_config({"preset": preset})
        lin = linearise(config.params, config.settings)
        root = rightmost_root(lin)
        lam = complex(float(root.growth_rate_1_s), float(root.frequency_rad_s))
        for order in orders:
            roots = np.asarray(spectral_roots(lin, order))
            roots = roots[np.isfinite(roots)]
            near = roots[np.argmin(np.abs(roots - lam))]
            rows.append({"preset": preset, "order": order, "delay_times_frequency": float(lin.delay_s) * lam.imag,
                         "rightmost_by_spectral": f"{roots[0].real:.10g}{roots[0].imag:+.10g}j",
                         "distance_to_newton_root": abs(near - lam) / abs(lam)})
    return rows


def speed():
    """256 x 256 grids of both variants (after compilation) beside the simulated map's cells per second."""
    out = {}
    for preset, keys in (("table4.1-sim1", ("operation.wob_n", (4e4, 1.6e5), "operation.omega_rad_s", (5.0, 60.0))),
                         ("lab-single-strong", ("operation.applied_weight_n", (1300.0, 2300.0),
                                                "operation.omega_rad_s", (10.0, 40.0)))):
        from drilljax.stability import stability_grid

        config = dj.load_config({"preset": preset})
        xk, xr, yk, yr = keys
        grid = lambda n: stability_grid(config, (xk, np.linspace(*xr, n)), (yk, np.linspace(*yr, n)))  # noqa: E731
        grid(256)  # compile (one chunk shape)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            grid(256)
            times.append(time.perf_counter() - t0)
        sim = config.replace({"numerics.duration_s": 2.0})
        t0 = time.perf_counter()
        dj.stability_map(sim, (xk, np.linspace(*xr, 4)), (yk, np.linspace(*yr, 4)), progress=False)
        t1 = time.perf_counter()
        dj.stability_map(sim, (xk, np.linspace(*xr, 4) * 1.01), (yk, np.linspace(*yr, 4)), progress=False)
        map_cell_s = (time.perf_counter() - t1) / 16 * (config.duration_s / 2.0)
        out[preset] = {"grid_256x256_median_s": float(np.median(times)), "grid_times_s": times,
                       "linear_cells_per_s": 65536 / float(np.median(times)),
                       "simulated_cells_per_s": 1 / map_cell_s,
                       "simulated_cell_duration_s": config.duration_s, "first_map_call_s": t1 - t0,
                       "ratio": 65536 / float(np.median(times)) * map_cell_s}
    return out


def plot(rows, path):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, (len(rows) + 1) // 2, figsize=(4 * ((len(rows) + 1) // 2), 6.5),
                             constrained_layout=True)
    for ax, r in zip(axes.ravel(), rows, strict=False):
        t, amp, idx = r["_t"], r["_amp"], r["_idx"]
        ax.semilogy(t, np.abs(r["_x"]), color="0.75", lw=0.5, label="|kick transient|")
        # the envelope over its fit window only: beyond it the average runs off the linear range's end
        ax.semilogy(t[idx], amp[idx], lw=1.5, label="demodulated envelope (fit window)")
        fit_t = t[idx]
        ax.semilogy(fit_t, amp[idx[0]] * np.exp(r["root_growth_rate_1_s"] * (fit_t - fit_t[0])), "k--", lw=1.2,
                    label=f"root: Re λ = {r['root_growth_rate_1_s']:.4g} 1/s")
        ax.set_title(f"{r['point']}\nsimulated {r['simulated_growth_rate_1_s']:.4g} 1/s "
                     f"({100 * r['growth_error']:+.2f} %)", fontsize=8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("|Ω − Ω_o| [rad/s]" if r["signal"] == "omega" else "|V − V0| [m/s]")
        ax.legend(fontsize=6)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="short runs at coarse steps (a smoke test)")
    parser.add_argument("--speed", action="store_true", help="also time 256 x 256 grids against a simulated map")
    parser.add_argument("--only", default="", help="only the points whose label contains this text")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import pandas as pd

    points = [p for p in (POINTS[2:3] + POINTS[5:6] if args.quick else POINTS) if args.only in p[0]]
    rows = [measure(*p, quick=args.quick) for p in points]
    table = pd.DataFrame([{k: v for k, v in r.items() if not k.startswith("_")} for r in rows])
    table.to_csv(out / "stability_verification.csv", index=False)
    conv = pd.DataFrame(convergence((10, 20, 40) if args.quick else (10, 20, 40, 80, 160, 320)))
    conv.to_csv(out / "stability_convergence.csv", index=False)
    plot(rows, out / "stability_transients.png")
    lines = ["# Linear stability against simulation (`experiments/stability_verification.py`)", "",
             "| point | mode | root Re λ [1/s] | simulated [1/s] | error | root Im λ [rad/s] | simulated | error | "
             "next root | dt [s] |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in table.itertuples():
        lines.append(f"| {r.point} | {r.mode} | {r.root_growth_rate_1_s:.5g} | {r.simulated_growth_rate_1_s:.5g} | "
                     f"{100 * r.growth_error:+.2f} % | {r.root_frequency_rad_s:.5g} | "
                     f"{r.simulated_frequency_rad_s:.5g} | {100 * r.frequency_error:+.3f} % | {r.next_root} | "
                     f"{r.dt_s:g} |")
    if args.speed:
        sp = speed()
        (out / "stability_speed.json").write_text(json.dumps(sp, indent=2))
        lines += ["", "| preset | 256 x 256 grid, median of 3 [s] | linear cells/s | simulated cells/s | ratio |",
                  "|---|---|---|---|---|"]
        for k, v in sp.items():
            lines.append(f"| {k} | {v['grid_256x256_median_s']:.2f} | {v['linear_cells_per_s']:.4g} | "
                         f"{v['simulated_cells_per_s']:.3g} ({v['simulated_cell_duration_s']:g} s per cell) | "
                         f"{v['ratio']:.3g} |")
    (out / "stability_verification.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(conv.to_string())


if __name__ == "__main__":
    main()
