"""Drop tests fall under the rig's own weights, never the drilling load (SPEC §5, issue 11 item 1).

W_top = ``rig.weight_top_n`` (Table 5.1's WOB_TOP, 362.47 N) or a drop manifest's
``weight_n``; W_bot = ``rig.weight_bottom_n``; ``operation.applied_weight_n`` and the
pump (F_hyd) play no part.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import preset_config

from drilljax import _lab_rig as lab_rig
from drilljax import simulate_drop
from identification.data import load_drop_tests
from identification.fitting import FitOptions, FitProblem, drop_weight_n, fit

DT = 1e-5


def drop(params, kind, duration, rigid=False, save_every=100):
    t, x = simulate_drop(params, kind=kind, dt_s=DT, n_steps=round(duration / DT), save_every=save_every,
                         rigid_coupling=rigid)
    return np.asarray(t), np.asarray(x)


def terminal_speed(t, x):
    n = max(5, t.size // 10)
    return float(np.polyfit(t[-n:], x[-n:], 1)[0])


def test_the_lab_presets_carry_table_5_1_head_weight():
    for tool in ("rigid", "single-strong", "double-strong", "none"):
        cfg = preset_config(f"lab-{tool}")
        assert cfg.get("rig.weight_top_n") == 362.47
        assert cfg.params.weight_top_n == 362.47
        # Drilling still uses the total applied weight minus W_bot.
        assert float(lab_rig.top_weight_n(cfg.params)) == pytest.approx(1894.302 - 84.06)
    assert "weight_top_n = 362.47  # N" in preset_config("lab-rigid").to_toml()


@pytest.mark.parametrize("applied", [446.53, 1894.302, 3000.0])
def test_head_drop_terminal_speed_is_the_rig_weight_over_rack_pinion(applied):
    # 3 s: 14 time constants M_top/R_rp (0.22 s).
    cfg = preset_config("lab-single-strong", operation__applied_weight_n=applied)
    p = cfg.params
    t, x = drop(p, "head", 3.0)
    assert terminal_speed(t, x) == pytest.approx(362.47 / p.rack_pinion_ns_m, rel=1e-4)
    reference = drop(preset_config("lab-single-strong").params, "head", 3.0)[1]
    np.testing.assert_array_equal(x, reference)  # applied_weight_n plays no part


def test_rig_weight_top_n_sets_the_head_drop():
    cfg = preset_config("lab-single-strong", rig__weight_top_n=500.0)
    t, x = drop(cfg.params, "head", 3.0)
    assert terminal_speed(t, x) == pytest.approx(500.0 / cfg.params.rack_pinion_ns_m, rel=1e-4)


@pytest.mark.parametrize("tool", ["single-strong", "none"])
def test_string_drop_falls_under_both_rig_weights_with_the_pump_off(tool):
    # The string drop: W_top + W_bot against R_rp + R_seal; neither the drilling load nor
    # the hydraulic force (pump off) enters. 0.6 s: 12 time constants (M_top + M_bot)/(R_rp + R_seal).
    cfg = preset_config(f"lab-{tool}")
    rigid = cfg.settings.rigid_coupling
    p = cfg.params
    t, x = drop(p, "string", 0.6, rigid)
    speed = (p.weight_top_n + p.weight_bottom_n) / (p.rack_pinion_ns_m + p.seal_ns_m)
    assert terminal_speed(t, x) == pytest.approx(speed, rel=1e-3)
    other = p._replace(applied_weight_n=3000.0, bhp_psi=300.0, flow_gpm=40.0)
    np.testing.assert_array_equal(drop(other, "string", 0.6, rigid)[1], x)


def test_drops_are_differentiable_in_the_rig_weight():
    # A head drop from rest is linear in W_top: d x(t)/d W_top = x(t)/W_top.
    p = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), preset_config("lab-single-strong").params)

    def end(w, kind):
        return simulate_drop(p._replace(weight_top_n=w), kind=kind, dt_s=DT, n_steps=20_000, save_every=100)[1][-1]

    w = jnp.asarray(362.47)
    assert float(jax.grad(end)(w, "head")) == pytest.approx(float(end(w, "head")) / 362.47, rel=1e-9)
    assert float(jax.grad(end)(w, "string")) > 0


def test_derivatives_top_weight_keyword():
    p = preset_config("lab-single-strong").params
    state = lab_rig.LabRigState(*(jnp.asarray(0.0) for _ in range(7)))
    zero = jnp.asarray(0.0)
    default = lab_rig.derivatives(p, state, zero, zero, hydraulic_force=0.0)
    assert float(default.v_top) == pytest.approx((1894.302 - 84.06) / p.mass_top_kg)  # drilling: unchanged
    dropped = lab_rig.derivatives(p, state, zero, zero, hydraulic_force=0.0, top_weight=p.weight_top_n)
    assert float(dropped.v_top) == pytest.approx(362.47 / p.mass_top_kg)
    assert float(dropped.v) == float(default.v)  # the bottom mass sees W_bot only
    one_mass = lab_rig.derivatives(p, state, zero, zero, True, hydraulic_force=0.0, top_weight=p.weight_top_n)
    assert float(one_mass.v) == pytest.approx((362.47 + 84.06) / (p.mass_top_kg + p.mass_bottom_kg))


# ------------------------------------------------------------------ the manifest's weight_n in the fit


def _write_drops(folder, curves, weights):
    """A drop manifest with (kind, t, x) curves; ``weights`` None: no weight_n column."""
    rows = ["test_id,file,kind" + ("" if weights is None else ",weight_n")]
    for j, (kind, t, x) in enumerate(curves):
        name = f"drop_{j}.csv"
        lines = "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, x, strict=True))
        (folder / name).write_text("time_s,position_m\n" + lines)
        rows.append(f"D{j},{name},{kind}" + ("" if weights is None else f",{weights[j]!r}"))
    path = folder / ("drops.csv" if weights is None else "drops_weighted.csv")
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def weighted_drops(tmp_path_factory):
    """Noise-free drops of a rig with R_rp = 190, R_seal = 700, under 362.47 N and under 600 N."""
    folder = tmp_path_factory.mktemp("drops")
    true = preset_config("lab-double-strong", rig__rack_pinion_ns_m=190.0, rig__seal_ns_m=700.0)
    weights = [362.47, 600.0, 362.47, 600.0]
    curves = []
    for kind, w in zip(("head", "head", "string", "string"), weights, strict=True):
        t, x = drop(true.params._replace(weight_top_n=w), kind, 0.3)  # under the loader's 1 m span
        curves.append((kind, t, x))
    return folder, true, curves, weights


def test_a_manifest_weight_changes_the_drop(weighted_drops):
    folder, true, curves, _ = weighted_drops
    head = [curves[0]]
    plain = load_drop_tests(_write_drops(folder, head, None))
    heavy = load_drop_tests(_write_drops(folder, head, [600.0]))
    assert plain[0].weight_n is None and heavy[0].weight_n == 600.0
    assert drop_weight_n(plain[0], true.params) == 362.47 and drop_weight_n(heavy[0], true.params) == 600.0
    free = ("rack_pinion_ns_m",)
    start = {"rack_pinion_ns_m": 190.0}
    sims = []
    for drops in (plain, heavy):
        problem = FitProblem(true, None, drops, free, FitOptions(), start)
        sim, _ = problem.drop(problem.drop_data[0], jnp.zeros(1), jacobian=False)
        sims.append(sim)
    np.testing.assert_allclose(sims[0], problem.drop_data[0]["measured"], rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(sims[1], sims[0] * 600.0 / 362.47, rtol=1e-9, atol=1e-15)  # linear in W_top


def test_the_fit_uses_each_drops_weight(weighted_drops):
    folder, true, curves, weights = weighted_drops
    nominal = preset_config("lab-double-strong")  # R_rp 170, R_seal 750; drilling load 1894.302 N
    drops = load_drop_tests(_write_drops(folder, curves, weights))
    assert [d.weight_n for d in drops] == weights
    result = fit(nominal, None, drops, progress=False)
    assert result.free == ("rack_pinion_ns_m", "seal_ns_m")
    for name in result.free:
        assert result.parameters[name]["value"] == pytest.approx(getattr(true.params, name), rel=1e-3), name
    assert [row["weight_n"] for row in result.drops] == weights
    # The same files without the column: the 600 N drops are taken at 362.47 N and R_rp comes out wrong.
    unweighted = load_drop_tests(_write_drops(folder, curves, None))
    wrong = fit(nominal, None, unweighted, progress=False)
    assert abs(wrong.parameters["rack_pinion_ns_m"]["value"] / 190.0 - 1) > 0.05
