"""Window estimators shared by the data reduction and the fit's simulated sensors.

A drill-off test is reduced to a few numbers over its steady window (the mean WOB,
the TOB, the ROP, the spread of the tool deflection). The fit compares them with
the same numbers computed from the simulated series sampled like the data, by
these same functions, so that every estimator bias (sampling of fast bit-rock
transients, RMS current in eq. B.4, the finite window) cancels between the two
sides instead of biasing the fitted parameters.

Every window estimator takes a 0/1 (or general non-negative) ``weight`` over the samples,
shape (N,), marking the window, and an array namespace ``xp`` (``numpy`` for the
loaders, ``jax.numpy`` inside the fit, where they are traced, vmapped and
differentiated). Shapes: all series (N,); results scalars. The steady-state detector's
block statistics (:func:`trend_statistics`, :func:`robust_std`) are NumPy and unweighted.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def rotation_angle(time_s, omega_rad_s, xp=np):
    """θ(t) = ∫Ω dt by the trapezoidal rule, θ(t_0) = 0 [rad], shape (N,)."""
    steps = 0.5 * (omega_rad_s[1:] + omega_rad_s[:-1]) * (time_s[1:] - time_s[:-1])
    return xp.concatenate([xp.zeros(1, dtype=steps.dtype), xp.cumsum(steps)])


def weighted_mean(y, weight, xp=np):
    """Σ w y / Σ w."""
    return xp.sum(weight * y) / xp.sum(weight)


def harmonics_resolved(theta_window, n_samples: int, harmonics: int) -> int:
    """How many angle harmonics a window can carry: all ``harmonics`` if it spans at least two revolutions
    with at least four samples per period of the highest; else 0 (a plain straight-line fit)."""
    revolutions = (float(np.max(theta_window)) - float(np.min(theta_window))) / TWO_PI
    if harmonics <= 0 or revolutions < 2.0 or n_samples / revolutions < 4 * harmonics:
        return 0
    return harmonics


TAPERS = ("hann", "none")


def window_taper(n_samples: int, taper: str = "hann") -> np.ndarray:
    """Weights over a window of ``n_samples``, shape (n_samples,): Hann, sin²(π (k + ½)/n), or flat.

    A flat window's mean or slope moves by ~ amplitude/(f T) as the phase at its edges
    of a vibration of frequency f moves, and the phase of a limit cycle (the rigid tool's
    blade-locked axial stick-slip) shifts with the parameters: the fit's ROP feature then
    wiggles by 0.23 % (RMS about its trend over +-3 % in ε). Hann weights go smoothly to
    zero at both edges and the leakage falls much faster with f T: 0.010 %
    (experiments/fit_window_roughness.py, results/fit_window_roughness.csv).
    """
    if taper not in TAPERS:
        raise ValueError(f"window taper {taper!r}: expected one of {', '.join(TAPERS)}")
    if taper == "none":
        return np.ones(n_samples)
    return np.sin(np.pi * (np.arange(n_samples) + 0.5) / n_samples) ** 2


def effective_samples(weight, xp=np):
    """(Σ w)² / Σ w²: the number of equally weighted samples with the same white-noise variance of the mean."""
    return xp.sum(weight) ** 2 / xp.sum(weight**2)


def _design(time_s, theta, weight, harmonics: int, xp):
    """The trend's regressors [1, t - t̄, cos hθ, sin hθ (h ≤ harmonics)], t̄ the weighted mean time:
    shape (N, 2 + 2 harmonics)."""
    tc = time_s - weighted_mean(time_s, weight, xp)
    cols = [xp.ones_like(tc), tc]
    for h in range(1, harmonics + 1):
        cols += [xp.cos(h * theta), xp.sin(h * theta)]
    return xp.stack(cols, axis=1)


def _trend_fit(time_s, theta, y, weight, harmonics: int, xp):
    """Weighted least squares of y on :func:`_design`'s regressors: (coefficients, residuals)."""
    x = _design(time_s, theta, weight, harmonics, xp)
    yc = y - weighted_mean(y, weight, xp)
    xw = x * weight[:, None]
    coef = xp.linalg.solve(xw.T @ x, xw.T @ yc)
    return coef, yc - x @ coef


def rop_slope(time_s, theta, position_m, weight, harmonics: int, xp=np):
    """ROP [m/s]: the weighted least-squares slope c1 of

        U(t) = c0 + c1 (t - t̄) + Σ_{h ≤ harmonics} (a_h cos hθ + b_h sin hθ).

    The angle harmonics take out vibration locked to the rotation (the 1x/2x/3x
    rotor unbalance of thesis Fig. 5.18-5.19 and the blades' n x Ω axial motion),
    which would otherwise bias a plain slope over a window of non-whole turns.
    ``harmonics`` = 0 gives the plain slope of SPEC §6.
    """
    return _trend_fit(time_s, theta, position_m, weight, harmonics, xp)[0][1]


def trend_statistics(time_s, theta, ys, harmonics: int) -> tuple:
    """Unweighted least squares of each column of ``ys``, shape (N, K), on the model of :func:`rop_slope`,

        y(t) = c0 + c1 (t - t̄) + Σ_{h ≤ harmonics} (a_h cos hθ + b_h sin hθ),

    with the standard errors of c0 and c1 (white residuals). c0 is the level at t̄ with
    the rotation-locked vibration taken out, c1 the trend (the ROP for a bit position).
    NumPy only: the steady-state detector's block statistics
    (:func:`identification.data.steady_state_check`). Solved through the inverse normal
    matrix (which gives the errors too) on the uncentred ``ys``: its slope agrees with
    :func:`rop_slope`'s to ~1e-10 relative, not to the bit.

    Returns:
      (c0, se(c0), c1, se(c1), RMS of the residuals), each shape (K,).
    """
    x = _design(time_s, theta, np.ones_like(time_s), harmonics, np)
    # Normal equations: the columns are near-orthogonal over whole revolutions, and an
    # SVD least squares per block was 50x slower on 1 kHz records.
    xtx = x.T @ x
    try:
        xtx_inv = np.linalg.inv(xtx)
    except np.linalg.LinAlgError:
        xtx_inv = np.linalg.pinv(xtx)
    coef = xtx_inv @ (x.T @ ys)
    dof = max(len(time_s) - x.shape[1], 1)
    resid = ys - x @ coef
    s2 = (resid**2).sum(axis=0) / dof
    rms = np.sqrt((resid**2).mean(axis=0))
    return coef[0], np.sqrt(s2 * xtx_inv[0, 0]), coef[1], np.sqrt(s2 * xtx_inv[1, 1]), rms


def robust_std(values, axis: int = 0):
    """1.4826·MAD along ``axis``: the standard deviation of normal samples, unmoved by a few outliers."""
    return 1.4826 * np.median(np.abs(values - np.median(values, axis=axis, keepdims=True)), axis=axis)


def tob_from_current(omega_rad_s, current_a, weight, calibration, xp=np):
    """TOB [N m] by thesis eq. B.4 from the window's mean speed and RMS motor current (eq. B.1)."""
    current_rms = xp.sqrt(weighted_mean(current_a**2, weight, xp))
    return calibration.torque(weighted_mean(omega_rad_s, weight, xp), current_rms)


def vibration_std(time_s, x, weight, xp=np, theta=None, harmonics: int = 0):
    """Standard deviation [m] of a series about its weighted trend, less white sensor noise.

    The trend is linear in t, plus the angle harmonics h ≤ ``harmonics`` of ``theta``
    where given (the head position carries the rotor unbalance at 1x-3x Ω, which is
    not the axial vibration). White noise of variance s² adds s² to var(x) and 2 s² to
    var(Δx), while a vibration far below the sampling rate barely changes between
    samples; so var(x) - var(Δx)/2 estimates the vibration's own variance. Floored at zero.
    """
    if theta is None:
        theta, harmonics = time_s, 0
    r = _trend_fit(time_s, theta, x, weight, harmonics, xp)[1]
    var = weighted_mean(r * r, weight, xp)
    pair = weight[1:] * weight[:-1]
    dr = r[1:] - r[:-1]
    diff_var = xp.sum(pair * dr * dr) / xp.maximum(xp.sum(pair), 1.0) - (
        xp.sum(pair * dr) / xp.maximum(xp.sum(pair), 1.0)) ** 2
    return xp.sqrt(xp.maximum(var - 0.5 * diff_var, 0.0) + 1e-30)


def force_deflection_rate_covariance(time_s, force, x, weight, xp=np):
    """The covariance of a force with a deflection's rate over the window [N m/s].

    With f~ and x~ the series about their weighted linear trends and ẋ~ the central difference
    (x~[k+1] - x~[k-1]) / (t[k+1] - t[k-1]) about its weighted mean,

        c_v = Σ w' f~ ẋ~ / Σ w',

    w' the weights of the samples whose two neighbours are in the window. On the lab rig the
    bottom mass takes f_tool = k_s x + R_d ẋ from the tool and gives the rock WOB = f_tool +
    W_bot - F_hyd - M_bot V' - R_seal V (SPEC §3). Over a limit cycle ẋ is uncorrelated with x
    and with ẍ, so c_v ~ R_d var(ẋ) less R_seal's small share. var(ẋ) grows with the tool's
    stiffness, so c_v depends on (k_s, R_d) in another direction than the spread of x does,
    and the pair separates the two, which the spreads of x and of the head position alone
    confound. (The in-phase covariance with x is k_s var(x) - M_bot cov(V', x); near the
    bottom mass's resonance on a soft tool the two nearly cancel, and at 1e-5 s it changed by
    up to 124 % with the step.) White sensor noise on f and on x, independent of each other,
    adds nothing to c_v in expectation (unlike a regression slope or a spread).
    """
    f = _trend_fit(time_s, time_s, force, weight, 0, xp)[1]
    r = _trend_fit(time_s, time_s, x, weight, 0, xp)[1]
    rate = (r[2:] - r[:-2]) / (time_s[2:] - time_s[:-2])
    inner = weight[1:-1] * (weight[2:] > 0) * (weight[:-2] > 0)
    rate = rate - weighted_mean(rate, inner, xp)
    return weighted_mean(f[1:-1] * rate, inner, xp)


def covariance_standard_error(var_a, var_b, noise_a, noise_b, n_effective):
    """Standard error of a covariance estimate of two series from their independent white noise.

    With var_a, var_b the series' variances (noise included) and noise_a, noise_b the noise
    variances, var(ĉ) ≈ (noise_a var_b + noise_b var_a) / N (the noise-noise term is counted
    twice, so this errs large). A floor for the feature's sigma.
    """
    return math.sqrt(max(noise_a * var_b + noise_b * var_a, 0.0) / n_effective)


def noise_variance(y):
    """White-noise variance of a series from its second differences, var(Δ²y) / 6: a vibration far
    below the sampling rate reaches it only by (ω dt)⁴ of its own variance."""
    return float(np.var(np.diff(y, 2)) / 6.0)


def rate_covariance_with_floor(time_s, force, x, weight, n_effective):
    """:func:`force_deflection_rate_covariance` of recorded series, and its standard error from their
    white noise (:func:`covariance_standard_error`, the noise from :func:`noise_variance`; the
    rate's is 2 n² / (2 dt)²): the value and a floor for the fit's sigma."""
    cov = float(force_deflection_rate_covariance(time_s, force, x, weight))
    rate = (x[2:] - x[:-2]) / (time_s[2:] - time_s[:-2])
    noise_rate = noise_variance(x) * 2.0 / float(np.median(time_s[2:] - time_s[:-2])) ** 2
    floor = covariance_standard_error(float(np.var(force)), float(np.var(rate)), noise_variance(force), noise_rate,
                                      n_effective)
    return cov, floor


def spread_standard_error(spread, noise_var, n_effective):
    """Standard error [m] of a noise-corrected spread s (:func:`estimators.vibration_std`) from white noise.

    var(s) is estimated as var(x) - var(Δx)/2: its error from noise of variance n² is
    SE(var) ≈ sqrt((4 s² n² + 2 n⁴)/N), so SE(s) ≈ SE(var)/(2s) (n/sqrt(N) for s >> n), and
    sqrt(SE(var)) where the vibration hides in the noise (s -> 0; a relative sigma would be
    ~0 there and swamp the loss). A floor for the feature's sigma.
    """
    se_var = math.sqrt((4.0 * spread**2 * noise_var + 2.0 * noise_var**2) / n_effective)
    return se_var / (2.0 * spread + math.sqrt(se_var))
