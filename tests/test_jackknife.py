"""identification.fitting.jackknife_covariance: the leave-one-record-out standard errors.

Oracles: exact refits of a linear least-squares problem without each record (the linearised
jackknife is exact there), and the coverage of the standard errors over many draws of data
whose records share an error, the case the Gauss-Newton errors miss.
"""

import numpy as np
import pytest

from identification.fitting import jackknife_covariance


def _design(rng, n_records, per_record, p):
    clusters = np.repeat(np.arange(n_records), per_record)
    jac = np.column_stack([np.ones(clusters.size), rng.normal(size=(clusters.size, p - 1))])
    return jac, clusters


@pytest.mark.parametrize("at_optimum", [True, False])
def test_it_equals_the_covariance_of_exact_leave_one_record_out_refits(at_optimum):
    # Away from the optimum (J^T r != 0: the fit widens some sigmas after it converged, or
    # stops short) the formula must still give the refits' spread about the full refit.
    rng = np.random.default_rng(3)
    jac, clusters = _design(rng, 7, 9, 3)
    y = jac @ np.array([1.0, -2.0, 0.5]) + rng.normal(size=clusters.size) + rng.normal(size=7)[clusters]
    theta = np.linalg.lstsq(jac, y, rcond=None)[0]
    if not at_optimum:
        theta = theta + np.array([0.3, -0.2, 0.1])
    r = jac @ theta - y  # residuals as the fit defines them: model minus data, J = dr/dtheta
    refits = np.array([np.linalg.lstsq(jac[clusters != g], y[clusters != g], rcond=None)[0] for g in range(7)])
    centred = refits - refits.mean(axis=0)
    exact = 6 / 7 * centred.T @ centred
    np.testing.assert_allclose(jackknife_covariance(jac, r, clusters), exact, rtol=1e-10, atol=1e-14)


def test_records_that_share_an_error_are_covered_where_gauss_newton_is_not():
    # 10 records of 50 residuals; each record carries one shared error (sd 0.4) beside
    # independent noise (sd 1): the intercept's true variance is ~9x what Gauss-Newton says.
    rng = np.random.default_rng(11)
    truth = np.array([0.0, 1.0])
    covered_gn = covered = 0
    draws = 300
    for _ in range(draws):
        jac, clusters = _design(rng, 10, 50, 2)
        y = jac @ truth + rng.normal(size=clusters.size) + 0.4 * rng.normal(size=10)[clusters]
        theta = np.linalg.lstsq(jac, y, rcond=None)[0]
        r = jac @ theta - y
        s2 = r @ r / (r.size - 2)
        var_gn = np.diag(s2 * np.linalg.inv(jac.T @ jac))
        var = np.maximum(var_gn, np.diag(jackknife_covariance(jac, r, clusters)))
        covered_gn += abs(theta[0] - truth[0]) <= 2 * np.sqrt(var_gn[0])
        covered += abs(theta[0] - truth[0]) <= 2 * np.sqrt(var[0])
    assert covered_gn / draws < 0.6, covered_gn / draws
    assert covered / draws > 0.88, covered / draws


def test_independent_residuals_keep_about_the_gauss_newton_errors():
    rng = np.random.default_rng(5)
    ratios = []
    for _ in range(50):
        jac, clusters = _design(rng, 12, 40, 2)
        y = jac @ np.array([0.5, -1.0]) + rng.normal(size=clusters.size)
        theta = np.linalg.lstsq(jac, y, rcond=None)[0]
        r = jac @ theta - y
        var_gn = np.diag(r @ r / (r.size - 2) * np.linalg.inv(jac.T @ jac))
        ratios.append(np.diag(jackknife_covariance(jac, r, clusters)) / var_gn)
    assert 0.7 < np.median(ratios) < 1.4, np.median(ratios, axis=0)


def test_a_parameter_that_one_record_alone_fixes_has_no_finite_jackknife_error_and_only_it():
    rng = np.random.default_rng(2)
    jac, clusters = _design(rng, 4, 10, 2)
    jac = np.column_stack([jac, (clusters == 3).astype(float)])  # only record 3 informs the third
    y = rng.normal(size=clusters.size)
    r = jac @ np.linalg.lstsq(jac, y, rcond=None)[0] - y
    var = np.diag(jackknife_covariance(jac, r, clusters))
    assert np.isinf(var[2]) and np.isfinite(var[:2]).all() and (var[:2] > 0).all(), var
    # The other two are the jackknife of the records that inform them: record 3's rows fit its
    # own offset exactly, so they are the refits of records 0-2 with 3 kept.
    refits = []
    for g in range(4):
        keep = clusters != g
        cols = [0, 1] if g == 3 else [0, 1, 2]
        refits.append(np.linalg.lstsq(jac[keep][:, cols], y[keep], rcond=None)[0][:2])
    centred = np.array(refits) - np.mean(refits, axis=0)
    np.testing.assert_allclose(var[:2], np.diag(3 / 4 * centred.T @ centred), rtol=1e-8)


def test_too_few_records_give_no_jackknife():
    rng = np.random.default_rng(1)
    jac, clusters = _design(rng, 2, 10, 2)
    r = rng.normal(size=clusters.size)
    assert np.isnan(jackknife_covariance(jac, r, clusters)).all()
