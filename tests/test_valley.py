"""The valley search (identification.fitting.valley_search) against an analytic loss with two basins."""

import math

import numpy as np
import pytest

from identification.fitting import FitOptions, valley_search, valley_stderr

FAR = (0.18, -0.45)  # the lower basin, in z of (k_s, R_d), off the end point's


def _basins(k, d):
    """1/2 chi^2 of the tool's residual: a local minimum 5 at (0, 0), the global 1 at FAR."""
    return np.minimum(5.0 + 50.0 * (k**2 + d**2), 1.0 + 50.0 * ((k - FAR[0]) ** 2 + (d - FAR[1]) ** 2))


def _residuals(z):
    """Three parameters (k_s, R_d, epsilon): epsilon's best value moves with the tool (the valley), and
    its residual is stiff, so a grid that holds it at the end's value sees only its cost."""
    k, d, e = z[..., 0], z[..., 1], z[..., 2]
    return np.stack([np.sqrt(2 * _basins(k, d)), 30.0 * (e - (0.1 * k - 0.2 * d))], axis=-1)


def _jacobian(z):
    k, d, _ = z
    r0 = math.sqrt(2 * _basins(k, d))
    near = 5.0 + 50.0 * (k**2 + d**2) <= 1.0 + 50.0 * ((k - FAR[0]) ** 2 + (d - FAR[1]) ** 2)
    gk, gd = (100 * k, 100 * d) if near else (100 * (k - FAR[0]), 100 * (d - FAR[1]))
    return np.array([[gk / r0, gd / r0, 0.0], [-3.0, 6.0, 30.0]])


STEPS = (tuple(math.log(f) for f in FitOptions().valley_stiffness_factors),
         tuple(math.log(f) for f in FitOptions().valley_damping_factors))


def test_the_conditioned_grid_finds_the_lower_basin_that_a_plain_grid_misses():
    z_end = np.zeros(3)
    r_end = _residuals(z_end)
    search = valley_search(lambda deltas: _residuals(z_end + deltas), r_end, _jacobian(z_end), (0, 1), STEPS,
                           margin=1.0)
    assert search.loss_end == pytest.approx(5.0)
    assert search.best >= 0
    best = search.deltas[search.best]
    # the grid point nearest FAR (k_s x1.2, R_d x0.6), epsilon conditioned onto its valley floor exactly
    # (the model is linear in epsilon): 1/2 chi^2 there is the basin's alone
    assert (math.exp(best[0]), math.exp(best[1])) == pytest.approx((1.2, 0.6))
    assert best[2] == pytest.approx(0.1 * best[0] - 0.2 * best[1], abs=1e-12)
    assert search.losses[search.best] == pytest.approx(float(_basins(best[0], best[1])), rel=1e-9)
    assert search.conditioned[search.best]
    # held at the end's epsilon, the same point is worse than the end: the plain grid sees no lower basin
    plain = np.array([best[0], best[1], 0.0])
    assert 0.5 * float(np.sum(_residuals(plain) ** 2)) > search.loss_end
    # every point is the better of its plain and conditioned evaluations
    for delta, loss in zip(search.deltas, search.losses, strict=True):
        assert loss == pytest.approx(0.5 * float(np.sum(_residuals(delta) ** 2)), rel=1e-12)
        plain = np.array([delta[0], delta[1], 0.0])
        assert loss <= 0.5 * float(np.sum(_residuals(plain) ** 2)) + 1e-12


def test_no_candidate_within_the_margin_and_inf_where_a_run_failed():
    z_end = np.array([FAR[0], FAR[1], 0.1 * FAR[0] - 0.2 * FAR[1]])  # already at the global minimum

    def with_a_failure(deltas):
        r = _residuals(z_end + deltas)
        r[0, 0] = np.nan
        return r

    search = valley_search(with_a_failure, _residuals(z_end), _jacobian(z_end), (0, 1), STEPS, margin=1.0)
    assert search.best == -1
    assert search.losses[0] == math.inf and np.isfinite(search.losses[1:]).all()
    # the failed point is not conditioned on its NaN residuals (they would make every offset NaN)
    assert search.deltas[0, 2] == 0.0 and np.isfinite(search.deltas).all()
    # stopped after the plain batch (a time limit): no conditioned points
    stopped = valley_search(lambda deltas: _residuals(z_end + deltas), _residuals(z_end), _jacobian(z_end), (0, 1),
                            STEPS, margin=1.0, stop=lambda: True)
    assert not stopped.conditioned.any() and (stopped.deltas[:, 2] == 0).all()


def test_valley_stderr_is_half_the_largest_offset_over_the_points_the_data_do_not_reject():
    offsets = np.array([[0.2, -0.1, 0.0], [-0.1, 0.4, 0.05], [0.3, 0.3, 0.3], [0.0, 0.0, -0.02]])
    losses = np.array([11.5, 12.9, 13.1, np.inf])
    # within 3 of the final 10.0: the first two; half the largest |offset| per parameter over them
    np.testing.assert_allclose(valley_stderr(offsets, losses, 10.0, 3.0), [0.1, 0.2, 0.025])
    np.testing.assert_allclose(valley_stderr(offsets, losses, 10.0, 2.0), [0.1, 0.05, 0.0])
    np.testing.assert_allclose(valley_stderr(offsets, losses, 10.0, 3.5), [0.15, 0.2, 0.15])
    assert np.isnan(valley_stderr(offsets, losses, 0.0, 2.0)).all()  # no point close: no bound from the grid


@pytest.mark.parametrize("bad", [{"valley_stiffness_factors": (0.9, -1.0)}, {"valley_damping_factors": ("x",)},
                                 {"valley_margin": -1.0}, {"valley_width_loss": float("nan")},
                                 {"valley_stiffness_factors": (1.0,), "valley_damping_factors": (1.0, 1)}])
def test_fit_options_refuse_bad_valley_settings(bad):
    with pytest.raises(ValueError, match="valley"):
        FitOptions(**bad)
