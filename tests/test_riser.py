"""Marine riser of Appendix C (SPEC §8): physics anchors, solvers, transforms, config and CLI.

Kept fast: dynamics run with n = 4 segments for 10 s with the fixed-step SDIRK3, and every
such test uses the same settings so that one compiled solve serves them (plus one vmapped,
one reverse-mode and one diffrax compile).
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.special import j0, y0

from drilljax.cli import main
from drilljax.config import ConfigError
from drilljax.riser import (
    derive,
    lateral_at,
    linear_modes,
    load_riser_config,
    solve,
    static_state,
    total_energy,
)
from drilljax.riser._model import drag_force, joint_forces, potential_energy
from drilljax.riser._run import half_sine_initial, peak_frequency
from drilljax.riser._solve import make_vector_field

N = 4
SMALL = {"riser.segments": N, "numerics.duration_s": 10.0, "numerics.save_dt_s": 0.5,
         "numerics.solver": "sdirk3", "numerics.step_s": 0.05}
CFG = load_riser_config({"preset": "appendix-c-table1"}, SMALL)
P, S = CFG.params, CFG.settings


def tension_formula(p, x):
    c = derive(p, 1)  # one segment: W_f and W_b of the whole riser
    return float(c.top_tension_n) - float(c.weight_n - c.buoyancy_n) * x / p.water_depth_m


@pytest.mark.parametrize("k", [0.9, 1.1, 1.6])
def test_static_tension_profile(k):
    p, n = P._replace(top_tension_factor=k), 10
    q = static_state(p, n)
    tension = np.asarray(joint_forces(q, p, n).axial_n)
    x = np.arange(n + 1) * p.water_depth_m / n
    expected = np.array([tension_formula(p, xi) for xi in x])
    np.testing.assert_allclose(tension, expected, rtol=1e-12, atol=1e-6 * expected[0])
    # ... and it is an equilibrium of the model: every generalised force vanishes.
    residual = np.asarray(jax.grad(potential_energy)(q, p, n))
    assert np.max(np.abs(residual)) < 1e-9 * expected[0]


def tensioned_beam_omega1(p):
    """First lateral frequency of a pinned beam under T(x) = T_top - w x (Bessel solution of the
    string, (T y')' + m ω² y = 0, plus the pinned-beam bending term (π/d)^4 EI/m)."""
    c = derive(p, 1)
    d = p.water_depth_m
    w = float(c.weight_n - c.buoyancy_n) / d
    m = float(c.mass_lateral_kg) / d
    s_top, s_bot = float(c.top_tension_n) / w, float(c.top_tension_n) / w - d

    def f(omega):
        zt, zb = 2 * omega * math.sqrt(m * s_top / w), 2 * omega * math.sqrt(m * s_bot / w)
        return j0(zb) * y0(zt) - j0(zt) * y0(zb)

    grid = np.linspace(0.01, 1.0, 400)
    vals = [f(g) for g in grid]
    i = next(i for i in range(len(grid) - 1) if vals[i] * vals[i + 1] < 0)
    string = brentq(f, grid[i], grid[i + 1], xtol=1e-14)
    bending = (math.pi / d) ** 4 * p.youngs_modulus_pa * float(c.second_moment_m4) / m
    return math.sqrt(string**2 + bending)


def test_lateral_frequency_converges_to_tensioned_beam():
    exact = tensioned_beam_omega1(P)
    errors = [abs(float(linear_modes(P, n).omega_lateral_rad_s[0]) / exact - 1) for n in (5, 10, 20, 40)]
    # The limit sits ~0.2 % from this reference: the reference's bending term assumes a sine
    # shape (the true mode bends more near the slack bottom), and the inertial-frame shear
    # springs carry the tension's lateral part (a T/(κGA_p) ~ 0.2 % softening).
    assert errors[1] < 2e-2 and errors[-1] < 4e-3, errors
    assert all(a > b for a, b in zip(errors, errors[1:])), errors  # converging as n grows


def test_drag_force_matches_eq11_on_one_segment():
    p = P
    rho, cd, do, d, l = p.water_density_kg_m3, p.drag_coefficient, p.outer_diameter_m, p.water_depth_m, p.water_depth_m
    for x, t, v in [(46.0, 0.0, 0.0), (46.0, 3.1, 0.5), (10.0, 1.0, 4.0), (500.0, 2.0, -0.2), (900.0, 7.0, 0.01)]:
        u = (math.pi * p.wave_height_m / p.wave_period_s * math.cosh(2 * math.pi / p.wave_length_m * (d - x))
             / math.sinh(2 * math.pi * d / p.wave_length_m) * math.cos(2 * math.pi * t / p.wave_period_s)
             + p.current_slope_1_s * (d - x))
        expected = 0.5 * rho * cd * do * l * (u - v) * abs(u - v)
        got = float(drag_force(jnp.array([x]), jnp.array([v]), t, p, 1)[0])
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-9)
    # Wired into the equations of motion: at the static state, at rest, the lateral
    # acceleration of each G is its drag over its lateral mass.
    acc = jax.jit(lambda p, z: make_vector_field(p, N)[0](2.0, z, None))(p, jnp.zeros(6 * N))
    acc = np.asarray(acc)[3 * N + N: 3 * N + 2 * N]
    q_s = static_state(p, N)
    c = derive(p, N)
    drag = np.asarray(drag_force(q_s[:N], jnp.zeros(N), 2.0, p, N))
    np.testing.assert_allclose(acc * float(c.mass_lateral_kg), drag, rtol=1e-9)


def free_energy(sol, p):
    return np.asarray(jax.vmap(lambda q, v: total_energy(q, v, p, N))(sol.q, sol.v))


def test_sdirk3_is_dissipative_only_slightly_without_drag_or_damping():
    # L-stable: it damps what it cannot resolve; at the tests' step, 0.4 % of the energy put in
    # over 10 s (Kvaerno5 conserves it, below).
    p = P._replace(drag_coefficient=0.0, damping_ratio=0.0)
    sol = solve(p, N, S, half_sine_initial(p, N))
    assert bool(sol.ok)
    e = free_energy(sol, p)
    delta0 = e[0] - float(total_energy(static_state(p, N), jnp.zeros(3 * N), p, N))
    assert delta0 > 100.0
    assert np.all(np.diff(e) <= 1e-9 * abs(e[0])) and e[0] - e[-1] < 5e-3 * delta0
    kinetic = 0.5 * np.sum(np.asarray(derive_mass(p)) * np.asarray(sol.v) ** 2, axis=1)
    assert kinetic.max() > 0.3 * delta0  # the riser did swing


def derive_mass(p):
    from drilljax.riser._model import mass_diagonal

    return mass_diagonal(p, N)


def peak_y(k):
    pk = P._replace(top_tension_factor=k)
    sol = solve(pk, N, S, jnp.zeros(6 * N))
    return jnp.max(jnp.abs(jax.vmap(lambda q: lateral_at(q, 414.0, pk, N))(sol.q)))


def test_vmap_over_k_tension_equals_a_loop():
    ks = jnp.array([1.0, 1.3, 1.6])
    batched = np.asarray(jax.vmap(peak_y)(ks))
    looped = np.array([float(peak_y(k)) for k in ks])
    np.testing.assert_allclose(batched, looped, rtol=1e-10)
    assert looped[0] > looped[1] > looped[2] > 0.1  # more tension, less sway


def test_gradient_matches_finite_difference():
    grad = float(jax.grad(peak_y)(1.1))
    h = 1e-4
    fd = float((peak_y(1.1 + h) - peak_y(1.1 - h)) / (2 * h))
    assert grad < 0
    assert grad == pytest.approx(fd, rel=1e-4)


def numpy_rhs(t, z, p, n):
    """An independent plain-NumPy right-hand side: explicit spring forces and the MTF torques of
    eq. 7 (no damping)."""
    l, d = p.water_depth_m / n, p.water_depth_m
    do, di = p.outer_diameter_m, p.inner_diameter_m
    ap, ip = math.pi / 4 * (do**2 - di**2), math.pi / 64 * (do**4 - di**4)
    mx = math.pi * l / 4 * (p.pipe_density_kg_m3 * (do**2 - di**2) + p.mud_density_kg_m3 * di**2)
    my = mx + math.pi * l / 4 * p.inertia_coefficient * p.water_density_kg_m3 * do**2
    jr = math.pi * l / 64 * (p.pipe_density_kg_m3 * (do**4 - di**4) + p.mud_density_kg_m3 * di**4
                             + p.inertia_coefficient * p.water_density_kg_m3 * do**4) + my * l**2 / 12
    kx, ky, kb = p.youngs_modulus_pa * ap / l, p.shear_coefficient * p.shear_modulus_pa * ap / l, \
        p.youngs_modulus_pa * ip / l
    wnet = 9.81 * (mx - math.pi * l / 4 * p.water_density_kg_m3 * do**2)
    ttop = p.top_tension_factor * n * wnet
    q, v = z[: 3 * n], z[3 * n:]
    x, y, th = q[:n], q[n: 2 * n], q[2 * n:]
    xa, ya = x - l / 2 * np.cos(th), y - l / 2 * np.sin(th)
    xb, yb = x + l / 2 * np.cos(th), y + l / 2 * np.sin(th)
    fa, fb = np.zeros((n, 2)), np.zeros((n, 2))  # forces at A and B of each segment
    for j in range(n - 1):
        fx, fy = kx * (xa[j + 1] - xb[j]), ky * (ya[j + 1] - yb[j])
        fb[j] += (fx, fy)
        fa[j + 1] -= (fx, fy)
    fb[n - 1] += (kx * (d - xb[n - 1]), ky * (0 - yb[n - 1]))
    fa[0] += (-ttop, -ky * ya[0])
    torque = np.zeros(n)
    for j in range(n - 1):
        m = kb * (th[j + 1] - th[j])
        torque[j] += m
        torque[j + 1] -= m
    torque[0] -= p.joint_stiffness_nm_rad * th[0]
    torque[n - 1] -= p.joint_stiffness_nm_rad * th[n - 1]
    s, c = np.sin(th), np.cos(th)
    torque += fa[:, 0] * l / 2 * s - fa[:, 1] * l / 2 * c - fb[:, 0] * l / 2 * s + fb[:, 1] * l / 2 * c
    k = 2 * math.pi / p.wave_length_m
    u = (math.pi * p.wave_height_m / p.wave_period_s * np.cosh(k * (d - x)) / np.sinh(k * d)
         * np.cos(2 * math.pi * t / p.wave_period_s) + p.current_slope_1_s * (d - x))
    rel = u - v[n: 2 * n]
    drag = 0.5 * p.water_density_kg_m3 * p.drag_coefficient * do * l * rel * np.abs(rel)
    ax = (fa[:, 0] + fb[:, 0] + wnet) / mx
    ay = (fa[:, 1] + fb[:, 1] + drag) / my
    return np.concatenate([v, ax, ay, torque / jr])


def test_against_a_plain_numpy_implementation():
    p = P._replace(damping_ratio=0.0)
    q_s = np.asarray(static_state(p, N))
    sol = solve(p, N, S, jnp.zeros(6 * N))
    t = np.asarray(sol.t)
    ref = solve_ivp(numpy_rhs, (0, t[-1]), np.concatenate([q_s, np.zeros(3 * N)]), method="Radau",
                    t_eval=t, rtol=1e-10, atol=1e-10, args=(p, N))
    assert ref.success
    y_ref, y_jax = ref.y[N: 2 * N].T, np.asarray(sol.q)[:, N: 2 * N]
    assert np.max(np.abs(y_ref)) > 0.1
    np.testing.assert_allclose(y_jax, y_ref, atol=2e-4 * np.max(np.abs(y_ref)))
    x_ref, x_jax = ref.y[:N].T - q_s[:N], np.asarray(sol.q)[:, :N] - q_s[:N]
    np.testing.assert_allclose(x_jax, x_ref, atol=1e-6)


def test_kvaerno5_energy_balance_sdirk3_agreement_and_free_response_fft():
    s5 = S._replace(solver="kvaerno5", duration_s=200.0)
    p = P._replace(drag_coefficient=0.0, damping_ratio=0.0)
    a = solve(p, N, s5, half_sine_initial(p, N))
    b = solve(p, N, S, half_sine_initial(p, N))  # 10 s
    assert bool(a.ok) and bool(b.ok) and int(a.steps) > 10
    # Energy balance with no drag and no damping, over 200 s (five periods of mode 1): the
    # drift is the solver's (rtol 1e-6 per step), 1.5e-4 of the energy put in.
    e = free_energy(a, p)
    delta0 = e[0] - float(total_energy(static_state(p, N), jnp.zeros(3 * N), p, N))
    assert np.max(np.abs(e - e[0])) < 5e-4 * delta0
    ya = np.asarray(jax.vmap(lambda q: lateral_at(q, p.water_depth_m / 2, p, N))(a.q))
    yb = np.asarray(jax.vmap(lambda q: lateral_at(q, p.water_depth_m / 2, p, N))(b.q))
    # SDIRK3 at the tests' 0.05 s step damps the fast modes Kvaerno5 resolves: 2.4e-4 m of a 0.5 m swing.
    np.testing.assert_allclose(ya[: yb.size], yb, atol=5e-4)
    omega = float(linear_modes(p, N).omega_lateral_rad_s[0])
    assert peak_frequency(np.asarray(a.t), ya) == pytest.approx(omega, rel=2e-3)


BAD = [
    ({"riser.segmets": 4}, "riser.segmets", "did you mean riser.segments"),
    ({"riser.segments": 1}, "riser.segments", "[2, 200]"),
    ({"riser.segments": 2.5}, "riser.segments", "integer"),
    ({"riser.segments": "ten"}, "riser.segments", "number"),
    ({"riser.damping_ratio": 0.9}, "riser.damping_ratio", "[0, 0.5]"),
    ({"riser.top_tension_factor": 0.0}, "riser.top_tension_factor", "(0, 10]"),
    ({"riser.inner_diameter_m": 0.5}, "riser.inner_diameter_m", "below riser.outer_diameter_m"),
    ({"analysis.depth_m": 1000.0}, "analysis.depth_m", "riser.water_depth_m"),
    ({"numerics.solver": "rk4"}, "numerics.solver", "kvaerno5"),
    ({"numerics.save_dt_s": 0.5, "numerics.step_s": 0.3, "numerics.solver": "sdirk3"}, "numerics.step_s",
     "multiple"),
    ({"analysis.free_response": "yes"}, "analysis.free_response", "true or false"),
    ({"bit.radius_m": 0.1}, "bit.radius_m", "unknown key"),
    ({"kind": "drill"}, "kind", "riser"),
    ({"preset": "table4.1-sim2"}, "preset", "appendix-c-table1"),
]


@pytest.mark.parametrize("overrides,key,text", BAD)
def test_config_refusals_name_the_key(overrides, key, text):
    with pytest.raises(ConfigError) as err:
        load_riser_config({"preset": "appendix-c-table1"}, overrides)
    assert key in str(err.value) and text in str(err.value)


def test_config_refuses_unknown_section_in_a_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('kind = "riser"\n[riser]\nsegments = 4\n[rock]\nzeta = 1\n')
    with pytest.raises(ConfigError, match="rock"):
        load_riser_config(path)


def test_cli_end_to_end(tmp_path, capsys):
    config = tmp_path / "riser.toml"
    config.write_text('kind = "riser"\npreset = "appendix-c-table1"\n[riser]\nsegments = 4\n'
                      '[numerics]\nduration_s = 10.0\nsave_dt_s = 0.5\nsolver = "sdirk3"\nstep_s = 0.05\n')
    out = tmp_path / "out"
    assert main(["riser", str(config), "--out", str(out), "--quiet", "--set", "riser.top_tension_factor=1.1"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"timeseries.csv", "summary.json", "axial_stress.png", "lateral_displacement.png", "shape.png",
            "stress_at_depth.png", "stress_fft.png", "free_response.png"} <= names
    assert {n for n in names if n.startswith(".")} == {".drilljax-set"}  # no lock or temporary left, the set's label
    for name in names:
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["omega_n1_rad_s"] == pytest.approx(float(linear_modes(P, N).omega_lateral_rad_s[0]))
    # 10 s is a fraction of ω_n1's period: its free response's FFT is no cross-check, and the run says so
    assert "no cross-check below 5 periods" in summary["warning"]
    assert "drilljax riser: warning: the free response spans" in capsys.readouterr().err
    assert summary["depth_m"] == 414.0 and summary["max_lateral_displacement_m"] > 0.05
    assert summary["max_normal_stress_pa"] > summary["mean_axial_stress_pa"] > 0
    assert len(summary["max_lateral_displacement_by_depth"]) == N
    import pandas as pd

    frame = pd.read_csv(out / "timeseries.csv")
    assert len(frame) == 21 and "normal_stress_max_pa_at_depth" in frame.columns
    # Bad input: exit 2, the key named, nothing written.
    bad_out = tmp_path / "bad"
    assert main(["riser", str(config), "--out", str(bad_out), "--quiet", "--set", "riser.segments=0"]) == 2
    assert "riser.segments" in capsys.readouterr().err
    assert not bad_out.exists()


def test_axial_stress_figure_reads_the_wave_part_about_each_mean_without_an_offset():
    # "0.0085 MPa" ticks under a "+1.312e2" offset that collided with the panel titles: the
    # waves move sigma_axial by kPa on a mean of 20-130 MPa.
    import matplotlib.pyplot as plt

    from drilljax.riser._plots import figures

    t = np.linspace(0.0, 40.0, 401)
    centres = np.array([46.0, 230.1, 414.2, 690.4, 874.5])
    axial = (131.2e6 - 0.12e6 * centres)[None, :] + 5e3 * np.sin(t)[:, None]
    joints = np.linspace(0.0, 920.5, centres.size + 1)
    result = {"t": t, "centres_m": centres, "summary": {"depth_m": 414.0, "omega_n1_rad_s": 0.2},
              "axial_centres": axial, "y_centres": 0.1 * np.sin(t)[:, None] * np.ones(centres.size),
              "joints_m": joints, "y_joints": 0.1 * np.sin(t)[:, None] * np.ones(joints.size),
              "smax_depth": 81.3e6 + 1e5 * np.sin(t), "smin_depth": 81.2e6 - 1e5 * np.sin(t),
              "shear_depth": 1e4 * np.sin(t), "stress_spectrum": (np.linspace(0, 3, 50), np.ones(50))}
    figs = figures(result)
    fig = figs["axial_stress.png"]
    fig.canvas.draw()
    for ax, mean in zip(fig.axes, axial.mean(axis=0), strict=True):
        assert ax.yaxis.get_offset_text().get_text() == ""
        assert f"mean σ_axial = {mean / 1e6:.2f} MPa" in ax.get_title(loc="left")
        assert "[kPa]" in ax.get_ylabel()
        np.testing.assert_allclose(np.ptp(ax.get_lines()[0].get_ydata()), 10.0, rtol=1e-3)  # ±5 kPa
    # constrained layout: each panel, its title included, stays below the panel above
    renderer = fig.canvas.get_renderer()
    for upper, lower in zip(fig.axes[:-1], fig.axes[1:]):
        assert lower.get_tightbbox(renderer).y1 <= upper.get_window_extent(renderer).y0 + 1.0
    for f in figs.values():
        plt.close(f)


def test_solving_in_chunks_matches_one_solve():
    # The riser runs in chunks of simulated time (signals stop it between chunks): the fixed-step solver
    # then gives the very samples of one call, the chunk boundaries being sample times.
    from drilljax.riser import load_riser_config, solve, solve_in_chunks

    cfg = load_riser_config({"kind": "riser", "preset": "appendix-c-table1", "riser": {"segments": 4},
                             "numerics": {"duration_s": 6.0, "solver": "sdirk3"}})
    p, n, settings = cfg.params, cfg.segments, cfg.settings
    one = solve(p, n, settings)
    seen = []
    chunked = solve_in_chunks(p, n, settings, chunk_s=2.5, on_chunk=seen.append)
    assert bool(chunked.ok) and chunked.q.shape == one.q.shape
    np.testing.assert_allclose(np.asarray(chunked.t), np.asarray(one.t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(chunked.q), np.asarray(one.q), rtol=1e-9, atol=1e-9)
    assert seen[-1] == pytest.approx(6.0) and len(seen) == 3  # 2.5 s chunks, the last cut at 6 s


def test_sigterm_stops_a_riser_run_between_chunks(tmp_path):
    # One compiled call of the whole run held SIGTERM off for its length and could die of SIGSEGV after
    # "interrupted"; in chunks of simulated time it stops within a chunk: exit 143, nothing written.
    import signal
    import subprocess
    import sys
    import time

    (tmp_path / "r.toml").write_text('kind = "riser"\npreset = "appendix-c-table1"\n[numerics]\n'
                                     'duration_s = 3000.0\nsolver = "sdirk3"\n')
    log = tmp_path / "log"
    with log.open("w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "drilljax", "riser", str(tmp_path / "r.toml"), "--out",
                                 str(tmp_path / "o")], stdout=subprocess.DEVNULL, stderr=err)
        deadline = time.monotonic() + 240
        while "s simulated" not in log.read_text() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)  # until the integration runs (after the compile)
        assert proc.poll() is None, log.read_text()
        proc.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        rc = proc.wait(timeout=60)
    assert rc == 143, log.read_text()
    assert time.monotonic() - sent < 10  # ~2 s on two loaded cores
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_modes_without_a_time_integration_match_an_independent_generalised_eigensolver(tmp_path, capsys):
    # drilljax riser --modes: the linearisation only. The frequencies are linear_modes'; the shapes are
    # checked against scipy's generalised symmetric eigensolver on the same K and M (lateral block).
    import pandas as pd
    from scipy.linalg import eigh

    from drilljax.riser._model import mass_diagonal, stiffness_matrix

    n = 6
    config = tmp_path / "riser.toml"
    config.write_text(f'kind = "riser"\npreset = "appendix-c-table1"\n[riser]\nsegments = {n}\n')
    out = tmp_path / "modes"
    assert main(["riser", str(config), "--modes", "3", "--out", str(out), "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".drilljax-set", "mode_shapes.csv", "modes.csv", "modes.png",
                                                    "summary.json"]  # no time series: nothing integrated
    cfg = load_riser_config(config)
    p = cfg.params
    modes = pd.read_csv(out / "modes.csv")
    exact = linear_modes(p, n)
    lateral, axial = modes[modes.kind == "lateral"], modes[modes.kind == "axial"]
    # (the CSV holds 10 significant digits)
    np.testing.assert_allclose(lateral.omega_rad_s, np.asarray(exact.omega_lateral_rad_s[:3]), rtol=1e-9)
    np.testing.assert_allclose(axial.omega_rad_s, np.asarray(exact.omega_axial_rad_s[:3]), rtol=1e-9)
    np.testing.assert_allclose(lateral.period_s * lateral.omega_rad_s, 2 * np.pi, rtol=1e-9)
    k = np.asarray(stiffness_matrix(p, n))[n:, n:]
    m = np.diag(np.asarray(mass_diagonal(p, n))[n:])
    lam, vectors = eigh(k, m)
    np.testing.assert_allclose(np.sqrt(lam[:3]), lateral.omega_rad_s, rtol=1e-9)
    shapes = pd.read_csv(out / "mode_shapes.csv")
    np.testing.assert_allclose(shapes.depth_m, (np.arange(n) + 0.5) * p.water_depth_m / n)
    for j in range(3):
        y = vectors[:n, j] / vectors[np.argmax(np.abs(vectors[:n, j])), j]
        np.testing.assert_allclose(shapes[f"mode_{j + 1}"], y, atol=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["omega_n1_rad_s"] == pytest.approx(float(exact.omega_lateral_rad_s[0]), rel=1e-12)
    assert summary["segments"] == n and summary["modes"] == 3
    with pytest.raises(SystemExit) as exit_:
        main(["riser", str(config), "--modes", "0", "--out", str(tmp_path / "x")])
    assert exit_.value.code == 2 and "--modes" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_the_continuous_beam_reference_and_the_lumped_models_limit(tmp_path):
    # experiments/riser_convergence.py's Galerkin beam: with a negligible EI and no end springs it is the
    # tensioned string, whose first frequency under T(x) = T_top - w x is a Bessel root (an independent
    # oracle); with the riser's EI, the lumped model at 160 segments sits below it by its shear springs'
    # compliance under the tension, -1/2 mean(T)/(kappa G A), to 0.02 percentage points.
    from experiments import riser_convergence as rc

    string = P._replace(youngs_modulus_pa=1e-3, joint_stiffness_nm_rad=0.0)
    exact = tensioned_beam_omega1(string)
    errors = [rc.beam_frequencies(string, e)[0] / exact - 1 for e in (800, 1600)]
    assert abs(errors[1]) < 1e-6 and errors[0] / errors[1] == pytest.approx(4.0, rel=0.05)  # second order (T at
    # each element's mid-point)
    for k_tension in (1.1, 1.6):
        p = P._replace(top_tension_factor=k_tension)
        beam = rc.beam_frequencies(p, 400)[0]
        lumped = float(linear_modes(p, 160).omega_lateral_rad_s[0])
        assert 100 * (lumped / beam - 1) == pytest.approx(rc.shear_compliance_pct(p), abs=0.02)
    assert rc.main(["--quick", "--out", str(tmp_path)]) == 0
    assert {p.name for p in tmp_path.iterdir()} == {"riser_convergence.csv", "riser_convergence.md",
                                                    "riser_convergence.png"}
