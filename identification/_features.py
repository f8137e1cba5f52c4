"""The fit's feature model: what a drill-off test's window says, on the simulated side and the data's.

Per test six features (:data:`FEATURES`): mean WOB, TOB (mean, or eq. B.4 from the mean speed
and RMS motor current), ROP (the slope of the bit position with the 1x-6x angle harmonics fitted
out), and, where the files carry the tool deflection, its detrended spread, the head position's
vibration about its trend and 1x-3x unbalance harmonics, and the covariance of the WOB with the
deflection's rate (the tool's damping seen through the limit cycle). Both sides use the loaders'
estimators (:mod:`identification.estimators`) with the same window weights, so every estimator
bias is the same on both sides and cancels.

The simulated side (:func:`features`) averages the features over several windows shifted across
the limit cycle's beat; the spread of those windows is returned beside the mean. The parameters
enter as z = log(p / p_reference) (:func:`apply_z`), so that every step stays positive.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from drilljax import State, simulate
from identification import estimators
from identification._record_start import record_state

__all__ = ["FEATURES", "AXIAL", "HEAD_HARMONICS", "apply_z", "features", "drilloff_functions",
           "measured_features", "test_taper"]

FEATURES = ("wob_n", "tob_nm", "rop_m_s", "deflection_std_m", "head_vibration_std_m",
            "wob_deflection_rate_cov_n_m_s")
AXIAL = slice(3, 6)  # the features measured only where the files carry the tool deflection / head position
# The head position's trend carries the rotor unbalance at 1x-3x Omega (thesis Fig. 5.18-5.19), fitted
# out beside it; higher orders would take the axial vibration itself (it is near 4x on the lab rig).
HEAD_HARMONICS = 3


def apply_z(base, z, reference, free: tuple):
    """``base`` with each free parameter set to reference_i exp(z_i) (z shape (p,))."""
    return base._replace(**{name: reference[i] * jnp.exp(z[i]) for i, name in enumerate(free)})


def window_features(tr, weight, from_current, harmonics: int, calibration):
    """The six features of one window (``weight``, shape (n_samples,)) of a simulated trajectory."""
    t, theta = tr.t, tr.theta
    wob = estimators.weighted_mean(tr.wob, weight, jnp)
    current = calibration.current_rms(tr.tob, tr.omega)
    tob = jnp.where(from_current > 0, estimators.tob_from_current(tr.omega, current, weight, calibration, jnp),
                    estimators.weighted_mean(tr.tob, weight, jnp))
    rop = estimators.rop_slope(t, theta, tr.u, weight, harmonics, jnp)
    deflection = estimators.vibration_std(t, tr.tool_compression, weight, jnp)
    head = estimators.vibration_std(t, tr.head_position, weight, jnp, theta, min(HEAD_HARMONICS, harmonics))
    damping = estimators.force_deflection_rate_covariance(t, tr.wob, tr.tool_compression, weight, jnp)
    return jnp.stack([wob, tob, rop, deflection, head, damping])


def features(params, settings, sensors, harmonics: int, calibration):
    """The test's features from the simulated series sampled like the data (SPEC §6 averages).

    ``sensors``: (weights, from_current, start): the test's windows over the saved samples,
    shape (n_windows, n_samples), each as long as the data's steady window (shifted
    across ``FitOptions.phase_span_s`` from the steady start; one window, at the record's own
    times, from a record start), 1.0 where the test's TOB comes from motor current, and the
    record's measured start (:class:`identification._record_start.RecordStart`) or None for
    the configured (steady) start. The estimators are the loaders' own (:mod:`identification.estimators`):
    mean WOB, TOB (mean, or eq. B.4 from mean speed and RMS current), ROP (slope with
    angle harmonics), the detrended standard deviation of the tool deflection over the
    window, that of the head position about its trend and 1x-3x angle harmonics
    (the unbalance), and the WOB's covariance with the deflection's rate
    (:func:`identification.estimators.force_deflection_rate_covariance`).

    Returns (features averaged over the windows, shape (6,); their standard deviation
    over the windows, shape (6,), 0 for one window; fault step).
    """
    weights, from_current, start = sensors
    initial = None
    if start is not None:  # the record's own measured state (identification._record_start)
        initial = State(*record_state(params, start, settings.rigid_coupling))
    tr = simulate(params, settings, check=False, initial=initial)  # the fault is read below, under jit/vmap
    per_window = jax.vmap(lambda w: window_features(tr, w, from_current, harmonics, calibration))(weights)
    n = weights.shape[0]
    spread = jnp.std(per_window, axis=0, ddof=1) if n > 1 else jnp.zeros(per_window.shape[1])
    return jnp.mean(per_window, axis=0), spread, tr.fault.step


def _drilloff_value(member, shared, *, settings, harmonics, calibration, free):
    base, sensors, z = member
    reference = shared
    return features(apply_z(base, z, reference, free), settings, sensors, harmonics, calibration)


def _drilloff_jacobian(member, shared, *, settings, harmonics, calibration, free):
    base, sensors = member
    z, reference = shared

    def f(zz):
        return features(apply_z(base, zz, reference, free), settings, sensors, harmonics, calibration)[0]

    value, spread, fault = features(apply_z(base, z, reference, free), settings, sensors, harmonics, calibration)
    return value, spread, jax.jacfwd(f)(z), fault


@functools.lru_cache(maxsize=16)
def drilloff_functions(settings, harmonics: int, calibration, free: tuple):
    # The same function objects for the same dataset shape, so that the compiled
    # sharded maps (keyed by function) are reused by every iteration and every fit.
    kw = {"settings": settings, "harmonics": harmonics, "calibration": calibration, "free": free}
    return functools.partial(_drilloff_value, **kw), functools.partial(_drilloff_jacobian, **kw)



def test_taper(test, taper: str):
    """The window weights of ``test``'s steady part (:func:`identification.estimators.window_taper`)."""
    return estimators.window_taper(len(test.time_s) - test.steady.start_index, taper)


def measured_features(tests, harmonics: int, taper: str, compliant: bool) -> tuple:
    """The data's features by the estimators the simulated side uses (:func:`features`).

    Each test over its steady window, weighted by :func:`test_taper`; the axial spreads only
    where the files carry them and the tool is compliant.

    Returns (features, shape (n_tests, len(FEATURES)), NaN where not measured; the mask of the
    measured ones, same shape; each axial feature's standard error from the sensor noise
    (:func:`identification.estimators.spread_standard_error`,
    :func:`identification.estimators.covariance_standard_error`), shape (n_tests, 3), a floor
    for its sigma).
    """
    rows, masks, floors = [], [], []
    for t in tests:
        window = t.steady_slice
        time = t.time_s[window] - t.time_s[0]
        weight = test_taper(t, taper)
        theta = estimators.rotation_angle(time, t.omega_rad_s[window])
        rop = float(estimators.rop_slope(time, theta, t.bit_position_m[window], weight, harmonics))
        wob = float(estimators.weighted_mean(t.wob_n[window], weight))
        if t.averages.torque_source == "motor_current_a":
            tob = float(estimators.tob_from_current(t.omega_rad_s[window], t.motor_current_a[window], weight,
                                                    t.calibration))
        else:
            tob = float(estimators.weighted_mean(t.tob_nm[window], weight))
        spreads, floor = [np.nan] * 3, [0.0] * 3
        series = []
        n_effective = float(estimators.effective_samples(weight))
        if t.tool_deflection_m is not None and compliant:
            x = t.tool_deflection_m[window]
            series.append((0, x, weight, None, 0))
            spreads[2], floor[2] = estimators.rate_covariance_with_floor(time, t.wob_n[window], x, weight, n_effective)
        if t.head_position_m is not None and compliant:
            series.append((1, t.head_position_m[window], weight, theta, min(HEAD_HARMONICS, harmonics)))
        for j, x, w, angle, orders in series:
            spreads[j] = float(estimators.vibration_std(time, x, w, np, angle, orders))
            floor[j] = estimators.spread_standard_error(spreads[j], float(np.var(np.diff(x)) / 2), n_effective)
        rows.append([wob, tob, rop, *spreads])
        masks.append([True, True, True, *np.isfinite(spreads)])
        floors.append(floor)
    return np.asarray(rows), np.asarray(masks), np.asarray(floors)
