"""The fit from drill-off averages through the simulator (``drilljax fit --summary``, SPEC §5).

Many labs keep only each drill-off test's averages (the thesis publishes only these: Tables
5.6-5.7). Each test of a summary is simulated with the variant-2 rig model at its own operating
point (applied weight, Omega, BHP, flow), from drilljax's steady start plus the config's kick,
settled for ``SummaryOptions.settle_s``; its window means over the next ``window_s`` (the SPEC §6
summary: ROP the least-squares slope of U, WOB and TOB the means) are compared with the measured
means the file holds:

    L(z) = 1/2 sum_i sum_f ((sim_if(z) - meas_if) / (s_f |meas_if|))^2,   p = p_start exp(z)

with one relative sigma s_f per mean (1 % to start, then the residuals' own, dof-corrected).

Stages:
1. A global stage where at most ``grid_max_free`` parameters are free: the loss on a grid over
   p_start x/÷ ``grid_span`` in each, every grid point and test simulated. Why: a
   window mean of an axially vibrating rig is a rough, in places flat, function of the tool
   (the Table 5.7 rigid stack's ROPs do not change between 30 and 300 MN/m, and jump where the
   bit starts to bounce), so a local search from the config's value can start on a plateau
   (results/summary_fit_thesis.md).
2. Levenberg-Marquardt from the grid's best point (``identification._lm``), every Jacobian a robust
   secant (:func:`identification._secant.combine_slopes`).
3. The relative sigmas from the residuals and a second pass. With one kind of mean (one sigma) the
   second pass's loss is the first's times a constant; where the first converged and the new sigma is
   no smaller, the second is skipped (its stopping rules, absolute in 1/2 chi^2, are then looser
   than the first's: it would restart the damping, and widen the jump check's 2-sigma allowance,
   from a point the first found converged) and the first's end is rescaled.
4. Twin runs at the optimum (the kick changed by 1e-6 and 1e-7, as the time-series fit does):
   a test whose means move by more than ``chaos_limit`` and do not shrink with the kick is
   chaotic, its mean one draw of a random variable; it is excluded with its reason and the pass
   repeated once.
5. Identifiability at the optimum: the singular values of the scaled Jacobian. A direction the
   means do not inform (k_s from ROP where the rig drills steadily, for one) refuses the fit,
   naming the parameters, instead of returning a number.
6. Standard errors: Gauss-Newton's and the leave-one-test-out jackknife's, the larger reported.

Cost: on the CPU a batch costs its size (each device runs its share one member after another), so
the fit is its count of simulations: each (point, test, kick) is simulated once, in batches of one
size (one compiled program). The Table 5.7 fit: 378 simulations (96 of them the grid), once 708.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from drilljax import REGIMES, ConfigError, simulate_batch
from identification._estimates import Estimate
from identification._lm import levenberg_marquardt
from identification._operating_point import FitError
from identification._report import FitResult
from identification._secant import combine_slopes
from identification._standard_errors import standard_errors

__all__ = ["SUMMARY_MEANS", "SummaryOptions", "fit_summary", "simulated_means", "summary_means"]

SUMMARY_MEANS = ("rop_m_s", "wob_n", "tob_nm")  # the means a summary can hold, as fit.json names them


@dataclasses.dataclass(frozen=True)
class SummaryOptions:
    """Knobs of the fit from averages.

    settle_s, window_s: each test is simulated for settle_s + window_s [s] from the steady start
      plus the config's kick, and its means taken over the last window_s. Measured at the Table
      5.7 fit (results/summary_fit_thesis.md): against 6 s + 4 s, settling 2 s changes a test's
      mean ROP by up to 12.9 %, 4 s by 9.1 %, 10 s by 3.5 %; a window of 2 s by 5.9 %, of 8 s by
      2.5 %: the axial stick-slip's slow modulation, below the 16 % scatter of those data about the
      model, but the floor of what one window can resolve.
    grid_points, grid_span, grid_max_free: the global stage, used where at most grid_max_free
      parameters are free: grid_points values of each over p_start x/÷ grid_span (log-spaced). 4:
      every other point of the 7 used at first, among which the Table 5.7 fit's best is (1 MN/m,
      7768 N s/m), so that fit is the same in 96 grid simulations instead of 294
      (three of its six leave-one-out fits, whose best of the 7 x 7 was at R_d 2500 N s/m, start at
      7768: results/summary_fit_thesis.md).
    max_iterations, tolerance, loss_resolution, initial_damping, max_step, consistency: of each
      Levenberg-Marquardt pass (``identification.fitting.FitOptions`` says what each does).
    secant_step: the robust secant's step in log p.
    chaos_limit: a test whose means move by more than this (relative) under a 1e-6 change of the
      kick, and by no less than a third of that under a 1e-7 change, is chaotic and excluded.
    rank_tolerance, sensitivity_floor: a singular value of the means' relative sensitivities
      (d ln mean / d ln p, every test and mean) below rank_tolerance times the largest, or below
      sensitivity_floor (an e-fold change of the parameters moving no mean by more than that
      fraction), is a direction the means do not inform: the fit refuses, naming it.
    initial_sigma: the relative sigma of every mean in the first pass.
    """

    settle_s: float = 6.0
    window_s: float = 4.0
    grid_points: int = 4
    grid_span: float = 30.0
    grid_max_free: int = 2
    max_iterations: int = 30
    tolerance: float = 1e-7
    loss_resolution: float = 0.01
    initial_damping: float = 1e-3
    max_step: float = 0.5
    consistency: float = 1.0
    secant_step: float = 0.05
    chaos_limit: float = 3e-4
    rank_tolerance: float = 1e-3
    sensitivity_floor: float = 1e-3
    initial_sigma: float = 0.01

    def __post_init__(self):
        if not (self.settle_s >= 0 and self.window_s > 0):
            raise ValueError(f"SummaryOptions: settle_s = {self.settle_s!r} must be >= 0 and window_s = "
                             f"{self.window_s!r} > 0")
        if self.grid_points < 1 or not self.grid_span >= 1:
            raise ValueError(f"SummaryOptions: grid_points = {self.grid_points!r} must be >= 1 and grid_span = "
                             f"{self.grid_span!r} >= 1")


def summary_means(frame) -> tuple:
    """The measured means of a summary frame (``load_drilloff_summary(..., for_fit=True)``): (names from
    :data:`SUMMARY_MEANS` present in every row, values shape (n_tests, len(names)))."""
    names = tuple(m for m in SUMMARY_MEANS if m in frame and np.all(np.isfinite(frame[m].to_numpy(float))))
    return names, np.stack([frame[m].to_numpy(float) for m in names], axis=1) if names else np.zeros((len(frame), 0))


class _SummaryProblem:
    """Every test's simulated window means at z = log(p / start), batched (one compiled batch size)."""

    def __init__(self, config, frame, free, options: SummaryOptions, start: dict):
        self.config, self.options, self.free = config, options, tuple(free)
        self.ids = [str(t) for t in frame["test_id"]]
        self.names, self.measured = summary_means(frame)
        self.weights = frame["applied_weight_n"].to_numpy(float)
        self.reference = np.asarray([float(start[name]) for name in self.free])
        run = config.replace({"numerics.duration_s": options.settle_s + options.window_s,
                              "analysis.window_start_s": options.settle_s,
                              "numerics.save_every": max(1, round(0.01 / config.dt_s))})
        self.settings = run.settings
        bases = []
        for i, row in enumerate(frame.to_dict(orient="records")):
            try:
                bases.append(run.replace(_operation(row, config)).params)
            except ConfigError as err:  # the config names the key; the summary's line is what to fix
                raise FitError(f"{frame.attrs.get('source', 'summary')}, test {self.ids[i]}: its operating point "
                               f"cannot be simulated with this rig: {err}") from None
        self.base = jax.tree_util.tree_map(lambda *xs: np.asarray(xs, np.float64), *bases)
        self.mask = np.ones(len(self.ids), bool)
        self.sigma = np.full(len(self.names), options.initial_sigma)
        self.simulations = 0  # distinct members simulated (not the padding)
        self.batch_sizes = set()  # the batch shapes run: one compiled program each
        self._record = {}  # (z bytes, test, kick) -> (means, bounce, regime, fault step)
        # On the CPU the devices run their shares one member after another, so a batch costs its size
        # and padding is waste: batches of the test count, rounded up to whole shares of at least two
        # members a device (drilljax._batch's rule), hold a point's tests with no padding. Elsewhere
        # (vmap) one batch per call.
        devices = jax.devices()
        n = len(devices)
        self.chunk = n * max(2, -(-len(self.ids) // n)) if devices[0].platform == "cpu" else None

    def run(self, zs, tests=None, kick: float = 0.0) -> tuple:
        """Means (len(zs) x len(tests) x len(names)), bit-bounce fraction, regime code and fault step of
        every test (default: all) at every z of ``zs`` (shape (k, p)).

        Each (z, test, kick) is simulated once per problem: a repeat (the Jacobian's centre at the step
        just accepted, the next pass's first Jacobian, the sigmas' and the twin runs' unkicked point, the
        grid's best point) is read from the record of the first. A member's result does not depend on
        the batch it ran in (the lax.map of each device runs one member after another; checked
        bitwise), so this changes no number. The new ones run in batches of one size,
        :attr:`chunk` (the last padded with copies of its last member), so that one program is
        compiled (jax.jit compiles once per shape) instead of one per grid, Jacobian and point."""
        tests = np.arange(len(self.ids)) if tests is None else np.asarray(tests)
        zs = np.atleast_2d(np.asarray(zs, float))
        keys = [(zs[a].tobytes(), int(t), float(kick)) for a in range(len(zs)) for t in tests]
        todo = list(dict.fromkeys(key for key in keys if key not in self._record))
        size = self.chunk or max(len(todo), 1)
        for first in range(0, len(todo), size):
            part = todo[first:first + size]
            index = np.asarray([key[1] for key in part])
            zz = np.stack([np.frombuffer(key[0], float) for key in part])
            pad = size - len(part)
            index, zz = np.concatenate([index, index[-1:].repeat(pad)]), np.concatenate([zz, zz[-1:].repeat(pad, 0)])
            params = jax.tree_util.tree_map(lambda x: jnp.asarray(x[index]), self.base)
            params = params._replace(**{name: jnp.asarray(self.reference[k] * np.exp(zz[:, k]))
                                        for k, name in enumerate(self.free)})
            if kick:
                params = params._replace(perturbation=params.perturbation * (1 + kick) + kick)
            summary, fault = simulate_batch(params, self.settings, summary_only=True, check=False)
            self.simulations += len(part)
            self.batch_sizes.add(len(index))
            means = np.stack([np.asarray(getattr(summary, name)) for name in self.names], axis=-1)
            bounce, regime = np.asarray(summary.bit_bounce_fraction), np.asarray(summary.regime_code)
            step = np.asarray(fault.step)
            for j, key in enumerate(part):
                self._record[key] = (means[j], bounce[j], regime[j], step[j])
        shape = (len(zs), len(tests))
        means, bounce, regime, step = (np.stack([self._record[key][f] for key in keys]) for f in range(4))
        return (means.reshape(*shape, len(self.names)), bounce.reshape(shape), regime.reshape(shape),
                step.reshape(shape))

    def scale(self) -> np.ndarray:
        return self.sigma[None, :] * np.abs(self.measured)

    def residuals(self, z, jacobian) -> tuple:
        """(r, J or None, info) for ``levenberg_marquardt``: residuals of the kept tests, in sigmas."""
        z = np.asarray(z, float)
        h = self.options.secant_step
        if jacobian:
            eye = np.eye(z.size) * h
            zs = np.concatenate([z[None], z + eye, z - eye])
        else:
            zs = z[None]
        means, bounce, regime, fault = self.run(zs)
        value = means[0]
        r = ((value - self.measured) / self.scale())[self.mask].ravel()
        jac = None
        if jacobian:
            p = z.size
            forward = (means[1:1 + p] - value[None]) / h
            backward = (value[None] - means[1 + p:]) / h
            slope = combine_slopes(forward, backward, "robust")  # (p, tests, names)
            jac = np.transpose(slope / self.scale()[None], (1, 2, 0))[self.mask].reshape(-1, p)
        info = {"value": value, "bounce": bounce[0], "regime": regime[0], "fault": fault[0],
                "clusters": np.repeat(np.flatnonzero(self.mask), len(self.names))}
        r = np.where(np.isfinite(r), r, 1e6)
        return r, jac, info

    def sigma_from_residuals(self, z) -> np.ndarray:
        value = self.run(np.asarray(z)[None])[0][0]
        relative = ((value - self.measured) / np.abs(self.measured))[self.mask]
        dof = max(relative.size - len(self.free), 1) / max(relative.size, 1)
        return np.maximum(np.sqrt(np.mean(relative**2, axis=0) / dof), 1e-6)

    def chaos(self, z) -> tuple:
        """Twin runs at z: (relative spread of the means under a 1e-6 kick change, per test; its ratio
        at a 1e-7 change)."""
        zs = np.asarray(z)[None]
        a, b, c = (self.run(zs, kick=k)[0][0] for k in (0.0, 1e-6, 1e-7))
        scale = np.maximum(np.abs(a), 1e-300)
        big = (np.abs(a - b) / scale).max(axis=1)
        small = (np.abs(a - c) / scale).max(axis=1)
        return big, small / np.maximum(big, 1e-300)


def simulated_means(config, frame, options: SummaryOptions = SummaryOptions()) -> dict:
    """Each summary row's simulated window means at the config's parameters, as the fit simulates them
    (the row's operating point, ``options.settle_s`` from the steady start plus the config's kick, means
    over ``options.window_s``): {name: shape (n_tests,)} for every name of :data:`SUMMARY_MEANS`, and
    ``regime`` (names from ``drilljax.REGIMES``). ``frame`` needs ``test_id``, ``applied_weight_n`` and
    ``omega_rad_s``; its measured means, if any, are not used."""
    frame = frame.assign(**{name: 1.0 for name in SUMMARY_MEANS})
    problem = _SummaryProblem(config, frame, ("seal_ns_m",), options, {"seal_ns_m": config.params.seal_ns_m})
    means, _, regime, _ = problem.run(np.zeros((1, 1)))
    out = {name: means[0][:, j] for j, name in enumerate(problem.names)}
    out["regime"] = [REGIMES[int(c)] for c in regime[0]]
    return out


def _grid(problem: _SummaryProblem, options: SummaryOptions, say) -> tuple:
    """The global stage: (the best grid point, the grid record for fit.json)."""
    p = len(problem.free)
    axis = np.linspace(-math.log(options.grid_span), math.log(options.grid_span), options.grid_points)
    points = np.stack(np.meshgrid(*([axis] * p), indexing="ij"), axis=-1).reshape(-1, p)
    means = problem.run(points)[0]
    r = (means - problem.measured[None]) / problem.scale()[None]
    loss = 0.5 * np.nansum(np.where(np.isfinite(r), r, 1e6) ** 2, axis=(1, 2))
    best = int(np.argmin(loss))
    say(f"grid: {len(points)} points over x/÷{options.grid_span:g} in {', '.join(problem.free)}: best loss "
        f"{loss[best]:.6g} at " + ", ".join(f"{n} {problem.reference[k] * math.exp(points[best, k]):.4g}"
                                            for k, n in enumerate(problem.free)))
    record = {"names": list(problem.free),
              "values": [[float(problem.reference[k] * math.exp(v)) for k, v in enumerate(pt)] for pt in points],
              "loss": [float(v) for v in loss]}
    return points[best], record


def _unidentified(jac, sigma_rows, free, options: SummaryOptions):
    """None where every direction is informed, else the message naming what is not.

    ``jac``: the residuals' Jacobian (sigmas per unit log p); ``sigma_rows``: each row's relative sigma,
    so that ``jac * sigma_rows`` is d ln(mean)/d ln p. Judged on the latter: where the residuals are
    tiny (noise-free means) their sigmas are too, and any sensitivity, however small, would pass."""
    if jac.size == 0:
        return "no residuals"
    relative = jac * np.asarray(sigma_rows)[:, None]
    s, v = np.linalg.svd(relative, full_matrices=False)[1:]
    weak = (s < options.rank_tolerance * s.max()) | (s < options.sensitivity_floor)
    if not weak.any():
        return None
    parts = []
    for k in np.flatnonzero(weak):
        direction = v[k]
        names = [free[i] for i in np.argsort(-np.abs(direction)) if abs(direction[i]) > 0.3]
        parts.append(f"{' and '.join(names)} (singular value {s[k]:.2g} of {s.max():.2g})")
    return ("the measured means do not inform " + "; ".join(parts) + ": the Jacobian of the residuals has rank "
            f"{int((~weak).sum())} < {len(free)} free parameters at the optimum. Fix those parameters, or add "
            "tests or means that depend on them (other speeds, WOB and TOB)")


def fit_summary(config, frame, *, free: tuple, start=None, options: SummaryOptions = SummaryOptions(),
                progress: bool = True) -> FitResult:
    """Fit ``free`` parameters of a variant-2 config to a drill-off summary's means (module docstring).

    Args:
      config: the rig ``Config`` (variant 2): the known constants and the starting values.
      frame: ``load_drilloff_summary(path, for_fit=True)``: per test ``applied_weight_n``,
        ``omega_rad_s``, optional ``bhp_psi, flow_gpm, tool`` and the measured means.
      free: names from ``identification.fitting.FIT_PARAMETERS``.
      start: starting values by name; others from the config.
      options: :class:`SummaryOptions`.
      progress: print the log.

    Returns:
      ``FitResult`` (``tests``: per test its measured and simulated means, the simulated regime and
      bit-bounce fraction, the twin runs' spread; ``grid``: the global stage's losses).

    Raises:
      FitError: fewer tests than free parameters, no means, a direction the means do not inform,
        too few tests left after the chaotic ones.
    """
    from identification.fitting import FIT_PARAMETERS

    free = tuple(free)
    if config.variant != 2:
        raise FitError("a fit from averages needs a variant-2 (lab rig) config")
    unknown = [f for f in free if f not in FIT_PARAMETERS]
    if unknown or not free or len(set(free)) != len(free):
        raise FitError(f"--free {','.join(free)!r}: name each parameter once, among {', '.join(FIT_PARAMETERS)}")
    if config.settings.rigid_coupling and {"tool_stiffness_n_m", "tool_damping_ns_m"} & set(free):
        raise FitError("the config's tool is 'none' (one rigid mass): it has no tool stiffness or damping to fit; "
                       "give rig.tool = \"custom\" with a starting tool_stiffness_n_m and tool_damping_ns_m")
    names, measured = summary_means(frame)
    source = frame.attrs.get("source", "the summary")
    if not names:
        raise FitError(f"{source}: no measured mean in every row (rop_mm_s or depth_of_cut_mm, wob_n, tob_nm)")
    if len(frame) * len(names) < len(free) + 1 or len(frame) < len(free):
        raise FitError(f"{source}: {len(frame)} tests of {len(names)} means ({', '.join(names)}) cannot determine "
                       f"{len(free)} free parameters and a residual sigma: give more tests or fewer parameters")
    values = {name: float(getattr(config.params, name)) for name in FIT_PARAMETERS}
    values.update({k: float(v) for k, v in (start or {}).items()})
    say = functools.partial(print, flush=True) if progress else (lambda text: None)
    problem = _SummaryProblem(config, frame, free, options, values)
    say(f"fit from averages: {len(frame)} tests, means {', '.join(names)}, free {', '.join(free)}; each test "
        f"{options.settle_s:g} s settled + {options.window_s:g} s window")
    lm = functools.partial(levenberg_marquardt, problem.residuals, max_iterations=options.max_iterations,
                           tolerance=options.tolerance, loss_resolution=options.loss_resolution,
                           initial_damping=options.initial_damping, max_step=options.max_step,
                           consistency=options.consistency, say=say)
    warnings, reasons, stopping = [], {}, []
    grid = None
    z = np.zeros(len(free))
    if len(free) <= options.grid_max_free and options.grid_points > 1:
        z, grid = _grid(problem, options, say)
    z_start = z.copy()
    end = lm(z, label="pass 1 (each mean's sigma 1 % of it)")
    stopping.append({"pass": "pass 1", "converged": end.converged, "steps": end.steps, "reason": end.reason})
    history, converged, steps = list(end.losses), end.converged, end.steps
    second = len(history)
    for attempt in range(2):
        before, problem.sigma = problem.sigma, problem.sigma_from_residuals(end.z)
        label = "pass 2 (each mean's sigma from its residuals)" if attempt == 0 else "pass again without chaotic tests"
        if attempt == 0 and end.converged and len(names) == 1 and problem.sigma[0] >= before[0]:
            # One mean: its new sigma is one factor on every residual, so pass 2's loss is pass 1's times
            # (before / sigma)^2 <= 1, with the same minimiser, and pass 1 converged under rules that are
            # absolute in 1/2 chi^2 and so stricter than pass 2's. Pass 2 would only restart the damping
            # (Table 5.7: 9 steps tried, none accepted, 54 simulations): its end is pass 1's, rescaled.
            r, jac, info = problem.residuals(end.z, True)  # recorded simulations: none run
            end = end._replace(r=r, jac=jac, info=info, steps=0, losses=[0.5 * float(r @ r)],
                               reason="skipped: one mean, whose new sigma only rescales pass 1's converged loss")
            say(f"{label}: loss {end.losses[0]:.6g} (1/2 chi^2) at pass 1's end, {end.reason}")
        else:
            end = lm(end.z, label=label, first=steps + 1)
        stopping.append({"pass": label.split(" (")[0], "converged": end.converged, "steps": end.steps,
                         "reason": end.reason})
        history += end.losses
        converged, steps = converged and end.converged, steps + end.steps
        spread, shrink = problem.chaos(end.z)
        chaotic = (spread > options.chaos_limit) & (shrink > 0.3) & problem.mask
        if chaotic.any() and attempt == 1:
            warnings.append(f"tests {', '.join(problem.ids[i] for i in np.flatnonzero(chaotic))} are chaotic at the "
                            "optimum of the repeated pass too: kept, but their means are one draw of a random "
                            "variable; the fit is NOT RELIABLE there")
        if not chaotic.any() or attempt == 1:
            break
        late = [problem.ids[i] for i in np.flatnonzero(chaotic)]
        if int(problem.mask.sum() - chaotic.sum()) < max(len(free), 2):
            raise FitError(f"tests {', '.join(late)} are chaotic at the fit's optimum (their window means move by up "
                           f"to {spread[chaotic].max():.1e} under a 1e-6 change of the start kick), leaving too few "
                           "tests for the free parameters")
        problem.mask &= ~chaotic
        reasons.update({tid: "chaotic at the optimum (twin runs: its means move under a 1e-6 and a 1e-7 change of "
                             "the kick alike)" for tid in late})
        warnings.append(f"tests {', '.join(late)} excluded at the optimum and the fit repeated without them: chaotic "
                        f"there (window means move by up to {spread[chaotic].max():.1e} under a 1e-6 change of the "
                        "start kick): one simulated window cannot match them")
    why = _unidentified(end.jac, np.tile(problem.sigma, int(problem.mask.sum())), free, options)
    if why is not None:
        raise FitError(why)
    errors = standard_errors(end.jac, end.r, end.info["clusters"], free)
    warnings += errors.warnings
    fitted = {name: float(problem.reference[i] * math.exp(float(end.z[i]))) for i, name in enumerate(free)}
    parameters = {
        name: Estimate(value=fitted[name],
                       stderr=fitted[name] * math.sqrt(np.nanmax([errors.gauss_newton[i], errors.jackknife[i]])),
                       start=values[name] * math.exp(float(z_start[i])),
                       stderr_gauss_newton=fitted[name] * math.sqrt(errors.gauss_newton[i]),
                       stderr_jackknife=fitted[name] * math.sqrt(errors.jackknife[i]))
        for i, name in enumerate(free)}
    info = end.info
    tests = []
    for i, tid in enumerate(problem.ids):
        row = {"test_id": tid, "applied_weight_n": float(problem.weights[i]),
               "omega_rad_s": float(frame["omega_rad_s"].iloc[i]),
               "simulated_regime": REGIMES[int(info["regime"][i])],
               "simulated_bit_bounce_fraction": float(info["bounce"][i]),
               "chaos_relative_spread": float(spread[i]), "excluded": not bool(problem.mask[i])}
        for j, name in enumerate(names):
            row[f"measured_{name}"] = float(problem.measured[i, j])
            row[f"simulated_{name}"] = float(info["value"][i, j])
        if int(info["fault"][i]) >= 0:
            warnings.append(f"test {tid}: the simulation faulted at the optimum (see drilljax simulate)")
        tests.append(row)
    if not converged:
        warnings.append("not converged: " + "; ".join(f"{p['pass']} stopped at {p['reason']}" for p in stopping
                                                         if not p["converged"]))
    excluded = [problem.ids[i] for i in np.flatnonzero(~problem.mask)]
    result = FitResult(parameters=parameters, fixed={n: values[n] for n in FIT_PARAMETERS if n not in free},
                       correlation=errors.correlation, free=free, loss_history=history, converged=converged,
                       iterations=steps, tests=tests, drops=[], warnings=warnings,
                       fitted_config=_at_median_test(config.with_params(fitted), frame), excluded=excluded,
                       second_pass_start=second, simulations=problem.simulations, stopping=stopping,
                       simulation_start="steady", exclusions=reasons, grid=grid,
                       relative_sigma={name: float(s) for name, s in zip(names, problem.sigma, strict=True)})
    return result


def _at_median_test(config, frame):
    """The config at the operating point of the test of median applied weight (the lower middle one)."""
    row = frame.sort_values("applied_weight_n").iloc[(len(frame) - 1) // 2]
    return config.replace({k: v for k, v in _operation(row.to_dict(), config).items() if k.startswith("operation.")})


def _operation(row: dict, config) -> dict:
    """A summary row's operating point as config overrides: applied weight and Omega, BHP and flow where
    given (else the config's), the tool where given (a "custom" config keeps its own constants)."""
    ops = {"operation.applied_weight_n": float(row["applied_weight_n"]),
           "operation.omega_rad_s": float(row["omega_rad_s"])}
    for column, key in (("bhp_psi", "operation.bhp_psi"), ("flow_gpm", "operation.flow_gpm")):
        if column in row and np.isfinite(row[column]):
            ops[key] = float(row[column])
    if isinstance(row.get("tool"), str) and config.tool != "custom":
        ops["rig.tool"] = row["tool"]
    return ops
