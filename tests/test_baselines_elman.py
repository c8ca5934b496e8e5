"""Elman NARX (thesis §5.5.3.1, §8.2.5.2.3): torch training, numpy recurrence, free run."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import torch

from baselines.elman import ElmanNARX, _ElmanNet
from baselines.ffnn import FFNNNARX
from gepwb.data import DataError
from gepwb.dynamic import Lags, regressors
from gepwb.dynamic_model import evaluate
from gepwb.errors import GepwbError, ModelError


def dynamic_scores(model, u, y):
    """The one-step and free-run score blocks of gepwb.dynamic_model.evaluate."""
    return evaluate(model, u, y)["scores"]


def arx_record(n: int, seed: int, noise: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.2 u(t-2) (stable, |z| = sqrt 0.7)."""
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
    return ElmanNARX(hidden=6, max_iter=60, random_state=0).fit(u, y)


def tiny_params(rng: np.random.Generator, *, context_init: str = "zero") -> dict:
    """A random fitted 2-2-1 Elman (na = nb = 1), unit scalers."""
    return {
        "na": 1, "nb": 1, "nk": 1, "hidden": 2, "context_init": context_init,
        "x_mean": [0.0, 0.0], "x_scale": [1.0, 1.0], "y_mean": 0.0, "y_scale": 1.0,
        "W1": rng.normal(size=(2, 2)).tolist(), "W3": rng.normal(size=(2, 2)).tolist(),
        "b1": rng.normal(size=2).tolist(), "w2": rng.normal(size=2).tolist(), "b2": 0.3,
        "divergence_bound": 1e3,
    }


def test_free_run_on_known_arx_system(records, fitted):
    _, (uv, yv) = records
    sc = dynamic_scores(fitted, uv, yv)
    assert sc["one_step"]["R"] > 0.999
    assert sc["free_run"]["R"] > 0.999
    assert not sc["free_run"]["diverged"]


def test_numpy_recurrence_equals_the_torch_network_it_was_trained_as(records, fitted):
    """predict() (numpy, Eq. 5.13) reproduces the torch nn.RNN forward used in training."""
    (u, y), _ = records
    p = fitted.parameters_dict()
    net = _ElmanNet(8, 6)
    with torch.no_grad():
        net.rnn.weight_ih_l0.copy_(torch.tensor(p["W1"], dtype=torch.float64))
        net.rnn.weight_hh_l0.copy_(torch.tensor(p["W3"], dtype=torch.float64))
        net.rnn.bias_ih_l0.copy_(torch.tensor(p["b1"], dtype=torch.float64))
        net.rnn.bias_hh_l0.zero_()
        net.out.weight.copy_(torch.tensor([p["w2"]], dtype=torch.float64))
        net.out.bias.fill_(p["b2"])
        phi, _ = regressors(u, y, Lags(4, 4, 1))
        xs = (phi - np.array(p["x_mean"])) / np.array(p["x_scale"])
        out = net(torch.from_numpy(xs)[None], p["context_warmup"]).numpy()[0]
    expected = out * p["y_scale"] + p["y_mean"]
    np.testing.assert_allclose(fitted.predict(u, y)[4:], expected, rtol=0, atol=1e-9)


def test_one_step_and_free_run_by_hand_on_a_tiny_network():
    """h(t) = tanh(W1 x(t) + W3 h(t-1) + b1) with h = 0 first (Eq. 5.12); y = w2.h + b2."""
    rng = np.random.default_rng(4)
    p = tiny_params(rng)
    m = ElmanNARX.from_parameters_dict(p)
    u, y = rng.uniform(-1, 1, 12), rng.uniform(-1, 1, 12)
    w1, w3, b1, w2 = (np.array(p[k]) for k in ("W1", "W3", "b1", "w2"))
    h, one = np.zeros(2), []
    for t in range(1, 12):
        h = np.tanh(w1 @ [y[t - 1], u[t - 1]] + w3 @ h + b1)
        one.append(w2 @ h + p["b2"])
    np.testing.assert_allclose(m.predict(u, y)[1:], one, atol=1e-12)
    h, ys = np.zeros(2), [y[0]]
    for t in range(1, 12):
        h = np.tanh(w1 @ [ys[-1], u[t - 1]] + w3 @ h + b1)
        ys.append(w2 @ h + p["b2"])
    np.testing.assert_allclose(m.simulate(u, y[:1]), ys, atol=1e-12)


def test_without_context_weights_the_elman_is_the_feedforward_net(records):
    """W3 = 0 leaves a static tansig net: it must equal the FFNN with the same weights."""
    (u, y), _ = records
    p = tiny_params(np.random.default_rng(5), context_init="steady")
    p["W3"] = [[0.0, 0.0], [0.0, 0.0]]
    elman = ElmanNARX.from_parameters_dict(p)
    ff = FFNNNARX.from_parameters_dict(p)
    np.testing.assert_allclose(elman.predict(u, y), ff.predict(u, y), atol=1e-12)
    np.testing.assert_allclose(elman.simulate(u, y[:1]), ff.simulate(u, y[:1]), atol=1e-12)


def test_deterministic_and_global_rng_untouched(records):
    (u, y), _ = records
    state = torch.get_rng_state()
    threads = torch.get_num_threads()
    a = ElmanNARX(hidden=3, max_iter=8, random_state=11).fit(u[:300], y[:300])
    b = ElmanNARX(hidden=3, max_iter=8, random_state=11).fit(u[:300], y[:300])
    c = ElmanNARX(hidden=3, max_iter=8, random_state=12).fit(u[:300], y[:300])
    assert torch.equal(state, torch.get_rng_state())
    assert torch.get_num_threads() == threads
    for k in ("W1", "W3", "b1", "w2"):
        np.testing.assert_array_equal(a.weights_[k], b.weights_[k])
    assert not np.array_equal(a.weights_["W1"], c.weights_["W1"])


def test_adam_also_trains(records):
    (u, y), (uv, yv) = records
    m = ElmanNARX(hidden=6, max_iter=60, optimizer="adam", lr=0.02).fit(u[:400], y[:400])
    assert dynamic_scores(m, uv, yv)["one_step"]["R"] > 0.99


def test_divergence_gives_nan_from_the_diverging_sample_on():
    """Output 0 while u(t-1) < 0.5 and 2e6 once u(t-1) > 0.5, above the bound 1e3."""
    p = tiny_params(np.random.default_rng(6))
    p.update(hidden=1, W1=[[0.0, 100.0]], W3=[[0.0]], b1=[-50.0], w2=[1e6], b2=1e6)
    m = ElmanNARX.from_parameters_dict(p)
    u = np.zeros(50)
    u[20:] = 1.0
    sim = m.simulate(u, [0.1])
    np.testing.assert_allclose(sim[1:21], 0.0, atol=1e-9)
    assert np.all(np.isnan(sim[21:]))


def test_parameters_dict_is_json_and_round_trips(records, fitted):
    _, (uv, yv) = records
    params = json.loads(json.dumps(fitted.parameters_dict()))
    assert np.asarray(params["W3"]).shape == (6, 6)
    again = ElmanNARX.from_parameters_dict(params)
    np.testing.assert_allclose(again.simulate(uv, yv[:4]), fitted.simulate(uv, yv[:4]), atol=1e-12)
    with pytest.raises(GepwbError, match="bad Elman parameters"):
        ElmanNARX.from_parameters_dict({**params, "W3": [[0.0]]})


def test_bad_input_is_a_clear_error(records):
    (u, y), _ = records
    with pytest.raises(ModelError, match="not fitted"):
        ElmanNARX().simulate(u, y[:4])
    with pytest.raises(GepwbError, match="optimizer must be"):
        ElmanNARX(optimizer="sgd").fit(u, y)
    with pytest.raises(GepwbError, match="context_init must be"):
        ElmanNARX(context_init="random").fit(u, y)
    with pytest.raises(GepwbError, match="lr must be"):
        ElmanNARX(lr=-1.0).fit(u, y)
    bad = u.copy()
    bad[3] = np.inf
    with pytest.raises(DataError, match="non-finite"):
        ElmanNARX().fit(bad, y)


def test_sweep_rows(records):
    (u, y), (uv, yv) = records
    rows = ElmanNARX.sweep(u[:400], y[:400], uv, yv, max_iter=30,
                           grid=[{"na": 1, "nb": 1, "hidden": 3},
                                 {"na": 2, "nb": 2, "hidden": 3}])
    assert [(r["na"], r["nb"]) for r in rows] == [(1, 1), (2, 2)]
    assert rows[1]["validation_one_step_MSE"] < rows[0]["validation_one_step_MSE"]


@pytest.mark.slow
def test_default_fit_of_2000_samples_under_a_minute():
    u, y = arx_record(2000, seed=5)
    t0 = time.perf_counter()
    m = ElmanNARX().fit(u, y)
    assert time.perf_counter() - t0 < 60.0
    uv, yv = arx_record(1000, seed=6)
    assert dynamic_scores(m, uv, yv)["free_run"]["R"] > 0.999
