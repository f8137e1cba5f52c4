"""Independent dt -> 0 reference of the variant-2 lab rig (SPEC §1-§3, §5), in numba.

Explicit Euler at a tiny step (dt <= 1e-7 s), written from SPEC §3 as one
``@njit`` loop. It serves two purposes:

* the dt -> 0 limit against which drilljax's stiff lab integrator is verified
  (SPEC §3: explicit Euler at dt <= 1e-7 s; at 1e-5 s it misses the mean ROP);
* a generator of "real-rig-like" lab records for identification studies: the
  ``"lab"`` start begins from a state unlike drilljax's exact steady start, and
  the sampled forces are averaged over each sample interval as a DAQ does.

Equations (SPEC §3, variant 2):

    J Omega'     = k_p phi + r_p (Omega_o - Omega) - TOB,   phi' = Omega_o - Omega,  theta' = Omega
    M_top V_top' = W_top - F_tool - R_rp V_top
    M_bot V'     = W_bot + F_tool - F_hyd - WOB - R_seal V
    F_tool = k_s x + R_d (V_top - V),   x' = V_top - V,   U' = V
    W_top = applied_weight_n - weight_bottom_n

Tool "none" (``rigid_coupling=True``): one mass M_top + M_bot,
(M_top + M_bot) V' = W_top + W_bot - F_hyd - WOB - (R_rp + R_seal) V, x = 0.

Bit-rock law SPEC §1 (overflow-free sigmoids), "surface" depth-of-cut semantics
(the rock surface at an angle only moves down). History: the angle-indexed ring of
SPEC §2 (the same layout as ``experiments/numba_ring.py``: K cells per blade
sector, scalars L, R, W, one write then one read per step).

It imports nothing from drilljax or identification: parameters come as a plain dict
keyed like ``drilljax.LabRigParams`` (``cfg.params._asdict()`` works); ``blades``
(default 2) and the hydraulic coefficients (defaults: SPEC §3) are optional keys.

Run ``python -m experiments.lab_reference`` for the convergence table of the three
verification cases (12 s, window 8-12 s, dt 1e-7 and 5e-8), written to
``results/lab_reference.csv``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

# Hydraulic force F_hyd = F_p + F_bhp (SPEC §3, thesis Fig. 5.10), in lbf * 4.44822 N/lbf.
# The thesis's Fig. 5.10 fits as SPEC §3 writes them; a params dict may carry drilljax's
# [hydraulics] coefficients (in N), which then replace them.
HYDRAULIC_DEFAULTS = {
    "pump_off_scale": 0.001, "pump_off_rate_per_gpm": 0.339,
    "bhp_a": 0.7, "bhp_b": -7.4, "bhp_c": 93.8, "bhp_scale": 0.001,
}
HYDRAULICS_KEYS_N = ("pump_off_force_n", "bhp_quadratic_n_per_psi2", "bhp_linear_n_per_psi", "bhp_constant_n")
LBF_N = 4.44822

#: Starts of ``reference_run``.
STARTS = ("steady", "lab")


# ----------------------------------------------------------------------------- plain-Python helpers

def hydraulic_force_n(p: dict) -> float:
    """F_hyd [N] from ``bhp_psi`` and ``flow_gpm`` (SPEC §3)."""
    h = {**HYDRAULIC_DEFAULTS, **{k: p[k] for k in HYDRAULIC_DEFAULTS if k in p}}
    q, pr = float(p["flow_gpm"]), float(p["bhp_psi"])
    if all(k in p for k in HYDRAULICS_KEYS_N):
        rate = float(p.get("pump_off_rate_per_gpm", h["pump_off_rate_per_gpm"]))
        return (float(p["pump_off_force_n"]) * math.exp(rate * q) + float(p["bhp_quadratic_n_per_psi2"]) * pr**2
                + float(p["bhp_linear_n_per_psi"]) * pr + float(p["bhp_constant_n"]))
    pump_off = h["pump_off_scale"] * math.exp(h["pump_off_rate_per_gpm"] * q) * LBF_N
    pressure = h["bhp_scale"] * (h["bhp_a"] * pr**2 + h["bhp_b"] * pr + h["bhp_c"]) * LBF_N
    return pump_off + pressure


def _s(x, c1, c2):
    """S(x) = 1/(1 + exp(c1 x + c2)) without overflow."""
    z = c1 * x + c2
    if z >= 0:
        e = math.exp(-z)
        return e / (1.0 + e)
    return 1.0 / (1.0 + math.exp(z))


def bit_rock(p: dict, d: float, omega: float, v: float):
    """(WOB [N], TOB [N m]) of SPEC §1 (plain Python, for the starts and tests)."""
    a, l_ = p["radius_m"], p["wearflat_length_m"]
    c1, c2 = p["c1"], p["c2"]
    hd, hw, hv = _s(d, c1, c2), _s(omega, c1, c2), _s(v, c1, c2)
    hw2 = math.tanh(p["c3"] * omega + p["c4"])
    cutting = p["epsilon_pa"] * a * d * hd * hw
    friction = a * l_ * p["sigma_pa"] * hv * hd
    return p["zeta"] * cutting + friction, 0.5 * a * cutting + 0.5 * a * p["gamma_mu"] * friction * hw2


def steady_depth_of_cut(p: dict, load_n: float, resistance_ns_m: float, newton_iterations: int = 12):
    """(d0, V0): WOB(d0, Omega_o, V0) + c V0 = load with V0 = d0 Omega_o/2 pi, sigmoids kept.

    Newton from the full-contact line d_lin = (load - a l sigma)/(zeta eps a + c Omega_o/2 pi),
    with the analytic derivative, a guarded slope and the iterate kept in [d/2, 2d];
    d0 = 0 where d_lin <= 0.
    """
    omega0 = p["omega_rad_s"]
    a, l_ = p["radius_m"], p["wearflat_length_m"]
    m1 = p["zeta"] * p["epsilon_pa"] * a
    b1 = a * l_ * p["sigma_pa"]
    feed = omega0 / (2.0 * math.pi)
    d_lin = (load_n - b1) / (m1 + resistance_ns_m * feed)
    if not d_lin > 0:
        return 0.0, 0.0
    c1, c2 = p["c1"], p["c2"]
    d = d_lin
    for _ in range(newton_iterations):
        wob, _ = bit_rock(p, d, omega0, d * feed)
        r = wob + resistance_ns_m * d * feed - load_n
        hd, hw, hv = _s(d, c1, c2), _s(omega0, c1, c2), _s(d * feed, c1, c2)
        dhd = -c1 * hd * (1.0 - hd)
        dhv = -c1 * feed * hv * (1.0 - hv)
        slope = m1 * hw * (hd + d * dhd) + b1 * (dhv * hd + hv * dhd) + resistance_ns_m * feed
        d_next = d - r / (slope if slope > 0 else m1)
        d = min(max(d_next, 0.5 * d), 2.0 * d)
    return d, d * feed


def _floats(p: dict) -> dict:
    out = {}
    for key, value in p.items():
        try:
            out[key] = float(value)
        except (TypeError, ValueError):
            continue
    return out


# ----------------------------------------------------------------------------- the loop

@njit(inline="always")
def _sig(z):
    """1/(1 + exp(z)); exactly 1.0 (as the formula rounds) for z < -38, where exp(z) < 2**-53."""
    if z < -38.0:
        return 1.0
    return 1.0 / (1.0 + math.exp(z))


@njit(inline="always")
def _tanh(y):
    """tanh(y); exactly +-1.0 (as libm rounds it) for |y| > 22."""
    if y > 22.0:
        return 1.0
    if y < -22.0:
        return -1.0
    return math.tanh(y)


@njit(cache=True, nogil=True)
def _run(consts, state, cells, ring, index, h, dt, n_steps, window_start, sample_every, rigid,
         sums, samples):
    """Explicit Euler, every state from the old one. Mutates state, cells, ring, sums, samples.

    state = [theta, omega, phi, u, v, v_top, x]; ring = [L, R, W]; samples rows:
    [omega, u, u + x, x, mean WOB, mean TOB] at t = j * sample_every * dt (forces
    averaged over the sample's steps). Window sums over steps i >= window_start use
    the state before step i, with t and u, x relative to the window start.
    Returns (kb, max |cells crossed in one step|, first non-finite step or -1, WOB at the window start).
    """
    (eps, zeta, sigma, gmu, a, l_, c1, c2, c3, c4, omega0, w_top, w_bot, f_hyd,
     m_top, m_bot, inertia, k_s, r_d, r_rp, r_seal, k_p, r_p, blades) = consts
    k = cells.shape[0]
    theta, omega, phi, u, v, vt, x = state[0], state[1], state[2], state[3], state[4], state[5], state[6]
    behind, ahead, written = ring[0], ring[1], ring[2]
    kb = index
    max_cross = 0
    bad_step = -1
    m_all = m_top + m_bot
    r_all = r_rp + r_seal
    b1 = a * l_ * sigma
    u_ref = 0.0
    x_ref = 0.0
    w_ref = 0.0
    # two-level sums (per block, then total) keep round-off small over 1e8 steps
    b_n = b_t = b_tt = b_u = b_tu = b_x = b_xx = b_tx = b_w = b_ww = b_tob = 0.0
    v_lo = sums[11]
    v_hi = sums[12]
    n_samples = samples.shape[0]
    acc_wob = 0.0
    acc_tob = 0.0
    j = 0  # current sample
    r = 0  # steps into it
    in_block = 0
    for i in range(n_steps):
        # depth of cut from the ring: U_prev linear in angle between L and R
        frac = theta / h - kb
        u_prev = behind + (ahead - behind) * frac
        d = blades * (u - u_prev)
        # bit-rock law, SPEC §1
        hd = _sig(c1 * d + c2)
        hw = _sig(c1 * omega + c2)
        hv = _sig(c1 * v + c2)
        hw2 = _tanh(c3 * omega + c4)
        cutting = eps * a * d * hd * hw
        friction = b1 * hv * hd
        wob = zeta * cutting + friction
        tob = 0.5 * a * cutting + 0.5 * a * gmu * friction * hw2
        # sampling (state at the sample instant, forces averaged over the interval)
        if j < n_samples:
            if r == 0:
                samples[j, 0] = omega
                samples[j, 1] = u
                samples[j, 2] = u + x
                samples[j, 3] = x
                acc_wob = 0.0
                acc_tob = 0.0
            acc_wob += wob
            acc_tob += tob
            r += 1
            if r == sample_every:
                samples[j, 4] = acc_wob / sample_every
                samples[j, 5] = acc_tob / sample_every
                r = 0
                j += 1
        # window sums at full step resolution
        if i >= window_start:
            if i == window_start:
                u_ref = u
                x_ref = x
                w_ref = wob
            t_rel = (i - window_start) * dt
            ur = u - u_ref
            xr = x - x_ref
            b_n += 1.0
            b_t += t_rel
            b_tt += t_rel * t_rel
            b_u += ur
            b_tu += t_rel * ur
            b_x += xr
            b_xx += xr * xr
            b_tx += t_rel * xr
            wr = wob - w_ref
            b_w += wr
            b_ww += wr * wr
            b_tob += tob
            if v < v_lo:
                v_lo = v
            if v > v_hi:
                v_hi = v
            in_block += 1
            if in_block == 65536:
                sums[0] += b_n; sums[1] += b_t; sums[2] += b_tt; sums[3] += b_u  # noqa: E702
                sums[4] += b_tu; sums[5] += b_x; sums[6] += b_xx; sums[7] += b_tx  # noqa: E702
                sums[8] += b_w; sums[9] += b_ww; sums[10] += b_tob  # noqa: E702
                b_n = b_t = b_tt = b_u = b_tu = b_x = b_xx = b_tx = b_w = b_ww = b_tob = 0.0
                in_block = 0
        # explicit Euler from the old state
        omega_rate = (k_p * phi + r_p * (omega0 - omega) - tob) / inertia
        if rigid:
            accel = (w_top + w_bot - f_hyd - wob - r_all * v) / m_all
            vt_rate = accel
            x_rate = 0.0
        else:
            f_tool = k_s * x + r_d * (vt - v)
            vt_rate = (w_top - f_tool - r_rp * vt) / m_top
            accel = (w_bot + f_tool - f_hyd - wob - r_seal * v) / m_bot
            x_rate = vt - v
        theta_n = theta + dt * omega
        omega_n = omega + dt * omega_rate
        phi_n = phi + dt * (omega0 - omega)
        u_n = u + dt * v
        v_n = v + dt * accel
        vt_n = vt + dt * vt_rate
        x_n = x + dt * x_rate
        if not math.isfinite(theta_n + omega_n + u_n + v_n + vt_n + x_n):
            bad_step = i
            break
        # ring advance: one write at kb + 1, then one read of the updated buffer
        new_kb = int(math.floor(theta_n / h))
        crossings = new_kb - kb
        if abs(crossings) > max_cross:
            max_cross = abs(crossings)
        if crossings >= 1:
            boundary = (kb + 1) * h
            weight = (boundary - theta) / (theta_n - theta)
            u_cross = u + weight * (u_n - u)
            cut = max(ahead, u_cross)  # "surface": the rock only moves down
            cells[(kb + 1) % k] = cut
            read = cells[(kb + 2) % k]
            behind = ahead
            ahead = read
            written = cut
            kb += 1
        elif crossings <= -1:
            read = cells[(kb - 1) % k]
            behind = read
            ahead = written
            written = read
            kb -= 1
        theta, omega, phi, u, v, vt, x = theta_n, omega_n, phi_n, u_n, v_n, vt_n, x_n
    sums[0] += b_n; sums[1] += b_t; sums[2] += b_tt; sums[3] += b_u  # noqa: E702
    sums[4] += b_tu; sums[5] += b_x; sums[6] += b_xx; sums[7] += b_tx  # noqa: E702
    sums[8] += b_w; sums[9] += b_ww; sums[10] += b_tob  # noqa: E702
    sums[11] = v_lo
    sums[12] = v_hi
    state[0], state[1], state[2], state[3], state[4], state[5], state[6] = theta, omega, phi, u, v, vt, x
    ring[0], ring[1], ring[2] = behind, ahead, written
    return kb, max_cross, bad_step, w_ref


def _consts(p: dict, w_top: float, f_hyd: float, blades: int):
    return (p["epsilon_pa"], p["zeta"], p["sigma_pa"], p["gamma_mu"], p["radius_m"], p["wearflat_length_m"],
            p["c1"], p["c2"], p["c3"], p["c4"], p["omega_rad_s"], w_top, p["weight_bottom_n"], f_hyd,
            p["mass_top_kg"], p["mass_bottom_kg"], p["inertia_kgm2"], p["tool_stiffness_n_m"],
            p["tool_damping_ns_m"], p["rack_pinion_ns_m"], p["seal_ns_m"], p["parasitic_stiffness_nm_rad"],
            p["parasitic_damping_nms_rad"], float(blades))


def _steady_history(v0: float, omega0: float, k: int, h: float):
    """Cells of steady motion one sector back (theta = Omega_o t, U = V0 t, t <= 0) and [L, R, W]."""
    seconds_per_cell = h / omega0
    j = np.arange(k, dtype=np.float64)
    cells = np.where(j == 0, 0.0, v0 * (j - k) * seconds_per_cell)
    ring = np.array([-v0 * k * seconds_per_cell, cells[1 % k], cells[0]])
    return cells, ring


def initial_state(p: dict, *, start: str = "steady", kick: float = 0.01, rigid_coupling: bool = False,
                  seed=None, history_cells: int = 1024):
    """(state, cells, ring, h, info) at t = 0; state = [theta, omega, phi, u, v, v_top, x].

    "steady": SPEC §3 exactly (d0 with the rig friction (R_rp + R_seal) V0), V(0) = (1 + kick) V0.
    "lab": d0 without the rig friction, a random kick drawn from ``default_rng(seed)``
    (|kick| uniform in [0.005, 0.03], random sign) when ``seed`` is given,
    V(0) = (1 + kick) V0 and Omega(0) = (1 + kick/2) Omega_o.
    """
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    blades = int(p.get("blades", 2))
    k = int(history_cells)
    h = (2.0 * math.pi / blades) / k
    w_top = p["applied_weight_n"] - p["weight_bottom_n"]
    f_hyd = hydraulic_force_n(p)
    load = w_top + p["weight_bottom_n"] - f_hyd
    omega0 = p["omega_rad_s"]
    if start == "steady":
        d0, v0 = steady_depth_of_cut(p, load, p["rack_pinion_ns_m"] + p["seal_ns_m"])
        omega_start = omega0
    else:
        d0, v0 = steady_depth_of_cut(p, load, 0.0)
        if seed is not None:
            rng = np.random.default_rng(seed)
            kick = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.005, 0.03))
        omega_start = (1.0 + 0.5 * kick) * omega0
    _, tob0 = bit_rock(p, d0, omega0, v0)
    x0 = 0.0 if rigid_coupling else (w_top - p["rack_pinion_ns_m"] * v0) / p["tool_stiffness_n_m"]
    v_start = (1.0 + kick) * v0
    state = np.array([0.0, omega_start, tob0 / p["parasitic_stiffness_nm_rad"], 0.0, v_start,
                      v_start if rigid_coupling else v0, x0])
    cells, ring = _steady_history(v0, omega0, k, h)
    info = {"d0_m": d0, "v0_m_s": v0, "kick": kick, "w_top_n": w_top, "f_hyd_n": f_hyd, "blades": blades}
    return state, cells, ring, h, info


def reference_run(p: dict, *, dt_s, duration_s, window_start_s, start="steady", kick=0.01,
                  rigid_coupling=False, sample_every_s=None, seed=None, history_cells=1024) -> dict:
    """One run of the variant-2 lab rig by explicit Euler at ``dt_s``.

    Returns a dict with the window statistics over [window_start_s, duration_s), at
    full step resolution: ``rop_m_s`` (least-squares slope of U), ``wob_n``, ``tob_nm``
    (means), ``wob_std_n``, ``tool_deflection_std_m`` (std of x about its linear
    trend; 0 for rigid coupling), ``v_min``, ``v_max``; the start's ``d0_m``,
    ``v0_m_s``, ``kick`` (the one used); ``n_steps``, ``wall_s``, ``cpu_s`` and ``ns_per_step``
    (CPU time of the loop's thread), ``max_crossings``, ``final_state``. ``seed`` only
    matters for ``start="lab"`` (see ``initial_state``).
    With ``sample_every_s``: arrays ``time_s``, ``wob_n``/``tob_nm`` averaged over each
    sample interval [t_j, t_j + T), and ``omega_rad_s``, ``bit_position_m`` (U),
    ``head_position_m`` (U + x), ``tool_deflection_m`` (x) at t_j, under ``"samples"``.
    """
    p = _floats(p)
    dt = float(dt_s)
    n_steps = int(round(duration_s / dt))
    window_start = int(round(window_start_s / dt))
    if not 0 <= window_start < n_steps - 2:
        raise ValueError(f"window_start_s = {window_start_s} must lie in [0, duration_s)")
    state, cells, ring, h, info = initial_state(p, start=start, kick=kick, rigid_coupling=rigid_coupling,
                                                seed=seed, history_cells=history_cells)
    if sample_every_s is not None:
        sample_every = int(round(sample_every_s / dt))
        if sample_every < 1 or abs(sample_every * dt - sample_every_s) > 1e-9 * sample_every_s + 1e-15:
            raise ValueError(f"sample_every_s = {sample_every_s} must be a whole number of steps of {dt}")
        n_samples = n_steps // sample_every
    else:
        sample_every, n_samples = 0, 0
    samples = np.full((n_samples, 6), np.nan)
    sums = np.zeros(13)
    sums[11], sums[12] = np.inf, -np.inf
    consts = _consts(p, info["w_top_n"], info["f_hyd_n"], info["blades"])
    t0, c0 = time.perf_counter(), time.thread_time()
    _, max_cross, bad, w_first = _run(consts, state, cells, ring, 0, h, dt, n_steps, window_start, sample_every,
                             bool(rigid_coupling), sums, samples)
    wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
    if bad >= 0:
        raise FloatingPointError(f"non-finite state at t = {bad * dt:.9g} s (dt = {dt:g} s)")
    if max_cross > 1:
        raise ValueError(f"a step crossed {max_cross} history cells: dt = {dt:g} s is too large for "
                         f"history_cells = {history_cells}")
    n, st, stt, su, stu, sx, sxx, stx, swob, swob2, stob = sums[:11]
    var_t = stt / n - (st / n) ** 2
    slope = (stu / n - st / n * su / n) / var_t
    cov_tx = stx / n - st / n * sx / n
    var_x = sxx / n - (sx / n) ** 2
    resid = max(var_x - cov_tx**2 / var_t, 0.0)
    wob_rel = swob / n  # relative to the window's first WOB
    wob_mean = wob_rel + w_first
    out = {
        "rop_m_s": slope,
        "wob_n": wob_mean,
        "tob_nm": stob / n,
        "tool_deflection_std_m": math.sqrt(resid),
        "wob_std_n": math.sqrt(max(swob2 / n - wob_rel**2, 0.0)),
        "v_min": sums[11],
        "v_max": sums[12],
        "d0_m": info["d0_m"],
        "v0_m_s": info["v0_m_s"],
        "kick": info["kick"],
        "n_steps": n_steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "ns_per_step": cpu / n_steps * 1e9,  # CPU time of the calling thread
        "max_crossings": int(max_cross),
        "final_state": dict(zip(("theta", "omega", "twist", "u", "v", "v_top", "x"), state.tolist())),
    }
    if sample_every:
        out["samples"] = {
            "time_s": np.arange(n_samples) * (sample_every * dt),
            "wob_n": samples[:, 4].copy(),
            "tob_nm": samples[:, 5].copy(),
            "omega_rad_s": samples[:, 0].copy(),
            "bit_position_m": samples[:, 1].copy(),
            "head_position_m": samples[:, 2].copy(),
            "tool_deflection_m": samples[:, 3].copy(),
        }
    return out


# ----------------------------------------------------------------------------- drop tests (SPEC §5)

@njit(cache=True, nogil=True)
def _drop(kind_head, rigid, w_top, w_bot, m_top, m_bot, k_s, r_d, r_rp, r_seal, dt, n_steps, every, out):
    """Drop from rest; out[j] = position at t = j * every * dt (head's for a head drop, else the bit's)."""
    u = 0.0
    v = 0.0
    vt = 0.0
    x = 0.0 if (kind_head or rigid) else -w_bot / k_s
    n_out = out.shape[0]
    for i in range(n_steps):
        if i % every == 0 and i // every < n_out:
            out[i // every] = u
        if kind_head:
            acc = (w_top - r_rp * v) / m_top
            u, v = u + dt * v, v + dt * acc
        elif rigid:
            acc = (w_top + w_bot - (r_rp + r_seal) * v) / (m_top + m_bot)
            u, v = u + dt * v, v + dt * acc
        else:
            f_tool = k_s * x + r_d * (vt - v)
            acc_t = (w_top - f_tool - r_rp * vt) / m_top
            acc = (w_bot + f_tool - r_seal * v) / m_bot  # WOB = 0, F_hyd = 0
            u, v, vt, x = u + dt * v, v + dt * acc, vt + dt * acc_t, x + dt * (vt - v)


def reference_drop(p: dict, kind: str, *, dt_s, duration_s, weight_top_n, sample_every_s,
                   rigid_coupling: bool = False):
    """SPEC §5 drop test from rest, explicit Euler at ``dt_s``: (time_s, position_m) sampled.

    ``kind`` "head": M_top V' = W_top - R_rp V (the head's position). "string": the
    axial equations with WOB = 0, F_hyd = 0, x(0) = -W_bot/k_s (the bit's position);
    W_top = ``weight_top_n`` (the rig's own weight, never the applied weight).
    """
    if kind not in ("head", "string"):
        raise ValueError(f"drop kind must be 'head' or 'string', got {kind!r}")
    p = _floats(p)
    dt = float(dt_s)
    n_steps = int(round(duration_s / dt))
    every = int(round(sample_every_s / dt))
    if every < 1:
        raise ValueError("sample_every_s must be at least one step")
    n = n_steps // every
    out = np.zeros(n)
    _drop(kind == "head", bool(rigid_coupling), float(weight_top_n), p["weight_bottom_n"], p["mass_top_kg"],
          p["mass_bottom_kg"], p["tool_stiffness_n_m"], p["tool_damping_ns_m"], p["rack_pinion_ns_m"],
          p["seal_ns_m"], dt, n_steps, every, out)
    return np.arange(n) * (every * dt), out


# ----------------------------------------------------------------------------- verification cases

#: Table 5.1 rig + rock (drilljax preset "lab-single-strong", drilljax/_presets.py), hard-coded
#: so that this script needs nothing from drilljax.
LAB_BASE = {
    "epsilon_pa": 116.729e6, "zeta": 0.8269, "sigma_pa": 11.682e6, "gamma_mu": 7.4473 * 0.25,
    "radius_m": 0.0156, "wearflat_length_m": 0.00488, "blades": 2,
    "c1": -2.0e5, "c2": -1.5, "c3": 7.0e4, "c4": 2.0,
    "omega_rad_s": 24.874, "applied_weight_n": 1894.302, "bhp_psi": 120.0, "flow_gpm": 23.95,
    "mass_top_kg": 36.95, "mass_bottom_kg": 8.57, "weight_bottom_n": 84.06, "inertia_kgm2": 0.0176,
    "tool_stiffness_n_m": 277_984.99, "tool_damping_ns_m": 2500.0,
    "rack_pinion_ns_m": 170.0, "seal_ns_m": 750.0,
    "parasitic_stiffness_nm_rad": 1000.0, "parasitic_damping_nms_rad": 8.4,
}

#: The three verification cases of SPEC §3 (12 s, window 8-12 s).
CASES = {
    "lab-rigid-1600": {**LAB_BASE, "tool_stiffness_n_m": 3.0e7, "tool_damping_ns_m": 2500.0,
                       "applied_weight_n": 1600.0, "omega_rad_s": 24.874, "bhp_psi": 120.0},
    "lab-single-strong-2000": {**LAB_BASE, "applied_weight_n": 2000.0},
    "tool-150k-2200": {**LAB_BASE, "tool_stiffness_n_m": 150e3, "tool_damping_ns_m": 1500.0,
                       "applied_weight_n": 2200.0, "omega_rad_s": 28.0, "bhp_psi": 100.0},
}

STAT_KEYS = ("rop_m_s", "wob_n", "tob_nm", "tool_deflection_std_m")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dts", default="1e-7,5e-8", help="comma-separated steps [s]")
    ap.add_argument("--duration", type=float, default=12.0)
    ap.add_argument("--window-start", type=float, default=8.0)
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "results", "lab_reference.csv"))
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)
    dts = [float(s) for s in args.dts.split(",")]
    cases = args.cases.split(",")
    # compile once before timing
    reference_run(CASES[cases[0]], dt_s=1e-6, duration_s=2e-3, window_start_s=1e-3)
    jobs = [(c, dt) for c in cases for dt in dts]

    def one(job):
        c, dt = job
        return job, reference_run(CASES[c], dt_s=dt, duration_s=args.duration, window_start_s=args.window_start,
                                  start="steady", kick=0.01)

    with ThreadPoolExecutor(max_workers=max(1, args.threads)) as pool:
        results = dict(pool.map(one, jobs))
    import pandas as pd

    rows = []
    for c in cases:
        for dt in dts:
            r = results[(c, dt)]
            rows.append({"case": c, "dt_s": dt, **{k: r[k] for k in STAT_KEYS}, "wall_s": r["wall_s"]})
            print(f"{c:24s} dt={dt:8.1e}  rop={r['rop_m_s']:.8e} m/s  wob={r['wob_n']:.6f} N  "
                  f"tob={r['tob_nm']:.6f} N m  x_std={r['tool_deflection_std_m']:.6e} m  "
                  f"v=[{r['v_min']:.3e}, {r['v_max']:.3e}]  wall {r['wall_s']:.1f} s, cpu {r['cpu_s']:.1f} s "
                  f"({r['ns_per_step']:.1f} ns/step)")
        if len(dts) >= 2:
            a, b = results[(c, dts[0])], results[(c, dts[-1])]
            rel = {k: (a[k] - b[k]) / abs(b[k]) if b[k] else float("nan") for k in STAT_KEYS}
            print(f"{'':24s} rel. diff dt={dts[0]:.0e} vs {dts[-1]:.0e}: "
                  + "  ".join(f"{k}={v:+.2e}" for k, v in rel.items()))
            # Euler is first order: the limit is about 2 r(dt/2) - r(dt) when dts halve.
            ratio = dts[0] / dts[-1]
            lim = {k: (ratio * b[k] - a[k]) / (ratio - 1) for k in STAT_KEYS}
            print(f"{'':24s} Richardson dt->0: " + "  ".join(f"{k}={v:.8e}" for k, v in lim.items()))
    out = os.path.abspath(args.out)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    pd.DataFrame(rows).to_csv(out, index=False)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
