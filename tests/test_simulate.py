"""simulate(): steady states, identities, gradients, batching, compilation, faults."""

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import preset_config

import drilljax
import drilljax._simulation as simulation
from drilljax import Settings, SimulationError, hydraulic_force_n, simulate, simulate_batch, steady_depth_of_cut


@pytest.mark.parametrize("preset", ["table4.1-sim2", "lab-single-strong", "lab-rigid", "lab-none"])
@pytest.mark.parametrize("semantics", ["surface", "delay"])
def test_steady_state_is_exact_for_1e5_steps(preset, semantics):
    cfg = preset_config(preset, numerics__perturbation=0.0, numerics__duration_s=1.0,
                        contact__depth_of_cut=semantics, numerics__save_every=100)
    assert cfg.settings.n_steps == 100_000
    tr = simulate(cfg.params, cfg.settings)
    p = cfg.params
    load = p.wob_n if cfg.variant == 1 else p.applied_weight_n - hydraulic_force_n(p.bhp_psi, p.flow_gpm)
    resistance = 0.0 if cfg.variant == 1 else p.rack_pinion_ns_m + p.seal_ns_m
    d0, v0 = (float(x) for x in steady_depth_of_cut(p, load, resistance))
    rel = {
        "d": np.abs(np.asarray(tr.depth_of_cut) / d0 - 1),
        "v": np.abs(np.asarray(tr.v) / v0 - 1),
        "omega": np.abs(np.asarray(tr.omega) / p.omega_rad_s - 1),
    }
    for name, err in rel.items():
        # The first 1e3 steps: round-off itself (theta and U grow by equal increments, d is
        # a 1e-3-sized difference of them). Over 1e5 steps: the lab equilibria are linearly
        # unstable axially (a 1 % kick grows), so round-off grows too; still < 1e-8.
        assert err[:10].max() < 1e-12, name
        assert err.max() < 1e-8, name
    assert float(tr.summary.stick_slip_severity) < 1e-10
    assert tr.summary.regime_code == 0


def test_rop_equals_d_omega_over_2pi_in_steady_drilling(sim2):
    # Independent quantities: ROP is the slope of U; d comes from the history lookup. They
    # agree in steady drilling; around it the finite-window estimates differ in proportion
    # to the oscillation amplitude (measured: 2.2e-3 at a 1 % kick, 2.2e-4 at 0.1 %).
    gaps = []
    for kick in (1e-2, 1e-3):
        cfg = sim2.replace({"numerics.duration_s": 4.0, "numerics.perturbation": kick})
        tr = simulate(cfg.params, cfg.settings)
        late = np.asarray(tr.t) >= cfg.window_start_s
        d_omega = np.mean(np.asarray(tr.depth_of_cut)[late] * np.asarray(tr.omega)[late]) / (2 * np.pi)
        gaps.append(abs(float(tr.summary.rop_m_s) / d_omega - 1))
    assert gaps[0] < 5e-3 and gaps[1] < gaps[0] / 5
    steady = simulate(sim2.params._replace(perturbation=0.0), sim2.settings)
    d0 = float(steady.depth_of_cut[-1])
    assert np.isclose(float(steady.summary.rop_m_s), d0 * sim2.params.omega_rad_s / (2 * np.pi), rtol=1e-9)


def _energy_terms(cfg, dt):
    cfg = cfg.replace({"numerics.dt_s": dt, "numerics.save_every": 1, "numerics.duration_s": 0.5})
    tr = simulate(cfg.params, cfg.settings)
    p = cfg.params
    omega, v, u = (np.asarray(x) for x in (tr.omega, tr.v, tr.u))
    wob, tob = np.asarray(tr.wob), np.asarray(tr.tob)
    # The twist is not sampled; integrate phi' = Omega_o - Omega the same way the simulator does.
    _, tob0 = drilljax.bit_rock_forces(p, float(tr.depth_of_cut[0]), p.omega_rad_s, float(v[0]))
    twist_change = np.concatenate([[0.0], np.cumsum(dt * (p.omega_rad_s - omega[:-1]))])
    phi = float(tob0) / p.torsional_stiffness_nm_rad + twist_change
    energy = 0.5 * p.inertia_kgm2 * omega**2 + 0.5 * p.mass_kg * v**2 + 0.5 * p.torsional_stiffness_nm_rad * phi**2
    power_in = p.torsional_stiffness_nm_rad * phi * p.omega_rad_s + p.wob_n * v  # top drive + weight
    dissipated = wob * v + tob * omega  # bit-rock
    balance = energy[-1] - energy[0] - dt * np.sum((power_in - dissipated)[:-1])
    return balance, dt * np.sum(dissipated[:-1]), (p, omega, v, phi, wob, tob, energy)


def test_energy_balance_variant1():
    """Top-drive and weight work = bit dissipation + change in kinetic and spring energy, O(dt)."""
    cfg = preset_config("table4.1-sim3")
    b1, dissipated, (p, omega, v, phi, wob, tob, energy) = _energy_terms(cfg, 1e-5)
    b2, _, _ = _energy_terms(cfg, 5e-6)
    assert abs(b1) < 1e-6 * dissipated  # the budget closes to 1 ppm of the dissipated energy
    assert 1.6 < b1 / b2 < 2.4  # and the residual is Euler's first-order error: it halves with dt
    # Exactly, explicit Euler adds 1/2 dt^2 (J W'^2 + M V'^2 + k phi'^2) per step; check to round-off.
    dt = 1e-5
    w_rate = (p.torsional_stiffness_nm_rad * phi - tob) / p.inertia_kgm2
    v_rate = (p.wob_n - wob) / p.mass_kg
    phi_rate = p.omega_rad_s - omega
    euler = 0.5 * dt**2 * (p.inertia_kgm2 * w_rate**2 + p.mass_kg * v_rate**2
                           + p.torsional_stiffness_nm_rad * phi_rate**2)
    assert np.isclose(b1, np.sum(euler[:-1]), rtol=1e-4)


def test_energy_balance_variant1_imex_closes_at_first_order():
    """The same budget with the linearly implicit step: its residual is O(dt) too, and halves with dt."""
    cfg = preset_config("table4.1-sim3", numerics__method="imex-euler")
    b1, dissipated, _ = _energy_terms(cfg, 1e-5)
    b2, _, _ = _energy_terms(cfg, 5e-6)
    assert abs(b1) < 1e-5 * dissipated
    assert 1.6 < b1 / b2 < 2.4


def _rop_tob(cfg):
    def f(x):
        p = cfg.params._replace(epsilon_pa=x[0], zeta=x[1], sigma_pa=x[2], gamma_mu=x[3])
        s = simulate(p, cfg.settings).summary
        return jnp.stack([s.rop_m_s, s.tob_nm])
    x0 = jnp.array([cfg.params.epsilon_pa, cfg.params.zeta, cfg.params.sigma_pa, cfg.params.gamma_mu])
    return f, x0


@pytest.mark.parametrize("preset,method", [("table4.1-sim3", "euler"), ("lab-double-strong", "euler"),
                                           ("lab-double-strong", "imex-euler")])
def test_gradients_match_central_finite_differences(preset, method):
    cfg = preset_config(preset, numerics__duration_s=0.6, numerics__method=method)
    f, x0 = _rop_tob(cfg)
    jac = np.asarray(jax.jit(jax.jacfwd(f))(x0))
    fj = jax.jit(f)
    f0 = np.asarray(fj(x0))
    for i in range(4):
        h = 1e-6 * float(x0[i])
        e = jnp.zeros(4).at[i].set(h)
        fd = (np.asarray(fj(x0 + e)) - np.asarray(fj(x0 - e))) / (2 * h)
        if method == "euler":
            # Euler's tangent is the exact derivative of its map.
            np.testing.assert_allclose(jac[:, i], fd, rtol=1e-5, atol=1e-12 * np.abs(fd).max())
        else:
            # imex-euler's tangent is the same scheme applied to the variational equation
            # (its step matrix is not differentiated): it agrees with the differences of
            # its map to O(dt). Measured: d ln f/d ln x within 3e-5 (TOB's sensitivity to
            # epsilon is 1e-3, so 3 % of it).
            np.testing.assert_allclose(jac[:, i] * float(x0[i]) / f0, fd * float(x0[i]) / f0, atol=1e-4)
        assert abs(jac[1, i]) > 0
    # gamma_mu enters only the torque; with the rig torsionally rigid and the contact kept,
    # it cannot reach the axial motion, so d ROP/d gamma_mu is exactly 0 there.
    assert np.all(np.abs(jac[0, :3]) > 0)


def test_every_physical_parameter_is_differentiable(lab):
    cfg = lab.replace({"numerics.duration_s": 0.2})
    grads = jax.jit(jax.jacfwd(lambda p: simulate(p, cfg.settings).summary.rop_m_s))(
        jax.tree_util.tree_map(jnp.asarray, cfg.params))
    for name, g in grads._asdict().items():
        assert np.isfinite(float(g)), name
    for name in ("epsilon_pa", "zeta", "sigma_pa", "applied_weight_n", "tool_stiffness_n_m", "seal_ns_m"):
        assert float(getattr(grads, name)) != 0.0, name


def test_forward_mode_memory_does_not_grow_with_steps(sim2):
    def temp_bytes(seconds):
        cfg = sim2.replace({"numerics.duration_s": seconds, "numerics.save_every": int(seconds / 1e-5 / 100)})
        f, x0 = _rop_tob(cfg)
        mem = jax.jit(jax.jacfwd(f)).lower(x0).compile().memory_analysis()
        return mem.temp_size_in_bytes
    short, long = temp_bytes(0.5), temp_bytes(2.0)  # 5e4 and 2e5 steps, both 100 samples
    assert long == short


def test_vmap_over_8_parameter_sets_equals_a_python_loop(sim2):
    cfg = sim2.replace({"numerics.duration_s": 0.5})
    wobs = np.linspace(50e3, 90e3, 8)
    omegas = np.linspace(15.0, 25.0, 8)
    batch = jax.tree_util.tree_map(lambda x: jnp.full(8, x), cfg.params)._replace(
        wob_n=jnp.asarray(wobs), omega_rad_s=jnp.asarray(omegas))
    vmapped = jax.jit(jax.vmap(lambda p: simulate(p, cfg.settings)))(batch)
    batched = simulate_batch(batch, cfg.settings)
    for i in range(8):
        one = simulate(cfg.params._replace(wob_n=wobs[i], omega_rad_s=omegas[i]), cfg.settings)
        for name in ("omega", "v", "u", "depth_of_cut"):
            np.testing.assert_allclose(np.asarray(getattr(vmapped, name))[i], np.asarray(getattr(one, name)),
                                       rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(np.asarray(getattr(batched, name))[i], np.asarray(getattr(one, name)),
                                       rtol=1e-12, atol=1e-15)
        assert float(batched.summary.rop_m_s[i]) == pytest.approx(float(one.summary.rop_m_s), rel=1e-12)


def test_second_call_with_new_values_does_not_recompile(sim2):
    cfg = sim2.replace({"numerics.duration_s": 0.37})  # a shape no other test compiles
    simulate(cfg.params, cfg.settings)
    before = simulation._blocks_jit._cache_size()
    simulate(cfg.params._replace(wob_n=60_000.0, epsilon_pa=55e6), cfg.settings)
    assert simulation._blocks_jit._cache_size() == before


def test_progress_chunks_give_the_same_result(lab):
    cfg = lab.replace({"numerics.duration_s": 0.3})
    whole = simulate(cfg.params, cfg.settings)
    chunked = simulate(cfg.params, cfg.settings, progress=True, chunk_samples=7)
    for name in ("omega", "v", "u", "v_top", "tool_compression"):
        np.testing.assert_allclose(np.asarray(getattr(chunked, name)), np.asarray(getattr(whole, name)),
                                   rtol=1e-13, atol=1e-18)
    assert float(chunked.summary.rop_m_s) == pytest.approx(float(whole.summary.rop_m_s), rel=1e-12)


@pytest.mark.parametrize("preset", ["lab-single-strong", "table4.1-sim2"])
def test_a_chunked_run_compiles_its_blocks_once(preset):
    # Every chunk has the same size: one program. Called with Python-float parameters the
    # blocks would start weakly typed, return more leaves strong each time and compile four
    # programs in the first four chunks; simulate() makes the parameters arrays first.
    cfg = preset_config(preset, numerics__duration_s=0.0123, numerics__save_every=41)  # 30 samples
    before = simulation._blocks_jit._cache_size()
    simulate(cfg.params, cfg.settings, progress=True, chunk_samples=5)
    assert simulation._blocks_jit._cache_size() == before + 1


def test_nonfinite_input_is_refused_naming_the_field(sim2):
    # A NaN slipped past the config (params built by hand) is the input's fault, not the step's: it is
    # refused before the run, naming the field (it was "reduce numerics.dt_s").
    p = sim2.params._replace(sigma_pa=float("nan"))
    with pytest.raises(ValueError, match=r"params\.sigma_pa .* = nan is not a finite number"):
        simulate(p, sim2.replace({"numerics.duration_s": 0.1}).settings)


def test_nonfinite_state_stops_with_time_and_state(lab):
    # A state that goes non-finite by itself (an absurd weight on a 1 g bottom mass): the fault names the
    # time, the state, the last finite sample, and the run's own method (it said "The Euler step" under
    # the imex methods too).
    p = lab.params._replace(mass_bottom_kg=1e-3, applied_weight_n=1e306)
    with pytest.raises(SimulationError) as err:
        simulate(p, lab.replace({"numerics.duration_s": 0.01}).settings)
    msg = str(err.value)
    assert msg.startswith("simulation faulted at t = 0 s (step 0): non-finite state")
    assert "(non-finite: omega, v, tool_compression)" in msg
    assert "Last finite sample: t=0," in msg
    assert "The imex-switch step is probably unstable here: reduce numerics.dt_s" in msg


def test_throw_raises_under_jit_and_vmap_and_changes_nothing_else(sim2):
    # Under jit the eager check cannot run; throw=True raises from a host callback instead.
    settings = sim2.replace({"numerics.duration_s": 0.1}).settings
    bad = sim2.params._replace(sigma_pa=float("nan"))
    rop = jax.jit(lambda p: simulate(p, settings, throw=True).summary.rop_m_s)
    with pytest.raises(Exception, match=r"simulation faulted at t = 0 s \(step 0\): non-finite state"):
        rop(bad).block_until_ready()
    batch = drilljax.batch_params(sim2.params, sigma_pa=jnp.array([sim2.params.sigma_pa, float("nan")]))
    with pytest.raises(Exception, match="simulation faulted"):
        jax.jit(jax.vmap(lambda p: simulate(p, settings, throw=True).summary.rop_m_s))(batch).block_until_ready()
    quiet = jax.jit(lambda p: simulate(p, settings).summary.rop_m_s)
    assert float(rop(sim2.params)) == float(quiet(sim2.params))
    assert np.isnan(float(quiet(bad)))  # throw=False (the default): the caller reads trajectory.fault


def test_runaway_stops_a_progress_run_at_its_first_chunk(sim2):
    # An absurd weight (1e306 N on a 1.2 kg string) runs away within the first step.
    p = sim2.params._replace(mass_kg=1.2, wob_n=1e306)
    settings = sim2.replace({"numerics.duration_s": 5.0}).settings
    with pytest.raises(SimulationError, match=r"faulted at t = 1e-05 s \(step 1\)") as err:
        simulate(p, settings, progress=True, chunk_samples=10)
    sample = str(err.value).split("Last finite sample: ")[1].split(". ")[0]
    assert sample.startswith("t=0,") and "nan" not in sample and "inf" not in sample


def test_multi_cell_crossing_is_refused_at_run_time(sim2):
    # Bypass the config check: cells far narrower than one step's rotation.
    settings = Settings(variant=1, blades=6, history_cells=1 << 16, n_steps=2000, window_start_step=1000)
    with pytest.raises(SimulationError, match="crossed more than one history cell"):
        simulate(sim2.params, settings)


def test_params_type_is_checked(sim2, lab):
    with pytest.raises(TypeError, match="variant 1 needs FieldStringParams"):
        simulate(lab.params, sim2.settings)


def test_interval_mean_forces_average_every_step_of_their_sample():
    # A bouncing bit: the rigid tool at dt = 1e-5 (contact spikes shorter than a sample).
    cfg = preset_config("lab-rigid", numerics__duration_s=0.5, numerics__save_every=100,
                        operation__applied_weight_n=2100.0)
    point = simulate(cfg.params, cfg.settings, check=False)
    settings = dataclasses.replace(cfg.settings, interval_mean_forces=True)
    mean = simulate(cfg.params, settings, check=False)
    # Same states (to round-off: another compilation); the forces of sample k are the mean
    # over steps 100 k ... 100 k + 99.
    np.testing.assert_allclose(mean.u, point.u, rtol=1e-9, atol=1e-15)
    assert mean.wob[0] != point.wob[0] or mean.wob[1] != point.wob[1]
    half = settings.window_start_step // settings.save_every
    assert float(jnp.mean(mean.wob[half:])) == pytest.approx(float(mean.summary.wob_n), rel=1e-12)
    assert float(jnp.mean(mean.tob[half:])) == pytest.approx(float(mean.summary.tob_nm), rel=1e-12)
    # Point samples of the same run miss or catch the spikes: their mean is off.
    assert abs(float(jnp.mean(point.wob[half:])) / float(mean.summary.wob_n) - 1) > 1e-6


@pytest.mark.parametrize("preset, overrides, regime", [
    ("lab-double-strong", {"operation.applied_weight_n": 2100.0, "numerics.duration_s": 3.0}, "axial-stick-slip"),
    ("table4.1-sim3", {"numerics.duration_s": 6.0}, None),
])
def test_axial_summary_equals_numpy_on_the_full_resolution_series(preset, overrides, regime):
    # SPEC §6's axial keys from the monitor's running sums against NumPy on every step's sample.
    from drilljax._simulation import AXIAL_STICK_THRESHOLD, REGIMES

    cfg = drilljax.load_config({"preset": preset}, overrides={**overrides, "numerics.save_every": 1})
    tr = drilljax.simulate(cfg.params, cfg.settings)
    s = tr.summary
    k0 = cfg.settings.window_start_step
    t, v, d, wob = (np.asarray(a)[k0:] for a in (tr.t, tr.v, tr.depth_of_cut, tr.wob))
    _, d0, v0 = simulation.initial_state(cfg.params, cfg.settings)
    v0 = float(v0)
    assert v0 == pytest.approx(float(d0) * float(cfg.params.omega_rad_s) / (2 * np.pi), rel=1e-12)
    assert float(s.axial_severity) == pytest.approx((v.max() - v.min()) / (2 * v0), rel=1e-12)
    assert float(s.axial_stick_fraction) == pytest.approx(np.mean((v <= AXIAL_STICK_THRESHOLD * v0) & (d > 0)),
                                                          abs=1e-12)
    assert float(s.wob_std_n) == pytest.approx(np.std(wob), rel=1e-9)
    if cfg.variant == 2:
        x = np.asarray(tr.tool_compression)[k0:]
        trend = np.polyval(np.polyfit(t, x, 1), t)
        assert float(s.tool_deflection_std_m) == pytest.approx(np.std(x - trend), rel=1e-7)
        assert "tool_deflection_std_m" in drilljax.summary_dict(s)
    else:
        assert "tool_deflection_std_m" not in drilljax.summary_dict(s)
    if regime:
        assert REGIMES[int(s.regime_code)] == regime


def test_the_regime_rule_follows_specs_precedence():
    from drilljax._simulation import REGIMES, regime_code

    def name(stick=0.0, bounce=0.0, severity=0.0, axial_stick=0.0, axial_severity=0.0):
        return REGIMES[int(regime_code(stick, bounce, severity, axial_stick, axial_severity))]

    assert name() == "steady"
    assert name(axial_severity=0.05) == "axial-oscillation"
    assert name(severity=0.05, axial_severity=1.0) == "torsional-oscillation"
    assert name(axial_stick=0.1, severity=0.5, axial_severity=1.0) == "axial-stick-slip"
    assert name(bounce=0.1, axial_stick=0.1) == "bit-bounce"
    assert name(stick=0.1, axial_stick=0.1) == "stick-slip"
    assert name(stick=0.1, bounce=0.1) == "stick-slip+bit-bounce"
    assert name(severity=0.049, axial_severity=0.049) == "steady"


def test_progress_is_bit_identical_on_a_chaotic_run():
    # The field example is chaotic (stick-slip with bit-bounce): any change of rounding shows.
    # A fused one-program path once differed from the chunked progress path by 381 kN in WOB.
    root = Path(__file__).resolve().parents[1]
    cfg = drilljax.load_config(root / "examples" / "field_stick_slip.toml", overrides=["numerics.duration_s=6"])
    quiet = simulate(cfg.params, cfg.settings, check=False)
    shown = simulate(cfg.params, cfg.settings, progress=True, chunk_samples=37, check=False)
    for name in ("omega", "v", "u", "wob", "tob", "depth_of_cut"):
        np.testing.assert_array_equal(np.asarray(getattr(shown, name)), np.asarray(getattr(quiet, name)), name)
    assert float(quiet.summary.stick_slip_severity) == float(shown.summary.stick_slip_severity)
    assert np.ptp(np.asarray(quiet.wob)) > 1e5  # it is the chaotic case: WOB swings by > 100 kN


def test_batch_params_varies_the_named_fields_and_keeps_the_rest():
    cfg = drilljax.load_config({"preset": "lab-single-strong"}, overrides={"numerics.duration_s": 0.2})
    weights = jnp.linspace(1400.0, 2200.0, 4)
    batch = drilljax.batch_params(cfg.params, applied_weight_n=weights, omega_rad_s=jnp.full(4, 20.0))
    idiom = jax.tree_util.tree_map(lambda x: jnp.full(4, x), cfg.params)._replace(
        applied_weight_n=weights, omega_rad_s=jnp.full(4, 20.0))
    for a, b in zip(batch, idiom, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="no field wob_n"):
        drilljax.batch_params(cfg.params, wob_n=weights)
    with pytest.raises(ValueError, match="one length"):
        drilljax.batch_params(cfg.params, applied_weight_n=weights, omega_rad_s=jnp.ones(3))


def test_the_lab_plot_shows_the_axial_motion_in_lab_units_and_the_field_plot_omega(lab, sim2):
    # The lab plot showed Omega (imposed, a flat line) on a 0-25 scale behind the legend, WOB in kN
    # with ticks like 1.5418, and neither the tool deflection nor the head's velocity. Then it had
    # no Omega at all (the README says plot.png shows it) and the deflection read 6450-6550 um.
    import matplotlib.pyplot as plt

    for cfg, expected in ((lab, ["Ω [rad/s]", "velocity [mm/s]", "d [mm/rev]", "tool deflection x − x̄ [µm]",
                                 "WOB [N]", "TOB [N·m]"]),
                          (sim2, ["Ω [rad/s]", "V [mm/s]", "d [mm/rev]", "WOB [kN]", "TOB [N·m]"])):
        short = cfg.replace({"numerics.duration_s": 0.2})
        tr = simulate(short.params, short.settings)
        fig = drilljax.plot_trajectory(tr, omega0_rad_s=float(short.params.omega_rad_s), window_start_s=0.1)
        assert [ax.get_ylabel().split("\n")[0] for ax in fig.axes] == expected
        if cfg is lab:
            assert [line.get_label() for line in fig.axes[1].get_lines()][:2] == ["bit V", "head V_top"]
            x = np.asarray(tr.tool_compression)[np.asarray(tr.t) >= 0.1]
            assert f"x̄ = {x.mean() * 1e6:.0f} µm" in fig.axes[3].get_ylabel()  # the mean, in the label
            deflection = fig.axes[3].get_lines()[0].get_ydata()
            assert abs(np.mean(deflection[np.asarray(tr.t) >= 0.1])) < 1e-6  # about the window mean
        for ax in fig.axes:
            fig.canvas.draw()
            assert ax.yaxis.get_offset_text().get_text() == ""  # plain tick labels, no offset
        # the title's last line is the run's own regime, from its summary (SPEC §6)
        assert f": {drilljax.summary_dict(tr.summary)['regime']} (" in fig.axes[0].get_title().splitlines()[-1]
        plt.close(fig)


def test_the_stick_slip_plot_shows_its_spikes_whole_on_a_symlog_axis_and_titles_its_own_regime(sim2):
    # Stick-slip with bit-bounce: WOB peaks of 1.4 MN against 77 kN nominal swamped a linear
    # axis; the demo's titles promised regimes the runs did not reach.
    import matplotlib.pyplot as plt

    short = sim2.replace({"operation.omega_rad_s": 10.0, "numerics.duration_s": 3.0})
    tr = simulate(short.params, short.settings)
    fig = drilljax.plot_trajectory(tr, omega0_rad_s=10.0, window_start_s=1.5, title="a promise: steady")
    regime = drilljax.summary_dict(tr.summary)["regime"]
    assert "bit-bounce" in regime
    first, last = fig.axes[0].get_title().splitlines()
    assert first == "a promise: steady" and f": {regime} (" in last
    wob_ax = fig.axes[3]
    assert wob_ax.get_yscale() == "symlog"
    peak = float(np.max(np.asarray(tr.wob))) / 1e3
    low, high = wob_ax.get_ylim()
    assert high >= peak and low <= 0.0  # nothing clipped: the peak and the off-bottom zeros both on the axis
    assert any(t.get_text().startswith("peak ") for t in wob_ax.texts)
    assert fig.axes[0].get_yscale() == "linear" and fig.axes[1].get_yscale() == "linear"
    plt.close(fig)


def test_imex_under_vmap_equals_a_loop_and_does_not_recompile():
    cfg = preset_config("lab-single-strong", numerics__duration_s=0.2)
    weights = jnp.array([1500.0, 1800.0, 2100.0])
    batched = jax.vmap(lambda w: simulate(cfg.params._replace(applied_weight_n=w), cfg.settings).summary.rop_m_s)
    together = np.asarray(jax.jit(batched)(weights))
    alone = [float(simulate(cfg.params._replace(applied_weight_n=float(w)), cfg.settings).summary.rop_m_s)
             for w in weights]
    np.testing.assert_allclose(together, alone, rtol=1e-12)
    from drilljax._simulation import _blocks_jit

    before = _blocks_jit._cache_size()
    simulate(cfg.params._replace(applied_weight_n=1900.0), cfg.settings)
    assert _blocks_jit._cache_size() == before


@pytest.mark.parametrize("preset", ["lab-single-strong", "lab-rigid", "table4.1-sim2"])
def test_each_rig_declares_the_fields_its_forces_enter(preset):
    # imex-switch takes U as sparse from the model's ``forced``: a rate equation that gains a
    # force term elsewhere must change the declaration, or the step would drop that term.
    from drilljax._simulation import initial_state, rig_model

    cfg = preset_config(preset)
    model = rig_model(cfg.settings)
    state, _, _ = initial_state(cfg.params, cfg.settings)
    mech = state[0]
    base = model.rates(cfg.params, mech, 0.0, 0.0)
    for j, names in enumerate(model.forced):
        unit = [0.0, 0.0]
        unit[j] = 1.0
        column = model.rates(cfg.params, mech, *unit)
        moved = {k for k, v in column._asdict().items() if float(v) != float(getattr(base, k))}
        assert moved == set(names), (j, moved, names)
