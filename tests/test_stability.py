"""Linear stability of steady drilling (SPEC §9): the linearisation, its roots, grids and the command.

Oracles: the spectral collocation of the DDE (an independent, exhaustive method) for the Newton
roots; central differences for the linearisation and for the root's derivative; a loop for vmap;
the kick transient of the nonlinear simulator for the growth rate (experiments/stability_verification.py
does the full comparison at eight points).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

import drilljax as dj
from drilljax import batch_params
from drilljax.cli import main
from drilljax.stability import (
    MODES,
    STABILITY_COLUMNS,
    characteristic_function,
    linearise,
    rightmost_root,
    rightmost_roots,
    spectral_roots,
    stability_grid,
    state_fields,
)

PRESETS = ("table4.1-sim1", "table4.1-sim3", "lab-single-strong", "lab-double-strong", "lab-rigid", "lab-none")


def _config(preset, **overrides):
    return dj.load_config({"preset": preset}, [f"{k}={v}" for k, v in overrides.items()])


def _lin(preset, **overrides):
    cfg = _config(preset, **overrides)
    return linearise(cfg.params, cfg.settings)


@pytest.mark.parametrize("preset", PRESETS)
def test_linearisation_is_the_central_difference_of_the_simulators_rates(preset):
    """B and g against central differences of the very rates and law the simulator integrates."""
    from drilljax._bit_rock import bit_rock_forces
    from drilljax._simulation import rig_model

    cfg = _config(preset)
    p, s = cfg.params, cfg.settings
    lin = linearise(p, s)
    fields = state_fields(s)
    steady, d0, _ = rig_model(s).initial_state(p._replace(perturbation=0.0), "steady")

    def rates(x, d):
        state = steady._replace(**dict(zip(fields, x, strict=True)))
        rate = rig_model(s).rates(p, state, *bit_rock_forces(p, d, state.omega, state.v))
        return np.array([float(getattr(rate, f)) for f in fields])

    x0 = np.array([float(getattr(steady, f)) for f in fields])
    scale = np.maximum(np.abs(x0), 1e-6)
    for j in range(len(fields)):
        h = 1e-6 * scale[j]
        up, down = x0.copy(), x0.copy()
        up[j] += h
        down[j] -= h
        np.testing.assert_allclose(lin.jacobian[:, j], (rates(up, d0) - rates(down, d0)) / (2 * h),
                                   rtol=1e-6, atol=1e-6 * np.abs(lin.jacobian).max())
    h = 1e-6 * float(d0)
    np.testing.assert_allclose(lin.depth_gain, (rates(x0, d0 + h) - rates(x0, d0 - h)) / (2 * h), rtol=1e-6,
                               atol=1e-9 * np.abs(lin.depth_gain).max())
    # theta and U enter no rate (the structural zeros the roots leave out)
    assert fields[-2:] == ("theta", "u")
    np.testing.assert_array_equal(lin.jacobian[:, -2:], 0.0)
    assert float(lin.delay_s) == pytest.approx(2 * np.pi / (s.blades * p.omega_rad_s), rel=1e-15)


@pytest.mark.parametrize("preset", PRESETS)
def test_the_rightmost_root_is_the_spectral_methods_rightmost(preset):
    lin = _lin(preset)
    root = rightmost_root(lin)
    # orders that resolve these roots (|Im lam| tau: 0.04-3.2 field, 30-68 lab; results/stability_convergence.csv)
    spectral = np.asarray(spectral_roots(lin, 40 if preset.startswith("table") else 100))
    # the eigenvalue solver's round-off on the (N+1) m-square collocation matrix: up to ~1e-8 |lam|
    assert float(root.growth_rate_1_s) == pytest.approx(spectral[0].real, rel=1e-7, abs=1e-7 * abs(spectral[0]))
    assert float(root.frequency_rad_s) == pytest.approx(abs(spectral[0].imag), rel=1e-7)
    assert float(root.margin_1_s) == -float(root.growth_rate_1_s)
    lam = complex(float(root.growth_rate_1_s), float(root.frequency_rad_s))
    assert abs(complex(characteristic_function(lin, lam))) < 1e-9


def test_the_rightmost_roots_agree_with_the_spectral_method_across_a_grid():
    """Random cells over WOB and speed of both variants, spectral at order 100 (resolves |Im lam| tau < ~40)."""
    rng = np.random.default_rng(7)
    for preset, key, lo, hi in (("table4.1-sim3", "wob_n", 4e4, 1.6e5), ("lab-rigid", "applied_weight_n", 1300, 2300),
                                ("lab-double-strong", "applied_weight_n", 1300, 2300)):
        cfg = _config(preset)
        n = 4
        batch = batch_params(cfg.params, **{key: rng.uniform(lo, hi, n),
                                            "omega_rad_s": rng.uniform(20.0, 40.0, n)})
        root, *_ = rightmost_roots(batch, cfg.settings)
        for i in range(n):
            member = jax.tree_util.tree_map(lambda a, i=i: a[i], batch)
            spectral = np.asarray(spectral_roots(linearise(member, cfg.settings), 100))[0]
            assert root.growth_rate_1_s[i] == pytest.approx(spectral.real, rel=1e-7, abs=1e-7 * abs(spectral)), \
                (preset, i)
            assert root.frequency_rad_s[i] == pytest.approx(abs(spectral.imag), rel=1e-7), (preset, i)


def test_the_spectral_roots_converge_with_the_order():
    lin = _lin("lab-single-strong")
    lam = complex(float(rightmost_root(lin).growth_rate_1_s), float(rightmost_root(lin).frequency_rad_s))
    distance = []
    for order in (20, 40, 80):
        roots = np.asarray(spectral_roots(lin, order))
        distance.append(np.min(np.abs(roots[np.isfinite(roots)] - lam)) / abs(lam))
    assert distance[0] > 1e-3 > distance[1] > 1e-6 > distance[2]


@pytest.mark.parametrize("preset,field", [("table4.1-sim3", "wob_n"), ("table4.1-sim1", "torsional_stiffness_nm_rad"),
                                          ("lab-single-strong", "tool_damping_ns_m"),
                                          ("lab-double-strong", "tool_stiffness_n_m"), ("lab-rigid", "epsilon_pa")])
def test_the_margins_derivative_matches_central_differences(preset, field):
    cfg = _config(preset)

    def margin(value):
        return rightmost_root(linearise(cfg.params._replace(**{field: value}), cfg.settings)).margin_1_s

    v0 = float(getattr(cfg.params, field))
    h = 1e-5 * v0
    fd = (float(margin(v0 + h)) - float(margin(v0 - h))) / (2 * h)
    assert float(jax.grad(margin)(v0)) == pytest.approx(fd, rel=1e-6)
    assert float(jax.jvp(margin, (v0,), (1.0,))[1]) == pytest.approx(fd, rel=1e-6)


def test_vmap_equals_a_loop_and_a_second_grid_does_not_recompile():
    cfg = _config("lab-double-strong")
    weights = np.linspace(1400.0, 2200.0, 5)
    batch = batch_params(cfg.params, applied_weight_n=weights)
    root, delay, depth, rop = rightmost_roots(batch, cfg.settings)
    for i, w in enumerate(weights):
        one = rightmost_root(linearise(cfg.params._replace(applied_weight_n=w), cfg.settings))
        assert root.growth_rate_1_s[i] == pytest.approx(float(one.growth_rate_1_s), rel=1e-12, abs=1e-12)
        assert root.frequency_rad_s[i] == pytest.approx(float(one.frequency_rad_s), rel=1e-12)
        assert root.mode_code[i] == int(one.mode_code)
    from drilljax.stability._grid import _chunk_function

    compiled = _chunk_function(cfg.settings)
    before = compiled._cache_size()
    rightmost_roots(batch_params(cfg.params, applied_weight_n=weights * 1.01), cfg.settings)
    assert compiled._cache_size() == before


def test_a_small_kick_grows_at_the_rightmost_roots_rate():
    """The nonlinear simulator from steady drilling plus a 1e-7 kick (explicit Euler, dt = 1e-6 s), its
    torsional speed demodulated at the root's frequency: the envelope's slope is Re lam to 1 %."""
    cfg = _config("table4.1-sim3", **{"operation.omega_rad_s": 12.0})
    root = rightmost_root(linearise(cfg.params, cfg.settings))
    lam = complex(float(root.growth_rate_1_s), float(root.frequency_rad_s))
    assert lam.real > 1.0 and MODES[int(root.mode_code)] == "coupled"
    run = cfg.replace({"numerics.dt_s": 1e-6, "numerics.duration_s": 1.2, "numerics.save_every": 100,
                       "numerics.perturbation": 1e-7, "numerics.method": "euler", "analysis.window_start_s": 0.0})
    traj = dj.simulate(run.params, run.settings)
    t = np.asarray(traj.t)
    x = np.asarray(traj.omega) - float(cfg.params.omega_rad_s)
    assert np.abs(x).max() < 1e-3 * float(cfg.params.omega_rad_s)  # still linear
    z = x * np.exp(-1j * lam.imag * t)
    half = int(round(2 * np.pi / lam.imag / (t[1] - t[0])))
    box = np.ones(half) / half
    z = np.convolve(z, np.convolve(box, box), mode="same")
    keep = slice(t.size // 4, t.size - half)
    growth = np.polyfit(t[keep], np.log(np.abs(z[keep])), 1)[0]
    assert growth == pytest.approx(lam.real, rel=0.01)


def test_steady_drilling_without_a_cut_has_the_bare_rigs_roots():
    """Below the weight that overcomes the wearflat contact d0 = 0 and the rock holds the bit: no
    regenerative coupling, so the roots are those of the rig on the rock, all stable (lab rig)."""
    lin = _lin("lab-single-strong", **{"operation.applied_weight_n": 600.0})
    assert float(lin.depth_of_cut_m) == 0.0
    root = rightmost_root(lin)
    assert float(root.margin_1_s) > 0


def test_stability_grid_lines_up_with_the_map_cells():
    cfg = _config("table4.1-sim1")
    xs, ys = np.array([5e4, 1e5]), np.array([10.0, 20.0, 40.0])
    frame = stability_grid(cfg, ("operation.wob_n", xs), ("operation.omega_rad_s", ys))
    assert list(frame.columns) == ["operation.wob_n", "operation.omega_rad_s", *STABILITY_COLUMNS]
    np.testing.assert_array_equal(frame["operation.wob_n"], np.tile(xs, 3))
    np.testing.assert_array_equal(frame["operation.omega_rad_s"], np.repeat(ys, 2))
    one = rightmost_root(linearise(cfg.params._replace(wob_n=1e5, omega_rad_s=20.0), cfg.settings))
    assert frame["rightmost_real_1_s"].iloc[3] == pytest.approx(float(one.growth_rate_1_s), rel=1e-12)
    assert set(frame["mode"]) <= set(MODES)
    assert (frame["stable"] == (frame["margin_1_s"] > 0)).all()


def test_stability_command_writes_its_set_and_draws_a_map_over_it(tmp_path, capsys):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('preset = "lab-single-strong"\n')
    out = tmp_path / "st"
    overlay = tmp_path / "map.csv"
    pd.DataFrame({"operation.applied_weight_n": [1400.0, 2000.0], "operation.omega_rad_s": [20.0, 30.0],
                  "regime": ["steady", "axial-stick-slip"]}).to_csv(overlay, index=False)
    code = main(["stability", str(cfg), "--x", "operation.applied_weight_n=1300:2300:6",
                 "--y", "operation.omega_rad_s=10:40:5", "--overlay", str(overlay), "--out", str(out)])
    assert code == 0
    frame = pd.read_csv(out / "stability.csv")
    assert len(frame) == 30 and (out / "stability.png").stat().st_size > 10_000
    assert "30 cells" in capsys.readouterr().out


@pytest.mark.parametrize("args,message", [
    (["--x", "operation.wob_n=1:2:3", "--y", "operation.omega_rad_s=10:40:5"], "not a key of this variant-2"),
    (["--x", "numerics.dt_s=1e-6:2e-6:2", "--y", "operation.omega_rad_s=10:40:5"], "static setting"),
    (["--x", "operation.applied_weight_n=1300:2300", "--y", "operation.omega_rad_s=10:40:5"], "LO:HI:N"),
    (["--x", "operation.applied_weight_n=1300:2300:3", "--y", "operation.omega_rad_s=-1:40:5"], "omega_rad_s"),
    (["--x", "operation.applied_weight_n=1300:2300:3", "--y", "operation.omega_rad_s=10:40:5",
      "--overlay", "MISSING.csv"], "missing.csv: [Errno 2] No such file"),
])
def test_stability_command_refuses_bad_arguments_before_compute(tmp_path, capsys, args, message):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('preset = "lab-single-strong"\n')
    out = tmp_path / "st"
    argv = ["stability", str(cfg), *[a.replace("MISSING.csv", str(tmp_path / "missing.csv")) for a in args],
            "--out", str(out)]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (out / "stability.csv").exists()


def test_an_overlay_without_the_swept_keys_is_refused(tmp_path, capsys):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('preset = "lab-single-strong"\n')
    overlay = tmp_path / "map.csv"
    overlay.write_text("operation.wob_n,regime\n1,steady\n")
    assert main(["stability", str(cfg), "--x", "operation.applied_weight_n=1300:2300:3", "--y",
                 "operation.omega_rad_s=10:40:3", "--overlay", str(overlay), "--out", str(tmp_path / "o")]) == 2
    assert "missing column(s) operation.applied_weight_n" in capsys.readouterr().err


def test_jit_of_the_root_is_the_eager_root():
    lin = _lin("lab-rigid")
    eager = rightmost_root(lin)
    jitted = jax.jit(rightmost_root)(lin)
    assert float(jitted.growth_rate_1_s) == pytest.approx(float(eager.growth_rate_1_s), rel=1e-12)
    assert jnp.isfinite(jitted.frequency_rad_s)
