"""Floor-1 dynamics (gepwb.dynamic) and the one protocol of every dynamic model."""

from __future__ import annotations

import pickle

import joblib
import numpy as np
import pytest
from scipy.signal import lfilter

from baselines.elman import ElmanNARX
from baselines.ffnn import FFNNNARX
from baselines.hammerstein import HammersteinModel
from baselines.narx_sigmoid import SigmoidNARX
from baselines.rbf import RBFNARX
from gepwb import dynamic
from gepwb.data import Dataset, lag_name, lagged
from gepwb.dynamic import Lags
from gepwb.dynamic_model import DynamicModel
from gepwb.engine.narx import GEPNARX
from gepwb.errors import GepwbError, ModelError, NotFittedError

A = (1.5, -0.7)  # y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.2 u(t-2)
B = (0.5, 0.2)


def arx(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    u = np.repeat(np.random.default_rng(seed).uniform(-1, 1, n // 5 + 1), 5)[:n]
    return u, lfilter([0.0, *B], [1.0, -A[0], -A[1]], u)


def arx_map(phi: np.ndarray) -> np.ndarray:
    return phi @ np.array([*A, *B])


FAST = {
    "hammerstein": lambda: HammersteinModel(order=1, na=2, nb=2),
    "narx": lambda: SigmoidNARX(na=2, nb=2, hidden=2, n_restarts=1, max_nfev=20),
    "ffnn": lambda: FFNNNARX(na=2, nb=2, hidden=2, n_restarts=1, max_nfev=20),
    "rbf": lambda: RBFNARX(na=2, nb=2, hidden=3),
    "elman": lambda: ElmanNARX(na=2, nb=2, hidden=2, max_iter=5),
    "gep": lambda: GEPNARX(na=2, nb=2, generations=5, n_runs=1, functions="+,-,*"),
}


@pytest.fixture(scope="module")
def fitted():
    u, y = arx(300, 1)
    return {name: make().fit(u, y) for name, make in FAST.items()}


# -- lags and tables ---------------------------------------------------------------------------
def test_one_naming_convention():
    assert lag_name("throttle_pct", 2) == "throttle_pct_lag2" == dynamic.lag_name("throttle_pct", 2)
    assert lag_name("u", 0) == "u"
    assert Lags(2, 3, 1).names() == ["y_lag1", "y_lag2", "u_lag1", "u_lag2", "u_lag3"]
    lags = Lags(1, (2, 1), (1, 0), n_inputs=2)
    assert lags.names(["throttle_pct", "speed_rpm"], "torque_nm") == [
        "torque_nm_lag1", "throttle_pct_lag1", "throttle_pct_lag2", "speed_rpm"]
    assert lags.max_lag == 2 and lags.n_regressors == 4
    with pytest.raises(GepwbError, match="3 values for 2 inputs"):
        Lags(1, (1, 1, 1), 1, n_inputs=2)


def test_array_table_is_the_dataset_table():
    u, y = arx(40, 2)
    ds = Dataset(["u", "y"], np.column_stack([u, y]))
    lags = Lags(2, 3, 1)
    phi, target = dynamic.regressors(u, y, lags)
    table = lagged(ds, {"y": [1, 2], "u": [1, 2, 3]}, target="y")
    assert table.columns == [*lags.names(), "y"]
    np.testing.assert_array_equal(table.values, np.column_stack([phi, target]))


# -- the three prediction modes --------------------------------------------------------------------
def test_k_step_between_one_step_and_free_run():
    u, y = arx(200, 3)
    y_noisy = y + 0.05 * np.random.default_rng(0).standard_normal(y.size)
    lags = Lags(2, 2, 1)
    one = dynamic.one_step(arx_map, u, y_noisy, lags)
    np.testing.assert_array_equal(dynamic.k_step(arx_map, u, y_noisy, lags, 1), one)
    free, at = dynamic.free_run(lambda row: float(arx_map(row[None])[0]), u, y_noisy, lags)
    assert at is None
    np.testing.assert_allclose(dynamic.k_step(arx_map, u, y_noisy, lags, 500), free, atol=1e-12)
    # two steps ahead by hand: y(t|t-2) = a1 yhat(t-1|t-2) + a2 y(t-2) + b1 u(t-1) + b2 u(t-2)
    two = dynamic.k_step(arx_map, u, y_noisy, lags, 2)
    t = np.arange(3, 200)
    hand = A[0] * one[t - 1] + A[1] * y_noisy[t - 2] + B[0] * u[t - 1] + B[1] * u[t - 2]
    np.testing.assert_allclose(two[3:], hand, atol=1e-12)


def test_divergence_is_nan_from_its_sample_and_strict_names_it():
    m = HammersteinModel.from_parameters([-1.5], [1.0], [1.0], bound=100.0)  # y = 1.5 y + u
    u = np.ones(40)
    ys = m.simulate(u, [1.0], allow_unstable=True)
    first = int(np.flatnonzero(np.isnan(ys))[0])
    assert np.all(np.isnan(ys[first:])) and np.all(np.abs(ys[:first]) <= 100.0)
    with pytest.raises(ModelError, match=f"diverged at sample {first}"):
        m.simulate(u, [1.0], allow_unstable=True, strict=True)


# -- the protocol, every model ---------------------------------------------------------------
@pytest.mark.parametrize("name", list(FAST))
def test_not_fitted_is_one_error(name):
    u, y = arx(100, 4)
    model = FAST[name]()
    assert isinstance(model, DynamicModel)
    for call in (lambda: model.predict(u, y), lambda: model.simulate(u, y[:4]),
                 lambda: model.predict(u, y, steps_ahead=None)):
        with pytest.raises(NotFittedError, match="not fitted"):
            call()


@pytest.mark.parametrize("name", list(FAST))
def test_modes_agree_and_predicting_changes_nothing(fitted, name):
    model = fitted[name]
    u, y = arx(150, 5)
    before = joblib.hash(model)
    m = model.max_lag_
    free = model.simulate(u, y[:m])
    np.testing.assert_array_equal(model.predict(u, y, steps_ahead=None), free)
    one = model.predict(u, y)
    np.testing.assert_array_equal(model.predict(u, y, steps_ahead=1), one)
    np.testing.assert_allclose(model.predict(u, y, steps_ahead=len(y)), free, rtol=1e-9,
                               atol=1e-9)
    assert model.predict(u, y, steps_ahead=3).shape == y.shape
    with pytest.raises(GepwbError, match="steps_ahead"):
        model.predict(u, y, steps_ahead=0)
    assert joblib.hash(model) == before


@pytest.mark.parametrize("name", list(FAST))
def test_pickle_and_joblib_keep_predictions(fitted, name, tmp_path):
    model = fitted[name]
    u, y = arx(120, 6)
    copies = [pickle.loads(pickle.dumps(model))]
    joblib.dump(model, tmp_path / "m.joblib")
    copies.append(joblib.load(tmp_path / "m.joblib"))
    for other in copies:
        np.testing.assert_array_equal(other.predict(u, y), model.predict(u, y))
        np.testing.assert_array_equal(other.simulate(u, y[:4]), model.simulate(u, y[:4]))


def test_one_sweep_signature_for_every_model():
    u, y = arx(300, 7)
    uv, yv = arx(200, 8)
    for make in FAST.values():
        cls, params = type(make()), make().get_params()
        params.pop("na"), params.pop("nb")
        rows = cls.sweep(u, y, uv, yv, grid=[{"na": 1, "nb": 1}, {"na": 2, "nb": 2}], **params)
        assert [(r["na"], r["nb"], r["status"]) for r in rows] == [(1, 1, "ok"), (2, 2, "ok")]
        for key in ("fit_seconds", "train_one_step_R", "validation_free_run_MSE",
                    "validation_free_run_diverged"):
            assert key in rows[1]


def test_hidden_size_has_one_name():
    for make in FAST.values():
        model = make()
        if not isinstance(model, (HammersteinModel, GEPNARX)):
            assert "hidden" in model.get_params()


def test_gep_narx_takes_every_engine_parameter():
    from gepwb import GEPRegressor

    m = GEPNARX(na=1, linker="mul", fitness="mae", head=5)
    engine = set(GEPRegressor().get_params())
    assert engine | {"na", "nb", "nk", "focus", "k", "rescore_every", "archive_size",
                     "refine", "warm_start", "method"} == set(m.get_params())
    assert (m.get_params()["linker"], m.get_params()["fitness"], m.get_params()["head"]) == (
        "mul", "mae", 5)
    assert m.set_params(mutation=0.1, na=3).get_params()["mutation"] == 0.1 and m.na == 3
    assert m.clone().get_params() == m.get_params()
    with pytest.raises(GepwbError, match="no_such"):
        GEPNARX(no_such=1)
    with pytest.raises(GepwbError, match="no_such"):
        m.set_params(no_such=1)


def test_several_inputs_through_the_protocol():
    rng = np.random.default_rng(9)
    n = 600
    u = np.column_stack([np.repeat(rng.uniform(-1, 1, n // 5), 5),
                         np.repeat(rng.uniform(-1, 1, n // 7 + 1), 7)[:n]])
    y = lfilter([0.0, 0.5], [1.0, -0.6], u[:, 0]) + lfilter([0.0, 0.0, 0.3], [1.0, -0.6], u[:, 1])
    m = FFNNNARX(na=2, nb=(1, 2), nk=(1, 1), hidden=3, n_restarts=1, max_nfev=100).fit(u, y)
    assert m.lags_.n_inputs == 2 and m.lags_.n_regressors == 5
    free = m.simulate(u, y[:2])
    assert np.sqrt(np.mean((free[2:] - y[2:]) ** 2)) < 0.05 * np.std(y)
    with pytest.raises(GepwbError, match="2 input"):
        m.predict(u[:, 0], y)


def test_steady_ann_not_fitted_and_pickled():
    from baselines.ann import SteadyANN

    rng = np.random.default_rng(10)
    X = rng.uniform(0, 1, (40, 2))
    y = 50 + 20 * X[:, 0] * X[:, 1]
    with pytest.raises(NotFittedError):
        SteadyANN().predict(X)
    model = SteadyANN(hidden=3, n_restarts=1, max_nfev=50).fit(X, y)
    again = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(again.predict(X), model.predict(X))


def test_select_orders_on_a_hold_out_tail():
    u, y = arx(800, 11)
    y = y + 0.01 * np.random.default_rng(1).standard_normal(y.size)
    grid = [{"na": 1, "nb": 1}, {"na": 2, "nb": 2}, {"na": 3, "nb": 1}]
    chosen, rows = SigmoidNARX.select_orders(u, y, grid=grid, hidden=0, focus="prediction")
    assert chosen == {"na": 2, "nb": 2}
    assert rows[0]["validation_free_run_MSE"] > 10 * rows[1]["validation_free_run_MSE"]
    with pytest.raises(GepwbError, match="holdout"):
        SigmoidNARX.select_orders(u, y, grid=grid, holdout=1.5)
