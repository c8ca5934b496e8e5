"""FFNN NARX (thesis §8.2.5.2.1): LM with an exact Jacobian, on a known ARX system."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from baselines import ffnn
from baselines.ffnn import FFNNNARX
from gepwb.data import DataError
from gepwb.dynamic_model import evaluate
from gepwb.errors import GepwbError, ModelError


def dynamic_scores(model, u, y):
    """The one-step and free-run score blocks of gepwb.dynamic_model.evaluate."""
    return evaluate(model, u, y)["scores"]


def arx_record(n: int, seed: int, noise: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.2 u(t-2), multi-level held input.

    Poles at |z| = sqrt(0.7) (stable); DC gain 0.7 / 0.2 = 3.5. Measurement noise ``noise``.
    """
    rng = np.random.default_rng(seed)
    u = np.empty(n)
    t = 0
    while t < n:
        hold = int(rng.integers(3, 15))
        u[t : t + hold] = rng.uniform(-1.0, 1.0)
        t += hold
    y = np.zeros(n)
    for k in range(2, n):
        y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + 0.5 * u[k - 1] + 0.2 * u[k - 2]
    return u, y + noise * rng.standard_normal(n)


@pytest.fixture(scope="module")
def records():
    return arx_record(800, seed=1), arx_record(600, seed=2)


@pytest.fixture(scope="module")
def fitted(records):
    (u, y), _ = records
    return FFNNNARX(focus="prediction", max_nfev=100, n_restarts=2, random_state=3).fit(u, y)


def test_analytic_jacobian_matches_central_differences():
    rng = np.random.default_rng(0)
    n_in, hidden = 5, 4
    x = rng.standard_normal((30, n_in))
    theta = rng.standard_normal(hidden * (n_in + 2) + 1)
    jac = ffnn.jacobian(theta, x, hidden)
    h = 1e-6
    fd = np.empty_like(jac)
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e[k] = h
        up, down = ffnn.forward(theta + e, x, hidden)[0], ffnn.forward(theta - e, x, hidden)[0]
        fd[:, k] = (up - down) / (2 * h)
    assert jac.shape == (30, theta.size)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-8)


def test_free_run_on_known_arx_system(records, fitted):
    _, (uv, yv) = records
    sc = dynamic_scores(fitted, uv, yv)
    assert sc["free_run"]["R"] > 0.999
    assert sc["one_step"]["R"] > 0.999
    assert not sc["free_run"]["diverged"]
    # the noise floor is 1e-6 (noise std 1e-3); the model gets near it, far below var(y)
    assert sc["one_step"]["MSE"] < 1e-4 * np.var(yv)


def test_predict_and_simulate_follow_the_lag_convention(records, fitted):
    _, (uv, yv) = records
    one = fitted.predict(uv, yv)
    sim = fitted.simulate(uv, yv[: fitted.max_lag_])
    assert fitted.max_lag_ == 4
    assert one.shape == sim.shape == yv.shape
    np.testing.assert_array_equal(one[:4], yv[:4])
    np.testing.assert_array_equal(sim[:4], yv[:4])


def test_same_seed_same_model_other_seed_other_weights(records):
    (u, y), _ = records
    u, y = u[:300], y[:300]
    a = FFNNNARX(focus="prediction", hidden=3, max_nfev=30, n_restarts=2, random_state=7).fit(u, y)
    b = FFNNNARX(focus="prediction", hidden=3, max_nfev=30, n_restarts=2, random_state=7).fit(u, y)
    c = FFNNNARX(focus="prediction", hidden=3, max_nfev=30, n_restarts=2, random_state=8).fit(u, y)
    np.testing.assert_array_equal(a.theta_, b.theta_)
    assert not np.array_equal(a.theta_, c.theta_)


def test_best_restart_is_kept(records):
    (u, y), _ = records
    m = FFNNNARX(focus="prediction", hidden=3, max_nfev=20, n_restarts=3,
                 random_state=1).fit(u[:300], y[:300])
    assert m.train_mse_scaled_ == min(m.restart_mse_scaled_)


def threshold_model(bound: float) -> FFNNNARX:
    """A 2-input, 1-unit net: output 0 while u(t-1) < 0.5, 2e6 once u(t-1) > 0.5."""
    return FFNNNARX.from_parameters_dict({
        "na": 1, "nb": 1, "nk": 1, "hidden": 1,
        "x_mean": [0.0, 0.0], "x_scale": [1.0, 1.0], "y_mean": 0.0, "y_scale": 1.0,
        "W1": [[0.0, 100.0]], "b1": [-50.0], "w2": [1e6], "b2": 1e6,
        "divergence_bound": bound,
    })


def test_divergence_gives_nan_from_the_diverging_sample_on():
    u = np.zeros(60)
    u[37:] = 1.0  # u(t-1) > 0.5 first at t = 38
    m = threshold_model(bound=1e3)
    sim = m.simulate(u, [0.25])
    assert sim[0] == 0.25
    np.testing.assert_allclose(sim[1:38], 0.0, atol=1e-9)
    assert np.all(np.isnan(sim[38:]))
    sc = dynamic_scores(m, u, np.linspace(0.0, 1.0, 60))
    assert sc["free_run"]["diverged"] is True
    assert sc["free_run"]["R"] is None and sc["free_run"]["MSE"] is None
    assert sc["free_run"]["diverged_at"] == 38


def test_parameters_dict_is_json_and_round_trips(records, fitted):
    _, (uv, yv) = records
    params = json.loads(json.dumps(fitted.parameters_dict()))
    assert np.asarray(params["W1"]).shape == (10, 8)
    assert params["regressors"][0] == "y_lag1" and params["regressors"][4] == "u_lag1"
    again = FFNNNARX.from_parameters_dict(params)
    np.testing.assert_allclose(again.predict(uv, yv), fitted.predict(uv, yv), rtol=0, atol=1e-12)
    with pytest.raises(GepwbError, match="bad FFNN parameters"):
        FFNNNARX.from_parameters_dict({**params, "w2": [1.0]})


def test_bad_input_is_a_clear_error(records):
    (u, y), _ = records
    with pytest.raises(ModelError, match="not fitted"):
        FFNNNARX(focus="prediction").predict(u, y)
    bad = y.copy()
    bad[10] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        FFNNNARX(focus="prediction").fit(u, bad)
    with pytest.raises(DataError, match="too short"):
        FFNNNARX(focus="prediction").fit(u[:10], y[:10])
    with pytest.raises(DataError, match="fewer than"):
        FFNNNARX(focus="prediction", hidden=10).fit(u[:60], y[:60])
    with pytest.raises(GepwbError, match="hidden must be"):
        FFNNNARX(focus="prediction", hidden=0).fit(u, y)
    with pytest.raises(DataError, match="samples but output"):
        FFNNNARX(focus="prediction").fit(u, y[:-1])


def test_params_follow_estimator_conventions():
    m = FFNNNARX(focus="prediction", na=2, hidden=7)
    assert m.get_params()["hidden"] == 7
    assert m.clone().get_params() == m.get_params()
    assert "na=2" in repr(m)


def test_sweep_prefers_the_true_order(records):
    """The system is second order: na = nb = 1 cannot represent it, na = nb = 2 can."""
    (u, y), (uv, yv) = records
    rows = FFNNNARX.sweep(u, y, uv, yv, grid=[{"na": 1, "nb": 1, "hidden": 3},
                                            {"na": 2, "nb": 2, "hidden": 3}],
                          max_nfev=60, n_restarts=1)
    assert [(r["na"], r["nb"], r["hidden"]) for r in rows] == [(1, 1, 3), (2, 2, 3)]
    for key in ("train_one_step_R", "validation_free_run_MSE", "validation_free_run_diverged"):
        assert key in rows[0]
    assert rows[1]["validation_free_run_MSE"] < 0.01 * rows[0]["validation_free_run_MSE"]
    assert rows[1]["validation_free_run_R"] > 0.999


@pytest.mark.slow
def test_default_fit_of_2000_samples_under_a_minute():
    u, y = arx_record(2000, seed=5)
    t0 = time.perf_counter()
    m = FFNNNARX(focus="prediction").fit(u, y)
    assert time.perf_counter() - t0 < 60.0
    uv, yv = arx_record(1000, seed=6)
    assert dynamic_scores(m, uv, yv)["free_run"]["R"] > 0.999
