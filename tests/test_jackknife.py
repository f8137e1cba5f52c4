"""identification.fitting.jackknife_covariance: the leave-one-record-out standard errors.

Oracles: exact refits of a linear least-squares problem without each record (the linearised
jackknife is exact there), and the coverage of the standard errors over many draws of data
whose records share an error, the case the Gauss-Newton errors miss.
"""

import numpy as np

from identification.fitting import jackknife_covariance


def _design(rng, n_records, per_record, p):
    clusters = np.repeat(np.arange(n_records), per_record)
    jac = np.column_stack([np.ones(clusters.size), rng.normal(size=(clusters.size, p - 1))])
    return jac, clusters


def test_it_equals_the_covariance_of_exact_leave_one_record_out_refits():
    rng = np.random.default_rng(3)
    jac, clusters = _design(rng, 7, 9, 3)
    y = jac @ np.array([1.0, -2.0, 0.5]) + rng.normal(size=clusters.size) + rng.normal(size=7)[clusters]
    theta = np.linalg.lstsq(jac, y, rcond=None)[0]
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


def test_a_parameter_that_one_record_alone_fixes_has_no_finite_jackknife_error():
    rng = np.random.default_rng(2)
    jac, clusters = _design(rng, 4, 10, 2)
    jac = np.column_stack([jac, (clusters == 3).astype(float)])  # only record 3 informs the third
    r = rng.normal(size=clusters.size)
    r -= jac @ np.linalg.lstsq(jac, r, rcond=None)[0]  # residuals orthogonal to J, as at an optimum
    assert np.isinf(jackknife_covariance(jac, r, clusters)).all()
    assert np.isinf(jackknife_covariance(jac[:, :2], r, np.zeros_like(clusters))).all()  # one record
