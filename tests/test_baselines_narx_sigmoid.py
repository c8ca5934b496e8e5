"""Sigmoidnet NARX (thesis §8.2.4, Eq. 8.19): checked against systems whose answer we know."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from scipy.special import expit

from baselines.narx_sigmoid import SigmoidNARX
from gepwb.data import DataError
from gepwb.dynamic import divergence_bound
from gepwb.dynamic_model import evaluate
from gepwb.errors import ModelError

TRUE_A = (1.5, -0.7)  # y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.2 u(t-2)
TRUE_B = (0.5, 0.2)


def dynamic_scores(model, u, y):
    """Flat one-step / free-run MSE and R (None where the free run diverged) and the flag."""
    s = evaluate(model, u, y)["scores"]
    flat = {f"{mode}_{k}": s[mode][k] for mode in s for k in ("MSE", "R")}
    return {**flat, "free_run_diverged": s["free_run"]["diverged"]}


def multilevel(n: int, rng: np.random.Generator, hold: int = 10) -> np.ndarray:
    """Random multi-level input, each level held ``hold`` samples."""
    return np.repeat(rng.uniform(-1.0, 1.0, size=n // hold + 1), hold)[:n]


def arx_record(n: int, seed: int, noise: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = multilevel(n, rng)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = TRUE_A[0] * y[t - 1] + TRUE_A[1] * y[t - 2] + TRUE_B[0] * u[t - 1] \
            + TRUE_B[1] * u[t - 2]
    return u, y + noise * rng.normal(size=n)


def tanh_record(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 0.6 y(t-1) + tanh(3 u(t-1)): a static nonlinearity no ARX model can follow."""
    rng = np.random.default_rng(seed)
    u = multilevel(n, rng)
    y = np.zeros(n)
    for t in range(1, n):
        y[t] = 0.6 * y[t - 1] + np.tanh(3.0 * u[t - 1])
    return u, y + 1e-3 * rng.normal(size=n)


@pytest.fixture(scope="module")
def arx_fit():
    u, y = arx_record(2000, seed=1)
    t0 = time.perf_counter()
    model = SigmoidNARX(focus="prediction").fit(u, y)  # thesis defaults na=5, nb=4, nk=1, 10 units
    return model, time.perf_counter() - t0


def test_free_run_on_known_arx_system_reaches_r_0999_on_independent_record(arx_fit):
    model, seconds = arx_fit
    uv, yv = arx_record(1000, seed=2)
    s = dynamic_scores(model, uv, yv)
    assert not s["free_run_diverged"]
    assert s["free_run_R"] > 0.999
    assert s["one_step_R"] > 0.999
    assert seconds < 60.0


def test_linear_part_is_exact_on_noise_free_system():
    u, y = arx_record(600, seed=3, noise=0.0)
    model = SigmoidNARX(focus="prediction", na=2, nb=2, hidden=0).fit(u, y)
    pred = model.predict(u, y)
    np.testing.assert_allclose(pred[2:], y[2:], rtol=0, atol=1e-10 * np.ptp(y))
    p = model.parameters_dict()
    # Eq. 8.19 with no units: F(x) = (x - r) P L + d, i.e. coefficients P L, intercept d - r.P L
    coef = np.asarray(p["P"]) @ np.asarray(p["L"])
    np.testing.assert_allclose(coef, TRUE_A + TRUE_B, atol=1e-9)
    assert abs(p["d"] - np.dot(p["r"], coef)) < 1e-9


def test_one_step_with_units_stays_exact_on_noise_free_system():
    u, y = arx_record(800, seed=4, noise=0.0)
    model = SigmoidNARX(focus="prediction", n_restarts=1).fit(u, y)
    pred = model.predict(u, y)
    assert np.max(np.abs(pred[5:] - y[5:])) < 1e-8 * np.ptp(y)
    # y(t-3), y(t-4) are exact linear combinations of the other regressors here: PCA drops them
    assert model.P_.shape == (9, 7)


def test_sigmoid_units_capture_a_static_nonlinearity_that_arx_cannot():
    u, y = tanh_record(1000, seed=5)
    uv, yv = tanh_record(600, seed=6)
    linear = dynamic_scores(SigmoidNARX(focus="prediction", na=1, nb=1, hidden=0).fit(u, y), uv, yv)
    net = dynamic_scores(SigmoidNARX(focus="prediction", na=1, nb=1, hidden=5,
                                     n_restarts=2).fit(u, y), uv, yv)
    assert net["free_run_MSE"] < 0.01 * linear["free_run_MSE"]
    assert net["free_run_R"] > 0.999


def test_parameters_reproduce_the_predictor_through_eq_8_19(arx_fit):
    model, _ = arx_fit
    p = json.loads(json.dumps(model.parameters_dict()))
    uv, yv = arx_record(300, seed=7)
    x = np.column_stack([yv[5 - i:-i] for i in range(1, 6)] + [uv[5 - j:-j] for j in range(1, 5)])
    xc = x - np.asarray(p["r"])
    f = xc @ np.asarray(p["P"]) @ np.asarray(p["L"]) + p["d"]
    for a_k, b_k, c_k in zip(p["a"], p["b"], p["c"], strict=True):
        f = f + a_k * expit(xc @ np.asarray(p["Q"]) @ np.asarray(b_k) + c_k)
    np.testing.assert_allclose(model.predict(uv, yv)[5:], f, rtol=1e-12, atol=1e-12)
    assert len(p["regressors"]) == 9 and p["regressors"][0] == "y_lag1"


def test_analytic_jacobian_matches_finite_differences():
    rng = np.random.default_rng(8)
    model = SigmoidNARX(focus="prediction", hidden=3)
    p = 4
    z = rng.normal(size=(50, p))
    theta = rng.normal(size=p + 3 * (p + 2) + 1)
    jac = model._jacobian(z, theta, p, p)
    h = 1e-6
    fd = np.empty_like(jac)
    for i in range(theta.size):
        e = np.zeros_like(theta)
        e[i] = h
        fd[:, i] = (model._eval(z, theta + e, p, p) - model._eval(z, theta - e, p, p)) / (2 * h)
    np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_diverging_free_run_gives_nan_not_a_silent_number():
    rng = np.random.default_rng(9)
    u = multilevel(300, rng)
    y = np.zeros(300)
    for t in range(1, 300):  # explosive: pole at 1.02
        y[t] = 1.02 * y[t - 1] + u[t - 1]
    model = SigmoidNARX(focus="prediction", na=1, nb=1, hidden=0).fit(u[:150], y[:150])
    long_u = multilevel(3000, rng)
    sim = model.simulate(long_u, y[:1])
    bad = np.flatnonzero(np.isnan(sim))
    assert bad.size > 0
    first = bad[0]
    assert np.all(np.isnan(sim[first:]))
    assert np.all(np.isfinite(sim[:first]))
    assert np.max(np.abs(sim[:first])) <= divergence_bound(y[:150])
    scores = dynamic_scores(model, long_u, np.zeros(3000))
    assert scores["free_run_diverged"] and scores["free_run_MSE"] is None


def test_same_seed_same_model_and_clone_is_unfitted():
    u, y = arx_record(400, seed=10)
    m1 = SigmoidNARX(focus="prediction", na=2, nb=2, hidden=3, n_restarts=2,
                     random_state=4).fit(u, y)
    m2 = SigmoidNARX(focus="prediction", na=2, nb=2, hidden=3, n_restarts=2,
                     random_state=4).fit(u, y)
    assert m1.parameters_dict() == m2.parameters_dict()
    c = m1.clone()
    assert c.get_params() == m1.get_params() and not hasattr(c, "theta_")
    assert m1.max_lag_ == 2


def test_bad_input_is_refused_with_clear_errors():
    u, y = arx_record(200, seed=11)
    y_nan = y.copy()
    y_nan[17] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        SigmoidNARX(focus="prediction").fit(u, y_nan)
    with pytest.raises(DataError, match="too short"):
        SigmoidNARX(focus="prediction").fit(u[:12], y[:12])
    with pytest.raises(DataError, match="samples"):
        SigmoidNARX(focus="prediction").fit(u, y[:-1])
    with pytest.raises(DataError, match="parameters"):
        SigmoidNARX(focus="prediction", hidden=20).fit(u, y)
    with pytest.raises(DataError, match="hidden"):
        SigmoidNARX(focus="prediction", hidden=-1).fit(u, y)
    with pytest.raises(ModelError, match="not fitted"):
        SigmoidNARX(focus="prediction").predict(u, y)
    model = SigmoidNARX(focus="prediction", na=2, nb=2, hidden=0).fit(u, y)
    with pytest.raises(DataError, match="initial outputs"):
        model.simulate(u, y[:1])


def test_order_sweep_prefers_the_true_order():
    u, y = arx_record(600, seed=12)
    uv, yv = arx_record(400, seed=13)
    grid = [{"na": na, "nb": nb, "hidden": 2} for na, nb in [(1, 1), (2, 1), (2, 2), (3, 2)]]
    rows = SigmoidNARX.sweep(u, y, uv, yv, grid=grid, n_restarts=1, max_nfev=50)
    assert [(r["na"], r["nb"]) for r in rows] == [(1, 1), (2, 1), (2, 2), (3, 2)]
    by = {(r["na"], r["nb"]): r for r in rows}
    # the true structure is na = nb = 2: smaller structures cannot reach the noise floor 1e-6
    assert by[(1, 1)]["validation_one_step_MSE"] > 100 * by[(2, 2)]["validation_one_step_MSE"]
    assert by[(2, 1)]["validation_one_step_MSE"] > 10 * by[(2, 2)]["validation_one_step_MSE"]
    assert by[(2, 2)]["validation_one_step_MSE"] < 1e-5
    assert all(r["fit_seconds"] >= 0 for r in rows)


@pytest.mark.slow
def test_rig_prbs_fit_validates_on_square_wave():
    from pathlib import Path

    from gepwb.data import read_csv

    root = Path(__file__).resolve().parents[1] / "datasets"
    if not (root / "prbs_2000.csv").exists() or not (root / "square_wave.csv").exists():
        pytest.skip("rig records datasets/prbs_2000.csv, square_wave.csv not generated")
    cols = ["throttle_pct", "torque_nm"]
    tr = read_csv(root / "prbs_2000.csv", require=cols)
    va = read_csv(root / "square_wave.csv", require=cols)
    u, y = tr.column("throttle_pct"), tr.column("torque_nm")
    model = SigmoidNARX(focus="prediction").fit(u, y)
    s = dynamic_scores(model, va.column("throttle_pct"), va.column("torque_nm"))
    # the thesis's dynamic baselines reach test R 0.973-0.978 (Table 8.13)
    assert s["one_step_R"] > 0.973
    assert not s["free_run_diverged"] and s["free_run_R"] > 0.9
