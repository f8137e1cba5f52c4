"""The key simulator checks run three ways: eagerly, under ``jax.jit`` and under ``jax.vmap``.

An eager ``simulate`` runs three compiled stages; under ``jit`` the whole run is one program,
and under ``vmap`` every array carries a batch axis. Each way must hold the exact steady state,
agree with the independent NumPy oracle as closely as the eager run does, and give the same
window means to round-off. Public API only.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import preset_config
from oracle import oracle_simulate

import drilljax

MODES = ("eager", "jit", "vmap")


def _run(mode, params, settings):
    """One trajectory of ``params`` by ``mode``; the vmapped one as member 1 of a batch of 2."""
    if mode == "eager":
        return drilljax.simulate(params, settings)
    run = lambda p: drilljax.simulate(p, settings, check=False)  # noqa: E731  (faults read below)
    if mode == "jit":
        out = jax.jit(run)(params)
    else:
        other = params._replace(perturbation=params.perturbation + 1e-3)  # a different member 0
        batch = jax.tree_util.tree_map(lambda a, b: jnp.stack([jnp.asarray(a), jnp.asarray(b)]), other, params)
        out = jax.tree_util.tree_map(lambda x: x[1], jax.vmap(run)(batch))
    assert int(out.fault.step) < 0
    return out


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("preset", ["table4.1-sim2", "lab-single-strong"])
def test_the_steady_state_is_exact_every_way(mode, preset):
    cfg = preset_config(preset, numerics__perturbation=0.0, numerics__duration_s=0.1, numerics__save_every=10)
    tr = _run(mode, cfg.params, cfg.settings)
    d = np.asarray(tr.depth_of_cut)
    assert np.abs(d / d[0] - 1).max() < 1e-12
    assert np.abs(np.asarray(tr.omega) / cfg.params.omega_rad_s - 1).max() < 1e-12
    assert float(tr.summary.stick_slip_severity) < 1e-10


@pytest.mark.parametrize("mode", MODES)
def test_the_lab_rig_agrees_with_the_numpy_oracle_every_way(mode):
    # The eager tolerances of tests/test_oracle.py (explicit Euler on both sides, 1500 N, 2 s).
    cfg = preset_config("lab-single-strong", operation__applied_weight_n=1500.0, numerics__duration_s=2.0,
                        contact__depth_of_cut="delay", numerics__method="euler")
    s, p = cfg.settings, cfg.params._asdict()
    ours = _run(mode, cfg.params, s)
    ref = oracle_simulate(s.variant, p, dt=s.dt_s, n_steps=s.n_steps, perturbation=p["perturbation"],
                          start=s.start, semantics="delay", blades=s.blades, tool_none=s.rigid_coupling,
                          save_every=s.save_every, backward="any-pass")
    for key, tol in (("omega", 1e-4), ("v", 2.5e-5), ("u", 5e-8)):
        assert float(np.max(np.abs(np.asarray(getattr(ours, key)) - ref[key]))) < tol, key


@pytest.mark.parametrize("preset", ["table4.1-sim3", "lab-double-strong"])
def test_window_means_agree_every_way_to_round_off(preset):
    cfg = preset_config(preset, numerics__duration_s=1.0)
    summaries = {mode: _run(mode, cfg.params, cfg.settings).summary for mode in MODES}
    for mode in ("jit", "vmap"):
        for name in ("rop_m_s", "wob_n", "tob_nm", "stick_slip_severity"):
            eager, other = float(getattr(summaries["eager"], name)), float(getattr(summaries[mode], name))
            assert other == pytest.approx(eager, rel=1e-9), (mode, name)
