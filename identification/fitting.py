"""Gradient-based identification through the simulator (``drilljax fit``).

Every drill-off test is simulated with the variant-2 rig model at its own applied
weight, speed, pressure and flow (one compiled function for the whole dataset,
sharded over devices), and every drop test with the same equations
(``drilljax.drops``). One joint weighted least-squares loss

    L(z) = 1/2 sum_i r_i(z)^2,   r_i = (simulated_i - measured_i) / sigma_i

is minimised over the free parameters, mapped to stay positive as
p = p_start exp(z), by Levenberg-Marquardt steps written as an optax gradient
transformation (``scale_by_levenberg_marquardt``).

Residuals: per drill-off test its WOB, TOB and ROP and, where the files carry the tool
deflection, that deflection's detrended standard deviation over the window (the axial
vibration's spread on its limit cycle; the spread's growth, which measures the unknown
start rather than the rig, is not compared) and, where they carry the head position, the
head's vibration about its trend and 1x-3x unbalance harmonics (the top mass moves by ~
k_s/(M_top w^2) times the deflection, which the spreads alone leave on a valley of k_s
against R_d; offsets cancel); per drop test the position curve, simulated under the
rig's own weights (SPEC §5: W_top the drop's manifest ``weight_n`` if given, else
``rig.weight_top_n``; never the drilling load ``operation.applied_weight_n``). The
simulated features come from the simulated series sampled like the data (the same
sampling step, WOB and current averaged over each sample interval as a DAQ does; each
test's data are compared over their own steady window, the simulation over windows as long
after ``FitOptions.settle_s`` of settling, averaged over ``FitOptions.phase_windows`` shifted
across ``phase_span_s`` (the limit cycle's amplitude beats slowly), so that neither start
matters, their scatter flooring each residual's sigma; Hann-
weighted on both sides so that the phase of a limit cycle at the window's edges does not
leak into the features: ``FitOptions.window_taper``; the "measured" values in the report
are therefore these weighted averages, not the loader's flat ones) and reduced by the
loaders' own estimators (``identification.estimators``: ROP with the 1x-6x angle
harmonics fitted out, TOB by eq. B.4 from the RMS current where the data give current),
so every estimator bias is the same on both sides and cancels.

Jacobians: forward mode (``jax.jacfwd`` of each test's features with respect to
z, memory independent of the simulated time). Where the bit loses contact
(V or Omega through zero), explicit Euler steps through the c1 = -2e5 sigmoid band
and the pathwise derivative is meaningless (non-finite or absurdly large; see the
README). Such a test is flagged and its Jacobian is taken as a secant over
a finite step (``FitOptions.secant_step`` in z, i.e. a few percent in the
parameters), which averages over the fast switching. Which test used which is
reported; nothing is silent.

Chaos: twin runs with the start kick changed by 1e-6 and by 1e-7 measure how much
each test's features depend on the start. That spread is added to the residual
sigmas; a test whose spread exceeds ``chaos_limit`` and does not shrink with the
kick is chaotic and excluded, at the start or at the optimum (then the fit is repeated
once without it); the fit refuses if too few remain or if that recurs. Where that
happens above ``friction_band_dt_limit_s`` the message says the chaos may be an
integration artifact (it is on the rigid tool).

Standard errors: the larger of two, per parameter (both are reported).
- Gauss-Newton: J^T J at the optimum, with each residual group's sigma re-estimated from
  its own residuals (and no less than each drill-off residual's beat-phase scatter, the
  part of the data's error that the sensor noise does not show), so cov(z) = s^2 (J^T J)^-1
  and stderr(p) = p stderr(z).
- The leave-one-record-out jackknife (:func:`jackknife_covariance`): how far the estimate
  moves when one drill-off or drop test is left out. Gauss-Newton takes every residual as
  independent; a record's residuals share its model error (a drop's 1e5 samples, a test's
  beat phase and what the integrator and the model leave out), which the fit absorbs into
  the parameters, most into those the data pin weakly (k_s, R_d). On the 600 kN/m study's
  draw 2 under imex-switch, k_s was -4.85 % off at 24 Gauss-Newton standard errors.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np
import optax

from drilljax import simulate
from drilljax.batch import map_over_devices
from drilljax.drops import simulate_drop
from drilljax.lab_rig import friction_band_dt_limit_s
from identification import estimators
from identification._estimates import Estimate, parameter_frame
from identification.data import SteadyDetection

FIT_PARAMETERS = ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu", "tool_stiffness_n_m", "tool_damping_ns_m",
                  "rack_pinion_ns_m", "seal_ns_m")
ROCK_PARAMETERS = FIT_PARAMETERS[:4]
FEATURES = ("wob_n", "tob_nm", "rop_m_s", "deflection_std_m", "head_vibration_std_m")
_AXIAL = slice(3, 5)  # the features measured only where the files carry the tool deflection / head position
# The head position's trend carries the rotor unbalance at 1x-3x Omega (thesis Fig. 5.18-5.19), fitted
# out beside it; higher orders would take the axial vibration itself (it is near 4x on the lab rig).
HEAD_HARMONICS = 3
# Initial residual scales (re-estimated from the residuals after a first convergence).
_INITIAL_RELATIVE_SIGMA = {"wob_n": 0.01, "tob_nm": 0.01, "rop_m_s": 0.01, "deflection_std_m": 0.05,
                          "head_vibration_std_m": 0.05}
_INITIAL_DROP_SIGMA_M = 1e-3


class FitError(ValueError):
    """The data cannot identify what was asked (e.g. a free parameter nothing depends on)."""


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Knobs of the fit.

    max_iterations: Levenberg-Marquardt iterations per pass (two passes: the second
      after re-estimating each residual group's sigma).
    tolerance: converged when the relative loss decrease and the largest step in z
      fall below it.
    loss_resolution: converged when a step changes 1/2 chi^2 (residuals in units of
      their sigmas) by less than this, up or down: the parameters then move by ~0.1
      standard errors, statistically nothing.
    secant: "forward" (default): the secant Jacobian is (f(z + h e_k) - f(z))/h, p simulations per
      test and iteration, f(z) being known; "central": (f(z + h e_k) - f(z - h e_k))/(2h), 2p. Every
      test of the compliant tools' limit cycles needs the secant, and it is most of a fit's cost: on
      the 600 kN/m study's draw 1, 12 Jacobians of 6 tests took 1152 of ~1400 simulations (459 s).
      The one-sided slope's curvature error, ~h/2 relative, moves the Gauss-Newton steps, not the
      optimum, which the residuals place.
    secant_step: step h in z of the secant used where forward-mode
      derivatives are meaningless (0.02: +-2 % in the parameter).
    jacobian_limit: a forward-mode relative sensitivity d ln f/d z of a window mean
      (WOB, TOB, ROP) above this marks the test's derivative as meaningless.
    rough_tolerance: at the first Jacobian every test's forward-mode derivative is
      compared with its secant; a relative mismatch above this marks the response as
      rough (fine wiggles on the trend) and the test uses the secant from then on.
    max_step: trust region: the largest change of any z in one iteration (0.1: ~10 %
      in its parameter). A full Gauss-Newton step from a start far off the optimum can
      leap across a ridge of the loss into another valley (the axial features have
      several: a stiffer, more damped tool grows its vibration alike); walking
      downhill in bounded steps keeps to the start's valley.
    window_taper: weights of every test's window in the drill-off features, the same
      on the data and the simulated side: "hann" (default) or "none" (flat). See
      :func:`identification.estimators.window_taper`.
    drop_points: at most this many samples of each drop curve are residuals (default: every
      sample of a 1 kHz record). A string drop carries the tool: k_s sets how far the bit
      hangs below the head (W_bot/k_s), R_d how the release rings. Between the fit's two
      minima on the 600 kN/m study data (k_s +33 %, R_d -51 % against the truth) the
      string drop differs by 35-55 um, a 5-sigma difference over a 500-sample record with
      0.2 mm laser noise, but 2.2 sigma over 100 samples (the earlier default).
    rough_limit: a rough test (its pathwise derivative disagrees with the secant) makes the
      fit NOT RELIABLE when its means wiggle by more than this many residual sigmas under
      0.1-1 % parameter changes; below it the wiggles are in the sigmas and the data, not
      the wiggles, place the optimum (measured: the 600 kN/m study's draw 1, wiggles of
      0.1-0.3 sigma, every parameter within 1.4 SE of the truth).
    chaos_limit: a test whose window means move by more than this (relative) under a
      1e-6 change of the start kick, and by no less than a third of that under a
      1e-7 change, is chaotic: its means are one draw of a random variable, not a
      function of the parameters, and it is excluded from the fit. (A smooth but
      sensitive response moves ten times less under the ten times smaller kick.)
    settle_s: the least simulated time [s] before a test's comparison stretch: the
      data's steady window is compared with as long a stretch of simulation, at the
      same time from the start, or from ``settle_s`` if the window begins earlier, so
      that the statistics compared are those of the settled motion on both sides and
      neither start matters (SPEC §5: a record starts wherever the rig was). On the
      Table 5.2 tools the axial vibration settles into its limit cycle within 3-6 s.
      0 compares at the data's own times (a simulation from the data's own start).
    step_correction: correct the simulated drill-off features for the integrator's
      first-order step error (Richardson): after the first pass, the features at dt and
      at dt/2 give e = 2 (f(dt) - f(dt/2)) ~ f(dt) - f(0), and f(dt) - e is compared
      with the data from then on. Lab data are the dt -> 0 limit; at 1e-5 s imex-euler
      biases the deflection spread by ~0.15 % on the 600 kN/m tool, which the fit would
      otherwise absorb into k_s (+5.6 %) and, through the vibration's effect on the mean
      ROP, epsilon (-1.9 %). Off for data that drilljax made at the fit's own dt.
    phase_windows, phase_span_s: the simulated features are the average of this many windows,
      each as long as the data's steady window, shifted evenly across phase_span_s [s] of
      further settled simulation; their spread, times sqrt(1 + 1/phase_windows), is each
      residual's least sigma. Why: the settled axial motion of a compliant tool is a limit
      cycle whose amplitude beats (47-65 um over a 2.5-3 s period on the 600 kN/m tool at
      1700 N), so the statistics of one window of a few seconds depend on where in the beat
      it falls, that is on the unknown start: from four kicks of 1-4 % the deflection spread
      of a 3 s window scatters by 3 % and the mean ROP by 0.17 %. One simulated window from
      the fit's own start, the same for every test, put every test at the same phase and
      biased them alike (ROP -0.8 %, spreads +3-6 % at the true parameters; the study's draw
      with 3 s windows missed k_s by -12 % at 15 standard errors). One window (no average) when
      settle_s is 0: the data come from the simulation's own start.
    """

    max_iterations: int = 40
    tolerance: float = 1e-7
    loss_resolution: float = 0.01
    secant_step: float = 0.02
    secant: str = "forward"
    jacobian_limit: float = 1e3
    rough_tolerance: float = 0.3
    max_step: float = 0.1
    window_taper: str = "hann"
    drop_points: int = 100_000
    initial_damping: float = 1e-3
    chaos_limit: float = 3e-4
    rough_limit: float = 0.5
    settle_s: float = 6.0
    step_correction: bool = True
    phase_windows: int = 4
    phase_span_s: float = 3.0

    def __post_init__(self):
        if self.window_taper not in estimators.TAPERS:
            raise ValueError(f"FitOptions.window_taper = {self.window_taper!r}: expected one of "
                             f"{', '.join(estimators.TAPERS)}")
        if self.secant not in ("forward", "central"):
            raise ValueError(f"FitOptions.secant = {self.secant!r}: expected 'forward' or 'central'")
        if not self.max_step > 0:
            raise ValueError(f"FitOptions.max_step = {self.max_step!r}: must be positive")
        if self.phase_windows < 1 or (self.phase_windows > 1 and not self.phase_span_s > 0):
            raise ValueError(f"FitOptions.phase_windows = {self.phase_windows!r}, phase_span_s = "
                             f"{self.phase_span_s!r}: need at least one window and, for several, a positive span")


class LMState(NamedTuple):
    damping: jax.Array


def scale_by_levenberg_marquardt(initial_damping: float = 1e-3,
                                 max_step: float = math.inf) -> optax.GradientTransformationExtraArgs:
    """Levenberg-Marquardt as an optax transformation.

    ``update(grads, state, params, *, hessian, improved)`` turns the loss gradient
    g = J^T r into the step -(J^T J + lambda diag(J^T J))^-1 g, scaled down as a whole
    (its direction kept) where its largest component exceeds ``max_step``. ``improved``
    (did the last step lower the loss?) adapts lambda: /3 on success, x4 on failure.
    """

    def init(params):
        del params
        return LMState(jnp.asarray(initial_damping, jnp.float64))

    def update(grads, state, params=None, *, hessian, improved=True, **_):
        del params
        damping = jnp.where(improved, state.damping / 3.0, state.damping * 4.0)
        diag = jnp.diag(hessian)
        system = hessian + damping * jnp.diag(jnp.where(diag > 0, diag, 1.0))
        step = -jnp.linalg.solve(system, grads)
        largest = jnp.max(jnp.abs(step))
        step = step * jnp.minimum(1.0, max_step / jnp.maximum(largest, 1e-300))
        return step, LMState(damping)

    return optax.GradientTransformationExtraArgs(init, update)


# ------------------------------------------------------------------ per-test model


def drop_weight_n(drop, params) -> float:
    """W_top of a drop test [N]: its manifest ``weight_n`` if given, else the config's ``rig.weight_top_n``."""
    weight = getattr(drop, "weight_n", None)
    return float(params.weight_top_n if weight is None else weight)


def _apply(base, z, reference, free: tuple):
    return base._replace(**{name: reference[i] * jnp.exp(z[i]) for i, name in enumerate(free)})


def _window_features(tr, weight, from_current, harmonics: int, calibration):
    """The five features of one window (``weight``, shape (n_samples,)) of a simulated trajectory."""
    t, theta = tr.t, tr.theta
    wob = estimators.weighted_mean(tr.wob, weight, jnp)
    current = calibration.current_rms(tr.tob, tr.omega)
    tob = jnp.where(from_current > 0, estimators.tob_from_current(tr.omega, current, weight, calibration, jnp),
                    estimators.weighted_mean(tr.tob, weight, jnp))
    rop = estimators.rop_slope(t, theta, tr.u, weight, harmonics, jnp)
    deflection = estimators.vibration_std(t, tr.tool_compression, weight, jnp)
    head = estimators.vibration_std(t, tr.head_position, weight, jnp, theta, min(HEAD_HARMONICS, harmonics))
    return jnp.stack([wob, tob, rop, deflection, head])


def _features(params, settings, sensors, harmonics: int, calibration):
    """The test's features from the simulated series sampled like the data (SPEC §6 averages).

    ``sensors``: (weights, from_current): the test's windows over the saved samples,
    shape (n_windows, n_samples), each as long as the data's steady window and shifted
    across ``FitOptions.phase_span_s``, and 1.0 where the test's TOB comes from motor
    current. The estimators are the loaders' own (:mod:`identification.estimators`):
    mean WOB, TOB (mean, or eq. B.4 from mean speed and RMS current), ROP (slope with
    angle harmonics), the detrended standard deviation of the tool deflection over the
    window, and that of the head position about its trend and 1x-3x angle harmonics
    (the unbalance).

    Returns (features averaged over the windows, shape (5,); their standard deviation
    over the windows, shape (5,), 0 for one window; fault step).
    """
    weights, from_current = sensors
    tr = simulate(params, settings, check=False)  # the fault is read below, under jit/vmap
    per_window = jax.vmap(lambda w: _window_features(tr, w, from_current, harmonics, calibration))(weights)
    n = weights.shape[0]
    spread = jnp.std(per_window, axis=0, ddof=1) if n > 1 else jnp.zeros(per_window.shape[1])
    return jnp.mean(per_window, axis=0), spread, tr.fault.step


def _drilloff_value(member, shared, *, settings, harmonics, calibration, free):
    base, sensors, z = member
    reference = shared
    return _features(_apply(base, z, reference, free), settings, sensors, harmonics, calibration)


def _drilloff_jacobian(member, shared, *, settings, harmonics, calibration, free):
    base, sensors = member
    z, reference = shared

    def f(zz):
        return _features(_apply(base, zz, reference, free), settings, sensors, harmonics, calibration)[0]

    value, spread, fault = _features(_apply(base, z, reference, free), settings, sensors, harmonics, calibration)
    return value, spread, jax.jacfwd(f)(z), fault


@functools.lru_cache(maxsize=16)
def _drilloff_functions(settings, harmonics: int, calibration, free: tuple):
    # The same function objects for the same dataset shape, so that the compiled
    # sharded maps (keyed by function) are reused by every iteration and every fit.
    kw = {"settings": settings, "harmonics": harmonics, "calibration": calibration, "free": free}
    return functools.partial(_drilloff_value, **kw), functools.partial(_drilloff_jacobian, **kw)


# ------------------------------------------------------------------ results


@dataclasses.dataclass
class FitResult:
    """Outcome of :func:`fit` (SPEC §6 ``fit.json`` via :meth:`to_json_dict`)."""

    parameters: dict  # name -> Estimate (value, stderr, start, stderr_gauss_newton, stderr_jackknife)
    fixed: dict  # name -> value (not free)
    correlation: np.ndarray
    free: tuple
    loss_history: list
    converged: bool
    iterations: int
    tests: list  # per drill-off test: measured and simulated features, jacobian method
    drops: list  # per drop: test_id, kind, weight_n (the W_top it was simulated under), rms residual
    warnings: list
    fitted_config: object
    drop_curves: list = dataclasses.field(default_factory=list)
    excluded: list = dataclasses.field(default_factory=list)
    # Tests whose window means are rough in the parameters (finite forward-mode derivatives that
    # disagree with the secant). With any, the optimum is one local minimum among many and the standard
    # errors, although widened by the measured wiggles, can be too small: reliable is False.
    rough_tests: list = dataclasses.field(default_factory=list)
    second_pass_start: int = 0  # index in loss_history where the re-estimated sigmas start

    def to_frame(self):
        """The free parameters as a DataFrame: index ``parameter``, columns value, stderr, start,
        stderr_gauss_newton, stderr_jackknife (SI units)."""
        return parameter_frame(self.parameters)

    @property
    def reliable(self) -> bool:
        return self.converged and not self.rough_tests

    def to_json_dict(self) -> dict:
        return {
            "parameters": {k: v.to_json() for k, v in self.parameters.items()},
            "start": {k: v["start"] for k, v in self.parameters.items()},
            "fixed": self.fixed,
            "free": list(self.free),
            "correlation": {"names": list(self.free), "matrix": np.asarray(self.correlation).tolist()},
            "loss_history": self.loss_history,
            "second_pass_start": self.second_pass_start,
            "converged": self.converged,
            "iterations": self.iterations,
            "tests": self.tests,
            "drops": self.drops,
            "warnings": self.warnings,
            "excluded_tests": self.excluded,
            "rough_tests": self.rough_tests,
            "reliable": self.reliable,
        }


# ------------------------------------------------------------------ the fit


class _Problem:
    """Everything fixed for one dataset: batched test inputs, targets, compiled functions."""

    def __init__(self, config, dataset, drops, free, options: FitOptions, start: dict):
        self.config = config
        self.options = options
        self.free = tuple(free)
        self.tests = list(dataset) if dataset is not None else []
        self.drops = list(drops or [])
        dt = config.dt_s
        self.reference = jnp.asarray([float(start[name]) for name in self.free], jnp.float64)

        # One Settings for every test, so the dataset compiles once: the simulated series
        # are sampled like the data (sample k at k * sample_dt from the record's start)
        # and each test's features are taken over its own steady window by weights.
        if self.tests:
            sample_dt = float(np.median([t.dt_s for t in self.tests]))
            # 1e-3: the mean step of jittered time stamps (SPEC §5) is known to ~jitter / n
            odd = [t.test_id for t in self.tests if abs(t.dt_s / sample_dt - 1) > 1e-3]
            if odd:
                raise FitError(f"tests {', '.join(odd)} are sampled at another rate than the others "
                               f"({1 / sample_dt:g} Hz); fit tests of one sampling rate together")
            save_every = max(1, round(sample_dt / dt))
            if abs(save_every * dt / sample_dt - 1) > 1e-3:
                raise FitError(f"the sampling step {sample_dt:g} s is not a whole number of simulation steps "
                               f"(numerics.dt_s = {dt:g} s); choose a dt_s that divides it")
            # A record starts wherever the rig was (SPEC §5), the simulation from exact
            # steady drilling plus a kick: only the settled part of each is comparable.
            # Each test's data window (its steady part) is compared with a simulated
            # stretch as long, at the same time from the start where that is at least
            # settle_s, else starting at settle_s.
            settle = round(options.settle_s / sample_dt)
            lengths = [len(t.time_s) - t.steady.start_index for t in self.tests]
            offsets = [max(t.steady.start_index, settle) for t in self.tests]
            # The settled motion can be a limit cycle whose amplitude beats slowly (a
            # 2.5-3 s modulation on the 600 kN/m tool): one window's statistics then
            # depend on where in the beat it falls, i.e. on the start. The simulated
            # side averages windows shifted across phase_span_s; their spread is the
            # scatter of the data's single window (FitOptions.phase_windows).
            self.n_windows = options.phase_windows if options.settle_s > 0 else 1
            span = round(options.phase_span_s / sample_dt) if self.n_windows > 1 else 0
            shifts = np.linspace(0, span, self.n_windows).round().astype(int)
            n_samples = max(o + n for o, n in zip(offsets, lengths)) + span
            duration = n_samples * save_every * dt
            run = config.replace({"numerics.duration_s": duration, "numerics.save_every": save_every,
                                  "analysis.window_start_s": min(offsets) * sample_dt})
            self.settings = dataclasses.replace(run.settings, interval_mean_forces=True)
            self.harmonics = min(
                estimators.harmonics_resolved(estimators.rotation_angle(t.time_s[t.steady_slice],
                                                                        t.omega_rad_s[t.steady_slice]),
                                              len(t.time_s) - t.steady.start_index, SteadyDetection.harmonics)
                for t in self.tests)
            weight = np.zeros((len(self.tests), self.n_windows, self.settings.n_samples))
            for i, t in enumerate(self.tests):
                for k, shift in enumerate(shifts):
                    weight[i, k, offsets[i] + shift:offsets[i] + shift + lengths[i]] = self._taper(t)
            from_current = np.asarray([float(t.averages.torque_source == "motor_current_a") for t in self.tests])
            self.sensors = (jnp.asarray(weight), jnp.asarray(from_current))
            calibration = self.tests[0].calibration
            bases = [_test_config(config, t, getattr(dataset, "manifest", None)).params for t in self.tests]
            self.base = jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs, jnp.float64), *bases)
            self.measured, self.mask = self._measured_features()
            self.value_fn, self.jac_fn = _drilloff_functions(self.settings, self.harmonics, calibration, self.free)
        self.drop_data = [self._drop_target(d) for d in self.drops]
        self.secant_reason = {}  # test index -> why its Jacobian is a secant (kept for the whole fit)
        self._secant_cache = (np.zeros((len(self.tests), len(FEATURES), len(self.free)))
                              if self.tests else None)  # raw (unscaled) secant Jacobians, last computed
        self.rough_checked = False
        self.chaos = np.zeros_like(self.measured) if self.tests else None
        self.phase = np.zeros_like(self.measured) if self.tests else None  # see _phase_scatter
        # Step-error correction of the simulated features (FitOptions.step_correction), set by
        # fit() after the first pass; zero until then.
        self.step_bias = np.zeros_like(self.measured) if self.tests else None
        self.sigma = self._initial_sigma()

    # -- targets
    def _taper(self, test):
        return estimators.window_taper(len(test.time_s) - test.steady.start_index, self.options.window_taper)

    def _measured_features(self):
        """The data's features by the estimators the simulated side uses (:func:`_features`)."""
        rows, masks, floors = [], [], []
        for t in self.tests:
            window = t.steady_slice
            time = t.time_s[window] - t.time_s[0]
            weight = self._taper(t)
            theta = estimators.rotation_angle(time, t.omega_rad_s[window])
            rop = float(estimators.rop_slope(time, theta, t.bit_position_m[window], weight, self.harmonics))
            wob = float(estimators.weighted_mean(t.wob_n[window], weight))
            if t.averages.torque_source == "motor_current_a":
                tob = float(estimators.tob_from_current(t.omega_rad_s[window], t.motor_current_a[window], weight,
                                                        t.calibration))
            else:
                tob = float(estimators.weighted_mean(t.tob_nm[window], weight))
            spreads, floor = [np.nan] * 2, [0.0] * 2
            compliant = not self.config.settings.rigid_coupling
            series = []
            if t.tool_deflection_m is not None and compliant:
                x = t.tool_deflection_m[window]
                series.append((0, x, weight, None, 0))
            if t.head_position_m is not None and compliant:
                series.append((1, t.head_position_m[window], weight, theta, min(HEAD_HARMONICS, self.harmonics)))
            for j, x, w, angle, orders in series:
                spreads[j] = float(estimators.vibration_std(time, x, w, np, angle, orders))
                floor[j] = _spread_standard_error(spreads[j], float(np.var(np.diff(x)) / 2),
                                                  float(estimators.effective_samples(w)))
            rows.append([wob, tob, rop, *spreads])
            masks.append([True, True, True, *np.isfinite(spreads)])
            floors.append(floor)
        self.axial_floor = np.asarray(floors)
        return np.asarray(rows), np.asarray(masks)

    def _drop_target(self, drop):
        # The drop is simulated on a grid of whole steps near the data's rate and read at
        # the recorded times (linear interpolation): jittered time stamps are used as
        # recorded, and on a uniform record the grid points are the samples.
        dt = self.config.dt_s
        save_every = max(1, round(drop.dt_s / dt))
        n = len(drop.time_s)
        pick = np.unique(np.linspace(0, n - 1, min(self.options.drop_points, n)).round().astype(int))
        grid_n = int(math.ceil(float(drop.time_s[-1]) / (save_every * dt))) + 2
        return {"drop": drop, "save_every": save_every, "n_steps": grid_n * save_every, "pick": pick,
                "times": jnp.asarray(drop.time_s[pick], jnp.float64),
                "measured": np.asarray(drop.position_m)[pick]}

    def _initial_sigma(self):
        sig = {}
        if self.tests:
            scale = np.abs(np.where(self.mask, self.measured, 1.0))
            rel = np.asarray([_INITIAL_RELATIVE_SIGMA[f] for f in FEATURES])
            sig["drilloff"] = np.maximum(scale * rel, 1e-12)
            sig["drilloff"][:, _AXIAL] = np.maximum(sig["drilloff"][:, _AXIAL], self.axial_floor)
        for kind in ("head", "string"):
            sig[kind] = _INITIAL_DROP_SIGMA_M
        return sig

    # -- model evaluation
    def drilloff(self, z, *, jacobian: bool):
        if not self.tests:
            return None
        shared = (z, self.reference)
        if not jacobian:
            n = len(self.tests)
            members = (self.base, self.sensors, jnp.broadcast_to(z, (n, z.size)))
            value, _, fault = map_over_devices(self.value_fn, members, self.reference)
            return np.asarray(value), None, np.asarray(fault), None
        n = len(self.tests)
        secant_name = (f"secant (+-{self.options.secant_step:g} in log p)" if self.options.secant == "central"
                       else f"secant (+{self.options.secant_step:g} in log p)")
        if len(self.secant_reason) == n:
            # Every test needs the secant: skip the forward-mode pass (the costlier
            # half of an iteration) and difference directly.
            value, _, fault, _ = self.drilloff(z, jacobian=False)
            return value, self._secant(z, list(range(n)), value), fault, self._methods(secant_name)
        value, _, jac, fault = map_over_devices(self.jac_fn, (self.base, self.sensors), shared)
        value, jac, fault = np.asarray(value), np.array(jac), np.asarray(fault)
        # Relative sensitivities d ln f/d z of the window means: order 1 for a smooth
        # response (d ln ROP/d ln eps is about -1); through a contact switch they blow up.
        scale = np.maximum(np.abs(value[:, :3, None]), 1e-300)
        relative = jac[:, :3] / scale
        for i in range(n):
            if i not in self.secant_reason and (not np.all(np.isfinite(jac[i][self.mask[i]]))
                                                or np.max(np.abs(relative[i])) > self.options.jacobian_limit):
                self.secant_reason[i] = "forward-mode derivative non-finite or beyond jacobian_limit"
        if not self.rough_checked:
            # Once, at the start: compare every test's pathwise derivative with the secant.
            # Where they differ the response is rough (e.g. the chatter's phase against the
            # previous blade's cut shifts with the parameters): exact derivatives of fine
            # wiggles, not of the trend a fit must follow.
            self.rough_checked = True
            secant = self._secant(z, list(range(n)), value)
            for i in range(n):
                if i in self.secant_reason:
                    continue
                fw, sc = relative[i][self.mask[i, :3]], (secant[i, :3] / scale[i])[self.mask[i, :3]]
                mismatch = np.linalg.norm(fw - sc) / max(np.linalg.norm(sc), 1e-12)
                if mismatch > self.options.rough_tolerance:
                    self.secant_reason[i] = (f"rough response: the forward-mode derivative differs from the secant "
                                             f"by {mismatch:.0%}")
            if self.secant_reason:
                jac[list(self.secant_reason)] = secant[list(self.secant_reason)]
            return value, jac, fault, self._methods(secant_name)
        if self.secant_reason:
            tests = list(self.secant_reason)
            jac[tests] = self._secant(z, tests, value[tests])
        return value, jac, fault, self._methods(secant_name)

    def _methods(self, secant_name):
        return [f"{secant_name}: {self.secant_reason[i]}" if i in self.secant_reason else "forward-mode"
                for i in range(len(self.tests))]

    def _shifted(self, z, tests, deltas):
        """Features of each test in ``tests`` at z + each row of ``deltas``.

        Shape (len(tests), len(deltas), len(FEATURES)).
        """
        members_z, index = [], []
        for i in tests:
            for d in deltas:
                members_z.append(np.asarray(z) + d)
                index.append(i)
        # Pad to the size for all tests, so that one compiled batch serves every call.
        full = len(self.tests) * len(deltas)
        used = len(index)
        members_z += [members_z[-1]] * (full - used)
        index += [index[-1]] * (full - used)
        base, sensors = jax.tree_util.tree_map(lambda x: x[np.asarray(index)], (self.base, self.sensors))
        value, _, _ = map_over_devices(self.value_fn, (base, sensors, jnp.asarray(np.stack(members_z))),
                                       self.reference)
        return np.asarray(value)[:used].reshape(len(tests), len(deltas), len(FEATURES))

    def _secant(self, z, tests, value):
        """Secant Jacobians of ``tests`` at z, shape (len(tests), len(FEATURES), p); ``value``: their
        features at z, shape (len(tests), len(FEATURES)) (FitOptions.secant)."""
        h = self.options.secant_step
        eye = np.eye(z.size) * h
        up = self._shifted(z, tests, eye)
        if self.options.secant == "central":
            down = self._shifted(z, tests, -eye)
            jac = (up - down) / (2 * h)
        else:
            jac = (up - np.asarray(value)[:, None, :]) / h
        jac = np.transpose(jac, (0, 2, 1))
        self._secant_cache[list(tests)] = jac
        return jac

    def drop(self, target, z, *, jacobian: bool):
        drop = target["drop"]
        base = self.config.params
        reference = self.reference
        free = self.free
        rigid = self.config.settings.rigid_coupling

        def f(zz):
            p = _apply(jax.tree_util.tree_map(jnp.asarray, base), zz, reference, free)
            # The weight on the head in this drop (SPEC §5), never the drilling load:
            # the manifest's weight_n, else the config's rig.weight_top_n (already in p).
            if drop.weight_n is not None:
                p = p._replace(weight_top_n=jnp.asarray(drop.weight_n, jnp.float64))
            t, pos = simulate_drop(p, kind=drop.kind, dt_s=self.config.dt_s, n_steps=target["n_steps"],
                                   save_every=target["save_every"], rigid_coupling=rigid)
            return jnp.interp(target["times"], t, pos)

        if jacobian:
            return np.asarray(f(z)), np.asarray(jax.jacfwd(f)(z))
        return np.asarray(f(z)), None

    def residuals(self, z, *, jacobian: bool):
        parts, jparts, info = [], [], {}
        if self.tests:
            value, jac, fault, methods = self.drilloff(z, jacobian=jacobian)
            value = value - self.step_bias
            r = (value - self.measured) / self.sigma["drilloff"]
            parts.append(r[self.mask])
            clusters = [np.nonzero(self.mask)[0]]  # each masked residual's test, in r[mask]'s order
            info.update(value=value, fault=fault, methods=methods)
            if jacobian:
                jparts.append((jac / self.sigma["drilloff"][:, :, None])[self.mask])
        else:
            clusters = []
        info["drops"] = []
        for k, target in enumerate(self.drop_data):
            sim, jac = self.drop(target, z, jacobian=jacobian)
            sigma = self.sigma[target["drop"].kind]
            parts.append((sim - target["measured"]) / sigma)
            clusters.append(np.full(len(sim), len(self.tests) + k))
            info["drops"].append(sim)
            if jacobian:
                jparts.append(jac / sigma)
        r = np.concatenate(parts)
        info["clusters"] = np.concatenate(clusters)  # the record (test, then drop) each residual comes from
        return r, (np.concatenate(jparts) if jacobian else None), info

    def step_error(self, z):
        """The simulated features' first-order step error at z, e = 2 (f(dt) - f(dt/2)) ~ f(dt) - f(0),
        shape (n_tests, len(FEATURES)) (zero where masked or not finite)."""
        half = self.config.replace({"numerics.dt_s": self.config.dt_s / 2})
        start = {name: float(v) for name, v in zip(self.free, np.asarray(self.reference), strict=True)}
        twin = _Problem(half, self.tests, None, self.free, self.options, start)
        fine, _, _, _ = twin.drilloff(z, jacobian=False)
        coarse, _, _, _ = self.drilloff(z, jacobian=False)
        error = 2.0 * (np.asarray(coarse) - np.asarray(fine))
        return np.where(self.mask & np.isfinite(error), error, 0.0)

    def roughness(self, z, steps=(1e-3, 1e-2)):
        """RMS departure of every secant test's features from the secant's straight line under +-``step``
        changes of each log-parameter, the largest over ``steps``, shape (n_tests, len(FEATURES)); zero for
        forward-mode tests. (The secant's own curvature error, O(step^2) relative, is included:
        tiny for smooth tests.)

        A smooth response follows its Jacobian at that scale to O(step^2); a rough one
        (wiggles finer than the secant's +-2 %) departs by the wiggles' amplitude: model
        noise that no amount of data removes, so it belongs in the residual sigma.
        Uses the last secant Jacobians computed (at z, by the final Jacobian of the fit).
        """
        out = np.zeros_like(self.measured)
        secant = sorted(self.secant_reason)
        if not secant:
            return out
        p = z.size
        value, _, _, _ = self.drilloff(z, jacobian=False)
        raw = self._secant_cache  # unscaled, unmasked secant Jacobians
        for step in steps:
            deltas = np.concatenate([np.eye(p), -np.eye(p)]) * step
            # in two batches of p, the secant's own batch shape (one compilation)
            shifted = np.concatenate([self._shifted(z, secant, deltas[:p]), self._shifted(z, secant, deltas[p:])],
                                     axis=1)  # (len(secant), 2p, len(FEATURES))
            for j, i in enumerate(secant):
                predicted = value[i][None, :] + deltas @ raw[i].T
                out[i] = np.maximum(out[i], np.sqrt(np.mean((shifted[j] - predicted) ** 2, axis=0)))
        return np.where(self.mask, out, 0.0)

    def measure_chaos(self, z, kick: float = 1e-6):
        """Twin runs: features at the start kick p and at p (1 + kick) + kick, per test, and once more at a
        kick ten times smaller.

        A smooth response moves in proportion to the kick (however sensitive it is: a
        growing vibration's amplitude is set by the kick); a chaotic one moves by its
        own fluctuation, which does not shrink with the kick. The spread at ``kick`` is
        added to each residual's sigma, so sensitive tests weigh what they are worth and
        the standard errors include it.

        Returns (relative spread of the window means at ``kick``, shape (n_tests, len(FEATURES));
        ratio of the spreads at kick/10 and at kick of the WOB, TOB and ROP means,
        shape (n_tests,): about 0.1 for a smooth response, about 1 for a chaotic one).
        """
        if not self.tests:
            return None
        n = len(self.tests)
        members = (self.base, self.sensors, jnp.broadcast_to(z, (n, z.size)))

        def kicked(k):
            twin = (self.base._replace(perturbation=self.base.perturbation * (1 + k) + k), *members[1:])
            return np.asarray(map_over_devices(self.value_fn, twin, self.reference)[0])

        a, phase, _ = map_over_devices(self.value_fn, members, self.reference)
        a = np.asarray(a)
        b, c = kicked(kick), kicked(0.1 * kick)
        self.chaos = np.abs(a - b)
        self.phase = self._phase_scatter(phase)
        self.sigma["drilloff"] = np.sqrt(self.sigma["drilloff"] ** 2 + self.chaos**2 + self.phase**2)
        scale = np.maximum(np.abs(a), 1e-300)
        big, small = (np.abs(a - b) / scale)[:, :3].max(axis=1), (np.abs(a - c) / scale)[:, :3].max(axis=1)
        return self.chaos / scale, small / np.maximum(big, 1e-300)

    def _phase_scatter(self, spread):
        """The scatter of the data's one window about the simulated mean of ``n_windows``: the windows'
        standard deviation ``spread`` times sqrt(1 + 1/n_windows) (masked; 0 with one window)."""
        if self.n_windows < 2:
            return np.zeros_like(self.measured)
        return np.where(self.mask, np.asarray(spread) * math.sqrt(1 + 1 / self.n_windows), 0.0)

    def reestimate_sigma(self, z, n_free: int):
        """Each group's sigma from its own residuals at z (dof-corrected), and no less than each
        residual's phase scatter there (a few tests cannot estimate their own scatter)."""
        if self.tests:
            n = len(self.tests)
            members = (self.base, self.sensors, jnp.broadcast_to(z, (n, z.size)))
            self.phase = self._phase_scatter(map_over_devices(self.value_fn, members, self.reference)[1])
        r, _, info = self.residuals(z, jacobian=False)
        n_total = r.size
        correction = max(1.0 - n_free / max(n_total, 1), 0.1)
        if self.tests:
            raw = info["value"] - self.measured
            new = self.sigma["drilloff"].copy()
            for j in range(len(FEATURES)):
                m = self.mask[:, j]
                if m.any():
                    rms = math.sqrt(np.mean(raw[m, j] ** 2) / correction)
                    floor = 1e-6 * np.mean(np.abs(self.measured[m, j]))
                    new[m, j] = np.maximum(max(rms, floor), self.phase[m, j])
            self.sigma["drilloff"] = np.sqrt(new**2 + self.chaos**2)
        for kind in ("head", "string"):
            res = [sim - t["measured"] for sim, t in zip(info["drops"], self.drop_data, strict=True)
                   if t["drop"].kind == kind]
            if res:
                allres = np.concatenate(res)
                self.sigma[kind] = max(math.sqrt(np.mean(allres**2) / correction), 1e-9)


def _levenberg_marquardt(problem: _Problem, z, options: FitOptions, history: list, progress: bool,
                         label: str = "", first: int = 1):
    """One Levenberg-Marquardt pass from z. ``label`` heads its log, whose steps are numbered from
    ``first`` (the passes of one fit continue one count). Returns (z, r, jac, info, converged,
    steps)."""
    opt = scale_by_levenberg_marquardt(options.initial_damping, options.max_step)
    state = opt.init(z)
    r, jac, info = problem.residuals(z, jacobian=True)
    loss = 0.5 * float(r @ r)
    history.append(loss)
    improved = True
    converged = False
    tried = 0  # steps tried (the count the log and FitResult.iterations give)
    reason = f"{options.max_iterations} steps"

    def say(text):
        if progress:
            print(text, flush=True)

    say(f"{label}: loss {loss:.6g} (1/2 chi^2)")
    for _ in range(options.max_iterations):
        grad = jnp.asarray(jac.T @ r)
        hess = jnp.asarray(jac.T @ jac)
        step, state = opt.update(grad, state, z, hessian=hess, improved=improved)
        # Gauss-Newton's predicted decrease: below the tolerance there is nothing left
        # to gain (on chaotic tests the loss is noisy at that level).
        predicted = -float(grad @ step) - 0.5 * float(step @ (hess @ step))
        # With unit sigmas, a predicted gain of 1e-3 in 1/2 chi^2 moves the parameters by
        # ~0.05 standard errors: statistically nothing.
        if improved and predicted < max(options.tolerance * loss, 1e-3):
            converged, reason = True, "the predicted gain is below the tolerance"
            break
        z_try = optax.apply_updates(z, step)
        tried += 1
        r_try, _, _ = problem.residuals(z_try, jacobian=False)
        loss_try = 0.5 * float(r_try @ r_try)
        improved = bool(np.isfinite(loss_try) and loss_try < loss)
        say(f"  step {first + tried - 1}: loss {loss:.6g} -> {loss_try:.6g}, "
            + ("accepted" if improved else f"rejected (the loss would rise), damping now {float(state.damping):.2g}"))
        if improved:
            decrease = (loss - loss_try) / max(loss, 1e-300)
            significant = loss - loss_try >= options.loss_resolution
            z = z_try
            if not significant:
                # A statistically insignificant gain (on a rough response the Gauss-Newton
                # model keeps promising more than the wiggles let it take): stop here
                # rather than creep, which costs a Jacobian per step.
                r, jac, info = problem.residuals(z, jacobian=True)
                history.append(0.5 * float(r @ r))
                converged, reason = True, f"a gain below {options.loss_resolution:g} in 1/2 chi^2"
                break
            r, jac, info = problem.residuals(z, jacobian=True)
            loss = 0.5 * float(r @ r)
            history.append(loss)
            if decrease < options.tolerance and float(jnp.max(jnp.abs(step))) < 1e3 * options.tolerance:
                converged, reason = True, "the relative decrease and the step are below the tolerance"
                break
        elif abs(loss_try - loss) < options.loss_resolution:
            # The step changes 1/2 chi^2 by a statistically insignificant amount either
            # way: the loss is flat (or rough) at this scale, the minimum is reached.
            converged, reason = True, f"a rejected step within {options.loss_resolution:g} of the loss: flat there"
            break
        elif float(state.damping) > 1e6:
            # No direction lowers the loss any more: the minimum within round-off.
            converged, reason = True, "no direction lowers the loss (damping above 1e6)"
            break
    say(f"  {'converged' if converged else 'NOT converged'} at loss {0.5 * float(r @ r):.6g} after {tried} "
        f"step{'s' if tried != 1 else ''}: {reason}")
    return z, r, jac, info, converged, tried


JACKKNIFE_MIN_RECORDS = 3  # fewer records give a jackknife of too few degrees of freedom to use


def jackknife_covariance(jac, r, clusters):
    """Leave-one-record-out (delete-one-cluster jackknife) covariance of a least-squares estimate, linearised.

    With J (n x p) and r (n) the scaled Jacobian and residuals at the estimate (r = (model -
    data)/sigma, J = dr/dz) and each residual's record ``clusters`` (n labels), the
    Gauss-Newton estimate from there is z + Delta, Delta = -(J^T J)^-1 J^T r, and without
    record g's rows it is z - (J^T J - J_g^T J_g)^-1 (J^T r - J_g^T r_g): one Gauss-Newton
    step, exact for a linear model. Their difference delta_g gives

        V = (G - 1)/G sum_g (delta_g - mean delta)(delta_g - mean delta)^T

    over the G records. (At an exact optimum J^T r = 0 and delta_g = (J^T J - J_g^T J_g)^-1
    J_g^T r_g; the general form also holds where the fit's sigmas were widened after it
    converged, or it stopped short of J^T r = 0.)

    Why: the Gauss-Newton covariance s^2 (J^T J)^-1 takes every residual as independent with
    the sigma it was given. A record's residuals are not: a drop test's 1e5 samples share one
    model error, and a drill-off test's five window statistics share its beat phase and
    whatever the model leaves out. What the fit absorbs of such a per-record error shows in
    how the estimate moves when that record is left out.

    Returns (p, p): NaN throughout with fewer than ``JACKKNIFE_MIN_RECORDS`` records (the
    jackknife cannot say); a parameter that some record alone determines (leaving it out
    leaves J^T J - J_g^T J_g singular along that parameter) has infinite variance, the
    others their jackknife variance.
    """
    jac = np.asarray(jac, float)
    r = np.asarray(r, float)
    clusters = np.asarray(clusters)
    labels = np.unique(clusters)
    p = jac.shape[1]
    if labels.size < JACKKNIFE_MIN_RECORDS:
        return np.full((p, p), np.nan)
    jtj = jac.T @ jac
    gradient = jac.T @ r
    full_step = -np.linalg.solve(jtj, gradient)
    deltas = []
    undetermined = np.zeros(p, bool)
    scale = np.outer(np.sqrt(np.diag(jtj)), np.sqrt(np.diag(jtj)))
    for g in labels:
        rows = clusters == g
        jg = jac[rows]
        reduced = jtj - jg.T @ jg
        # The reduced matrix's null space, relative to the full one's scale: the parameter
        # combinations that nothing but record g informs.
        w, v = np.linalg.eigh(reduced / scale)
        null = w <= 1e-12 * w.max()
        if null.any():
            undetermined |= np.abs(v[:, null]).max(axis=1) > 1e-6
            step = -np.linalg.pinv(reduced) @ (gradient - jg.T @ r[rows])
        else:
            step = -np.linalg.solve(reduced, gradient - jg.T @ r[rows])
        deltas.append(step - full_step)
    deltas = np.asarray(deltas)
    centred = deltas - deltas.mean(axis=0)
    cov = (labels.size - 1) / labels.size * centred.T @ centred
    cov[undetermined, :] = np.inf
    cov[:, undetermined] = np.inf
    return cov


def _spread_standard_error(spread, noise_var, n_effective):
    """Standard error [m] of a noise-corrected spread s (:func:`estimators.vibration_std`) from white noise.

    var(s) is estimated as var(x) - var(Δx)/2: its error from noise of variance n² is
    SE(var) ≈ sqrt((4 s² n² + 2 n⁴)/N), so SE(s) ≈ SE(var)/(2s) (n/sqrt(N) for s >> n), and
    sqrt(SE(var)) where the vibration hides in the noise (s -> 0; a relative sigma would be
    ~0 there and swamp the loss). A floor for the feature's sigma.
    """
    se_var = math.sqrt((4.0 * spread**2 * noise_var + 2.0 * noise_var**2) / n_effective)
    return se_var / (2.0 * spread + math.sqrt(se_var))


_MANIFEST_COLUMN = {"operation.applied_weight_n": "applied_weight_n", "operation.omega_rad_s": "omega_rad_s",
                    "operation.bhp_psi": "bhp_psi", "operation.flow_gpm": "flow_gpm", "rig.tool": "tool"}


def _test_config(config, test, manifest=None):
    """The config at the test's operating point. A manifest value the rig cannot take is reported at
    the manifest's line and column, not as the config's (the config did not set it)."""
    from drilljax.config import ConfigError

    ops = _operation(test, config)
    try:
        return config.replace(ops)
    except ConfigError as err:
        text = str(err)
        key = next((k for k in ops if k in text), None)
        if key is None:
            raise
        where = f"{manifest}, line {test.manifest_line}" if manifest else f"manifest line {test.manifest_line}"
        reason = text.split(" is out of range: ", 1)[-1] if " is out of range: " in text else text
        value = f"{ops[key]:g}" if isinstance(ops[key], (int, float)) else repr(ops[key])
        raise FitError(f"{where}, column '{_MANIFEST_COLUMN.get(key, key)}': test {test.test_id}'s "
                       f"{key.split('.')[-1]} = {value} cannot be simulated with this rig: {reason}") from None


def _operation(test, config) -> dict:
    """The test's operating point as config overrides. A config with its own tool constants
    ("custom", e.g. a previous fitted.toml) keeps them: the manifest's tool label (Table 5.2)
    would conflict with them."""
    ops = test.operation()
    if config.tool == "custom":
        ops.pop("rig.tool", None)
    return ops


def median_test(tests):
    """The drill-off test of median applied weight (the lower middle one of an even count), or None."""
    tests = sorted(tests, key=lambda t: t.applied_weight_n)
    return tests[(len(tests) - 1) // 2] if tests else None


def _fitted_config(config, fitted: dict, tests):
    """The config with the fitted values, at the median test's operating point (a meaningful one:
    a rig config's applied weight may be anything, e.g. the weight with no plates)."""
    out = config.with_params({name: float(value) for name, value in fitted.items()})
    test = median_test(tests)
    if test is not None:
        ops = {k: v for k, v in _operation(test, config).items() if k.startswith("operation.")}
        out = out.replace(ops)
    return out


def _chaotic(spread, shrink, options: FitOptions):
    """Chaotic: moved beyond ``chaos_limit`` by the kick, and by no less than a third of that by a ten times
    smaller kick (a smooth response would move ten times less)."""
    return (spread > options.chaos_limit) & (shrink > 0.3)


def _friction_band_advice(config) -> str:
    limit = friction_band_dt_limit_s(config.params, config.settings.rigid_coupling)
    if config.settings.method == "euler" and config.dt_s > limit:
        return (f" Note: numerics.method = \"euler\" at numerics.dt_s = {config.dt_s:g} s is above {limit:.2g} s, "
                "the explicit-Euler stability limit inside the friction contact band "
                "(drilljax.lab_rig.friction_band_dt_limit_s); where the bit vibrates through V = 0 this chaos may be "
                "an integration artifact (on the rigid tool it is): use numerics.method = \"imex-euler\".")
    return (" Such chaos can be the rig's own: the rigid tool at 1900 N, 31.41 rad/s is chaotic in the "
            "continuous model (docs/integration.md); fit tests from a regular range of weights.")


def default_free(dataset, drops, config) -> tuple:
    """What the data can inform: the rock with drill-off tests; R_rp/R_seal with head/string drops; the tool
    constants where the files carry the tool deflection or the head position and the tool is compliant.

    Not for tool "none" (no spring) nor "rigid": Table 5.2's 3e7 N/m is a stand-in for a
    stiff connection, not a property to identify. Its deflection is the 300 Hz chatter, which
    informs those constants barely (on the identification study's rigid data, with the flat
    windows from 0 s of an earlier version, they came out -10 % and +180 % at 0.6-1.5 standard
    errors) while their freedom widens every rock parameter's error; give ``free`` explicitly to
    fit them anyway.
    """
    free = list(ROCK_PARAMETERS) if dataset else []
    kinds = {d.kind for d in (drops or [])}
    compliant = not config.settings.rigid_coupling and config.tool != "rigid"
    axial = any(t.tool_deflection_m is not None or t.head_position_m is not None for t in dataset or [])
    if dataset is not None and compliant and axial:
        free += ["tool_stiffness_n_m", "tool_damping_ns_m"]
    if "head" in kinds:
        free.append("rack_pinion_ns_m")
    if "string" in kinds:
        free.append("seal_ns_m")
    return tuple(free)


def fit(config, dataset=None, drops=None, *, free: Optional[tuple] = None, start: Optional[dict] = None,
        options: FitOptions = FitOptions(), progress: bool = True) -> FitResult:
    """Fit the free parameters of a variant-2 config to drill-off and drop-test data.

    Args:
      config: the rig ``Config`` (variant 2): known constants and the starting values
        of everything not in ``start``.
      dataset: ``identification.data.DrilloffDataset`` (or a list of its tests), or None.
      drops: list of ``identification.data.DropTest``, or None.
      free: names from ``FIT_PARAMETERS`` (default: :func:`default_free`).
      start: starting values by name (e.g. the regression estimate); others from the config.

    Returns:
      ``FitResult``.
    """
    if config.variant != 2:
        raise FitError("fitting uses the lab-rig model: the config must be variant 2")
    if dataset is None and not drops:
        raise FitError("nothing to fit: give drill-off tests, drop tests or both")
    free = tuple(free) if free else default_free(dataset, drops, config)
    unknown = [f for f in free if f not in FIT_PARAMETERS]
    if unknown:
        raise FitError(f"cannot fit {', '.join(unknown)}; choose among {', '.join(FIT_PARAMETERS)}")
    if config.settings.rigid_coupling and any(f.startswith("tool_") for f in free):
        raise FitError('rig.tool = "none" has no tool spring or damper: do not free tool_stiffness_n_m/'
                       "tool_damping_ns_m")
    if not dataset and any(f in ROCK_PARAMETERS for f in free):
        raise FitError("the rock parameters need drill-off tests: give --drilloff or leave them fixed")
    kinds = {d.kind for d in (drops or [])}
    if "rack_pinion_ns_m" in free and "head" not in kinds and not dataset:
        raise FitError("rack_pinion_ns_m needs head drop tests")
    values = {name: float(getattr(config.params, name)) for name in FIT_PARAMETERS}
    values.update({k: float(v) for k, v in (start or {}).items()})
    problem = _Problem(config, dataset, drops, free, options, values)
    warnings = []

    z = jnp.zeros(len(free), jnp.float64)
    history: list = []
    configured = {name: float(getattr(config.params, name)) for name in free}
    if any(configured[name] != values[name] for name in free):
        # Two candidate starts: the given one (e.g. the regression, which assumes full
        # contact and can be far off where the bit vibrates) and the config's values.
        # Start from whichever fits the data better.
        z_config = jnp.asarray([math.log(configured[n] / values[n]) for n in free], jnp.float64)
        losses = []
        for candidate in (z, z_config):
            r0, _, _ = problem.residuals(candidate, jacobian=False)
            losses.append(0.5 * float(r0 @ r0) if np.all(np.isfinite(r0)) else math.inf)
        if losses[1] < losses[0]:
            z = z_config
            warnings.append(f"started from the config's values (loss {losses[1]:.4g}), which fit the data better "
                            f"than the given start (loss {losses[0]:.4g})")
        if progress:
            chosen = "the config's values" if losses[1] < losses[0] else "the given start (e.g. the regression)"
            print(f"start: {chosen}, of the given start (loss {losses[0]:.6g}) and the config's values "
                  f"(loss {losses[1]:.6g}) the one that fits the data better", flush=True)
    elif progress:
        print("start: the config's values", flush=True)
    z_start = np.asarray(z)
    chaos = problem.measure_chaos(z)
    excluded = []
    if chaos is not None:
        chaos, shrink = chaos
        spread = chaos[:, :3].max(axis=1)
        chaotic = _chaotic(spread, shrink, options)
        noisy = [(t.test_id, float(spread[i])) for i, t in enumerate(problem.tests) if 1e-4 < spread[i]]
        excluded = [t.test_id for i, t in enumerate(problem.tests) if chaotic[i]]
        if noisy:
            warnings.append("sensitive response (a 1e-6 change of the start kick moves the window means by "
                            + ", ".join(f"{tid}: {c:.1e}" for tid, c in noisy)
                            + "); that spread is added to those tests' residual sigmas and to the errors")
        if excluded:
            problem.mask[chaotic] = False
            warnings.append(f"tests {', '.join(excluded)} excluded: chaotic (window means move by more than "
                            f"{options.chaos_limit:g} under a 1e-6 change of the start kick, and no less under "
                            "a ten times smaller one: they are not a function of the parameters)"
                            + _friction_band_advice(config))
            kept = len(problem.tests) - len(excluded)
            if any(f in ROCK_PARAMETERS for f in free) and kept < 3:
                raise FitError(
                    f"{len(excluded)} of {len(problem.tests)} drill-off tests are chaotic (window means move "
                    f"by up to {spread.max():.1e} under a 1e-6 change of the start kick), leaving {kept}: too "
                    "few to fit the rock parameters. Use longer records, other weights or tool, or the "
                    "regression (drilljax regress)." + _friction_band_advice(config))
    z, r, jac, info, converged1, it1 = _levenberg_marquardt(problem, z, options, history, progress,
                                                             "pass 1 (initial residual sigmas)")
    if options.step_correction and problem.tests:
        # The data are the dt -> 0 limit: take the integrator's step error out of the simulated
        # features (near the optimum, where it is evaluated once) before the second pass.
        problem.step_bias = problem.step_error(z)
        relative = np.abs(problem.step_bias) / np.maximum(np.abs(problem.measured), 1e-300)
        warnings.append(f"step-error correction (features at dt = {config.dt_s:g} s and dt/2, Richardson): "
                        f"up to {relative[:, :3].max():.1e} relative in WOB, TOB and ROP"
                        + (f", {relative[:, 3:].max():.1e} in the axial spreads" if problem.mask[:, 3:].any()
                           else ""))
    # Second pass with each residual group's sigma estimated from its residuals.
    problem.reestimate_sigma(z, len(free))
    second_pass = len(history)  # the loss is not comparable across the re-estimate
    z, r, jac, info, converged, it2 = _levenberg_marquardt(
        problem, z, options, history, progress, "pass 2 (each residual group's sigma from its residuals; the loss "
        "is on another scale)", first=it1 + 1)
    converged = converged and converged1
    for attempt in range(2 if problem.tests else 0):
        # The optimum may sit where the response of some tests is chaotic although the start
        # did not. Exclude those and fit again from there, once; refuse if that recurs or
        # leaves too few tests.
        kept = problem.mask[:, 0].copy()
        sigma_before = problem.sigma["drilloff"].copy()
        chaos, shrink = problem.measure_chaos(z)
        spread = chaos[:, :3].max(axis=1)
        chaotic = _chaotic(spread, shrink, options) & kept
        problem.sigma["drilloff"] = sigma_before
        late = [t.test_id for i, t in enumerate(problem.tests) if chaotic[i]]
        if not late:
            break
        remaining = int(kept.sum()) - len(late)
        if attempt == 1 or (any(f in ROCK_PARAMETERS for f in free) and remaining < 3):
            raise FitError(
                f"the fit moved into a chaotic regime: at its optimum tests {', '.join(late)} have window means "
                f"that move by up to {spread[chaotic].max():.1e} under a 1e-6 change of the start kick, so that "
                "optimum is not a reliable estimate. Use longer records, other weights or tool, or the regression."
                + _friction_band_advice(config))
        problem.mask[chaotic] = False
        excluded += late
        warnings.append(f"tests {', '.join(late)} excluded at the optimum and the fit repeated without them: "
                        f"chaotic there (window means move by up to {spread[chaotic].max():.1e} under a 1e-6 "
                        "change of the start kick)" + _friction_band_advice(config))
        problem.reestimate_sigma(z, len(free))
        z, r, jac, info, converged_again, it3 = _levenberg_marquardt(
            problem, z, options, history, progress, f"pass again without {', '.join(late)}", first=it1 + it2 + 1)
        converged = converged and converged_again
        it2 += it3

    # Wiggles at two scales, 0.1 % and 1 % in the parameters (the secant spans 2 %).
    rough = problem.roughness(z) if problem.tests else None
    s2_floor = 0.0
    rough_tests = []
    if rough is not None and np.any(rough > 0):
        # Model roughness is part of each residual's sigma: rescale the residuals and the
        # Jacobian rows of the drill-off block to the widened sigmas.
        old = problem.sigma["drilloff"]
        new = np.sqrt(old**2 + rough**2)
        factor = (old / new)[problem.mask]
        r, jac = r.copy(), jac.copy()
        r[:factor.size] *= factor
        jac[:factor.size] *= factor[:, None]
        problem.sigma["drilloff"] = new
        s2_floor = 1.0  # the sigmas now model the roughness: the residuals may not shrink them
        # Rough: a finite pathwise derivative that disagrees with the secant (the first
        # Jacobian's check). Then wiggles, not the data, decide where the optimum lands.
        # (Tests on the secant because their tangents overflowed in the friction band can
        # still have smooth means: the double-strong and soft tools' fits are accurate.)
        ratio = rough[:, :3] / old[:, :3]
        worst = [(problem.tests[i].test_id, float(ratio[i].max())) for i in range(len(problem.tests))
                 if problem.mask[i, 0] and problem.secant_reason.get(i, "").startswith("rough")
                 and float(ratio[i].max()) > options.rough_limit]
        rough_tests = [tid for tid, _ in worst]
        if worst:
            warnings.append("NOT RELIABLE: rough response (the forward-mode derivative disagrees with the secant; "
                            "under 0.1-1 % parameter changes the window means wiggle by "
                            + ", ".join(f"{tid}: {v:.1f}" for tid, v in worst)
                            + " residual sigmas); the optimum is one of many local minima and its errors can exceed "
                            "the standard errors, although the measured wiggles are added to those tests' "
                            "sigmas. Check the steady windows (a transient to a limit cycle inside them makes the "
                            "means rough: experiments/fit_window_roughness.py), or use the regression where "
                            "contact is kept")
    jtj = jac.T @ jac
    dof = max(r.size - len(free), 1)
    s2 = max(float(r @ r) / dof, s2_floor)
    rank = np.linalg.matrix_rank(jtj)
    if rank < len(free):
        warnings.append(f"J^T J has rank {rank} < {len(free)} free parameters: some combination is not "
                        "identifiable from these data; its standard errors are infinite")
        cov = np.full((len(free), len(free)), np.inf)
        corr = np.full((len(free), len(free)), np.nan)
        var_gn = var_jk = np.diag(cov)
    else:
        cov = s2 * np.linalg.inv(jtj)
        sd = np.sqrt(np.diag(cov))
        corr = cov / np.outer(sd, sd)
        var_gn = np.diag(cov)
        var_jk = np.diag(jackknife_covariance(jac, r, info["clusters"]))
        alone = [name for i, name in enumerate(free) if np.isinf(var_jk[i])]
        optimistic = [name for i, name in enumerate(free) if np.isfinite(var_jk[i]) and var_jk[i] > 4 * var_gn[i]]
        if np.isnan(var_jk).all():
            warnings.append(f"fewer than {JACKKNIFE_MIN_RECORDS} records: the standard errors are Gauss-Newton's "
                            "alone, which take every residual as independent")
        if alone:
            warnings.append(f"{', '.join(alone)}: one record alone determines it (leaving that record out leaves it "
                            "undetermined), so its jackknife standard error is infinite: add records that inform it")
        if optimistic:
            warnings.append("the records disagree with one another more than their residual sigmas say: for "
                            + ", ".join(optimistic) + " the leave-one-record-out (jackknife) standard error is "
                            "more than twice the Gauss-Newton one, and is the one reported")
    fitted = {name: float(problem.reference[i] * np.exp(float(z[i]))) for i, name in enumerate(free)}
    parameters = {
        name: Estimate(value=fitted[name], stderr=fitted[name] * math.sqrt(np.nanmax([var_gn[i], var_jk[i]])),
                       start=values[name] * math.exp(float(z_start[i])),
                       stderr_gauss_newton=fitted[name] * math.sqrt(var_gn[i]),
                       stderr_jackknife=fitted[name] * math.sqrt(var_jk[i]))
        for i, name in enumerate(free)
    }
    fixed = {name: values[name] for name in FIT_PARAMETERS if name not in free}

    tests = []
    if problem.tests:
        methods = info.get("methods") or ["forward-mode"] * len(problem.tests)
        for i, t in enumerate(problem.tests):
            row = {"test_id": t.test_id, "applied_weight_n": t.applied_weight_n, "jacobian": methods[i],
                   "roughness_relative": (float(np.max(rough[i, :3] / np.maximum(np.abs(problem.measured[i, :3]),
                                                                               1e-300))) if rough is not None else 0.0),
                   "chaos_relative_spread": float(np.max(problem.chaos[i, :3] /
                                                         np.maximum(np.abs(problem.measured[i, :3]), 1e-300)))}
            for j, feat in enumerate(FEATURES):
                if problem.mask[i, j]:
                    row[f"measured_{feat}"] = float(problem.measured[i, j])
                    row[f"simulated_{feat}"] = float(info["value"][i, j])
            if int(info["fault"][i]) >= 0:
                warnings.append(f"test {t.test_id}: the simulation faulted (see drilljax simulate)")
            tests.append(row)
        secant = [t["test_id"] for t in tests if t["jacobian"] != "forward-mode"]
        if secant:
            warnings.append(f"tests {', '.join(secant)}: forward-mode derivatives are not the trend a fit needs "
                            "(non-finite where explicit Euler steps through the friction band as V passes zero, "
                            "or rough: see each test's 'jacobian'); their Jacobians are "
                            f"{options.secant} secants over {options.secant_step:g} in log p")
    drop_rows, drop_curves = [], []
    for sim, target in zip(info["drops"], problem.drop_data, strict=True):
        d = target["drop"]
        resid = sim - target["measured"]
        drop_rows.append({"test_id": d.test_id, "kind": d.kind, "weight_n": drop_weight_n(d, config.params),
                          "rms_residual_m": float(np.sqrt(np.mean(resid**2)))})
        drop_curves.append({"test_id": d.test_id, "kind": d.kind, "time_s": d.time_s[target["pick"]],
                            "measured_m": target["measured"], "simulated_m": sim})
    if not converged:
        warnings.append(f"not converged after {options.max_iterations} iterations per pass")
    return FitResult(parameters=parameters, fixed=fixed, correlation=corr, free=free, loss_history=history,
                     converged=converged, iterations=it1 + it2, tests=tests, drops=drop_rows,
                     warnings=warnings, fitted_config=_fitted_config(config, fitted, problem.tests),
                     drop_curves=drop_curves, excluded=excluded, rough_tests=rough_tests,
                     second_pass_start=second_pass)
