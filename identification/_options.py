"""The fit's options (:class:`FitOptions`): iteration, Jacobian, window and error knobs, each with its reason."""

from __future__ import annotations

import dataclasses
from typing import Optional

from identification import estimators

__all__ = ["FitOptions"]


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
    secant: "robust" (default): both one-sided slopes, (f(z + h e_k) - f(z))/h and
      (f(z) - f(z - h e_k))/h, 2p simulations per test and iteration; their mean where they agree
      within half their sizes, else the gentler one. Where cycles coexist, a secant step can cross
      the end of the record's cycle (a cliff of the loss), and that side's slope is then the jump
      over h: on data/examples the one-sided secant from +2 % steps sent pass 1 across it ten times
      running and ended at epsilon -6.4 %, R_d +12 %. "forward": (f(z + h e_k) - f(z))/h, p
      simulations; "central": (f(z + h e_k) - f(z - h e_k))/(2h), 2p. Every
      test of the compliant tools' limit cycles needs the secant, and it is most of a fit's cost: on
      the 600 kN/m study's draw 1, 12 Jacobians of 6 tests took 1152 of ~1400 simulations (459 s).
      The one-sided slope's curvature error, ~h/2 relative, moves the Gauss-Newton steps, not the
      optimum, which the residuals place.
    broyden: between true Jacobians, the secant rows (p simulations per test each) come from
      Broyden's rank-one update along the step just taken; a true Jacobian is evaluated again
      where a step on an updated one is rejected, where a stopping rule would fire on one, and at
      each pass's end, so the errors and the roughness are computed from true Jacobians
      (:func:`identification.fitting.levenberg_marquardt`). A step costs one evaluation (p + 1
      with a fresh secant). Off by default: on the 600 kN/m study's draws 1-3 it took 738, 906
      and 1194 test simulations (draw 1 without it: 1056) and fitted draws 1 and 2 as well or
      better (draw 2: k_s -2.8 % against -5.9 %), but stopped draw 3 in the k_s-R_d valley
      (k_s -7.3 % at 4.5 standard errors, against +2.5 %): the updated Jacobian led pass 1 along
      another path of a rough loss (docs/identification.md).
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
    unresolved_limit: an axial feature of a test (a spread or the WOB-deflection-rate
      covariance) whose step error |e| exceeds this fraction of its measured value is not
      compared from the second pass on, with a warning: the integrator does not resolve it
      at dt, and the first-order correction is then no better than its own size. (The WOB's
      in-phase covariance with the deflection, tried as a feature, nearly cancels on the
      150 kN/m tool and changed by 12-124 % between dt and dt/2 there.)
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
    start: where each test's simulation starts. "record" (default): from the record's own
      measured state ``lead_s`` before its steady window (``identification._record_start``), so
      that it runs on the settled motion the record is on, and the windows line up in time
      (one window each; ``settle_s``, ``phase_windows`` and ``phase_span_s`` do not apply).
      "steady": drilljax's steady start plus its kick, settled for ``settle_s``. Why: where
      cycles coexist (axial stick-slip at lower speeds) the steady start can settle on another
      cycle than the record's, and the fit then moves the parameters to make up the difference
      (docs/identification.md, issue 30).
    consistency: a Levenberg-Marquardt step is rejected where the residuals move away from the
      Gauss-Newton prediction by more than consistency x |J s| + 2 sigmas
      (``identification._lm.levenberg_marquardt``): the response jumped to another branch. Where
      cycles coexist the loss has cliffs: on the shipped example (data/examples) the record's cycle
      ends between epsilon +1 % and +3 % of the truth, beyond which every test jumps to another
      whose deflection spread is 28 % larger; a pass that stepped across ended there, at
      epsilon +20 %, k_s -45 %. inf: no check.
    jacobian: the drill-off tests' Jacobians. "both" (default): the first pass twice from the start,
      once with forward-mode tangents ("auto" below) and once with every test's Jacobian by the
      secant (``secant``), and the fit goes on from the end with the lower 1/2 chi^2, with secants.
      "auto": forward mode, and the secant where the tangent is non-finite or disagrees with the
      secant by more than ``rough_tolerance`` at the start. "secant": every test by the secant.
      Why both: neither derivative model is right everywhere where cycles coexist. Forward mode's
      tangents are local, so its steps keep to the record's cycle, but over a window of the cycle
      they also carry its phase: on the 600 kN/m study's draw 1 (experiments/lab_datasets.py) it
      crept (0.004 in 1/2 chi^2 per step) and stopped at epsilon -3.2 %, k_s +11 % (1/2 chi^2
      40.79 with the initial sigmas), where the secant went to within 0.1 % of the truth (39.65).
      On data/examples the secant's steps of 2 % crossed the end of the record's cycle and stopped
      at epsilon -6.4 % (57.7), where forward mode went to within 0.6 % (51 and below).
    lead_s: with ``start = "record"``, how long before the steady window the simulation starts
      [s]: the start's mismatch under wrong parameters decays in it, outside the comparison.
    start_leads_s: with ``start = "record"``, further leads [s] from which every test is also
      started, at the start point and again where the first pass ends (as the step error); the
      spread of each feature over these starts and ``lead_s``'s is added to its sigma, like the
      twin runs' (``FitProblem.start_scatter``). () turns it off. Why: where a test's window
      still holds the growth to its limit cycle (axial stick-slip at lower speeds), its
      statistics depend on the measured start, which carries the sensors' noise: on the
      600 kN/m holdout2 draw 5 (experiments/lab_datasets.py), at the true parameters, the
      deflection spread of the two 25 rad/s, 135 psi tests moved by 1.3 % between starts 0.5 s
      and 1.0 s before the window, the 30 rad/s tests' by 0.02 %. Weighed as exact, those two
      tests pulled k_s to +7.2 % at 16 standard errors, a minimum whose 1/2 chi^2 (1014) was below the
      truth's (1049); with the spread in their sigmas the truth's is the lower (999 against 1009).
    step_refinements: where the step error at the first passes' end (``step_correction``) exceeds
      ``unresolved_limit`` in an axial feature or a tenth of that in WOB, TOB or ROP, the first passes
      start again from the start at half the step, at most this many times (0, the default: set the
      unresolved axial features aside instead, as it still does beyond the last refinement).
      ``fitted.toml`` then carries the step. Why a restart: at a step that does not resolve a test its
      simulation can sit on another cycle than at dt -> 0, and passes at that step follow the
      integrator's cycle (docs/identification.md, "The stages"); going on from their end at the finer
      step did not recover. Off by default: measured on one dataset only.
    reweight_rounds, reweight_limit: after the second pass (and any repeat without tests chaotic
      at the optimum), each residual group's sigma is estimated again from the residuals at the
      pass's end, with the step error evaluated afresh there; where some group's sigma shrinks
      below ``reweight_limit`` times the one the pass ran with, the pass is repeated with the new
      sigmas, at most ``reweight_rounds`` times (iteratively reweighted least squares, stopped when
      the weights are consistent with the residuals they weight). Why: the second pass's sigmas
      come from the first pass's end; where that end was far from the optimum they are loose, the
      stopping rule (``loss_resolution`` in units of those sigmas) fires while the parameters are
      still several true standard errors from the optimum, and the fit reports converged there.
      0 rounds: one re-estimate, as before.
    valley_stiffness_factors, valley_damping_factors: the valley search's grid (``identification._valley``):
      after the second pass, where both tool parameters are free and drill-off tests are fitted, every
      product of these factors on the end's tool_stiffness_n_m and tool_damping_ns_m is evaluated in
      two batches, the other free parameters conditioned on each point by one Gauss-Newton step, and
      where the lowest point's 1/2 chi^2 is below the end's by more than ``valley_margin``, a pass
      starts from it and the fit goes on from the lower of the two ends. () in either turns it off.
      Why: where axial cycles coexist the loss over (k_s, R_d) has several basins, and epsilon moves
      with them; a local search keeps to the one it starts in. On the 600 kN/m holdout3 draw 2 the
      fit ended at k_s -14 %, R_d +56 % (1/2 chi^2 1014) while the truth's was 996; the conditioned
      grid found k_s x1.2, R_d x0.6 at 1002 (a plain grid with the rock held: nothing below 1014).
      Cost: 2 x (grid points) runs per test, ~350 on 6 tests, and the extra pass where it moves.
    valley_margin: see above, in 1/2 chi^2 (1: a point must fit better by more than ~1.4 sigma in
      chi^2 to be worth a pass).
    valley_width_loss: the grid points within this of the final 1/2 chi^2 are fits the data do not
      reject (2 in 1/2 chi^2, 4 in chi^2: ~2 sigma for one parameter); half the largest offset of
      each parameter over them is its valley standard error (``Estimate.stderr_valley``), and the
      reported stderr is the largest of the Gauss-Newton, jackknife and valley ones.
    time_limit_s: wall-clock seconds for the whole fit (None: no limit; ``drilljax fit --time-limit``).
      Past it no further step is tried; the fit reports the point reached, not converged, with
      "the time limit" as its stopping reason, skipping the stages after the passes that cost
      simulations (the chaos check at the optimum, the roughness, the settled-motion rows).
    """

    max_iterations: int = 40
    tolerance: float = 1e-7
    loss_resolution: float = 0.01
    secant_step: float = 0.02
    secant: str = "robust"
    broyden: bool = False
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
    unresolved_limit: float = 0.1
    phase_windows: int = 4
    phase_span_s: float = 3.0
    start: str = "record"
    lead_s: float = 0.5
    start_leads_s: tuple = (0.75, 1.0)
    jacobian: str = "both"
    consistency: float = 1.0
    step_refinements: int = 0
    reweight_rounds: int = 2
    reweight_limit: float = 0.5
    valley_stiffness_factors: tuple = (0.8, 0.9, 1.0, 1.1, 1.2)
    valley_damping_factors: tuple = (0.6, 0.75, 0.9, 1.0, 1.15, 1.35)
    valley_margin: float = 1.0
    valley_width_loss: float = 2.0
    time_limit_s: Optional[float] = None

    def __post_init__(self):
        if self.window_taper not in estimators.TAPERS:
            raise ValueError(f"FitOptions.window_taper = {self.window_taper!r}: expected one of "
                             f"{', '.join(estimators.TAPERS)}")
        if self.secant not in ("forward", "central", "robust"):
            raise ValueError(f"FitOptions.secant = {self.secant!r}: expected 'forward', 'central' or 'robust'")
        if self.jacobian not in ("both", "secant", "auto"):
            raise ValueError(f"FitOptions.jacobian = {self.jacobian!r}: expected 'both', 'secant' or 'auto'")
        if self.start not in ("record", "steady"):
            raise ValueError(f"FitOptions.start = {self.start!r}: expected 'record' or 'steady'")
        if self.time_limit_s is not None and not self.time_limit_s > 0:
            raise ValueError(f"FitOptions.time_limit_s = {self.time_limit_s!r}: must be positive (or None)")
        if self.reweight_rounds < 0 or not 0 < self.reweight_limit <= 1:
            raise ValueError(f"FitOptions.reweight_rounds = {self.reweight_rounds!r}, reweight_limit = "
                             f"{self.reweight_limit!r}: need rounds >= 0 and 0 < limit <= 1")
        if not (isinstance(self.step_refinements, int) and 0 <= self.step_refinements <= 4):
            raise ValueError(f"FitOptions.step_refinements = {self.step_refinements!r}: a whole number from 0 to 4")
        if not self.lead_s >= 0:
            raise ValueError(f"FitOptions.lead_s = {self.lead_s!r}: must be non-negative")
        leads = tuple(self.start_leads_s)
        if any(not (isinstance(v, (int, float)) and v >= 0 and v != self.lead_s) for v in leads) \
                or len(set(leads)) != len(leads):
            raise ValueError(f"FitOptions.start_leads_s = {self.start_leads_s!r}: distinct non-negative seconds, "
                             f"each other than lead_s = {self.lead_s!r}")
        object.__setattr__(self, "start_leads_s", tuple(float(v) for v in leads))
        for name in ("valley_stiffness_factors", "valley_damping_factors"):
            factors = tuple(getattr(self, name))
            if any(not (isinstance(v, (int, float)) and v > 0) for v in factors):
                raise ValueError(f"FitOptions.{name} = {factors!r}: positive factors (or () for no valley search)")
            object.__setattr__(self, name, tuple(float(v) for v in factors))
        if (self.valley_stiffness_factors and self.valley_damping_factors
                and set(self.valley_stiffness_factors) | set(self.valley_damping_factors) == {1.0}):
            raise ValueError("FitOptions.valley_stiffness_factors and valley_damping_factors hold only 1: a grid "
                             "without a point off the end (give factors other than 1, or () for no valley search)")
        if not (self.valley_margin >= 0 and self.valley_width_loss >= 0):
            raise ValueError(f"FitOptions.valley_margin = {self.valley_margin!r}, valley_width_loss = "
                             f"{self.valley_width_loss!r}: must be non-negative")
        if not self.max_step > 0:
            raise ValueError(f"FitOptions.max_step = {self.max_step!r}: must be positive")
        if self.phase_windows < 1 or (self.phase_windows > 1 and not self.phase_span_s > 0):
            raise ValueError(f"FitOptions.phase_windows = {self.phase_windows!r}, phase_span_s = "
                             f"{self.phase_span_s!r}: need at least one window and, for several, a positive span")
