"""Property tests of the bit-rock law (eq. 3.3-3.11) and its static relations (eq. 5.1-5.4)."""

import jax.numpy as jnp
import numpy as np
from helpers import preset_config
from hypothesis import given, settings
from hypothesis import strategies as st

import drilljax  # noqa: F401  (float64)
from drilljax import FieldStringParams
from drilljax._bit_rock import (
    backward_rotation_factor,
    bit_rock_forces,
    bit_rock_split,
    contact_sigmoid,
    friction_line,
    parameters_from_lines,
    specific_energy,
    static_lines,
)

C1, C2, C3, C4 = -2e5, -1.5, 7e4, 2.0

rock = st.fixed_dictionaries(
    {
        "epsilon_pa": st.floats(1e6, 1e9),
        "zeta": st.floats(0.3, 2.0),
        "sigma_pa": st.floats(1e5, 1e8),
        "gamma_mu": st.floats(0.01, 3.0),
        "radius_m": st.floats(0.005, 0.3),
        "wearflat_length_m": st.floats(1e-4, 0.05),
    }
)
finite = st.floats(-1e3, 1e3, allow_nan=False)


def _params(r):
    return FieldStringParams(**r, c1=C1, c2=C2, c3=C3, c4=C4, omega_rad_s=20.0, wob_n=1e4, mass_kg=1.0,
                             inertia_kgm2=1.0, torsional_stiffness_nm_rad=1.0, perturbation=0.0)


@given(finite)
def test_sigmoid_is_bounded_and_never_overflows(x):
    s = float(contact_sigmoid(jnp.float64(x), C1, C2))
    assert 0.0 <= s <= 1.0 and np.isfinite(s)
    # Reference formula where it does not overflow.
    z = C1 * x + C2
    if abs(z) < 700:
        assert np.isclose(s, 1.0 / (1.0 + np.exp(z)), rtol=1e-12, atol=1e-300)


@given(st.floats(-1e-2, 1e-2), st.floats(-1e-2, 1e-2))
def test_sigmoid_is_monotone_increasing(x, y):
    lo, hi = sorted((x, y))
    assert float(contact_sigmoid(lo, C1, C2)) <= float(contact_sigmoid(hi, C1, C2))


def test_sigmoid_values_at_thesis_constants():
    # S(0) = 1/(1 + e^-1.5): contact is still 82 % "on" at exactly zero velocity.
    assert np.isclose(float(contact_sigmoid(0.0, C1, C2)), 1 / (1 + np.exp(-1.5)))
    assert float(contact_sigmoid(1e-3, C1, C2)) == 1.0
    assert float(contact_sigmoid(-1e-3, C1, C2)) < 1e-80
    assert np.isclose(float(backward_rotation_factor(0.0, C3, C4)), np.tanh(2.0))
    assert float(backward_rotation_factor(-1.0, C3, C4)) == -1.0


@given(rock, st.floats(5e-4, 1e-2), st.floats(0.5, 100.0), st.floats(5e-4, 1.0))
@settings(max_examples=60)
def test_full_contact_limit_is_the_static_lines(r, d, omega, v):
    p = _params(r)
    wob, tob = bit_rock_forces(p, d, omega, v)
    lines = static_lines(p)
    assert np.isclose(float(wob), lines.m1 * d + lines.b1, rtol=1e-10)
    assert np.isclose(float(tob), lines.m2 * d + lines.b2, rtol=1e-10)


@given(rock, st.floats(-1.0, 1.0), st.floats(-1e3, 1e3), st.floats(-10.0, 10.0))
@settings(max_examples=80)
def test_forces_are_finite_and_contact_cases_hold(r, d, omega, v):
    p = _params(r)
    wob, tob = (float(x) for x in bit_rock_forces(p, d, omega, v))
    assert np.isfinite(wob) and np.isfinite(tob)
    if d < -1e-3:  # bit-bounce: no contact at all (case 2)
        assert abs(wob) < 1e-30 and abs(tob) < 1e-30
    if v < -1e-3 and omega < -1e-3:  # wearflat off and cutter face off: nothing left
        assert abs(wob) < 1e-30 and abs(tob) < 1e-30
    if d > 1e-3 and v > 1e-3 and omega < -1e-3:  # backward rotation: friction torque reverses (case 3)
        assert tob < 0 and wob > 0


@given(rock)
@settings(max_examples=60)
def test_regression_inverts_static_lines(r):
    p = _params(r)
    back = parameters_from_lines(static_lines(p), r["radius_m"], r["wearflat_length_m"])
    for key in ("epsilon_pa", "zeta", "sigma_pa", "gamma_mu"):
        assert np.isclose(float(back[key]), r[key], rtol=1e-12)


@given(rock, st.floats(5e-4, 1e-2))
@settings(max_examples=60)
def test_es_diagram_identity(r, d):
    # Full contact: E = E0 + gamma_mu S with E0 = (1 - beta) eps, beta = gamma_mu zeta (eq. 2.9-2.14).
    p = _params(r)
    wob, tob = bit_rock_forces(p, d, 20.0, 0.1)
    e, s = specific_energy(wob, tob, d, r["radius_m"])
    e0, beta = friction_line(p)
    assert np.isclose(float(e), float(e0) + r["gamma_mu"] * float(s), rtol=1e-9)
    assert np.isclose(float(beta), r["gamma_mu"] * r["zeta"])


def test_the_split_recombines_to_the_bit_rock_law():
    p = preset_config("lab-single-strong").params
    d = jnp.array([-1e-5, 0.0, 2e-6, 4e-4])
    omega = jnp.array([-0.5, 0.0, 3.0, 30.0])
    v = jnp.array([-2e-5, 1e-6, 0.0, 3e-3])
    (a_w, a_t), (b_w, b_t) = bit_rock_split(p, d, omega, v)
    s = contact_sigmoid(v, p.c1, p.c2)
    wob, tob = bit_rock_forces(p, d, omega, v)
    np.testing.assert_allclose(a_w + s * b_w, wob, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(a_t + s * b_t, tob, rtol=1e-14, atol=1e-12)
