"""Where a drill-off record's steady part starts (:func:`steady_state_check`).

The block-wise comparison of each record with its end, used by the loaders
(:mod:`identification.data`) for every test whose manifest gives no ``steady_start_s``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from identification import estimators
from identification.estimators import TWO_PI

MIN_SAMPLES = 10  # the fewest samples a window or block may hold (identification.data uses it too)


@dataclasses.dataclass(frozen=True)
class SteadyDetection:
    """Settings of :func:`detect_steady_start` (defaults suit the 1 kHz lab records).

    Attributes:
      rel_tol: a block is steady if its ROP, mean WOB and mean Ω are within this
        fraction of the final-window values (or within the noise band, if wider).
      noise_factor: width of the noise band in standard errors / robust spreads.
      final_fraction: the last part of the record taken as the steady reference.
      target_blocks: about how many blocks the record is cut into.
      harmonics: orders of the rotation angle fitted out of every block and of the
        averages' ROP: 1x-3x for the rotor unbalance (thesis Fig. 5.18-5.19), up to 6x
        for the two-blade bit's blade-locked axial motion at 2x, 4x, 6x (a plain slope
        over a window of non-whole turns picks up a few percent of a stick-slip
        staircase); 0 disables.
      outlier_fraction: after the start, this fraction of blocks may fail: spikes, and the
        beat of a modulated limit cycle (the 600 kN/m tool's axial vibration swells and
        ebbs over ~2.7 s, and the block ROP at its swell leaves the final window's band in
        2 of every ~11 blocks; with 0.1 half the study's records were cut to their last 3 s,
        one beat, whose statistics then depend on the beat's phase).
      confirm_blocks: the start block and the next ``confirm_blocks - 1`` must pass.
      vibration_tol: a block is steady only if its WOB fluctuation (RMS about the
        block's fit) is within this fraction of the final window's (or within the
        noise band of the final blocks' spread, if wider). A vibration growing to a
        limit cycle changes the block means little against their own scatter, but
        its level plainly.
    """

    rel_tol: float = 0.03
    noise_factor: float = 4.0
    final_fraction: float = 0.25
    target_blocks: int = 32
    harmonics: int = 6
    outlier_fraction: float = 0.2
    confirm_blocks: int = 3
    vibration_tol: float = 0.5


def detect_steady_start(time_s, bit_position_m, wob_n, omega_rad_s,
                        detection: Optional[SteadyDetection] = None) -> float:
    """Start of the steady part of a drill-off record [s]; see :func:`steady_state_check` for the method."""
    return steady_state_check(time_s, bit_position_m, wob_n, omega_rad_s, detection)[0]


def steady_state_check(time_s, bit_position_m, wob_n, omega_rad_s,
                       detection: Optional[SteadyDetection] = None) -> tuple:
    """Start of the steady part of a drill-off record [s] (end of the transient).

    Method (block-wise comparison with the end of the record, which is assumed steady):

    1. The record is cut into about ``target_blocks`` consecutive blocks, each an
       integer number of revolutions of the rotation angle θ = ∫Ω dt (time blocks
       if the bit turns too little or too slowly).
    2. In every block, and once over the final window (last ``final_fraction`` of
       the record), a least-squares fit ``y = c0 + c1 (t - t̄) + Σ_{h≤6} (a_h cos hθ +
       b_h sin hθ)`` (:func:`identification.estimators.trend_statistics`) gives the ROP
       (c1 for the bit position) and the mean levels of WOB and Ω (c0). The angle
       harmonics take out the 1x/2x/3x rotor-unbalance vibration and the blades'
       2x/4x/6x axial motion, which are locked to the rotation, so it biases neither the
       block ROP nor the block means; white sensor noise only widens their standard errors.
       The RMS of the WOB residuals measures the block's vibration level.
    3. A block is steady when each of ROP, WOB and Ω lies within
       ``max(rel_tol·|ref|, noise_factor·√(se_block² + se_ref²), noise_factor·MAD-σ of the
       final-window blocks)`` of the final-window value (MAD-σ:
       :func:`identification.estimators.robust_std`), and its WOB vibration level
       likewise with ``vibration_tol`` in place of ``rel_tol``. (On the rigid tool the
       axial vibration grows from the start kick to a limit cycle of blade-locked axial
       stick-slip; its block ROPs scatter by ~30 % and hide the change of mean ROP, but
       the vibration level jumps from the load cell's noise to ~100 N.)
    4. The start is the first sample of the earliest block that passes together with
       the next ``confirm_blocks - 1``, after which at most ``outlier_fraction`` of the
       blocks fail (isolated spikes do not push the start to the end). It is never
       later than the start of the final window.

    The method assumes the record ends in steady drilling. As a check of that
    assumption it also returns the robust spread (1.4826·MAD) of the block ROPs in
    the final window beyond their white-noise standard errors, relative to the
    final-window ROP: near 0 for a steady end; growing vibration, bit bounce or a
    drift make it large.

    Args:
      time_s, bit_position_m, wob_n, omega_rad_s: uniformly sampled series, shape (N,).
      detection: settings (:class:`SteadyDetection`).

    Returns:
      (start time [s], one of ``time_s``; relative ROP spread of the final window
      [-], NaN if it has fewer than 3 blocks, inf if its ROP is not positive).
    """
    det = detection or SteadyDetection()
    t = np.asarray(time_s, dtype=np.float64)
    u = np.asarray(bit_position_m, dtype=np.float64)
    w = np.asarray(wob_n, dtype=np.float64)
    om = np.asarray(omega_rad_s, dtype=np.float64)
    n = len(t)
    theta = estimators.rotation_angle(t, om)
    revolutions = (theta[-1] - theta[0]) / TWO_PI
    # Angle blocks need enough turns for a block-by-block comparison, a forward-only
    # angle, and the highest harmonic resolved (>= 4 samples per period; at least the 1x).
    use_angle = (revolutions >= 8 and bool(np.all(np.diff(theta) >= 0))
                 and estimators.harmonics_resolved(theta, n, max(det.harmonics, 1)) > 0)
    harmonics = det.harmonics if use_angle else 0
    min_block = max(3 * (2 + 2 * harmonics), MIN_SAMPLES)
    if use_angle:
        revs_per_block = max(1, int(revolutions // det.target_blocks))
        edges_theta = np.arange(0.0, theta[-1] + 1e-12, revs_per_block * TWO_PI)
        edges = np.searchsorted(theta, edges_theta, side="left")
    else:
        edges = np.linspace(0, n, det.target_blocks + 1).round().astype(int)
    edges = np.unique(np.concatenate([edges, [n]]))
    # Merge a short tail into the last full block: with angle blocks a tail shorter than
    # the others is a fraction of a revolution, where the slope and the 1x harmonic are
    # nearly collinear and a vibration locked to the blades (axial stick-slip) puts the
    # block ROP anywhere.
    blocks = [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
    typical = float(np.median([b - a for a, b in blocks])) if blocks else 0.0
    merged = []
    for a, b in blocks:
        if merged and (b - a < min_block or (use_angle and b == n and b - a < typical)):
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    if len(merged) > 1 and merged[0][1] - merged[0][0] < min_block:
        merged[1] = (merged[0][0], merged[1][1])
        merged.pop(0)
    blocks = merged
    if len(blocks) < 2:
        return float(t[0]), math.nan

    series = np.stack([u, w, om], axis=1)

    def fit(a, b):
        # Block ROP (the position's trend), mean WOB and Ω (levels), and the WOB's vibration level.
        level, se_level, slope, se_slope, rms = estimators.trend_statistics(t[a:b], theta[a:b], series[a:b],
                                                                             harmonics)
        # The WOB fluctuation's RMS: its standard error for white noise is RMS/sqrt(2 n).
        return (np.array([slope[0], level[1], level[2], rms[1]]),
                np.array([se_slope[0], se_level[1], se_level[2], rms[1] / math.sqrt(2 * (b - a))]))

    values, errors = zip(*(fit(a, b) for a, b in blocks), strict=True)
    values, errors = np.array(values), np.array(errors)
    t_final = t[0] + (1.0 - det.final_fraction) * (t[-1] - t[0])
    starts = np.array([t[a] for a, _ in blocks])
    final_first = int(np.searchsorted(starts, t_final, side="left"))
    final_first = min(final_first, len(blocks) - 2)  # at least two blocks in the reference
    ref, se_ref = fit(blocks[final_first][0], n)
    final_vals = values[final_first:]
    if len(final_vals) >= 3:
        spread = estimators.robust_std(final_vals, axis=0)
        # Only the spread beyond what the blocks' own white-noise errors explain.
        excess = math.sqrt(max(spread[0] ** 2 - np.median(errors[final_first:, 0]) ** 2, 0.0))
        rop_spread = float(excess / ref[0]) if ref[0] > 0 else math.inf
    else:
        spread = np.zeros(4)
        rop_spread = math.nan
    rel_tol = np.array([det.rel_tol] * 3 + [det.vibration_tol])
    tol = np.maximum.reduce([
        np.broadcast_to(rel_tol * np.abs(ref), values.shape),
        det.noise_factor * np.sqrt(errors**2 + se_ref**2),
        np.broadcast_to(det.noise_factor * spread, values.shape),
    ])
    ok = np.all(np.abs(values - ref) <= tol, axis=1)
    n_blocks = len(blocks)
    # fail_after[k]: failing blocks among k..end.
    fail_after = np.cumsum((~ok)[::-1])[::-1]
    for k in range(final_first + 1):
        confirm = ok[k:min(k + det.confirm_blocks, n_blocks)]
        if confirm.all() and fail_after[k] <= det.outlier_fraction * (n_blocks - k):
            return float(t[blocks[k][0]]), rop_spread
    return float(t[blocks[final_first][0]]), rop_spread
