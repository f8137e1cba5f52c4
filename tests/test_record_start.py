"""A simulation started from a given state, and from a lab record's measured state (issue 30, SPEC §5).

Oracles: the steady history in closed form; the configured start passed back as a given start (bit
for bit); a noise-free record of drilljax's own run, whose state at a sample is known exactly.
"""

import types

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import preset_config
from hypothesis import given, settings
from hypothesis import strategies as st

import drilljax
from drilljax._history import previous_position, steady_history
from drilljax._simulation import initial_state
from identification import estimators
from identification.fitting import FitOptions, levenberg_marquardt, record_start, record_state, start_index_bounds


@settings(max_examples=25)
@given(omega=st.floats(5.0, 60.0), v0=st.floats(1e-4, 1e-2), blades=st.integers(1, 6),
       cells=st.sampled_from([8, 64, 1024]), rate=st.floats(0.2, 5.0))
def test_history_of_a_steady_path_is_the_steady_history(omega, v0, blades, cells, rate):
    """theta = Omega t, U = V0 t sampled at any rate fills the ring exactly as steady_history does."""
    sector = 2 * np.pi / blades
    dt = sector / omega / (50 * rate)
    t = np.arange(-int(3.2 * sector / omega / dt), 1) * dt
    got = drilljax.history_from_path(omega * t, v0 * t, cells, blades, surface=True)
    want = steady_history(v0, omega, cells, sector / cells)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15 * v0)


def test_history_needs_one_sector():
    t = np.linspace(-0.01, 0, 11)
    with pytest.raises(ValueError, match="less than one blade sector"):
        drilljax.history_from_path(10.0 * t, 1e-3 * t, 16, 2, surface=False)


def test_surface_keeps_the_deepest_pass():
    """After a bounce (the bit lifted over the last pass) the surface is the earlier, deeper cut."""
    omega, blades = 10.0, 2
    sector = 2 * np.pi / blades
    t = np.linspace(-3 * sector / omega, 0, 3001)
    u = 1e-3 * t
    lifted = t > -sector / omega  # the last pass 0.5 mm above the path: no cut there
    u = np.where(lifted, u - 5e-4, u)
    surface = drilljax.history_from_path(omega * t, u, 64, blades, surface=True)
    delay = drilljax.history_from_path(omega * t, u, 64, blades, surface=False)
    assert float(np.min(np.asarray(surface.cells) - np.asarray(delay.cells))) >= 0.0
    # the earlier pass is shallower by the advance of one sector, 1e-3 sector/omega = 0.31 mm
    deeper = 5e-4 - 1e-3 * sector / omega
    assert float(np.max(np.asarray(surface.cells) - np.asarray(delay.cells))) == pytest.approx(deeper, rel=1e-6)


def test_given_start_equal_to_the_configured_one_is_bit_for_bit(lab):
    cfg = lab.replace({"numerics.duration_s": 0.05})
    state, _, _ = initial_state(cfg.params, cfg.settings)
    a = drilljax.simulate(cfg.params, cfg.settings)
    b = drilljax.simulate(cfg.params, cfg.settings, initial=state)
    for x, y in zip((a.u, a.v, a.omega, a.wob), (b.u, b.v, b.omega, b.wob), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_given_start_refuses_a_rest_start(lab):
    cfg = lab.replace({"numerics.duration_s": 0.01, "numerics.start": "rest"})
    state, _, _ = initial_state(cfg.params, cfg.settings)
    with pytest.raises(ValueError, match='numerics.start = "steady"'):
        drilljax.simulate(cfg.params, cfg.settings, initial=state)


@pytest.fixture(scope="module")
def vibrating_record():
    """drilljax's own lab run on its limit cycle, sampled at 10 kHz without noise, as a record."""
    cfg = preset_config("lab-single-strong").replace({"numerics.duration_s": 3.0, "numerics.save_every": 10,
                                                       "numerics.perturbation": 0.05})
    tr = drilljax.simulate(cfg.params, cfg.settings)
    record = types.SimpleNamespace(
        time_s=np.asarray(tr.t), omega_rad_s=np.asarray(tr.omega), bit_position_m=np.asarray(tr.u),
        tool_deflection_m=np.asarray(tr.tool_compression), head_position_m=None)
    return cfg, tr, record


def test_record_start_recovers_the_runs_state(vibrating_record):
    """Omega, V, the deflection's departure and the depth of cut at the start from the record alone."""
    cfg, tr, record = vibrating_record
    index = 24_000  # 2.4 s: on the cycle
    window = slice(10_000, len(record.time_s))
    start = record_start(record, index, window, blades=cfg.settings.blades,
                         history_cells=cfg.settings.history_cells, surface=True, half_width=4)
    v = np.asarray(tr.v)
    assert abs(float(start.omega) - float(tr.omega[index])) < 1e-6 * float(cfg.params.omega_rad_s)
    assert abs(float(start.v) - v[index]) < 0.01 * np.ptp(v[window])
    x = np.asarray(tr.tool_compression)
    assert abs(float(start.deflection_departure) - (x[index] - x[window].mean())) < 0.01 * np.ptp(x[window])
    depth = cfg.settings.blades * (0.0 - float(previous_position(start.history, jnp.zeros(()),
                                                                   cfg.settings.cell_width_rad)))
    assert depth == pytest.approx(float(tr.depth_of_cut[index]), rel=2e-3)


def test_a_run_from_the_record_stays_on_the_records_motion(vibrating_record):
    """Restarted from the record's state at the true parameters, the next 0.2 s follow the record."""
    cfg, tr, record = vibrating_record
    index = 24_000
    window = slice(10_000, len(record.time_s))
    start = record_start(record, index, window, blades=cfg.settings.blades,
                         history_cells=cfg.settings.history_cells, surface=True, half_width=4)
    params = cfg.params._replace(perturbation=0.0)
    mech, history = record_state(params, start, cfg.settings.rigid_coupling)
    short = cfg.replace({"numerics.duration_s": 0.2})
    again = drilljax.simulate(params, short.settings, initial=drilljax.State(mech, history))
    x = np.asarray(tr.tool_compression)
    follow = np.asarray(again.tool_compression) - np.mean(again.tool_compression)
    recorded = x[index:index + follow.size] - np.mean(x[index:index + follow.size])
    assert np.max(np.abs(follow - recorded)) < 0.15 * np.ptp(recorded)


def test_start_index_bounds_spans_three_passes(vibrating_record):
    cfg, _, record = vibrating_record
    i = start_index_bounds(record, cfg.settings.blades)
    theta = estimators.rotation_angle(record.time_s, record.omega_rad_s)
    assert theta[i] >= 3 * 2 * np.pi / cfg.settings.blades > theta[i - 2]


def test_fit_options_refuse_an_unknown_start():
    with pytest.raises(ValueError, match="FitOptions.start"):
        FitOptions(start="rest")


def test_lm_does_not_step_across_a_jump():
    """A loss with a cliff: beyond z = 1 the response jumps to another branch whose loss is lower than
    anywhere near the start. The consistency rule keeps the pass on its branch; without it the
    pass leaps."""
    def evaluate(z, jacobian):
        x = float(np.asarray(z)[0])
        r = 10.0 * x - 30.0 + (25.0 if x >= 1.0 else 0.0)  # in sigmas; a branch switch at z = 1
        return np.array([r]), (np.full((1, 1), 10.0) if jacobian else None), {}

    options = dict(max_iterations=30, tolerance=1e-12, loss_resolution=1e-9, initial_damping=1e-6, max_step=2.0)
    leaping = levenberg_marquardt(evaluate, jnp.zeros(1), **options)
    assert float(leaping.z[0]) > 1.0
    kept = levenberg_marquardt(evaluate, jnp.zeros(1), consistency=0.5, **options)
    assert float(kept.z[0]) < 1.0


def test_the_fit_from_the_records_state_reproduces_drilljax_s_own_record(tmp_path):
    """On a noise-free record of drilljax's own run (its integrator, its dt), the features simulated from
    the record's measured state at the true parameters are the record's: the start's reconstruction
    (Omega, V, deflection, the rock surface) is all that differs."""
    import warnings

    from identification.data import load_drilloff_series
    from identification.fitting import FitProblem
    from identification.synthetic import SensorNoise, make_lab_dataset

    cfg = preset_config("lab-single-strong", operation__omega_rad_s=25.0)
    make_lab_dataset(cfg, tmp_path, applied_weights_n=[1500.0, 2000.0], duration_s=8.0, perturbation=0.03,
                     noise=SensorNoise.none(), progress=False, drop_kinds=())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = load_drilloff_series(tmp_path / "drilloff.csv", steady_start_s=6.0)  # on the settled cycle
    problem = FitProblem(cfg, ds, None, ("epsilon_pa",), FitOptions(), {"epsilon_pa": cfg.params.epsilon_pa})
    seconds = problem.settings.n_samples * problem.settings.save_every * problem.settings.dt_s
    assert seconds == pytest.approx(2.5, abs=0.01)  # the steady 2 s and the 0.5 s lead
    value, _, fault, _ = problem.drilloff(jnp.zeros(1), jacobian=False)
    assert np.all(np.asarray(fault) < 0)
    relative = np.abs(value / problem.measured - 1)
    assert np.all(relative[:, :3] < 1e-3), relative  # WOB, TOB, ROP
    assert np.all(relative[:, 3:][problem.mask[:, 3:]] < 2e-2), relative


@pytest.fixture(scope="module")
def growing_and_settled(tmp_path_factory):
    """drilljax's own noise-free record of a test growing to its axial limit cycle (lab-single-strong,
    25 rad/s, a 0.3 % kick), loaded with its steady window once inside the growth and once on the
    settled cycle."""
    import warnings

    from identification.data import load_drilloff_series
    from identification.synthetic import SensorNoise, make_lab_dataset

    folder = tmp_path_factory.mktemp("growth")
    cfg = preset_config("lab-single-strong", operation__omega_rad_s=25.0)
    make_lab_dataset(cfg, folder, applied_weights_n=[1800.0], duration_s=8.0, perturbation=0.003,
                     noise=SensorNoise.none(), progress=False, drop_kinds=())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        growing = load_drilloff_series(folder / "drilloff.csv", steady_start_s=1.5)
        settled = load_drilloff_series(folder / "drilloff.csv", steady_start_s=6.0)
    return cfg, growing, settled


def test_start_scatter_is_large_inside_the_growth_and_small_on_the_settled_cycle(growing_and_settled):
    """FitOptions.start_leads_s: a settled window forgets which instant of its record the simulation
    started from; a window holding the growth to the limit cycle does not (the oracle: the same noise-free
    record, two windows)."""
    from identification.fitting import FitProblem

    cfg, growing, settled = growing_and_settled
    spreads = []
    for ds in (growing, settled):
        problem = FitProblem(cfg, ds, None, ("epsilon_pa",), FitOptions(), {"epsilon_pa": cfg.params.epsilon_pa})
        spread = problem.start_scatter(jnp.zeros(1))
        assert spread.shape == problem.measured.shape and np.all(np.isfinite(spread))
        spreads.append(float(np.max(spread[:, 2:4] / np.abs(problem.measured[:, 2:4]))))  # ROP, deflection
    growing_spread, settled_spread = spreads
    assert settled_spread < 1e-3, spreads
    assert growing_spread > 10 * settled_spread, spreads


def test_start_scatter_is_zero_without_further_leads_or_from_the_steady_start(growing_and_settled):
    from identification.fitting import FitProblem

    cfg, _, settled = growing_and_settled
    for options in (FitOptions(start_leads_s=()), FitOptions(start="steady", settle_s=1.0)):
        problem = FitProblem(cfg, settled, None, ("epsilon_pa",), options, {"epsilon_pa": cfg.params.epsilon_pa})
        assert not np.any(problem.start_scatter(jnp.zeros(1)))
        assert problem.simulations == 0


@pytest.mark.parametrize("leads", [(-0.1,), (0.5,), (0.75, 0.75), ("1",)])
def test_fit_options_refuse_bad_start_leads(leads):
    with pytest.raises(ValueError, match="start_leads_s"):
        FitOptions(start_leads_s=leads)


def test_refined_is_the_problem_at_half_the_step(growing_and_settled):
    """FitOptions.step_refinements: FitProblem.refined() is a fresh problem at dt/2 that keeps what the fit
    set (mask, sigmas); its runs count twice."""
    from identification.fitting import FitProblem

    cfg, _, settled = growing_and_settled
    start = {"epsilon_pa": cfg.params.epsilon_pa}
    problem = FitProblem(cfg, settled, None, ("epsilon_pa",), FitOptions(start_leads_s=()), start)
    problem.mask[0, 4] = False
    problem.sigma = {**problem.sigma, "drilloff": 2.0 * problem.sigma["drilloff"]}
    twin = problem.refined()
    assert twin.config.dt_s == cfg.dt_s / 2 and twin.settings.save_every == 2 * problem.settings.save_every
    np.testing.assert_array_equal(twin.mask, problem.mask)
    np.testing.assert_array_equal(twin.sigma["drilloff"], problem.sigma["drilloff"])
    fresh = FitProblem(cfg.replace({"numerics.dt_s": cfg.dt_s / 2}), settled, None, ("epsilon_pa",),
                       FitOptions(start_leads_s=()), start)
    z = jnp.asarray([0.01])
    np.testing.assert_array_equal(twin.drilloff(z, jacobian=False)[0], fresh.drilloff(z, jacobian=False)[0])
    assert twin.simulations == 2 * fresh.simulations == 2


def test_step_refinements_restart_the_first_passes_at_half_the_step(growing_and_settled):
    """FitOptions.step_refinements (off by default): where the step error at the first passes' end exceeds
    the limits (forced here by a limit of 1e-12), the first passes start again from the start at dt/2, and
    the result's config carries that step."""
    from identification.fitting import fit

    cfg, _, settled = growing_and_settled
    options = FitOptions(step_refinements=1, unresolved_limit=1e-12, max_iterations=1, start_leads_s=(),
                         jacobian="auto", reweight_rounds=0)
    result = fit(cfg, settled, None, free=("epsilon_pa",), options=options, progress=False)
    passes = [p["pass"] for p in result.stopping]
    assert passes[:2] == ["pass 1", f"pass 1 at dt = {cfg.dt_s / 2:g} s"], passes
    assert any(f"the fit started again at dt = {cfg.dt_s / 2:g} s" in w for w in result.warnings)
    assert result.fitted_config.dt_s == cfg.dt_s / 2
    assert abs(result.parameters["epsilon_pa"].value / cfg.params.epsilon_pa - 1) < 0.01  # its own record
    with pytest.raises(ValueError, match="step_refinements"):
        FitOptions(step_refinements=-1)
