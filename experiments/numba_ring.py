"""Numba reference of drilljax's angle-indexed ring history (variant 1), for benchmarking.

The same algorithm as ``drilljax._history`` + ``drilljax._simulation.step`` (SPEC §2),
written as one ``@njit`` loop so that ``experiments/bench_simulate.py`` can compare
drilljax's ns/step with what a compiled scalar loop achieves:

* variant 1 (field string): J W' = k_t phi - TOB, phi' = W_o - W, theta' = W,
  M V' = WOB_o - WOB, U' = V; explicit Euler, every state from the old one;
* bit-rock law with the overflow-free sigmoids S(x) = 1/(1 + exp(c1 x + c2)) and
  F(W) = tanh(c3 W + c4), written in the same order as ``drilljax._bit_rock``;
* one blade sector 2 pi/n split into K cells; scalars L (previous blade's value at
  the boundary behind the bit), R (value at the boundary ahead) and W (value the
  current blade last wrote); per step exactly one write at boundary kb + 1, then
  one read of the updated buffer (kb + 2 forward, kb - 1 backward);
* "surface" semantics (cut = max(R, U at the crossing)) or "delay" (cut = U).

It imports nothing from drilljax: the steady start (d0 by the same guarded Newton
iteration, the prefilled history) is recomputed here from a parameter dict.
No summary monitors are accumulated; the decimated samples (every ``save_every``
steps: theta, omega, u, v, d, WOB, TOB, as in ``drilljax.Trajectory``) and the
final state are returned so that the work cannot be optimised away.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Columns of the samples array returned by ``simulate_ring``.
SAMPLE_FIELDS = ("theta", "omega", "u", "v", "depth_of_cut", "wob", "tob")
#: Entries of the final mechanical state returned by ``simulate_ring``.
STATE_FIELDS = ("theta", "omega", "twist", "u", "v")


def _sigmoid_contact(x, c1, c2):
    """S(x) = sigmoid(-(c1 x + c2)) as XLA evaluates it, 1/(1 + exp(c1 x + c2))."""
    return 1.0 / (1.0 + math.exp(c1 * x + c2))


def _forces_py(p, d, omega, v):
    a, l_ = p["radius_m"], p["wearflat_length_m"]
    c1, c2 = p["c1"], p["c2"]
    hd = _sigmoid_contact(d, c1, c2)
    hw = _sigmoid_contact(omega, c1, c2)
    hv = _sigmoid_contact(v, c1, c2)
    hw2 = math.tanh(p["c3"] * omega + p["c4"])
    cutting = p["epsilon_pa"] * a * d * hd * hw
    friction = a * l_ * p["sigma_pa"] * hv * hd
    wob = p["zeta"] * cutting + friction
    tob = 0.5 * a * cutting + 0.5 * a * p["gamma_mu"] * friction * hw2
    return wob, tob


def steady_depth_of_cut(p: dict, newton_iterations: int = 12):
    """(d0, V0) of steady drilling: the guarded Newton iteration of ``drilljax._bit_rock``."""
    omega0 = p["omega_rad_s"]
    a, l_ = p["radius_m"], p["wearflat_length_m"]
    m1 = p["zeta"] * p["epsilon_pa"] * a
    b1 = a * l_ * p["sigma_pa"]
    feed = omega0 / (2 * math.pi)
    d_lin = (p["wob_n"] - b1) / m1
    if not d_lin > 0:
        return 0.0, 0.0
    c1, c2 = p["c1"], p["c2"]
    d = d_lin
    for _ in range(newton_iterations):
        wob, _ = _forces_py(p, d, omega0, d * feed)
        r = wob - p["wob_n"]
        # derivative of the full-sigmoid WOB along (d, V = feed d); dS/dx = -c1 S (1 - S)
        hd = _sigmoid_contact(d, c1, c2)
        hw = _sigmoid_contact(omega0, c1, c2)
        hv = _sigmoid_contact(d * feed, c1, c2)
        dhd = -c1 * hd * (1 - hd)
        dhv = -c1 * feed * hv * (1 - hv)
        slope = m1 * hw * (hd + d * dhd) + b1 * (dhv * hd + hv * dhd)
        d_next = d - r / (slope if slope > 0 else m1)
        d = min(max(d_next, 0.5 * d), 2.0 * d)
    return d, d * feed


def steady_start(p: dict, blades: int, history_cells: int):
    """Initial (state, cells, ring, index, cell width) of a "steady" start (SPEC §3).

    state = [theta, omega, twist, u, v] with Omega(0) = (1 + perturbation) Omega_o;
    cells[j] = V0 (j - K) h/Omega_o (j >= 1), cells[0] = 0; ring = [L, R, W].
    """
    k = int(history_cells)
    h = (2.0 * math.pi / blades) / k
    d0, v0 = steady_depth_of_cut(p)
    omega0 = p["omega_rad_s"]
    _, tob0 = _forces_py(p, d0, omega0, v0)
    state = np.array([0.0, (1 + p["perturbation"]) * omega0, tob0 / p["torsional_stiffness_nm_rad"], 0.0, v0])
    seconds_per_cell = h / omega0
    j = np.arange(k, dtype=np.float64)
    cells = np.where(j == 0, 0.0, v0 * (j - k) * seconds_per_cell)
    ring = np.array([-v0 * k * seconds_per_cell, cells[1 % k], cells[0]])
    return state, cells, ring, 0, h


@njit(cache=False)
def _run(consts, state, cells, ring, index, h, dt, n_blocks, save_every, blades, surface, samples):
    """The loop. Mutates state, cells, ring and samples in place; returns (index, max |crossings|)."""
    eps, zeta, sigma, gmu, a, l_, c1, c2, c3, c4, omega0, wob_o, mass, inertia, kt = consts
    k = cells.shape[0]
    theta, omega, twist, u, v = state[0], state[1], state[2], state[3], state[4]
    behind, ahead, written = ring[0], ring[1], ring[2]
    kb = index
    max_cross = 0
    for blk in range(n_blocks):
        for s in range(save_every):
            # depth of cut from the ring: U_prev linear in angle between L and R
            frac = theta / h - kb
            u_prev = behind + (ahead - behind) * frac
            d = blades * (u - u_prev)
            # bit-rock law (same evaluation order as drilljax._bit_rock)
            hd = 1.0 / (1.0 + math.exp(c1 * d + c2))
            hw = 1.0 / (1.0 + math.exp(c1 * omega + c2))
            hv = 1.0 / (1.0 + math.exp(c1 * v + c2))
            hw2 = math.tanh(c3 * omega + c4)
            cutting = eps * a * d * hd * hw
            friction = a * l_ * sigma * hv * hd
            wob = zeta * cutting + friction
            tob = 0.5 * a * cutting + 0.5 * a * gmu * friction * hw2
            if s == 0:
                samples[blk, 0] = theta
                samples[blk, 1] = omega
                samples[blk, 2] = u
                samples[blk, 3] = v
                samples[blk, 4] = d
                samples[blk, 5] = wob
                samples[blk, 6] = tob
            # explicit Euler from the old state
            theta_n = theta + dt * omega
            omega_n = omega + dt * ((kt * twist - tob) / inertia)
            twist_n = twist + dt * (omega0 - omega)
            u_n = u + dt * v
            v_n = v + dt * ((wob_o - wob) / mass)
            # ring advance: one write at kb + 1, then one read of the updated buffer
            new_kb = int(math.floor(theta_n / h))
            crossings = new_kb - kb
            forward = crossings >= 1
            backward = crossings <= -1
            if abs(crossings) > max_cross:
                max_cross = abs(crossings)
            if forward:
                boundary = (kb + 1) * h
                weight = (boundary - theta) / (theta_n - theta)
                u_cross = u + weight * (u_n - u)
                cut = max(ahead, u_cross) if surface else u_cross
                cells[(kb + 1) % k] = cut
                read = cells[(kb + 2) % k]
                behind = ahead
                ahead = read
                written = cut
                kb += 1
            elif backward:
                cells[(kb + 1) % k] = ahead  # the write of an unchanged value, as drilljax does
                read = cells[(kb - 1) % k]
                behind = read
                ahead = written
                written = read
                kb -= 1
            else:
                cells[(kb + 1) % k] = ahead
            theta, omega, twist, u, v = theta_n, omega_n, twist_n, u_n, v_n
    state[0], state[1], state[2], state[3], state[4] = theta, omega, twist, u, v
    ring[0], ring[1], ring[2] = behind, ahead, written
    return kb, max_cross


PARAM_ORDER = (
    "epsilon_pa", "zeta", "sigma_pa", "gamma_mu", "radius_m", "wearflat_length_m", "c1", "c2", "c3", "c4",
    "omega_rad_s", "wob_n", "mass_kg", "inertia_kgm2", "torsional_stiffness_nm_rad",
)


def simulate_ring(p: dict, *, blades: int, history_cells: int, dt: float, n_steps: int,
                  save_every: int = 100, surface: bool = True) -> dict:
    """Run ``n_steps // save_every * save_every`` steps from the steady start.

    Args:
      p: variant-1 parameters keyed like ``drilljax.FieldStringParams`` (floats).

    Returns:
      dict with ``samples`` ((n_samples, 7), columns ``SAMPLE_FIELDS``), ``state``
      (final [theta, omega, twist, u, v]), ``cells``, ``ring`` ([L, R, W]),
      ``index`` (kb) and ``max_crossings`` (largest |cells crossed| in one step;
      the layout is only valid while it is <= 1).
    """
    p = {key: float(value) for key, value in p.items()}
    state, cells, ring, index, h = steady_start(p, blades, history_cells)
    consts = tuple(p[name] for name in PARAM_ORDER)
    n_blocks = n_steps // save_every
    samples = np.empty((n_blocks, len(SAMPLE_FIELDS)))
    index, max_cross = _run(consts, state, cells, ring, index, h, float(dt), n_blocks, int(save_every),
                            int(blades), bool(surface), samples)
    return {"samples": samples, "state": state, "cells": cells, "ring": ring, "index": index,
            "max_crossings": max_cross}
