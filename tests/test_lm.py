"""The fit's Levenberg-Marquardt pass (identification.fitting.levenberg_marquardt), on a model with a closed form."""

import numpy as np
import pytest

from identification.fitting import levenberg_marquardt

T = np.linspace(0.0, 4.0, 40)
TRUTH = np.array([2.0, 0.7, 0.3])  # y = a exp(-b t) + c


def _model(noise_seed=3):
    rng = np.random.default_rng(noise_seed)
    y = TRUTH[0] * np.exp(-TRUTH[1] * T) + TRUTH[2] + rng.normal(0, 0.01, T.size)
    calls = {"full": 0, "cheap": 0, "value": 0}

    def evaluate(z, jacobian):
        a, b, c = np.asarray(z)
        e = np.exp(-b * T)
        r = (a * e + c - y) / 0.01
        if not jacobian:
            calls["value"] += 1
            return r, None, {}
        jac = np.stack([e, -a * T * e, np.ones_like(T)], axis=1) / 0.01
        if jacobian == "cheap":
            calls["cheap"] += 1
            jac[: T.size // 2] = np.nan  # rows the model cannot afford: the Broyden update's
        else:
            calls["full"] += 1
        return r, jac, {"at": np.asarray(z)}

    return evaluate, calls, y


OPTIONS = dict(max_iterations=60, tolerance=1e-10, loss_resolution=1e-6, initial_damping=1e-3, max_step=0.5)


def _optimum(y):
    """The least-squares optimum by plain Gauss-Newton from the truth (converges quadratically here), and its
    1/2 chi^2 and standard errors."""
    z = TRUTH.copy()
    for _ in range(50):
        a, b, c = z
        e = np.exp(-b * T)
        r = (a * e + c - y) / 0.01
        jac = np.stack([e, -a * T * e, np.ones_like(T)], axis=1) / 0.01
        z = z - np.linalg.solve(jac.T @ jac, jac.T @ r)
    assert np.abs(jac.T @ r).max() < 1e-6  # the normal equations hold
    return z, 0.5 * float(r @ r), np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))


@pytest.mark.parametrize("broyden", [False, True])
def test_a_pass_reaches_the_optimum_within_its_stopping_resolution(broyden):
    evaluate, calls, y = _model()
    end = levenberg_marquardt(evaluate, np.array([1.0, 0.3, 0.0]), broyden=broyden, **OPTIONS)
    best, loss, se = _optimum(y)
    assert end.converged, end.reason
    # The rule "predicted gain below 1e-3 in 1/2 chi^2" stops within ~0.05 standard errors.
    assert 0.5 * float(end.r @ end.r) - loss < 2e-3
    assert np.all(np.abs(np.asarray(end.z) - best) < 0.1 * se)


def test_broyden_updates_save_true_jacobians_and_end_on_one():
    evaluate, full_calls, y = _model()
    plain = levenberg_marquardt(evaluate, np.array([1.0, 0.3, 0.0]), **OPTIONS)
    evaluate_b, calls, _ = _model()
    updated = levenberg_marquardt(evaluate_b, np.array([1.0, 0.3, 0.0]), broyden=True, **OPTIONS)
    _, _, se = _optimum(y)
    assert np.all(np.abs(np.asarray(updated.z) - np.asarray(plain.z)) < 0.1 * se)
    assert calls["full"] < full_calls["full"], (calls, full_calls)
    assert calls["cheap"] > 0
    # The pass ends on a true Jacobian at its point: the errors are computed from it.
    _, true_jac, info = evaluate_b(updated.z, True)
    np.testing.assert_array_equal(updated.jac, true_jac)
    np.testing.assert_array_equal(info["at"], np.asarray(updated.z))
    assert np.all(np.isfinite(updated.jac))


def test_without_broyden_the_model_is_never_asked_for_a_cheap_jacobian():
    evaluate, calls, _ = _model()
    levenberg_marquardt(evaluate, np.array([1.0, 0.3, 0.0]), **OPTIONS)
    assert calls["cheap"] == 0 and calls["full"] > 1


def test_the_damping_follows_nielsens_schedule_and_keeps_its_floor():
    import jax.numpy as jnp

    from identification.fitting import scale_by_levenberg_marquardt

    opt = scale_by_levenberg_marquardt(initial_damping=1e-3)
    state = opt.init(jnp.zeros(2))
    g, h = jnp.array([1.0, 2.0]), jnp.array([[2.0, 0.1], [0.1, 3.0]])
    damping = []
    for improved, rho in [(True, None), (False, None), (False, None), (False, None), (True, 1.0), (True, 0.5),
                          (True, 0.9), (False, None)]:
        step, state = opt.update(g, state, hessian=h, improved=improved, gain_ratio=rho)
        damping.append(float(state.damping))
    d0 = 1e-3 / 3
    expected = [d0, 2 * d0, 8 * d0, 64 * d0, 64 * d0 / 3, 64 * d0 / 3 * 1.0, 64 * d0 / 3 * (1 - 0.8**3)]
    expected.append(expected[-1] * 2)  # nu back to 2 after an accepted step
    np.testing.assert_allclose(damping, expected, rtol=1e-12)
    # the step is the damped Gauss-Newton one
    lam = damping[-1]
    np.testing.assert_allclose(step, -np.linalg.solve(np.asarray(h) + lam * np.diag(np.diag(h)), np.asarray(g)),
                               rtol=1e-12)
    for _ in range(40):  # a long run of very good steps: never below the floor
        _, state = opt.update(g, state, hessian=h, improved=True, gain_ratio=1.0)
    assert float(state.damping) == pytest.approx(1e-9)
