"""The fit's report: :class:`FitResult` (SPEC §6 ``fit.json``) and the per-record rows it carries."""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from identification._estimates import parameter_frame
from identification._features import FEATURES
from identification._operating_point import drop_weight_n

__all__ = ["FitResult", "record_rows"]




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
    simulations: int = 0  # drill-off test runs the fit took (at its dt; a forward-mode run counts once)
    stopping: list = dataclasses.field(default_factory=list)  # per pass: {"pass", "converged", "steps", "reason"}
    simulation_start: str = "record"  # FitOptions.start: where each test's simulation started
    exclusions: dict = dataclasses.field(default_factory=dict)  # excluded test id -> why
    # A global stage's grid ({names, values, loss, ...}): the fit from averages' (``fit --summary``) or
    # the time-series fit's valley search (``stage``: "valley search"); and, from averages only, each
    # mean's relative residual sigma.
    grid: Optional[dict] = None
    relative_sigma: dict = dataclasses.field(default_factory=dict)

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
            "simulations": self.simulations,
            "converged": self.converged,
            "iterations": self.iterations,
            "tests": self.tests,
            "drops": self.drops,
            "warnings": self.warnings,
            "excluded_tests": self.excluded,
            "rough_tests": self.rough_tests,
            "reliable": self.reliable,
            "stopping": self.stopping,
            "simulation_start": self.simulation_start,
            "exclusions": self.exclusions,
            **({"grid": self.grid} if self.grid is not None else {}),
            **({"relative_sigma": self.relative_sigma} if self.relative_sigma else {}),
        }


def record_rows(problem, info, rough, params, secant_kind: str, secant_step: float) -> tuple:
    """The per-record rows of the report at the optimum, and the warnings they raise.

    Args:
      problem: the ``FitProblem``; ``info``: its ``residuals`` record at the optimum;
      rough: the drill-off roughness (``FitProblem.roughness``) or None;
      params: the config's ``LabRigParams`` (the drops' default W_top);
      secant_kind, secant_step: ``FitOptions.secant`` and ``secant_step``, named in the warning about secant Jacobians.

    Returns (tests: a dict per drill-off test with its measured and simulated features, Jacobian
    method, roughness and start sensitivity; drops: a dict per drop with its W_top and RMS
    residual; drop_curves: measured and simulated curves; warnings).
    """
    warnings = []
    tests = []
    if problem.tests:
        methods = info.get("methods") or ["forward-mode"] * len(problem.tests)
        for i, t in enumerate(problem.tests):
            row = {"test_id": t.test_id, "applied_weight_n": t.applied_weight_n, "jacobian": methods[i],
                   "roughness_relative": (float(np.max(rough[i, :3] / np.maximum(np.abs(problem.measured[i, :3]),
                                                                               1e-300))) if rough is not None else 0.0),
                   "chaos_relative_spread": float(np.max(problem.chaos[i, :3] /
                                                         np.maximum(np.abs(problem.measured[i, :3]), 1e-300))),
                   # the features' spread over record starts at other leads (FitOptions.start_leads_s)
                   "start_spread_relative": float(np.max(np.where(problem.mask[i], problem.start_spread[i], 0.0) /
                                                         np.maximum(np.abs(problem.measured[i]), 1e-300)))}
            for j, feat in enumerate(FEATURES):
                if problem.mask[i, j]:
                    row[f"measured_{feat}"] = float(problem.measured[i, j])
                    row[f"simulated_{feat}"] = float(info["value"][i, j])
            if int(info["fault"][i]) >= 0:
                warnings.append(f"test {t.test_id}: the simulation faulted (see drilljax simulate)")
            tests.append(row)
        # Secants chosen by FitOptions.jacobian are the design, not a finding about the test.
        on_secant = [t["test_id"] for t in tests
                     if t["jacobian"] != "forward-mode" and "FitOptions.jacobian" not in t["jacobian"]]
        if on_secant:
            warnings.append(f"tests {', '.join(on_secant)}: forward-mode derivatives are not the trend a fit needs "
                            "(non-finite, or rough where the bit's axial velocity passes through the friction "
                            "band: see each test's 'jacobian' for which and why); their Jacobians are "
                            f"{secant_kind} secants over {secant_step:g} in log p")
    drop_rows, drop_curves = [], []
    for sim, target in zip(info["drops"], problem.drop_data, strict=True):
        d = target["drop"]
        resid = sim - target["measured"]
        drop_rows.append({"test_id": d.test_id, "kind": d.kind, "weight_n": drop_weight_n(d, params),
                          "rms_residual_m": float(np.sqrt(np.mean(resid**2)))})
        drop_curves.append({"test_id": d.test_id, "kind": d.kind, "time_s": d.time_s[target["pick"]],
                            "measured_m": target["measured"], "simulated_m": sim})
    return tests, drop_rows, drop_curves, warnings
