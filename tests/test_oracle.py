"""drilljax against the independent NumPy oracle of the thesis algorithm (tests/oracle.py).

The oracle keeps the full time history and interpolates U at theta - 2 pi/n inside the
Euler step where the bit passed that angle (the thesis's interp1 pair). drilljax keeps one
sector in K angular cells and interpolates between cell boundaries. With the same Euler
steps, the only difference is that interpolation: linear, so O(h^2) in the cell width
h = 2 pi/(n K). Each tolerance below is about 3x the difference measured at the default
K = 1024, and ``test_difference_is_second_order_in_cell_width`` shows the difference
falling 16x per 4x finer cells, i.e. it is the interpolation, not a modelling difference.
"""

import numpy as np
import pytest
from helpers import preset_config
from oracle import oracle_simulate

from drilljax import simulate


def _both(config, semantics="delay"):
    # The oracle is explicit Euler: compare it with drilljax's explicit Euler (the lab
    # presets default to imex-switch, checked against the dt -> 0 reference elsewhere).
    config = config.replace({"contact.depth_of_cut": semantics, "numerics.method": "euler"})
    s = config.settings
    p = config.params._asdict()
    ours = simulate(config.params, s)
    ref = oracle_simulate(s.variant, p, dt=s.dt_s, n_steps=s.n_steps, perturbation=p["perturbation"],
                          start=s.start, semantics=semantics, blades=s.blades, tool_none=s.rigid_coupling,
                          save_every=s.save_every, backward="any-pass")
    return ours, ref


def _max_error(ours, ref, key):
    return float(np.max(np.abs(np.asarray(getattr(ours, key)) - ref[key])))


@pytest.mark.slow
def test_table41_sim2_20s_matches_oracle():
    # Measured at K = 1024: 3.0e-9 rad/s, 2.5e-10 m/s, 5.5e-12 m.
    ours, ref = _both(preset_config("table4.1-sim2", numerics__duration_s=20.0))
    assert _max_error(ours, ref, "omega") < 1e-8
    assert _max_error(ours, ref, "v") < 1e-9
    assert _max_error(ours, ref, "u") < 2e-11
    assert _max_error(ours, ref, "depth_of_cut") < 2e-10
    np.testing.assert_allclose(np.asarray(ours.t), ref["t"], rtol=0, atol=1e-12)


def test_lab_single_strong_1500n_2s_matches_oracle():
    # Measured at K = 1024: 3.5e-5 rad/s (of 24.9), 7.8e-6 m/s (of 2.9e-3), 1.5e-8 m.
    # The lab case is axially unstable (the 1 % kick grows), which amplifies the O(h^2)
    # interpolation difference; it still falls 16x per 4x cells (see below).
    ours, ref = _both(preset_config("lab-single-strong", operation__applied_weight_n=1500.0,
                                    numerics__duration_s=2.0))
    assert _max_error(ours, ref, "omega") < 1e-4
    assert _max_error(ours, ref, "v") < 2.5e-5
    assert _max_error(ours, ref, "u") < 5e-8


def test_difference_is_second_order_in_cell_width():
    errors = []
    for cells in (256, 1024):
        cfg = preset_config("lab-single-strong", operation__applied_weight_n=1500.0, numerics__duration_s=1.0,
                            numerics__history_cells=cells)
        ours, ref = _both(cfg)
        errors.append(_max_error(ours, ref, "v"))
    assert errors[1] < errors[0] / 10  # 4x finer cells: 16x smaller for a second-order error


@pytest.mark.parametrize("semantics", ["surface", "delay"])
def test_bit_bounce_and_stick_onset_match_oracle(semantics):
    # Table 4.1 base at Omega_o = 10 rad/s: the first stick and the first bounces occur before
    # 1.5 s. Compare the onset only: the regime is chaotic, so later trajectories separate.
    cfg = preset_config("table4.1-sim2", operation__omega_rad_s=10.0, numerics__duration_s=1.5)
    ours, ref = _both(cfg, semantics)
    assert _max_error(ours, ref, "omega") < 1e-3 * 10.0
    assert np.min(ref["depth_of_cut"]) < 0  # the window really contains bit-bounce


def test_rest_start_matches_oracle():
    # Field string from rest: the bit sticks until the spring winds up, d is held at d0 for
    # the first sector (Appendix A), then the history takes over. While stuck, explicit Euler
    # chatters through the c1 = -2e5 sigmoid of Omega (dt |c1| eps a^2 d0/8 / J = 16 > 2: the
    # step is unstable there, the iteration stays bounded by the sigmoid's saturation), so
    # round-off differences grow during the stick and pointwise comparison is meaningless.
    # Compare what the chatter cannot move: the breakaway times and the drilling that follows.
    cfg = preset_config("table4.1-sim2", numerics__start="rest", numerics__duration_s=3.0,
                        numerics__save_every=10)
    ours, ref = _both(cfg)
    t = ref["t"]
    theta = np.asarray(ours.theta)
    assert np.max(theta) > 2 * np.pi / 6  # the history was used
    for angle in (0.01, 0.1, 1.0, 3.0):  # measured: equal to within 3e-4 s
        assert abs(t[np.argmax(theta > angle)] - t[np.argmax(ref["theta"] > angle)]) < 1e-3
    late = t > 1.5  # measured: ROP within 0.05 %, mean Omega within 0.04 %
    rop, rop_ref = (np.polyfit(t[late], u[late], 1)[0] for u in (np.asarray(ours.u), ref["u"]))
    assert abs(rop / rop_ref - 1) < 2e-3
    assert abs(np.asarray(ours.omega)[late].mean() / ref["omega"][late].mean() - 1) < 2e-3
