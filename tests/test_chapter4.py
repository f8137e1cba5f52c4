"""Thesis Chapter 4 (and Fig. 5.17), qualitatively, on the Table 4.1 base and the lab rig."""

import numpy as np
import pytest
from helpers import preset_config

from drilljax import axial_vibration, dominant_frequency, simulate


def _amplitude(tr, omega0, start, stop):
    t, omega = np.asarray(tr.t), np.asarray(tr.omega)
    m = (t >= start) & (t < stop)
    return (omega[m].max() - omega[m].min()) / (2 * omega0)


def test_sim2_oscillation_stays_near_its_kick_while_sim3_grows():
    # Fig. 4.2: 21.28 rad/s holds the 1 % start; 19.15 rad/s amplifies it.
    # Measured over 30 s: sim 2 0.8-1.0 % throughout; sim 3 1.0 % -> 6.3 %.
    sim2 = preset_config("table4.1-sim2", numerics__duration_s=30.0)
    sim3 = preset_config("table4.1-sim3", numerics__duration_s=30.0)
    a2, a3 = simulate(sim2.params, sim2.settings), simulate(sim3.params, sim3.settings)
    assert _amplitude(a2, 21.28, 0, 2) == pytest.approx(0.01, rel=0.1)
    assert _amplitude(a2, 21.28, 28, 30) < 0.012
    assert _amplitude(a3, 19.15, 28, 30) > 4 * _amplitude(a3, 19.15, 0, 2)


@pytest.mark.parametrize("semantics", ["surface", "delay"])
def test_low_speed_reaches_stick_slip(semantics):
    cfg = preset_config("table4.1-sim2", operation__omega_rad_s=10.0, numerics__duration_s=30.0,
                        contact__depth_of_cut=semantics)
    s = simulate(cfg.params, cfg.settings).summary
    assert float(s.stick_fraction) > 0.01
    assert float(s.first_stick_time_s) < 20.0
    assert float(s.stick_slip_severity) > 1.0


def test_surface_stick_slip_is_physical_and_delay_is_not():
    # SPEC §2: with "surface" the bit never climbs out of its hole; with "delay" a blade
    # "cuts" rock that an earlier blade already removed after every bounce and the mean
    # ROP goes negative. Measured: surface ROP +0.0171 m/s, Omega in [-0.004, 29.5] rad/s;
    # delay ROP -0.0125 m/s.
    base = preset_config("table4.1-sim2", operation__omega_rad_s=10.0, numerics__duration_s=30.0)
    surface = simulate(base.params, base.settings).summary
    delay_cfg = base.replace({"contact.depth_of_cut": "delay"})
    delay = simulate(delay_cfg.params, delay_cfg.settings).summary
    assert float(surface.omega_min_rad_s) >= -0.1
    assert float(surface.rop_m_s) > 0.005
    assert float(delay.rop_m_s) < 0


def test_larger_wearflat_lowers_rop():
    # Table 4.3 trend (l_n = 0, 3.6, 10.1 mm per cutter; l = 6 l_n).
    rops = []
    for ln in (1e-6, 3.6e-3, 10.1e-3):
        cfg = preset_config("table4.1-sim3", bit__wearflat_length_m=6 * ln, numerics__duration_s=20.0)
        rops.append(float(simulate(cfg.params, cfg.settings).summary.rop_m_s))
    assert rops[0] > rops[1] > rops[2] > 0


@pytest.mark.parametrize("preset", ["lab-single-strong", "lab-double-strong"])
def test_compliant_tool_axial_vibration_peaks_at_n_omega(preset):
    # Fig. 5.17a-b: the detrended axial vibration (eq. 5.6) peaks at n Omega_o (2x for two cutters).
    # Measured: 7.75 Hz against n Omega_o/2 pi = 7.92 Hz, with harmonics at 15.5 and 23.25 Hz.
    # The regenerative (delay) mode runs 2 % below the blade-passing frequency; the thesis
    # resolved its spectra to 0.2 Hz (section 5.4.2), so it could not have told them apart.
    cfg = preset_config(preset, numerics__duration_s=10.0, numerics__save_every=10)
    tr = simulate(cfg.params, cfg.settings)
    t, u = np.asarray(tr.t), np.asarray(tr.u)
    window = t >= 2.0  # 8 s: 0.125 Hz resolution
    peak = dominant_frequency(axial_vibration(t[window], u[window]), 10 * cfg.dt_s, min_hz=1.0)
    expected = cfg.settings.blades * cfg.params.omega_rad_s / (2 * np.pi)
    assert abs(peak - expected) < 0.2


@pytest.mark.parametrize(
    "preset, overrides",
    [
        ("table4.1-sim3", {"numerics__duration_s": 30.0, "numerics__dt_s": 5e-6}),
        ("lab-single-strong", {"numerics__duration_s": 4.0}),
        ("lab-double-strong", {"numerics__duration_s": 4.0, "operation__applied_weight_n": 1500.0}),
    ],
)
def test_default_history_cells_converged_within_1_percent_of_4x_finer(preset, overrides):
    # Measured (K = 1024 vs 4096): ROP, TOB, WOB, Omega min/max differ by < 1e-4 relative;
    # the stick-slip severity (a small difference of extremes) by < 0.6 %. Variant 1 runs at
    # dt = 5e-6 here because 4096 cells are too narrow for dt = 1e-5 (config refuses it).
    a = preset_config(preset, **overrides)
    b = a.replace({"numerics.history_cells": 4 * a.settings.history_cells})
    sa, sb = (simulate(c.params, c.settings).summary for c in (a, b))
    for key in ("rop_m_s", "tob_nm", "wob_n", "omega_min_rad_s", "omega_max_rad_s", "stick_slip_severity"):
        assert abs(float(getattr(sa, key)) / float(getattr(sb, key)) - 1) < 0.01, key
