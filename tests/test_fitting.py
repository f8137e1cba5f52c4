"""Synthetic lab data and the fit through the simulator."""

import dataclasses
import json
import re
import warnings

import jax
import numpy as np
import pytest
from helpers import preset_config

from drilljax import friction_band_dt_limit_s, simulate_drop
from identification.data import SteadyDetection, load_drilloff_series, load_drop_tests
from identification.fitting import FIT_PARAMETERS, FitError, FitOptions, FitProblem, fit
from identification.synthetic import SensorNoise, make_lab_dataset

# Drops fall under rig.weight_top_n (362.47 N), whatever operation.applied_weight_n (SPEC §5).
TRUE = {"rig.rack_pinion_ns_m": 190.0, "rig.seal_ns_m": 700.0, "rock.epsilon_pa": 1.1 * 116.729e6}
# These unit tests fit short records that drilljax made from its own start: compare at the data's own
# times (settle_s = 0). The default, settled comparison is tested on data from other starts below.
SAME_START = FitOptions(start="steady", settle_s=0.0, step_correction=False)  # drilljax's own data: same start, same dt


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    true = preset_config("lab-double-strong", **{k.replace(".", "__"): v for k, v in TRUE.items()})
    truth = make_lab_dataset(true, out, applied_weights_n=[1400.0, 1800.0, 2200.0], duration_s=1.0, seed=3)
    return out, true, truth


def test_head_drop_matches_the_closed_form():
    p = preset_config("lab-single-strong").params
    t, x = (np.asarray(a) for a in simulate_drop(p, kind="head", dt_s=1e-5, n_steps=50_000, save_every=100))
    w, r, m = p.weight_top_n, p.rack_pinion_ns_m, p.mass_top_kg  # the rig's own weight, not the drilling load
    exact = w / r * (t - m / r * (1 - np.exp(-r * t / m)))
    assert np.max(np.abs(x - exact)) < 1e-4 * exact.max()  # Euler's O(dt)


def test_synthetic_files_load_and_carry_the_truth(small_dataset):
    out, true, truth = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    drops = load_drop_tests(out / "drops.csv")
    assert len(ds) == 3 and [d.kind for d in drops] == ["head", "head", "string", "string"]
    # The drops fell under the rig's own weight, and the manifest says so.
    assert [d.weight_n for d in drops] == [362.47] * 4
    assert truth["drop_weights_n"] == [362.47] * 4
    assert json.loads((out / "truth.json").read_text())["parameters"]["seal_ns_m"] == 700.0
    test = ds.tests[0]
    assert test.head_position_m is not None and test.tool_deflection_m is not None
    assert abs(test.dt_s - 1e-3) < 1e-12  # 1000 Hz like the thesis's DAQ
    # The unbalance at 1x, 2x, 3x Omega is on the head position, not on the deflection.
    freq = np.fft.rfftfreq(test.time_s.size, test.dt_s)
    spec = np.abs(np.fft.rfft(test.head_position_m - np.polyval(np.polyfit(test.time_s, test.head_position_m, 1),
                                                                 test.time_s)))
    f1 = true.params.omega_rad_s / (2 * np.pi)
    assert abs(freq[np.argmax(spec[freq > 1]) + np.sum(freq <= 1)] - f1) < 1.5


def test_noise_free_synthetic_averages_equal_the_simulator(tmp_path):
    cfg = preset_config("lab-double-strong", numerics__duration_s=1.0)
    make_lab_dataset(cfg, tmp_path, applied_weights_n=[1894.302], duration_s=1.0, noise=SensorNoise.none())
    ds = load_drilloff_series(tmp_path / "drilloff.csv", steady_start_s=0.5)
    from drilljax import simulate
    s = simulate(cfg.params, cfg.settings).summary
    avg = ds.tests[0].averages
    # WOB samples are interval means (the DAQ's anti-alias averaging): their mean over the
    # window is the every-step mean.
    assert avg.wob_n == pytest.approx(float(s.wob_n), rel=1e-9)
    assert avg.rop_m_s == pytest.approx(float(s.rop_m_s), rel=2e-3)  # 1 kHz samples, harmonics out
    assert avg.tob_nm == pytest.approx(float(s.tob_nm), rel=2e-3)  # eq. B.4 from RMS current


@pytest.mark.parametrize("preset", ["lab-double-strong", "lab-none"])
def test_simulated_sensors_reproduce_noise_free_data_at_the_truth(tmp_path, preset):
    # The fit computes its features from the simulated series with the loaders' own
    # estimators, sampled like the data: at the true parameters every residual vanishes
    # (to the round-off of another compilation), whatever the estimators' biases. These data
    # start where the simulation starts, so settle_s = 0 compares at the data's own times.
    cfg = preset_config(preset)
    make_lab_dataset(cfg, tmp_path, applied_weights_n=[1500.0, 1900.0, 2300.0], duration_s=1.0,
                     noise=SensorNoise.none(), progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(tmp_path / "drilloff.csv")
    free = ("epsilon_pa", "zeta")
    problem = FitProblem(cfg, ds, None, free, FitOptions(start="steady", settle_s=0.0),
                       {n: float(getattr(cfg.params, n)) for n in free})
    value, _, _, _ = problem.drilloff(jax.numpy.zeros(2), jacobian=False)
    measured = problem.measured
    assert problem.harmonics == SteadyDetection.harmonics == 6
    np.testing.assert_allclose(value[:, :3], measured[:, :3], rtol=1e-5)
    if preset == "lab-double-strong":
        np.testing.assert_allclose(value[:, 3:], measured[:, 3:], rtol=1e-4)
    else:
        assert np.isnan(measured[:, 3:]).all()  # no tool: no deflection features


def test_drop_tests_alone_recover_rack_pinion_and_seal(small_dataset):
    out, true, _ = small_dataset
    # The lab preset's drilling load (1894.302 N) plays no part in the drops.
    nominal = preset_config("lab-double-strong")
    drops = load_drop_tests(out / "drops.csv")
    result = fit(nominal, None, drops, progress=False)
    assert result.free == ("rack_pinion_ns_m", "seal_ns_m")
    for name in result.free:
        truth = getattr(true.params, name)
        assert abs(result.parameters[name]["value"] / truth - 1) < 0.02, name
        assert abs(result.parameters[name]["value"] - truth) < 4 * result.parameters[name]["stderr"], name
        # The reported error is the larger of Gauss-Newton's and the leave-one-drop-out jackknife's.
        est = result.to_json_dict()["parameters"][name]
        assert est["stderr"] == max(est["stderr_gauss_newton"], est["stderr_jackknife"]) > 0, est
        assert result.parameters[name].value == result.parameters[name]["value"] == est["value"]
    frame = result.to_frame()
    assert list(frame.index) == list(result.free)
    assert list(frame.columns) == ["value", "stderr", "start", "stderr_gauss_newton", "stderr_jackknife"]
    assert result.converged


def test_fit_compiles_once_per_dataset_shape(small_dataset):
    out, _, _ = small_dataset
    nominal = preset_config("lab-double-strong", operation__applied_weight_n=446.53)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    short = dataclasses.replace(SAME_START, max_iterations=1)  # every stage runs, each function compiles
    fit(nominal, ds, None, free=("epsilon_pa", "sigma_pa"), options=short, progress=False)
    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda name, *_a, **_k: compiles.append(name) if "backend_compile" in name else None)
    # Same shapes, other values: a different start must reuse every compiled function.
    result = fit(nominal, ds, None, free=("epsilon_pa", "sigma_pa"), start={"epsilon_pa": 1.2e8}, options=short,
                 progress=False)
    assert compiles == []
    assert result.parameters["epsilon_pa"]["value"] > 0


def test_a_start_worse_than_the_config_yields_to_the_config(small_dataset):
    # The regression can be far off where the bit vibrates (the rigid tool: eps -42 %); the
    # fit then starts from the config's values if those fit the data better.
    out, true, _ = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    eps = true.params.epsilon_pa
    result = fit(true, ds, None, free=("epsilon_pa", "sigma_pa"), start={"epsilon_pa": 0.6 * eps},
                 options=SAME_START, progress=False)
    assert any("started from the config's values" in w for w in result.warnings)
    assert result.parameters["epsilon_pa"]["start"] == pytest.approx(eps, rel=1e-12)
    assert result.parameters["epsilon_pa"]["value"] == pytest.approx(eps, rel=0.02)
    # A start that fits better than the config is kept.
    kept = fit(true.replace({"rock.epsilon_pa": 0.6 * eps}), ds, None, free=("epsilon_pa", "sigma_pa"),
               start={"epsilon_pa": eps}, options=SAME_START, progress=False)
    assert not any("started from the config's values" in w for w in kept.warnings)
    assert kept.parameters["epsilon_pa"]["start"] == pytest.approx(eps, rel=1e-12)


def test_a_fitted_config_with_custom_tool_constants_fits_again(small_dataset):
    # fitted.toml has tool = "custom"; the manifest names "double-strong". That once raised a
    # ConfigError (the manifest's Table 5.2 label against the custom constants).
    out, true, _ = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    custom = true.replace({"rig.tool": "custom", "rig.tool_stiffness_n_m": 700e3, "rig.tool_damping_ns_m": 2300.0})
    options = FitOptions(start="steady", max_iterations=2, settle_s=0.0, step_correction=False)
    result = fit(custom, ds, None, free=("epsilon_pa",), options=options, progress=False)
    assert result.fixed["tool_stiffness_n_m"] == 700e3
    assert result.fitted_config.params.tool_stiffness_n_m == 700e3


def test_fit_refuses_what_the_data_cannot_inform(small_dataset):
    out, _, _ = small_dataset
    nominal = preset_config("lab-double-strong")
    drops = load_drop_tests(out / "drops.csv")
    with pytest.raises(FitError, match="rock parameters need drill-off tests"):
        fit(nominal, None, drops, free=("epsilon_pa",), progress=False)
    with pytest.raises(FitError, match="cannot fit mass_kg"):
        fit(nominal, None, drops, free=("mass_kg",), progress=False)
    with pytest.raises(FitError, match="variant 2"):
        fit(preset_config("table4.1-sim2"), None, drops, progress=False)


def test_friction_band_step_limit():
    p = preset_config("lab-rigid").params
    slope = p.radius_m * p.wearflat_length_m * p.sigma_pa * abs(p.c1) / 4  # d(friction)/dV at the band centre
    limit = friction_band_dt_limit_s(p, rigid_coupling=False)
    assert limit * slope / p.mass_bottom_kg == pytest.approx(2.0)
    assert friction_band_dt_limit_s(p, rigid_coupling=True) == pytest.approx(
        limit * (p.mass_bottom_kg + p.mass_top_kg) / p.mass_bottom_kg)


def test_rigid_tool_chaos_of_explicit_euler_is_refused_and_gone_with_the_lab_default(tmp_path):
    # The rigid tool chatters at ~300 Hz; its bit passes V = 0 every cycle. At dt = 1e-5 s
    # explicit Euler is unstable in the friction band and the runs are chaotic: the fit refuses,
    # and says why. With the stiff-aware step the same rig is regular and its tests are all kept.
    rigid = preset_config("lab-rigid", numerics__method="euler")
    make_lab_dataset(rigid, tmp_path / "coarse", applied_weights_n=[1900.0, 2000.0, 2100.0], duration_s=2.0,
                     seed=5, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(tmp_path / "coarse" / "drilloff.csv")
    with pytest.raises(FitError, match="of 3 drill-off tests are chaotic.*integration artifact"):
        fit(rigid, ds, None, options=SAME_START, progress=False)

    stiff = preset_config("lab-rigid", numerics__dt_s=2.5e-6)
    assert stiff.settings.method == "imex-switch"
    make_lab_dataset(stiff, tmp_path / "stiff", applied_weights_n=[1300.0, 1600.0], duration_s=1.0,
                     seed=5, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(tmp_path / "stiff" / "drilloff.csv")
    free = ("epsilon_pa",)
    problem = FitProblem(stiff, ds, None, free, SAME_START, {"epsilon_pa": stiff.params.epsilon_pa})
    chaos = problem.measure_chaos(jax.numpy.zeros(1))
    assert np.all(chaos.relative[:, :3] < 1e-3)
    assert np.all(chaos.shrink < 0.2)  # moves in proportion to the kick: smooth, not chaotic


def _sigma_problem(small_dataset):
    """The small dataset's FitProblem with sigma free (and the config and tests it was made of)."""
    out, true, _ = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    return FitProblem(true, ds, None, ("sigma_pa",), SAME_START, {"sigma_pa": true.params.sigma_pa}), true, ds


def test_a_true_jacobian_at_the_same_point_is_not_simulated_twice(small_dataset):
    # A pass starts where the last ended: the same z, other sigmas, the same features and Jacobian.
    problem, _, _ = _sigma_problem(small_dataset)
    z = jax.numpy.zeros(1)
    first = problem.drilloff(z, jacobian=True)
    runs = problem.simulations
    again = problem.drilloff(z, jacobian=True)
    assert problem.simulations == runs > 0
    for a, b in zip(first[:3], again[:3]):
        np.testing.assert_array_equal(a, b)
    problem.drilloff(z + 1e-3, jacobian=True)
    assert problem.simulations > runs


def test_runs_at_a_point_already_simulated_are_not_simulated_again(small_dataset):
    # A Levenberg-Marquardt trial point is where the next Jacobian is taken, and the chaos and sigma
    # stages start at a pass's end point: the features there are the runs already made, unchanged.
    problem, true, ds = _sigma_problem(small_dataset)
    n = len(problem.tests)
    z = jax.numpy.asarray([2e-3])
    value, _, fault, _ = problem.drilloff(z, jacobian=False)
    runs = problem.simulations
    assert runs == n
    problem.secant_reason = {i: "every test on the secant" for i in range(n)}
    _, jac, _, _ = problem.drilloff(z, jacobian=True)
    assert problem.simulations - runs == 2 * n * z.size  # the robust secant's own runs only (both sides)
    assert np.all(np.isfinite(jac))
    runs = problem.simulations
    problem.measure_chaos(z)
    assert problem.simulations - runs == 2 * n  # the two kicked twins, not the point itself
    fresh = FitProblem(true, ds, None, ("sigma_pa",), SAME_START, {"sigma_pa": true.params.sigma_pa})
    again, _, fault_again, _ = fresh.drilloff(z, jacobian=False)
    np.testing.assert_array_equal(value, again)
    np.testing.assert_array_equal(fault, fault_again)


def test_a_forward_derivative_that_disagrees_with_the_secant_marks_the_test_rough(small_dataset):
    problem, true, ds = _sigma_problem(small_dataset)
    z = jax.numpy.zeros(1)
    value, jac, _, methods = problem.drilloff(z, jacobian=True)
    smooth = [i for i, m in enumerate(methods) if m == "forward-mode"]
    assert smooth, methods  # sigma: the friction line, smooth wherever the bit keeps contact
    np.testing.assert_allclose(jac[smooth, :3, 0], problem.secant(z, smooth, value[smooth])[:, :3, 0], rtol=0.05,
                               atol=1e-9)

    # A secant three times the forward-mode derivative: the response is "rough".
    fresh = FitProblem(true, ds, None, ("sigma_pa",), SAME_START, {"sigma_pa": true.params.sigma_pa})
    real = fresh.secant
    fresh.secant = lambda zz, tests, value: 3.0 * real(zz, tests, value)
    _, jac, _, methods = fresh.drilloff(z, jacobian=True)
    for i in smooth:
        assert "secant" in methods[i] and "rough response" in methods[i]
    assert len(fresh.secant_reason) == len(ds)
    # From then on every test is differenced directly (no forward-mode pass).
    fresh.jac_fn = None  # would fail if called
    fresh._last_jacobian = None  # not the remembered Jacobian: compute it again
    _, jac2, _, methods2 = fresh.drilloff(z, jacobian=True)
    assert methods2 == methods
    np.testing.assert_allclose(jac2, jac)


def test_the_forward_secant_agrees_with_the_central_one_to_its_order(small_dataset):
    # The default one-sided secant (p simulations per test) against the central one (2p): on a
    # smooth response they differ by the curvature term, ~h/2 relative (h = 0.02).
    out, true, _ = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    free = ("epsilon_pa", "sigma_pa")
    start = {name: getattr(true.params, name) for name in free}
    z = jax.numpy.zeros(2)
    jacs = {}
    for scheme in ("forward", "central"):
        problem = FitProblem(true, ds, None, free, dataclasses.replace(SAME_START, secant=scheme), start)
        value, _, _, _ = problem.drilloff(z, jacobian=False)
        jacs[scheme] = problem.secant(z, list(range(len(ds))), value)[:, :3]
    scale = np.abs(jacs["central"]).max()
    assert np.abs(jacs["forward"] - jacs["central"]).max() < 0.03 * scale
    assert np.abs(jacs["forward"] - jacs["central"]).max() > 0  # two different schemes
    with pytest.raises(ValueError, match="FitOptions.secant"):
        dataclasses.replace(SAME_START, secant="backward")


def _shipped_examples():
    """data/examples (what `drilljax demo` fits): (folder, true parameters, drill-off series, rig config)."""
    from pathlib import Path

    from drilljax.config import load_config

    root = Path(__file__).resolve().parents[1] / "data" / "examples"
    truth = json.loads((root / "truth.json").read_text())["parameters"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(root / "drilloff.csv")
    return root, truth, ds, load_config(root / "rig.toml")


def test_the_shipped_examples_statistics_are_reproduced_at_the_truth():
    # data/examples is what `drilljax demo` fits: 6 tests of 12 s and 4 drops under
    # rig.weight_top_n, made by the independent reference (experiments/lab_reference.py,
    # explicit Euler at 2.5e-7 s) from its "lab" start with random kicks of 0.5-3 %. At the
    # true parameters the fit's model (imex-switch at 1e-5 s, from each record's measured state,
    # Hann-weighted windows, the loaders' estimators on both sides) must give the
    # data's statistics back: WOB, TOB and ROP to their integration error and noise, and the
    # axial spreads to the start-to-start scatter of a limit cycle touching the friction band
    # (a few %). A fit cannot be better than this. (The full fit of these data, 20 minutes on 2
    # cores, is measured by experiments/identification_study.py, not here.)
    root, truth, ds, cfg = _shipped_examples()
    free = FIT_PARAMETERS
    problem = FitProblem(cfg, ds, None, free, FitOptions(), {name: truth[name] for name in free})
    value, _, fault, _ = problem.drilloff(np.zeros(len(free)), jacobian=False)
    assert np.all(np.asarray(fault) < 0)  # -1: no fault (no non-finite state)
    relative = np.abs(value / problem.measured - 1.0)
    assert np.all(relative[:, :3] < 2e-3), relative[:, :3]  # WOB, TOB, ROP
    assert np.all(relative[:, 3:] < 5e-2), relative[:, 3:]  # deflection and head vibration spreads
    # The rig's drop weights: every drop of the shipped set falls under rig.weight_top_n.
    drops = load_drop_tests(root / "drops.csv")
    assert {round(d.weight_n, 2) for d in drops} == {truth["weight_top_n"]}


def test_the_wob_deflection_rate_covariance_tells_the_tool_stiffness_from_its_damping():
    # The spreads left a k_s-R_d valley (a softer, more damped tool vibrates alike). The WOB's
    # covariance with the deflection's rate, ~R_d var(x'), responds to k_s strongly (var(x') grows
    # with it) and in another direction of (ln k_s, ln R_d) than the deflection spread: measured
    # on the shipped example's T04 (1700 N) by +2 % secants, -0.93/+0.05 against -0.34/-0.45.
    from identification.fitting import FEATURES

    _, truth, ds, cfg = _shipped_examples()
    free = ("tool_stiffness_n_m", "tool_damping_ns_m")
    problem = FitProblem(cfg, [ds[3]], None, free, FitOptions(start="steady"),
                         {name: truth[name] for name in free})
    h = 0.02
    base, k_up, r_up = (problem.drilloff(np.asarray(z), jacobian=False)[0][0] for z in ([0, 0], [h, 0], [0, h]))
    sensitivity = {f: np.array([k_up[j] / base[j] - 1, r_up[j] / base[j] - 1]) / h for j, f in enumerate(FEATURES)}
    cov, spread = sensitivity["wob_deflection_rate_cov_n_m_s"], sensitivity["deflection_std_m"]
    assert abs(cov[0]) > 0.5, sensitivity
    sine = abs(cov[0] * spread[1] - cov[1] * spread[0]) / (np.linalg.norm(cov) * np.linalg.norm(spread))
    assert sine > 0.5, sensitivity


def test_the_compared_statistics_do_not_depend_on_the_records_start(tmp_path):
    # Two records of the same rig from different starts (kicks of 1 % and 4 %): once both have
    # settled into the limit cycle their window statistics agree, and the fit's simulation (from
    # its own start, settled for settle_s) reproduces them. A growth-of-the-transient feature
    # would not: it measures the start.
    cfg = preset_config("lab-single-strong", rig__tool="custom", rig__tool_stiffness_n_m=150e3,
                        rig__tool_damping_ns_m=1500.0, operation__omega_rad_s=28.0)
    measured = []
    for kick, folder in ((0.01, tmp_path / "a"), (0.04, tmp_path / "b")):
        make_lab_dataset(cfg, folder, applied_weights_n=[2200.0], duration_s=8.0, perturbation=kick,
                         noise=SensorNoise.none(), progress=False, drop_kinds=())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = load_drilloff_series(folder / "drilloff.csv", steady_start_s=5.0)
        free = ("epsilon_pa",)
        problem = FitProblem(cfg, ds, None, free, FitOptions(start="steady", settle_s=6.0),
                             {"epsilon_pa": cfg.params.epsilon_pa})
        value, _, _, _ = problem.drilloff(jax.numpy.zeros(1), jacobian=False)
        measured.append(problem.measured[0])
    simulated = value[0]
    np.testing.assert_allclose(measured[0][:3], measured[1][:3], rtol=1e-3)  # WOB, TOB, ROP
    np.testing.assert_allclose(simulated[:3], measured[0][:3], rtol=1e-3)
    np.testing.assert_allclose(measured[0][3:], measured[1][3:], rtol=1e-2)  # deflection, head spreads
    np.testing.assert_allclose(simulated[3:], measured[0][3:], rtol=1e-2)


def test_the_step_error_estimate_matches_a_finer_step(small_dataset):
    # FitOptions.step_correction: e = 2 (f(dt) - f(dt/2)) estimates f(dt) - f(0) for a first-order
    # integrator. An independent estimate from dt/4: f(dt) - f(0) ~ 4/3 (f(dt) - f(dt/4)).
    out, true, _ = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    free = ("epsilon_pa",)
    start = {"epsilon_pa": float(true.params.epsilon_pa)}
    z = np.zeros(1)
    problem = FitProblem(true, ds, None, free, SAME_START, start)
    e = problem.step_error(z)
    quarter = FitProblem(true.replace({"numerics.dt_s": true.dt_s / 4}), ds, None, free, SAME_START, start)
    coarse = problem.drilloff(z, jacobian=False)[0]
    reference = 4.0 / 3.0 * (coarse - quarter.drilloff(z, jacobian=False)[0])
    m = problem.mask
    assert np.all(np.abs(e[m] - reference[m]) <= 0.2 * np.abs(reference[m]) + 1e-7 * np.abs(coarse[m]))
    assert np.abs(reference[m] / coarse[m]).max() > 1e-5  # there is an error to estimate


def test_the_fit_log_numbers_steps_once_and_says_where_it_started_and_why_it_stopped(small_dataset, capsys):
    # The log showed "iteration 1" once per pass, called a loss going 5.06 -> 10 -> 8.25 "converged"
    # without a word on the rejected step, and named no start.
    out, true, _ = small_dataset
    drops = load_drop_tests(out / "drops.csv")
    cfg = true.replace({"rig.rack_pinion_ns_m": 1.3 * true.params.rack_pinion_ns_m})
    fit(cfg, None, drops, free=("rack_pinion_ns_m",), options=SAME_START, progress=True)
    log = capsys.readouterr().out
    assert log.startswith("start: the config's values")
    assert "pass 1 (initial residual sigmas)" in log and "pass 2 (each residual group's sigma" in log
    steps = [int(n) for n in re.findall(r"^  step (\d+):", log, re.M)]
    assert steps == list(range(1, len(steps) + 1)) and steps  # one count over both passes
    assert all(("accepted" in line) or ("rejected (the loss would rise)" in line)
               for line in log.splitlines() if line.startswith("  step "))
    assert log.count("converged at loss") == 2 and re.search(r"converged at loss \S+ after \d+ steps?: \w", log)


def test_a_manifest_value_the_rig_cannot_take_is_blamed_on_the_manifest_line(small_dataset, tmp_path):
    # It was reported as "rig.toml: operation.applied_weight_n = 50 N (from replace(...))".
    import shutil

    out, true, _ = small_dataset
    folder = tmp_path / "data"
    shutil.copytree(out, folder)
    manifest = folder / "drilloff.csv"
    lines = manifest.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[2].split(",")
    row[header.index("applied_weight_n")] = "50"
    lines[2] = ",".join(row)
    manifest.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(manifest)
    with pytest.raises(FitError) as err:
        fit(true, ds, None, free=("epsilon_pa",), options=SAME_START, progress=False)
    message = str(err.value)
    assert f"{manifest}, line 3, column 'applied_weight_n'" in message and "= 50 " in message
    assert "replace(" not in message and "rig.weight_bottom_n" in message


def test_the_beat_of_the_limit_cycle_is_in_the_sigmas(tmp_path):
    # The 600 kN/m tool's axial limit cycle beats (amplitude 47-65 um over ~2.7 s). A 3 s window's
    # spread then depends on the start; one simulated window, the same start for every test, biased
    # every test alike (the study's draw 3: k_s -12 % at 15 SE). The fit's windows averaged over the
    # beat carry that scatter as each residual's least sigma; two records from other starts differ
    # by no more than it allows.
    # the study's draw 3 (its truth.json), where the beat was found
    cfg = preset_config("lab-double-strong", rig__tool="custom", rig__tool_stiffness_n_m=600e3,
                        rig__tool_damping_ns_m=2200.0, rock__epsilon_pa=109144355.4, rock__zeta=0.74594106,
                        rock__sigma_pa=11039206.4, rock__gamma_mu=1.95732393, rig__rack_pinion_ns_m=179.218,
                        rig__seal_ns_m=678.312)
    measured = []
    for kick, folder in ((0.012, tmp_path / "a"), (0.03, tmp_path / "b")):
        make_lab_dataset(cfg, folder, applied_weights_n=[1700.0], duration_s=12.0, perturbation=kick,
                         noise=SensorNoise.none(), progress=False, drop_kinds=())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = load_drilloff_series(folder / "drilloff.csv", steady_start_s=9.0)
        problem = FitProblem(cfg, ds, None, ("epsilon_pa",), FitOptions(start="steady"),
                             {"epsilon_pa": cfg.params.epsilon_pa})
        measured.append(problem.measured[0])
    scatter = problem.measure_chaos(jax.numpy.zeros(1)).phase[0]  # the beat's scatter at the start
    assert scatter[3] > 0.005 * measured[0][3]  # the beat moves a 3 s window's deflection spread
    assert np.all(np.abs(measured[0] - measured[1]) <= 3.0 * np.sqrt(2.0) * scatter)
    single = FitProblem(cfg, ds, None, ("epsilon_pa",), FitOptions(start="steady", phase_windows=1),
                      {"epsilon_pa": cfg.params.epsilon_pa})
    assert np.all(single.measure_chaos(jax.numpy.zeros(1)).phase == 0.0)


def test_axial_features_the_step_does_not_resolve_are_set_aside_with_a_warning(small_dataset):
    # FitOptions.unresolved_limit: an axial feature whose step error (dt against dt/2) exceeds the
    # limit is not compared from the second pass on; WOB, TOB and ROP always are; the warning names
    # the feature and the tests. A limit of 0 sets every measured axial feature aside.
    out, true, _ = small_dataset
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(out / "drilloff.csv")
    options = dataclasses.replace(SAME_START, step_correction=True, unresolved_limit=0.0, max_iterations=1,
                                  jacobian="auto")
    result = fit(true, ds, None, free=("epsilon_pa", "tool_stiffness_n_m"), options=options, progress=False)
    (note,) = [w for w in result.warnings if w.startswith("not compared from the second pass on")]
    for feature in ("deflection_std_m", "head_vibration_std_m", "wob_deflection_rate_cov_n_m_s"):
        assert f"{feature} of {ds[0].test_id} (" in note
    for row in result.tests:
        assert "measured_rop_m_s" in row and "measured_deflection_std_m" not in row
    kept = fit(true, ds, None, free=("epsilon_pa", "tool_stiffness_n_m"),
               options=dataclasses.replace(options, unresolved_limit=np.inf), progress=False)
    assert not any(w.startswith("not compared") for w in kept.warnings)
    assert all("measured_wob_deflection_rate_cov_n_m_s" in row for row in kept.tests)


def test_a_time_limit_stops_the_fit_with_the_point_reached(small_dataset):
    # FitOptions.time_limit_s (--time-limit): no step past it; the point reached is reported, not converged,
    # with the reason in every stopped pass and a warning naming the option.
    out, _, _ = small_dataset
    nominal = preset_config("lab-double-strong")
    drops = load_drop_tests(out / "drops.csv")
    result = fit(nominal, None, drops, progress=False, options=FitOptions(time_limit_s=1e-6))
    assert not result.converged and result.iterations == 0
    assert result.stopping[0]["reason"].startswith("the time limit")
    assert any("--time-limit" in w for w in result.warnings)
    assert all(np.isfinite(e.value) for e in result.parameters.values())


def _interrupted_after(calls: int):
    """FitProblem.residuals that raises KeyboardInterrupt (Ctrl-C, or SIGTERM as the CLI maps it) on call
    ``calls + 1``: a fit interrupted after a few accepted steps."""
    original, count = FitProblem.residuals, {"n": 0}

    def residuals(self, z, *, jacobian):
        count["n"] += 1
        if count["n"] > calls:
            raise KeyboardInterrupt
        return original(self, z, jacobian=jacobian)

    return residuals


def test_an_interrupted_fit_carries_its_best_point(small_dataset, monkeypatch):
    # Ctrl-C (or SIGTERM, a KeyboardInterrupt here) in a pass: the exception carries the best point so far,
    # which the command writes; it is the last accepted point, not the start.
    out, _, _ = small_dataset
    nominal = preset_config("lab-double-strong")
    drops = load_drop_tests(out / "drops.csv")
    monkeypatch.setattr(FitProblem, "residuals", _interrupted_after(6))
    with pytest.raises(KeyboardInterrupt) as err:
        fit(nominal, None, drops, progress=False)
    partial = err.value.partial_fit
    assert not partial.converged and partial.stopping[-1]["reason"] == "interrupted"
    assert "interrupted" in partial.warnings[0]
    start = {n: float(getattr(nominal.params, n)) for n in partial.free}
    assert any(partial.parameters[n].value != start[n] for n in partial.free)  # it moved: a step was accepted
    assert all(np.isnan(partial.parameters[n].stderr) for n in partial.free)


def test_an_interrupt_during_the_jacobian_after_a_step_keeps_that_step(small_dataset, monkeypatch):
    # The bug: the accepted point was recorded only after the Jacobian there, so Ctrl-C during that
    # (costly) Jacobian wrote the start with its loss. The first step of a drop-only fit is accepted
    # (its loss falls by ~100x), and the interrupt comes in the second Jacobian, at that step's point.
    out, _, _ = small_dataset
    nominal = preset_config("lab-double-strong")
    drops = load_drop_tests(out / "drops.csv")
    original, count = FitProblem.residuals, {"jacobians": 0}

    def residuals(self, z, *, jacobian):
        count["jacobians"] += bool(jacobian)
        if count["jacobians"] == 2:
            raise KeyboardInterrupt
        return original(self, z, jacobian=jacobian)

    monkeypatch.setattr(FitProblem, "residuals", residuals)
    with pytest.raises(KeyboardInterrupt) as err:
        fit(nominal, None, drops, progress=False)
    partial = err.value.partial_fit
    start = {n: float(getattr(nominal.params, n)) for n in partial.free}
    assert all(partial.parameters[n].start == pytest.approx(start[n], rel=1e-12) for n in partial.free)
    assert any(partial.parameters[n].value != start[n] for n in partial.free)
    assert len(partial.loss_history) == 2 and partial.loss_history[1] < 0.1 * partial.loss_history[0]
    assert partial.iterations == 1


def test_fit_command_writes_the_best_point_when_interrupted(small_dataset, tmp_path, monkeypatch):
    import identification
    import identification.fitting as fitting

    out, _, _ = small_dataset
    monkeypatch.setattr(fitting.FitProblem, "residuals", _interrupted_after(6))
    with pytest.raises(KeyboardInterrupt):
        identification.run_fit(preset_config("lab-double-strong"), None, out / "drops.csv", tmp_path / "o",
                               progress=False)
    payload = json.loads((tmp_path / "o" / "fit.json").read_text())
    assert payload["converged"] is False and payload["interrupted"] is True
    assert (tmp_path / "o" / "fitted.toml").is_file()


def test_sigmas_are_reestimated_until_consistent(small_dataset):
    # FitOptions.reweight_rounds: where a group's sigma shrinks below reweight_limit of the pass's at its end,
    # the pass is repeated with the new sigmas. Passes of one step each end far from the optimum, so pass 2's
    # sigmas (from pass 1's end) are loose: the head drops' shrinks to ~0.1 at pass 2's end, and one more pass
    # follows; after it the sigmas agree with the residuals and the fit stops.
    out, true, _ = small_dataset
    nominal = preset_config("lab-double-strong")
    drops = load_drop_tests(out / "drops.csv")
    result = fit(nominal, None, drops, progress=False, options=FitOptions(max_iterations=1))
    again = [p for p in result.stopping if p["pass"].startswith("again with re-estimated sigmas")]
    assert len(again) == 1 and "head drops" in again[0]["pass"]
    for name in result.free:
        assert abs(result.parameters[name].value / getattr(true.params, name) - 1) < 0.002, name
    once = fit(nominal, None, drops, progress=False, options=FitOptions(max_iterations=1, reweight_rounds=0))
    assert [p["pass"] for p in once.stopping] == ["pass 1", "pass 2"]
    with pytest.raises(ValueError, match="reweight"):
        FitOptions(reweight_limit=0.0)


def test_the_valley_search_goes_on_from_its_lowest_point_and_reports_its_grid():
    # The passes take no step here, so the search runs about the start: the shipped example's truth with
    # k_s x1.25 and R_d x0.8, on three of its six tests. Its grid holds the truth's tool (k_s x0.8, R_d x1.25
    # of the start), which fits the reference's records best; a pass from there takes no step either, and the
    # fit ends exactly there.
    # (That the conditioned grid finds a lower basin a plain one misses is tests/test_valley.py's.)
    _, truth, ds, cfg = _shipped_examples()
    k, r = truth["tool_stiffness_n_m"], truth["tool_damping_ns_m"]
    start = cfg.replace({**{f"rock.{n}": truth[n] for n in ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu")},
                         "rig.rack_pinion_ns_m": truth["rack_pinion_ns_m"], "rig.seal_ns_m": truth["seal_ns_m"],
                         "rig.tool": "custom", "rig.tool_stiffness_n_m": 1.25 * k, "rig.tool_damping_ns_m": 0.8 * r})
    factors = ((0.8, 1.0, 1.1), (1.0, 1.25))
    options = FitOptions(max_iterations=0, reweight_rounds=0, jacobian="auto", step_correction=False,
                         start_leads_s=(), valley_stiffness_factors=factors[0], valley_damping_factors=factors[1])
    free = ("epsilon_pa", "tool_stiffness_n_m", "tool_damping_ns_m")
    result = fit(start, ds[::2], None, free=free, options=options, progress=False)
    grid = result.to_json_dict()["grid"]
    assert grid["stage"] == "valley search" and grid["names"] == list(free)
    points = [(a, b) for a in factors[0] for b in factors[1] if (a, b) != (1.0, 1.0)]
    np.testing.assert_allclose([v[1:] for v in grid["values"]], [(1.25 * a * k, 0.8 * b * r) for a, b in points],
                               rtol=1e-12)
    lowest = int(np.argmin(grid["loss"]))
    assert points[lowest] == (0.8, 1.25), grid["loss"]
    assert grid["loss"][lowest] < grid["loss_at_centre"] - options.valley_margin
    valley = [p for p in result.stopping if p["pass"] == "from the valley search"]
    assert grid["moved"] and len(valley) == 1 and valley[0]["taken"] and valley[0]["steps"] == 0
    assert any("found a lower minimum of the k_s-R_d valley" in w for w in result.warnings)
    end = result.parameters
    assert (end["tool_stiffness_n_m"].value, end["tool_damping_ns_m"].value) == pytest.approx((k, r), rel=1e-9)
    assert end["epsilon_pa"].value == pytest.approx(grid["values"][lowest][0], rel=1e-9)  # conditioned or not
    for est in result.to_json_dict()["parameters"].values():
        local = [est[key] for key in ("stderr_gauss_newton", "stderr_jackknife", "stderr_valley") if key in est]
        assert est["stderr"] == pytest.approx(max(local))
