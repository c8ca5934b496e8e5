"""The shared steady-state run-folder writer: files, JSON structure, atomicity."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from gepwb.errors import GepwbError
from gepwb.workflows import steady_run
from gepwb.workflows.steady_run import write_steady_run


def _data(n: int = 20):
    rng = np.random.default_rng(1)
    y = rng.uniform(40.0, 90.0, n)
    y_pred = y + rng.normal(0.0, 1.0, n)
    test = np.array([1, 4, 7, 12, 19])
    train = np.setdiff1d(np.arange(n), test)
    return y, y_pred, train, test


def _write(out, **kw):
    y, y_pred, train, test = _data()
    args = dict(
        command="gepwb test",
        parameters={"seed": 3, "hidden": 13},
        data_file=None,
        target="torque_nm",
        features=["a", "b"],
        y=y,
        y_pred=y_pred,
        train_idx=train,
        test_idx=test,
    )
    args.update(kw)
    return write_steady_run(out, **args)


def test_file_set_and_json_structure(tmp_path):
    out = tmp_path / "run"
    y, y_pred, train, test = _data()
    path = _write(
        out,
        formula_tex="T = a + b",
        formula_py="def model(*, a, b):\n    return a + b\n",
        formula_txt="a + b",
        formula_c="double model(double a, double b) { return a + b; }",
        history=(["generation", "best"], [[0, 1.5], [1, 0.5]]),
        extra_json={"weights.json": {"W": [[1.0, 2.0]]}},
        extra_text={"notes.txt": "hello\n"},
    )
    assert path == out
    names = {p.name for p in out.iterdir()}
    assert names == {
        "manifest.json",
        "metrics.json",
        "predictions.csv",
        "formula.tex",
        "formula.py",
        "formula.txt",
        "formula.c",
        "history.csv",
        "weights.json",
        "notes.txt",
        "parity.png",
    }
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"train", "test"}
    for split, idx in (("train", train), ("test", test)):
        assert set(metrics[split]) == {"R", "MSE", "MAE", "MAPE", "RMSE", "R2"}
        # independent expectation: numpy's own definitions
        assert math.isclose(
            metrics[split]["R"], np.corrcoef(y[idx], y_pred[idx])[0, 1], rel_tol=1e-12
        )
        assert math.isclose(
            metrics[split]["MSE"], np.mean((y[idx] - y_pred[idx]) ** 2), rel_tol=1e-12
        )
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"] == "gepwb test"
    assert manifest["parameters"]["seed"] == 3
    assert manifest["target"] == "torque_nm" and manifest["features"] == ["a", "b"]
    assert (out / "parity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "weights.json").read_text()) == {"W": [[1.0, 2.0]]}
    with (out / "history.csv").open() as fh:
        assert list(csv.reader(fh)) == [["generation", "best"], ["0", "1.5"], ["1", "0.5"]]


def test_predictions_csv_round_trips(tmp_path):
    out = tmp_path / "run"
    y, y_pred, train, test = _data()
    _write(out)
    with (out / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["row", "split", "y_true", "y_pred"]
    assert [int(r["row"]) for r in rows] == list(range(y.size))
    for r in rows:
        i = int(r["row"])
        assert r["split"] == ("test" if i in set(test.tolist()) else "train")
        assert float(r["y_true"]) == y[i] and float(r["y_pred"]) == y_pred[i]


def test_no_test_set_gives_empty_test_block(tmp_path):
    out = tmp_path / "run"
    y, y_pred, _, _ = _data()
    _write(out, train_idx=np.arange(y.size), test_idx=np.array([], dtype=int))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["test"] == {}
    assert metrics["train"]["R"] > 0.9
    assert not (out / "formula.tex").exists()


def test_exception_inside_leaves_no_folder(tmp_path, monkeypatch):
    out = tmp_path / "run"

    def boom(*a, **k):
        raise RuntimeError("plot failed")

    monkeypatch.setattr(steady_run, "parity_png", boom)
    with pytest.raises(RuntimeError):
        _write(out, formula_tex="x")
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_failed_rewrite_keeps_old_folder(tmp_path, monkeypatch):
    out = tmp_path / "run"
    _write(out)
    before = (out / "predictions.csv").read_text()
    monkeypatch.setattr(steady_run, "parity_png", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        _write(out, y_pred=np.zeros(20))
    assert (out / "predictions.csv").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"y_pred": np.zeros(5)}, "y_pred"),
        ({"test_idx": np.array([0, 99])}, "outside"),
        ({"test_idx": np.array([0, 2])}, "overlap"),
        ({"extra_text": {"metrics.json": "x"}}, "clashes"),
        ({"extra_text": {"../x.txt": "x"}}, "bad extra"),
        ({"history": (["a", "b"], [[1]])}, "history"),
    ],
)
def test_bad_input_raises_and_writes_nothing(tmp_path, kw, match):
    out = tmp_path / "run"
    with pytest.raises(GepwbError, match=match):
        _write(out, **kw)
    assert list(tmp_path.iterdir()) == []
