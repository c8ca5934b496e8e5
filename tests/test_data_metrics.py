"""Floor 1: CSV I/O, splits, lagged regressors and the thesis's metric definitions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gepwb import metrics
from gepwb.data import (
    DataError,
    Dataset,
    lagged,
    read_csv,
    split_indices,
    write_csv,
)


def test_csv_round_trip_is_exact_and_writes_meta(tmp_path):
    vals = np.array([[0.1, 1e-17], [2.0 / 3.0, -5.5]])
    p = write_csv(tmp_path / "t.csv", ["a_x", "b_y"], vals, meta={"seed": 3})
    ds = read_csv(p, require=["a_x", "b_y"])
    assert np.array_equal(ds.values, vals)
    assert ds.meta == {"seed": 3}
    assert json.loads((tmp_path / "t.meta.json").read_text())["seed"] == 3


@pytest.mark.parametrize(
    "text, match",
    [("a,b\n1,2\n", "column 'c' not found"), ("a,c\n1,x\n", "not numeric"),
     ("a,c\n1,nan\n", "non-finite")],
)
def test_read_csv_errors_name_the_problem(tmp_path, text, match):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DataError, match=match):
        read_csv(p, require=["a", "c"])
    with pytest.raises(DataError, match="not found"):
        read_csv(tmp_path / "missing.csv")


def test_split_63_18_and_errors():
    tr, te = split_indices(81, test_size=18, seed=1)
    assert len(tr) == 63 and len(te) == 18 and not set(tr) & set(te)
    assert set(tr) | set(te) == set(range(81))
    tr2, te2 = split_indices(81, test_size=18, seed=1)
    assert np.array_equal(te, te2)
    assert len(split_indices(100, test_frac=0.2, seed=0)[1]) == 20
    with pytest.raises(DataError, match="too few rows"):
        split_indices(5, test_size=4)


def test_lagged_builds_narx_regressors():
    t = np.arange(10.0)
    ds = Dataset(["u", "y"], np.column_stack([t, 10 * t]))
    lag = lagged(ds, {"y": [1, 2], "u": [1]}, target="y")
    assert lag.columns == ["y_lag1", "y_lag2", "u_lag1", "y"]
    assert lag.n_rows == 8
    row = lag.values[0]  # t = 2
    assert list(row) == [10.0, 0.0, 1.0, 20.0]
    with pytest.raises(DataError, match="too few"):
        lagged(Dataset(["u"], np.zeros((2, 1))), {"u": [3]})


def test_metrics_match_their_definitions():
    d = np.array([1.0, 2.0, 4.0, 8.0])
    y = np.array([1.5, 1.5, 5.0, 7.0])
    assert metrics.mse(d, y) == pytest.approx((0.25 + 0.25 + 1 + 1) / 4)
    assert metrics.mae(d, y) == pytest.approx((0.5 + 0.5 + 1 + 1) / 4)
    assert metrics.mape(d, y) == pytest.approx(100 * (0.5 + 0.25 + 0.25 + 0.125) / 4)
    assert metrics.r(d, y) == pytest.approx(np.corrcoef(d, y)[0, 1])
    assert metrics.r(d, 3 * d + 1) == pytest.approx(1.0)
    ss_res, ss_tot = np.sum((d - y) ** 2), np.sum((d - d.mean()) ** 2)
    assert metrics.r2(d, y) == pytest.approx(1 - ss_res / ss_tot)
    assert np.isnan(metrics.r(d, np.ones(4)))
    s = metrics.scores(d, y)
    assert set(s) >= set(metrics.SCORE_KEYS)
