"""One riser run: linear modes, the time integration, the free-response check, outputs (SPEC §8)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from drilljax.riser._model import (
    RiserParams,
    derive,
    lateral_at,
    lateral_mode_shapes,
    linear_modes,
    static_state,
    stresses_at,
)
from drilljax.riser._solve import solve_in_chunks

FREE_AMPLITUDE_M = 0.5


class RiserError(RuntimeError):
    """The integration failed (step budget, Newton not converged, non-finite state)."""


def half_sine_initial(p: RiserParams, n: int, amplitude_m: float = FREE_AMPLITUDE_M) -> jnp.ndarray:
    """Deviation state of a half-sine lateral shape, at rest (free response).

    The joints sit on y = a sin(π x/d) and each rigid segment spans two of them; the
    segments are lifted to keep every axial gap at its static value. So no spring but the
    bending ones starts off its static deformation, and mode 1 carries nearly all of it.
    """
    l = p.water_depth_m / n
    joints = amplitude_m * jnp.sin(math.pi * jnp.arange(n + 1) / n)
    th = jnp.arcsin((joints[1:] - joints[:-1]) / l)
    y = 0.5 * (joints[1:] + joints[:-1])
    short = l * (1 - jnp.cos(th))  # how much shorter each segment is in x
    below = jnp.cumsum(short[::-1])[::-1] - short  # the segments under segment i
    dx = -(below + 0.5 * short)
    return jnp.concatenate([dx, y, th, jnp.zeros(3 * n)])


def free_params(p: RiserParams) -> RiserParams:
    """No drag, no damping, still water: what the free response runs with."""
    return p._replace(drag_coefficient=0.0, damping_ratio=0.0, wave_height_m=0.0, current_slope_1_s=0.0)


def spectrum(t: np.ndarray, signal: np.ndarray, pad: int = 16):
    """One-sided amplitude spectrum (Hann window, mean removed, zero-padded): (ω [rad/s], amplitude)."""
    x = np.asarray(signal, float) - np.mean(signal)
    w = np.hanning(x.size)
    nfft = pad * x.size
    amp = np.abs(np.fft.rfft(x * w, nfft)) * 2 / w.sum()
    dt = float(t[1] - t[0])
    return 2 * np.pi * np.fft.rfftfreq(nfft, dt), amp


# The free response's FFT peak cross-checks ω_n1 only over several periods (its bins are 2 pi / T apart).
FREE_RESPONSE_MIN_PERIODS = 5


def peak_frequency(t: np.ndarray, signal: np.ndarray) -> float:
    """ω of the spectrum's highest peak, refined by a parabola through its three bins [rad/s]."""
    omega, amp = spectrum(t, signal)
    k = int(np.argmax(amp[1:])) + 1
    if 1 <= k < amp.size - 1:
        a, b, c = np.log(amp[k - 1: k + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) != 0 else 0.0
        return float(omega[k] + shift * (omega[1] - omega[0]))
    return float(omega[k])


def _post(p: RiserParams, n: int, depth_m: float, q):
    """Per sample: y at segment centres, y and stresses at depth_m, axial stress at centres."""
    centres = (jnp.arange(n) + 0.5) * p.water_depth_m / n

    def one(qk):
        y_c = qk[n: 2 * n]
        axial_c = jax.vmap(lambda x: stresses_at(qk, x, p, n)[0])(centres)
        y_d = lateral_at(qk, depth_m, p, n)
        return y_c, axial_c, y_d, jnp.stack(stresses_at(qk, depth_m, p, n))

    return jax.vmap(one)(q)


_post_jit = jax.jit(_post, static_argnums=(1,))


def simulate_riser(config, *, progress: bool = False) -> dict:
    """Run a validated RiserConfig; return a dict of NumPy arrays and the summary (no files)."""
    p, n, settings, depth = config.params, config.segments, config.settings, config.depth_m
    modes = linear_modes(p, n)
    omega_n1 = float(modes.omega_lateral_rad_s[0])
    started = time.perf_counter()
    # In chunks of simulated time: a signal then stops the run between two compiled calls, cleanly
    # (one call of the whole run held SIGTERM off for its length and could crash on exit).
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=settings.duration_s, desc="riser", unit=" s simulated", unit_scale=False,
                   bar_format="{desc}: {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}]")

    def advance(t_end):
        if bar is not None:
            bar.update(t_end - bar.n)

    try:
        sol = solve_in_chunks(p, n, settings, jnp.zeros(6 * n), on_chunk=advance)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - started
    q, t = np.asarray(sol.q), np.asarray(sol.t)
    if not bool(sol.ok) or not np.all(np.isfinite(q)):
        bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
        when = f"non-finite from t = {t[bad[0]]:.4g} s" if bad.size else "it did not reach the end"
        raise RiserError(f"the {settings.solver} integration failed ({when}; steps {int(sol.steps)}, "
                         f"budget numerics.max_steps = {settings.max_steps}); try smaller numerics.rtol/step_s "
                         "or a larger numerics.max_steps")
    y_c, axial_c, y_d, st = (np.asarray(a) for a in _post_jit(p, n, depth, sol.q))
    axial_d, smax_d, smin_d, shear_d = st.T
    l = p.water_depth_m / n
    centres = (np.arange(n) + 0.5) * l
    th = q[:, 2 * n:]
    y_joints = np.concatenate([y_c - 0.5 * l * np.sin(th), (y_c + 0.5 * l * np.sin(th))[:, -1:]], axis=1)
    out = {"t": t, "centres_m": centres, "y_centres": y_c, "axial_centres": axial_c, "y_depth": y_d,
           "axial_depth": axial_d, "smax_depth": smax_d, "smin_depth": smin_d, "shear_depth": shear_d,
           "joints_m": np.arange(n + 1) * l, "y_joints": y_joints,
           "top_axial_m": q[:, 0] - float(static_state(p, n)[0])}

    omega_fft = None
    if config.free_response:
        free = solve_in_chunks(free_params(p), n, settings, half_sine_initial(p, n))
        y_mid = np.asarray(jax.vmap(lambda qk: lateral_at(qk, p.water_depth_m / 2, p, n))(free.q))
        if bool(free.ok) and np.all(np.isfinite(y_mid)):
            omega_fft = peak_frequency(t, y_mid)
            out["free_y_mid"] = y_mid
    omega_stress, amp_stress = spectrum(t, smax_d)
    out["stress_spectrum"] = (omega_stress, amp_stress)

    c = derive(p, n)
    summary = {
        "omega_n1_rad_s": omega_n1 if math.isfinite(omega_n1) else None,
        "omega_n1_fft_rad_s": omega_fft,
        "omega_n1_fft_relative_difference": (omega_fft / omega_n1 - 1) if omega_fft and math.isfinite(omega_n1)
        else None,
        "omega_axial1_rad_s": float(modes.omega_axial_rad_s[0]),
        "depth_m": depth,
        "max_lateral_displacement_m": float(np.max(np.abs(y_d))),
        "max_normal_stress_pa": float(np.max(smax_d)),
        "min_normal_stress_pa": float(np.min(smin_d)),
        "mean_axial_stress_pa": float(np.mean(axial_d)),
        "max_shear_stress_pa": float(np.max(np.abs(shear_d))),
        "stress_fft_peak_rad_s": float(omega_stress[1:][np.argmax(amp_stress[1:])]),
        "top_tension_factor": float(p.top_tension_factor),
        "top_tension_n": float(c.top_tension_n),
        "top_axial_stress_pa": float(c.top_tension_n / c.area_pipe_m2),
        "bottom_tension_n": float(c.top_tension_n - n * (c.weight_n - c.buoyancy_n)),
        "segments": n,
        "duration_s": settings.duration_s,
        "solver": settings.solver,
        "solver_steps": int(sol.steps),
        "solver_rejected_steps": int(sol.rejected),
        "solve_wall_s": wall,
        "max_lateral_displacement_by_depth": [
            {"depth_m": float(x), "max_lateral_displacement_m": float(v)}
            for x, v in zip(centres, np.max(np.abs(y_c), axis=0))],
    }
    if not math.isfinite(omega_n1):
        summary["warning"] = "the static state is buckled (a lateral eigenvalue is negative): no ω_n1"
    elif config.free_response and omega_fft is not None:
        periods = settings.duration_s * omega_n1 / (2 * np.pi)
        if periods < FREE_RESPONSE_MIN_PERIODS:
            # The FFT's bins are 2 pi / T apart: below a few periods its peak is set by the window, not ω_n1.
            summary["warning"] = (
                f"the free response spans {periods:.2g} periods of ω_n1 = {omega_n1:.4g} rad/s (numerics.duration_s "
                f"= {settings.duration_s:g} s): its FFT peak ({omega_fft:.4g} rad/s, bins "
                f"{2 * np.pi / settings.duration_s:.3g} rad/s apart) is no cross-check below "
                f"{FREE_RESPONSE_MIN_PERIODS} periods; give numerics.duration_s >= "
                f"{FREE_RESPONSE_MIN_PERIODS * 2 * np.pi / omega_n1:.0f} s")
    out["summary"] = summary
    return out


def timeseries_frame(result: dict):
    import pandas as pd

    cols = {"time_s": result["t"]}
    for i, x in enumerate(result["centres_m"]):
        cols[f"y_m_at_{x:.1f}m"] = result["y_centres"][:, i]
    for i, x in enumerate(result["centres_m"]):
        cols[f"axial_stress_pa_at_{x:.1f}m"] = result["axial_centres"][:, i]
    d = result["summary"]["depth_m"]
    cols[f"y_m_at_depth_{d:g}m"] = result["y_depth"]
    cols["normal_stress_max_pa_at_depth"] = result["smax_depth"]
    cols["normal_stress_min_pa_at_depth"] = result["smin_depth"]
    cols["shear_stress_pa_at_depth"] = result["shear_depth"]
    cols["top_axial_displacement_m"] = result["top_axial_m"]
    return pd.DataFrame(cols)


PLOTS = ("axial_stress.png", "lateral_displacement.png", "shape.png", "stress_at_depth.png", "stress_fft.png")


def write_outputs(result: dict, out_dir: Path, title: str = "") -> list[str]:
    """timeseries.csv, summary.json and the plots, as a set (drilljax.outputs.output_set)."""
    from drilljax import outputs
    from drilljax.riser import _plots

    names = ["timeseries.csv", "summary.json", *PLOTS]
    figures = _plots.figures(result, title)
    if "free_y_mid" in result:
        names.append("free_response.png")
    with outputs.output_set(out_dir) as tmp:
        outputs.write_csv(tmp / "timeseries.csv", timeseries_frame(result))
        outputs.write_json(tmp / "summary.json", result["summary"])
        for name, fig in figures.items():
            outputs.save_figure(tmp / name, fig)
            _plots.close(fig)
    return names


def run_riser(config, out_dir, *, quiet: bool = False, title: str = "") -> dict:
    """Simulate, then write every output into out_dir (nothing is written if the run fails)."""
    result = simulate_riser(config, progress=not quiet)
    write_outputs(result, Path(out_dir), title or (str(config.source) if config.source else "riser"))
    if result["summary"].get("warning"):
        import warnings

        warnings.warn(result["summary"]["warning"], RuntimeWarning, stacklevel=2)
    return result["summary"]


def riser_modes(config, count: int = 5) -> dict:
    """The first ``count`` lateral and axial natural frequencies of the model linearised about its static
    state, and the lateral mode shapes, without a time integration (``drilljax riser --modes``): a dict of
    ``modes`` (a DataFrame: mode, kind, omega_rad_s, frequency_hz, period_s), ``shapes`` (a DataFrame:
    depth_m and y_G of each lateral mode, scaled to a largest |y_G| of 1) and ``summary``."""
    import pandas as pd

    p, n = config.params, config.segments
    started = time.perf_counter()
    omega_y, shapes = (np.asarray(a) for a in lateral_mode_shapes(p, n))
    omega_x = np.asarray(linear_modes(p, n).omega_axial_rad_s)
    wall = time.perf_counter() - started
    count = int(min(count, n))
    rows = [{"mode": k + 1, "kind": kind, "omega_rad_s": float(w),
             "frequency_hz": float(w) / (2 * np.pi), "period_s": 2 * np.pi / float(w) if w > 0 else None}
            for kind, omegas in (("lateral", omega_y), ("axial", omega_x)) for k, w in enumerate(omegas[:count])]
    centres = (np.arange(n) + 0.5) * p.water_depth_m / n
    frame = pd.DataFrame({"depth_m": centres, **{f"mode_{k + 1}": shapes[k] for k in range(count)}})
    finite = np.isfinite(omega_y[:count])
    summary = {"omega_n1_rad_s": float(omega_y[0]) if finite[0] else None,
               "omega_n2_rad_s": float(omega_y[1]) if count > 1 and finite[1] else None,
               "omega_axial1_rad_s": float(omega_x[0]), "segments": n, "modes": count,
               "top_tension_factor": float(p.top_tension_factor), "modes_wall_s": wall}
    if not finite[0]:
        summary["warning"] = "the static state is buckled (a lateral eigenvalue is negative): no ω_n1"
    return {"modes": pd.DataFrame(rows), "shapes": frame, "summary": summary}


def run_riser_modes(config, out_dir, *, count: int = 5, title: str = "") -> dict:
    """:func:`riser_modes`, written as a set: modes.csv, mode_shapes.csv, summary.json and modes.png."""
    from drilljax import outputs
    from drilljax.riser import _plots

    result = riser_modes(config, count)
    fig = _plots.mode_shapes_figure(result, title or (str(config.source) if config.source else "riser"))
    with outputs.output_set(Path(out_dir)) as tmp:
        outputs.write_csv(tmp / "modes.csv", result["modes"])
        outputs.write_csv(tmp / "mode_shapes.csv", result["shapes"])
        outputs.write_json(tmp / "summary.json", result["summary"])
        outputs.save_figure(tmp / "modes.png", fig)
    _plots.close(fig)
    if result["summary"].get("warning"):
        import warnings

        warnings.warn(result["summary"]["warning"], RuntimeWarning, stacklevel=2)
    return result["summary"]
