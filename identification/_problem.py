"""The fit's problem: one dataset's simulated features, drop curves and residuals at given parameters.

:class:`FitProblem` holds what is fixed for a dataset (the batched per-test inputs, the data's
features, the compiled sharded functions, the drop targets) and evaluates the model at
z = log(p / start). Its measurements (step error, roughness, start sensitivity, sigmas from
residuals) return values; ``identification.fitting.fit`` decides what enters the sigmas.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from drilljax import map_over_devices, simulate_drop
from identification import estimators
from identification._features import AXIAL, FEATURES, apply_z, drilloff_functions, measured_features, test_taper
from identification._operating_point import FitError, test_config
from identification._options import FitOptions
from identification._record_start import record_start, start_index_bounds
from identification._secant import combine_slopes
from identification.data import SteadyDetection

__all__ = ["FitProblem", "Chaos"]

# Initial residual scales (re-estimated from the residuals after a first convergence).
_INITIAL_RELATIVE_SIGMA = {"wob_n": 0.01, "tob_nm": 0.01, "rop_m_s": 0.01, "deflection_std_m": 0.05,
                          "head_vibration_std_m": 0.05, "wob_deflection_rate_cov_n_m_s": 0.05}
_INITIAL_DROP_SIGMA_M = 1e-3


class Chaos(NamedTuple):
    """:meth:`FitProblem.measure_chaos`'s twin-run measurement, per drill-off test.

    absolute: |features(kick) - features|, shape (n_tests, len(FEATURES)), in the features' units;
    phase: the beat's scatter of one data window (:meth:`FitProblem.phase_scatter`), same shape;
    relative: ``absolute`` over |features|;
    shrink: the ratio of the WOB/TOB/ROP spreads at kick/10 and at kick, shape (n_tests,): about
      0.1 for a smooth response, about 1 for a chaotic one.
    """

    absolute: np.ndarray
    phase: np.ndarray
    relative: np.ndarray
    shrink: np.ndarray


class FitProblem:
    """The fit's model of one dataset: batched test inputs, the data's features, compiled functions.

    ``FitProblem(config, dataset, drops, free, options, start)`` evaluates, at z = log(p / start)
    (shape (p,), one entry per name in ``free``):

    - :meth:`drilloff`: every drill-off test's simulated features (:data:`FEATURES`), and their
      Jacobian (forward mode, or a secant where the tangent is meaningless or rough);
    - :meth:`drop`: a drop test's simulated position at the recorded times;
    - :meth:`residuals`: both, scaled by ``sigma``, as the least-squares residual vector;
    - :meth:`step_error`, :meth:`roughness`, :meth:`measure_chaos`, :meth:`sigma_from_residuals`:
      measurements that return values; the caller (``fit``) decides what enters the sigmas.

    What the caller sets: ``sigma`` (per drill-off residual, shape (n_tests, len(FEATURES)), and per drop
    kind), ``mask`` (the residuals compared), ``step_bias`` (subtracted from the simulated
    features), ``chaos`` and ``phase`` (the start- and beat-scatter, kept for the report and
    the sigma re-estimate). What it keeps itself: ``secant_reason``, the Jacobian method of each
    test, chosen at the first Jacobian (the pathwise derivative compared with the secant) and
    extended wherever a later tangent is non-finite, so that one test's method does not flip
    between iterations.
    """

    def __init__(self, config, dataset, drops, free, options: FitOptions, start: dict, *, layout_of=None):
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
            self.record_start = options.start == "record"
            if self.record_start:
                # Each test simulated from its record's own measured state (SPEC §5: a record sits on
                # the cycle its history chose) lead_s before its steady window: sample 0 of the
                # simulation is sample ``first`` of the record, and the windows line up in time.
                lead = round(options.lead_s / sample_dt)
                firsts = []
                for t in self.tests:
                    earliest = start_index_bounds(t, config.settings.blades)
                    first = max(t.steady.start_index - lead, earliest)
                    if first > t.steady.start_index:
                        raise FitError(f"test {t.test_id}: its steady window starts at "
                                       f"{t.time_s[t.steady.start_index] - t.time_s[0]:.3g} s, before the "
                                       f"{earliest * sample_dt:.3g} s of record a start from its measured state "
                                       "needs (three blade passes); give it a later steady_start_s in the manifest")
                    firsts.append(first)
                lengths = [len(t.time_s) - t.steady.start_index for t in self.tests]
                offsets = [t.steady.start_index - f for t, f in zip(self.tests, firsts, strict=True)]
                self.n_windows, span = 1, 0
                shifts = np.zeros(1, int)
                n_samples = max(o + n for o, n in zip(offsets, lengths))
            else:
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
            window_start = min(offsets) * sample_dt
            if layout_of is not None and self.record_start:
                # start_scatter's twins: one run length and analysis window (settings), so one compilation
                n_samples = max(n_samples, layout_of.settings.n_samples)
                duration, window_start = n_samples * save_every * dt, layout_of.window_start_s
            self.window_start_s = window_start
            run = config.replace({"numerics.duration_s": duration, "numerics.save_every": save_every,
                                  "analysis.window_start_s": window_start})
            self.settings = dataclasses.replace(run.settings, interval_mean_forces=True)
            self.harmonics = min(
                estimators.harmonics_resolved(estimators.rotation_angle(t.time_s[t.steady_slice],
                                                                        t.omega_rad_s[t.steady_slice]),
                                              len(t.time_s) - t.steady.start_index, SteadyDetection.harmonics)
                for t in self.tests)
            weight = np.zeros((len(self.tests), self.n_windows, self.settings.n_samples))
            for i, t in enumerate(self.tests):
                for k, shift in enumerate(shifts):
                    first = offsets[i] + shift
                    weight[i, k, first:first + lengths[i]] = test_taper(t, options.window_taper)
            from_current = np.asarray([float(t.averages.torque_source == "motor_current_a") for t in self.tests])
            starts = None
            if self.record_start:
                surface = self.settings.depth_of_cut == "surface"
                starts = [record_start(t, f, t.steady_slice, blades=self.settings.blades,
                                       history_cells=self.settings.history_cells, surface=surface)
                          for t, f in zip(self.tests, firsts, strict=True)]
                starts = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *starts)
            self.sensors = (jnp.asarray(weight), jnp.asarray(from_current), starts)
            calibration = self.tests[0].calibration
            bases = [test_config(config, t, getattr(dataset, "manifest", None)).params for t in self.tests]
            self.base = jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs, jnp.float64), *bases)
            if self.record_start:  # the twin runs' kick scales the record's V(0): none by default
                self.base = self.base._replace(perturbation=jnp.zeros_like(self.base.perturbation))
            self.measured, self.mask, self.axial_floor = measured_features(
                self.tests, self.harmonics, options.window_taper, not config.settings.rigid_coupling)
            self.value_fn, self.jac_fn = drilloff_functions(self.settings, self.harmonics, calibration, self.free)
        self.drop_data = [self._drop_target(d) for d in self.drops]
        self.secant_reason = {}  # test index -> why its Jacobian is a secant (kept for the whole fit)
        if options.jacobian == "secant":
            self.use_secants('FitOptions.jacobian = "secant"')
        self.simulations = 0  # drill-off test runs so far (the fit's cost, machine-independent)
        self.step_weight = 1  # a run's cost in runs at the config's first dt (2 after one refined())
        self._last_jacobian = None  # (state key, drilloff(z, jacobian=True)) of the last true Jacobian
        self._runs = {}  # z's bytes -> (features, the windows' spread, fault step) of every test at z
        self.rough_checked = False
        self.chaos = np.zeros_like(self.measured) if self.tests else None
        # The features' spread over record starts at other leads (start_scatter), set by fit().
        self.start_spread = np.zeros_like(self.measured) if self.tests else None
        self.phase = np.zeros_like(self.measured) if self.tests else None  # see _phase_scatter
        # Step-error correction of the simulated features (FitOptions.step_correction), set by
        # fit() after the first pass; zero until then.
        self.step_bias = np.zeros_like(self.measured) if self.tests else None
        self.sigma = self._initial_sigma()

    # -- targets
    def use_secants(self, reason: str) -> None:
        """Every drill-off test's Jacobian by the secant from now on, for ``reason``."""
        self.secant_reason = {i: reason for i in range(len(self.tests))}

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
            sig["drilloff"][:, AXIAL] = np.maximum(sig["drilloff"][:, AXIAL], self.axial_floor)
        for kind in ("head", "string"):
            sig[kind] = _INITIAL_DROP_SIGMA_M
        return sig

    # -- model evaluation
    def drilloff(self, z, *, jacobian):
        """:meth:`_drilloff`, with the last true Jacobian remembered: a pass starts where the last one
        ended, at the same z, where only the sigmas changed (which scale the residuals, not these
        features), so its first Jacobian is that one again, p + 1 simulations per test saved."""
        if jacobian is not True or not self.tests:
            return self._drilloff(z, jacobian=jacobian)
        def key():  # what the result depends on besides z: the mask and the Jacobian methods
            return (np.asarray(z).tobytes(), self.mask.tobytes(), tuple(sorted(self.secant_reason.items())),
                    self.rough_checked)

        if self._last_jacobian is None or self._last_jacobian[0] != key():
            result = self._drilloff(z, jacobian=True)
            self._last_jacobian = (key(), result)  # after the call: the first one chooses the methods
        value, jac, fault, methods = self._last_jacobian[1]
        return value.copy(), jac.copy(), fault.copy(), list(methods)

    def _drilloff(self, z, *, jacobian):
        """Every drill-off test's simulated features at z, shape (n_tests, len(FEATURES)), and with
        ``jacobian`` their derivatives in z, shape (n_tests, len(FEATURES), p): forward mode, or the
        secant (:meth:`secant`) for the tests in ``secant_reason``; ``jacobian="cheap"`` leaves the
        secant rows NaN (a Broyden update fills them). Returns (features, Jacobian or None, fault
        step per test (-1: none), the Jacobian method per test or None)."""
        if not self.tests:
            return None
        shared = (z, self.reference)
        if not jacobian:
            value, _, fault = self._run(z)
            return value.copy(), None, fault.copy(), None
        n = len(self.tests)
        secant_name = {"central": f"secant (+-{self.options.secant_step:g} in log p)",
                       "robust": f"robust secant (+-{self.options.secant_step:g} in log p, the gentler side at a jump)",
                       }.get(self.options.secant, f"secant (+{self.options.secant_step:g} in log p)")
        cheap = jacobian == "cheap" and self.rough_checked
        if len(self.secant_reason) == n:
            # Every test needs the secant: skip the forward-mode pass (the costlier
            # half of an iteration) and difference directly.
            value, _, fault, _ = self._drilloff(z, jacobian=False)
            jac = (np.full((n, len(FEATURES), z.size), np.nan) if cheap
                   else self.secant(z, list(range(n)), value))
            return value, jac, fault, self._methods(secant_name)
        value, _, jac, fault = self._batch(self.jac_fn, (self.base, self.sensors), shared)
        value, jac, fault = np.asarray(value), np.array(jac), np.asarray(fault)
        # Relative sensitivities d ln f/d z of the window means: order 1 for a smooth
        # response (d ln ROP/d ln eps is about -1); through a contact switch they blow up.
        scale = np.maximum(np.abs(value[:, :3, None]), 1e-300)
        relative = jac[:, :3] / scale
        for i in range(n):
            if i not in self.secant_reason and (not np.all(np.isfinite(jac[i][self.mask[i]]))
                                                or np.max(np.abs(relative[i])) > self.options.jacobian_limit):
                self.secant_reason[i] = "forward-mode derivative non-finite or beyond jacobian_limit"
        if cheap:
            jac[list(self.secant_reason)] = np.nan  # what a secant would cost: left to the caller
            return value, jac, fault, self._methods(secant_name)
        if not self.rough_checked:
            # Once, at the start: compare every test's pathwise derivative with the secant.
            # Where they differ the response is rough (e.g. the chatter's phase against the
            # previous blade's cut shifts with the parameters): exact derivatives of fine
            # wiggles, not of the trend a fit must follow.
            self.rough_checked = True
            secant = self.secant(z, list(range(n)), value)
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
            jac[tests] = self.secant(z, tests, value[tests])
        return value, jac, fault, self._methods(secant_name)

    def _run(self, z):
        """Every test's (features, the phase windows' spread, fault step) at z, as ``value_fn`` gives them,
        remembered for the last few z: a Levenberg-Marquardt step's trial point is where the next Jacobian
        is taken, and the chaos, sigma and roughness stages start at the pass's end point, so each would
        otherwise simulate the same runs again (the same compiled batch of the same inputs: the same
        numbers)."""
        key = np.asarray(z, np.float64).tobytes()
        if key not in self._runs:
            n = len(self.tests)
            members = (self.base, self.sensors, jnp.broadcast_to(jnp.asarray(z), (n, np.size(z))))
            self._runs[key] = tuple(np.asarray(x) for x in self._batch(self.value_fn, members, self.reference))
            while len(self._runs) > 8:
                self._runs.pop(next(iter(self._runs)))
        return self._runs[key]

    def _batch(self, fn, members, shared):
        """``map_over_devices`` over the tests in ``members``, counted in ``simulations`` (test runs at
        the fit's dt; a forward-mode run counts as one, whatever its p tangents cost)."""
        self.simulations += self.step_weight * int(jax.tree_util.tree_leaves(members)[0].shape[0])
        return map_over_devices(fn, members, shared)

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
        value, _, _ = self._batch(self.value_fn, (base, sensors, jnp.asarray(np.stack(members_z))),
                                       self.reference)
        return np.asarray(value)[:used].reshape(len(tests), len(deltas), len(FEATURES))

    def secant(self, z, tests, value):
        """Secant Jacobians of ``tests`` at z, shape (len(tests), len(FEATURES), p); ``value``: their
        features at z, shape (len(tests), len(FEATURES)) (FitOptions.secant)."""
        h = self.options.secant_step
        eye = np.eye(z.size) * h
        value = np.asarray(value)[:, None, :]
        forward = (self._shifted(z, tests, eye) - value) / h
        backward = (value - self._shifted(z, tests, -eye)) / h if self.options.secant != "forward" else None
        jac = combine_slopes(forward, backward, self.options.secant)
        return np.transpose(jac, (0, 2, 1))

    def drop(self, target, z, *, jacobian: bool):
        drop = target["drop"]
        base = self.config.params
        reference = self.reference
        free = self.free
        rigid = self.config.settings.rigid_coupling

        def f(zz):
            p = apply_z(jax.tree_util.tree_map(jnp.asarray, base), zz, reference, free)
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

    def residuals(self, z, *, jacobian):
        """The residual vector r = (simulated - measured) / sigma over the masked drill-off features and
        the drop samples, with (``jacobian`` True or "cheap", as :meth:`drilloff`) dr/dz, and an ``info``
        record: the simulated features, faults, Jacobian methods, drop curves, each residual's record
        (``clusters``) and the unscaled drill-off Jacobian."""
        parts, jparts, info = [], [], {}
        if self.tests:
            value, jac, fault, methods = self.drilloff(z, jacobian=jacobian)
            value = value - self.step_bias
            r = (value - self.measured) / self.sigma["drilloff"]
            parts.append(r[self.mask])
            clusters = [np.nonzero(self.mask)[0]]  # each masked residual's test, in r[mask]'s order
            info.update(value=value, fault=fault, methods=methods)
            if jacobian:
                info["drilloff_jacobian"] = jac  # unscaled, shape (n_tests, len(FEATURES), p)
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

    def residuals_at(self, z, deltas):
        """The residual vectors at z + each row of ``deltas`` (shape (G, p)), as :meth:`residuals` gives them
        without a Jacobian, shape (G, n): every test's runs at every point in one batch."""
        deltas = np.atleast_2d(np.asarray(deltas, np.float64))
        parts = []
        if self.tests:
            value = self._shifted(z, list(range(len(self.tests))), deltas) - self.step_bias[:, None, :]
            r = (value - self.measured[:, None, :]) / self.sigma["drilloff"][:, None, :]
            parts.append(np.transpose(r, (1, 0, 2))[:, self.mask])
        for target in self.drop_data:
            sigma = self.sigma[target["drop"].kind]
            parts.append(np.stack([(self.drop(target, np.asarray(z) + d, jacobian=False)[0] - target["measured"])
                                   / sigma for d in deltas]))
        return np.concatenate(parts, axis=1)

    def reference_values(self) -> dict:
        """The reference point z = 0 by parameter name: the start a twin problem is built with."""
        return {name: float(v) for name, v in zip(self.free, np.asarray(self.reference), strict=True)}

    def refined(self, keep_methods: bool = True) -> "FitProblem":
        """The same problem at half the step (``numerics.dt_s`` / 2): what the caller set (``mask``,
        ``sigma``, ``chaos``, ``phase``, ``start_spread``) and, with ``keep_methods``, the Jacobian
        methods carried over (else chosen afresh at the next Jacobian), the step bias zero until taken
        again at the new step. Runs count twice (``simulations``)."""
        config = self.config.replace({"numerics.dt_s": self.config.dt_s / 2})
        start = self.reference_values()
        twin = FitProblem(config, self.tests, self.drops, self.free, self.options, start)
        for name in ("mask", "sigma", "chaos", "phase", "start_spread") + (("secant_reason",) if keep_methods else ()):
            setattr(twin, name, copy.deepcopy(getattr(self, name)))
        twin.rough_checked = self.rough_checked if keep_methods else False
        twin.simulations = self.simulations
        twin.step_weight = 2 * self.step_weight
        return twin

    def step_error(self, z):
        """The simulated features' first-order step error at z, e = 2 (f(dt) - f(dt/2)) ~ f(dt) - f(0),
        shape (n_tests, len(FEATURES)) (zero where masked or not finite)."""
        half = self.config.replace({"numerics.dt_s": self.config.dt_s / 2})
        start = self.reference_values()
        twin = FitProblem(half, self.tests, None, self.free, self.options, start)
        fine, _, _, _ = twin.drilloff(z, jacobian=False)
        self.simulations += 2 * self.step_weight * twin.simulations  # at dt/2: twice the steps
        coarse, _, _, _ = self.drilloff(z, jacobian=False)
        error = 2.0 * (np.asarray(coarse) - np.asarray(fine))
        return np.where(self.mask & np.isfinite(error), error, 0.0)

    def start_scatter(self, z):
        """Each test's features at z from its record's state at ``lead_s`` and at each of
        ``FitOptions.start_leads_s`` before its steady window: their standard deviation, shape
        (n_tests, len(FEATURES)) (zero where masked or not finite; all zero for the steady start or
        without further leads).

        A settled motion forgets its start; a window that still holds the growth to a limit cycle
        does not, and the measured start carries the sensors' noise, so its statistics scatter with
        the start's instant. That scatter is model noise no parameter removes: ``fit`` adds it to
        the sigmas (``FitOptions.start_leads_s``).
        """
        leads = self.options.start_leads_s
        if not self.tests or not self.record_start or not leads:
            return np.zeros_like(self.measured)
        start = self.reference_values()
        twins = []
        for lead in sorted(leads, reverse=True):  # the earliest start first: its run serves all
            twins.append(FitProblem(self.config, self.tests, None, self.free,
                                    dataclasses.replace(self.options, lead_s=lead, start_leads_s=()), start,
                                    layout_of=twins[0] if twins else None))
        values = [np.asarray(self.drilloff(z, jacobian=False)[0])]
        for twin in twins:
            values.append(np.asarray(twin.drilloff(z, jacobian=False)[0]))
            self.simulations += self.step_weight * twin.simulations
        spread = np.std(np.stack(values), axis=0, ddof=1)
        return np.where(self.mask & np.isfinite(spread), spread, 0.0)

    def roughness(self, z, jacobian, steps=(1e-3, 1e-2)):
        """RMS departure of every secant test's features from the secant's straight line under +-``step``
        changes of each log-parameter, the largest over ``steps``, shape (n_tests, len(FEATURES)); zero for
        forward-mode tests. (The secant's own curvature error, O(step^2) relative, is included:
        tiny for smooth tests.)

        A smooth response follows its Jacobian at that scale to O(step^2); a rough one
        (wiggles finer than the secant's +-2 %) departs by the wiggles' amplitude: model
        noise that no amount of data removes, so it belongs in the residual sigma.
        ``jacobian``: the unscaled drill-off Jacobian at z (``residuals(z, jacobian=True)``'s
        ``info["drilloff_jacobian"]``, shape (n_tests, len(FEATURES), p)), whose secant rows
        give the straight lines.
        """
        out = np.zeros_like(self.measured)
        secant = sorted(self.secant_reason)
        if not secant:
            return out
        p = z.size
        value, _, _, _ = self.drilloff(z, jacobian=False)
        raw = np.asarray(jacobian)
        for step in steps:
            deltas = np.concatenate([np.eye(p), -np.eye(p)]) * step
            # in two batches of p, the secant's own batch shape (one compilation)
            shifted = np.concatenate([self._shifted(z, secant, deltas[:p]), self._shifted(z, secant, deltas[p:])],
                                     axis=1)  # (len(secant), 2p, len(FEATURES))
            for j, i in enumerate(secant):
                predicted = value[i][None, :] + deltas @ raw[i].T
                out[i] = np.maximum(out[i], np.sqrt(np.mean((shifted[j] - predicted) ** 2, axis=0)))
        return np.where(self.mask, out, 0.0)

    def measure_chaos(self, z, kick: float = 1e-6) -> "Chaos":
        """Twin runs: features at the start kick p and at p (1 + kick) + kick, per test, and once more at a
        kick ten times smaller; and the beat's scatter (:meth:`phase_scatter`) at z.

        A smooth response moves in proportion to the kick (however sensitive it is: a
        growing vibration's amplitude is set by the kick); a chaotic one moves by its
        own fluctuation, which does not shrink with the kick. ``fit`` adds the spread at
        ``kick`` to each residual's sigma, so sensitive tests weigh what they are worth and
        the standard errors include it.

        Returns a :class:`Chaos` (None without drill-off tests).
        """
        if not self.tests:
            return None
        n = len(self.tests)
        members = (self.base, self.sensors, jnp.broadcast_to(z, (n, z.size)))

        def kicked(k):
            twin = (self.base._replace(perturbation=self.base.perturbation * (1 + k) + k), *members[1:])
            return np.asarray(self._batch(self.value_fn, twin, self.reference)[0])

        a, phase, _ = self._run(z)
        b, c = kicked(kick), kicked(0.1 * kick)
        scale = np.maximum(np.abs(a), 1e-300)
        big, small = (np.abs(a - b) / scale)[:, :3].max(axis=1), (np.abs(a - c) / scale)[:, :3].max(axis=1)
        return Chaos(absolute=np.abs(a - b), phase=self.phase_scatter(phase), relative=np.abs(a - b) / scale,
                     shrink=small / np.maximum(big, 1e-300))

    def phase_scatter(self, spread):
        """The scatter of the data's one window about the simulated mean of ``n_windows``: the windows'
        standard deviation ``spread`` times sqrt(1 + 1/n_windows) (masked; 0 with one window)."""
        if self.n_windows < 2:
            return np.zeros_like(self.measured)
        return np.where(self.mask, np.asarray(spread) * math.sqrt(1 + 1 / self.n_windows), 0.0)

    def sigma_from_residuals(self, z, n_free: int) -> tuple:
        """Each group's sigma from its own residuals at z (dof-corrected), and no less than each
        residual's phase scatter there (a few tests cannot estimate their own scatter); ``chaos``
        is added in quadrature. Returns (the new ``sigma``, the phase scatter at z)."""
        phase = self.phase
        if self.tests:
            phase = self.phase_scatter(self._run(z)[1])
        r, _, info = self.residuals(z, jacobian=False)
        n_total = r.size
        correction = max(1.0 - n_free / max(n_total, 1), 0.1)
        sigma = dict(self.sigma)
        if self.tests:
            raw = info["value"] - self.measured
            new = self.sigma["drilloff"].copy()
            for j in range(len(FEATURES)):
                m = self.mask[:, j]
                if m.any():
                    rms = math.sqrt(np.mean(raw[m, j] ** 2) / correction)
                    floor = 1e-6 * np.mean(np.abs(self.measured[m, j]))
                    new[m, j] = np.maximum(max(rms, floor), phase[m, j])
            sigma["drilloff"] = np.sqrt(new**2 + self.chaos**2 + self.start_spread**2)
        for kind in ("head", "string"):
            res = [sim - t["measured"] for sim, t in zip(info["drops"], self.drop_data, strict=True)
                   if t["drop"].kind == kind]
            if res:
                allres = np.concatenate(res)
                sigma[kind] = max(math.sqrt(np.mean(allres**2) / correction), 1e-9)
        return sigma, phase
