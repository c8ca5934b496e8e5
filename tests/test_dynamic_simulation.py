"""focus="simulation": fits on the free-run error (baselines.simulation_fit)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from baselines import simulation_fit as sf
from baselines.ffnn import FFNNNARX
from baselines.hammerstein import HammersteinModel
from baselines.narx_sigmoid import SigmoidNARX
from gepwb import dynamic
from gepwb.dynamic import as_inputs, input_regressors
from gepwb.dynamic_model import evaluate
from gepwb.errors import GepwbError

A_TRUE = np.array([-1.5, 0.7])  # A(q^-1) = 1 - 1.5 q^-1 + 0.7 q^-2
B_TRUE = np.array([0.4, 0.2])
G2 = -0.01


def hammerstein_oe(n: int, seed: int, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Noise on the *output* (an output-error system), so the one-step fit is biased."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(10, 60, n // 8 + 1), 8)[:n]
    y0 = lfilter([0.0, *B_TRUE], [1.0, *A_TRUE], u + G2 * u**2)
    return u, y0 + noise * rng.standard_normal(n)


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - b) / np.linalg.norm(b))


def test_output_error_removes_the_bias_of_the_one_step_fit():
    u, y = hammerstein_oe(1500, 1, noise=1.0)
    pred = HammersteinModel(order=2, na=2, nb=2, focus="prediction").fit(u, y)
    sim = HammersteinModel(order=2, na=2, nb=2, intercept=False).fit(u, y)
    assert rel(sim.a_, A_TRUE) < 0.02 < rel(pred.a_, A_TRUE)
    assert rel(sim.b_, B_TRUE) < 0.05
    assert sim.gamma_[0] == 1.0 and abs(sim.gamma_[1] - G2) < 0.1 * abs(G2)
    params = sim.parameters_dict()
    assert {"a", "b", "gamma", "offset"} <= params.keys() and params["gamma"][0] == 1.0
    uv, yv = hammerstein_oe(800, 2, noise=0.0)
    free = {m.focus: evaluate(m, uv, yv)["scores"]["free_run"]["RMSE"] for m in (pred, sim)}
    assert free["simulation"] < 0.5 * free["prediction"]


@pytest.mark.parametrize("cls", [FFNNNARX, SigmoidNARX])
def test_networks_trained_on_the_free_run_simulate_better(cls):
    rng = np.random.default_rng(3)
    n = 700
    u = np.repeat(rng.uniform(-2, 2, n // 6 + 1), 6)[:n]
    y0 = np.zeros(n)
    for t in range(1, n):
        y0[t] = 0.85 * y0[t - 1] + np.tanh(u[t - 1])
    y = y0 + 0.4 * rng.standard_normal(n)
    kw = {"na": 1, "nb": 1, "hidden": 3, "n_restarts": 1, "random_state": 0}
    pred = cls(focus="prediction", **kw).fit(u[:500], y[:500])
    sim = cls(**kw).fit(u[:500], y[:500])
    score = {m.focus: evaluate(m, u[500:], y0[500:])["scores"]["free_run"]["RMSE"]
             for m in (pred, sim)}
    assert score["simulation"] < 0.7 * score["prediction"]
    assert score["simulation"] < 0.25 * np.std(y0)


def test_focus_is_checked():
    u, y = hammerstein_oe(200, 4, noise=0.0)
    with pytest.raises(GepwbError, match="focus must be one of simulation, prediction"):
        FFNNNARX(focus="free").fit(u, y)


@pytest.mark.parametrize("make", [
    lambda: HammersteinModel(order=2, na=2, nb=2, focus="prediction", intercept=True),
    lambda: FFNNNARX(na=2, nb=2, hidden=3, focus="prediction", n_restarts=1, max_nfev=20),
    lambda: SigmoidNARX(na=2, nb=2, hidden=3, focus="prediction", n_restarts=1, max_nfev=20),
])
def test_forward_sensitivities_are_the_exact_jacobian(make):
    u, y = hammerstein_oe(300, 5, noise=0.5)
    model = make().fit(u, y)
    theta = (model._theta_oe() if isinstance(model, HammersteinModel) else model.theta_).copy()
    U, lags = as_inputs(u), model.lags_
    starts, length = dynamic.window_starts(y.size, lags.max_lag, 3)
    clip = (-1e9, 1e9)

    def sim(th):
        return sf.simulate_sensitivities(model._jacobian_map, th, input_regressors(U, lags), y,
                                         lags, starts, length, clip)

    out, jac = sim(theta)
    # the simulated stretches are free runs from the measured outputs before each start
    free = model.simulate(u[starts[1] - lags.max_lag:], y[starts[1] - lags.max_lag:starts[1]])
    np.testing.assert_allclose(out[1], free[lags.max_lag:lags.max_lag + length], rtol=1e-9)
    step = 1e-6 * np.maximum(np.abs(theta), 1e-2)
    for k in np.linspace(0, theta.size - 1, 6).astype(int):
        e = np.zeros_like(theta)
        e[k] = step[k]
        fd = (sim(theta + e)[0] - sim(theta - e)[0]) / (2 * step[k])
        np.testing.assert_allclose(jac[:, :, k], fd, rtol=1e-4,
                                   atol=1e-6 * np.max(np.abs(fd)) + 1e-9)
