"""The knee (``select_final="knee"``) on a real fit, recomputed independently with plain numpy:
the carve-out's price of a node (slope through 0 of carve-out MSE less fitted MSE against size,
at least 0), the expected unseen error fitted MSE + price * size, the simplest model within
rounding of its least (docs/decisions, "The knee")."""

from __future__ import annotations

import numpy as np
import pytest

from gepwb import GEPRegressor
from gepwb.bundled import resolve_data
from gepwb.data import read_csv
from gepwb.engine.pareto import carve_validation

FEATURES = ["spark_advance_deg", "throttle_pct", "speed_rpm"]


def _mse(front: list[dict], X: np.ndarray, y: np.ndarray, rows: np.ndarray) -> np.ndarray:
    return np.array([np.mean((r["formula"].evaluate(X[rows]) - y[rows]) ** 2) for r in front])


@pytest.fixture(scope="module")
def fitted():
    ds = read_csv(resolve_data("steady_state_81"), require=["torque_nm", *FEATURES])
    X, y = ds.matrix(FEATURES), ds.column("torque_nm")
    model = GEPRegressor(generations=60, population=30, random_state=3,
                         select_final="knee").fit(X, y, feature_names=FEATURES)
    return model, X, y


def test_the_knee_is_the_least_expected_unseen_error(fitted):
    model, X, y = fitted
    front = model.pareto_
    assert model.selection_["rule"] == "knee" and sum(r["chosen"] for r in front) == 1
    _, val, _ = carve_validation(y.size, 0.2, seed=3)
    fit_rows = np.setdiff1d(np.arange(y.size), val)
    comp = np.array([r["complexity"] for r in front], dtype=float)
    f_mse, v_mse = _mse(front, X, y, fit_rows), _mse(front, X, y, val)
    price = max(np.sum((v_mse - f_mse) * comp) / np.sum(comp**2), 0.0)
    assert model.selection_["price"] == pytest.approx(price, rel=1e-9)
    est = f_mse + price * comp
    ok = est <= est.min() * (1 + 1e-9) + 1e-12 * np.var(y)
    chosen = next(r for r in front if r["chosen"])
    assert chosen["complexity"] == comp[ok].min() or model.notes_
    best = min(front, key=lambda r: (r["validation_loss"], r["complexity"]))
    assert best["most_accurate"] and sum(r["most_accurate"] for r in front) == 1


def test_the_rule_changes_only_the_final_choice(fitted):
    model, X, y = fitted
    accurate = GEPRegressor(generations=60, population=30, random_state=3).fit(
        X, y, feature_names=FEATURES)
    # same seed, same archive: only the final choice differs
    assert [r["complexity"] for r in accurate.pareto_] == [r["complexity"]
                                                           for r in model.pareto_]
    assert [r["train_loss"] for r in accurate.pareto_] == [r["train_loss"]
                                                           for r in model.pareto_]
    assert accurate.selection_["rule"] == "accurate"
