"""``gepwb.load_run`` and ``gepwb predict``: a saved run applied to new data.

Independent expectations: the run's own ``formula.py`` (imported as a module here, as a user
would) and its ``predictions.csv``; for a NARX run, the free run that ``evolve-narx`` itself
recorded in ``predictions.csv``. Both must agree to 1e-9.
"""

from __future__ import annotations

import csv
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import gepwb
from gepwb.cli.main import main
from gepwb.engine.karva import Formula
from gepwb.errors import GepwbError

FEATURES = ["Speed (rpm)", "torque_nm"]


def write_table(path: Path, n: int = 40, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    speed, torque = rng.uniform(1000, 4000, n), rng.uniform(10, 90, n)
    fuel = 0.05 + 2e-5 * speed * torque / 10 + rng.normal(0, 0.01, n)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*FEATURES, "fuel_g_per_s", "label"])
        for i, row in enumerate(zip(speed, torque, fuel, strict=True)):
            w.writerow([*(repr(float(v)) for v in row), f"pt{i}"])
    return path


@pytest.fixture(scope="module")
def steady(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("load")
    data = write_table(d / "table.csv")
    out = d / "run"
    code = main(["evolve", "--data", str(data), "--target", "fuel_g_per_s", "--features",
                 ",".join(FEATURES), "--test-size", "8", "--generations", "15",
                 "--population", "20", "--head", "4", "--functions", "+,-,*,/,sqrt",
                 "--evaluator", "numpy", "--no-progress", "--out", str(out)])
    assert code == 0
    return out, data


def formula_py(folder: Path):
    spec = importlib.util.spec_from_file_location("formula_under_test", folder / "formula.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def columns(data: Path) -> dict[str, np.ndarray]:
    with data.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {f: np.array([float(r[f]) for r in rows]) for f in FEATURES}


def test_load_run_reproduces_formula_py_and_predictions(steady) -> None:
    out, data = steady
    model = gepwb.load_run(out)
    assert model.feature_names == FEATURES and model.target == "fuel_g_per_s"
    mod = formula_py(out)
    assert list(mod.FEATURES) == FEATURES and list(mod.ARGUMENTS) == model.code_names
    cols = columns(data)
    expected = mod.model(**{c: cols[f] for c, f in zip(model.code_names, FEATURES, strict=True)})
    X = np.column_stack([cols[f] for f in FEATURES])
    np.testing.assert_allclose(model.predict(X), expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.predict(cols), expected, rtol=1e-9, atol=1e-12)
    with (out / "predictions.csv").open() as fh:
        recorded = np.array([float(r["y_pred"]) for r in csv.DictReader(fh)])
    np.testing.assert_allclose(model.predict(X), recorded, rtol=1e-9, atol=1e-12)


def test_dataframe_like_input_by_column_name(steady) -> None:
    out, data = steady
    model = gepwb.load_run(out)

    class Frame:  # the part of a DataFrame that load_run uses: .columns and [name]
        def __init__(self, cols):
            self._cols = cols
            self.columns = list(cols)

        def __getitem__(self, name):
            return self._cols[name]

    cols = columns(data)
    reordered = Frame({FEATURES[1]: cols[FEATURES[1]], FEATURES[0]: cols[FEATURES[0]]})
    np.testing.assert_array_equal(model.predict(reordered), model.predict(cols))
    with pytest.raises(GepwbError, match="not found"):
        model.predict({FEATURES[0]: cols[FEATURES[0]]})
    with pytest.raises(GepwbError, match="2 column"):
        model.predict(np.ones((3, 3)))


def test_sympy_and_latex_use_the_real_names(steady) -> None:
    out, _ = steady
    model = gepwb.load_run(out)
    names = {s.name for s in model.sympy().free_symbols}
    assert names <= set(FEATURES)
    tex = model.latex()
    assert r"\mathrm{Speed\ (rpm)}" in tex or "Speed" not in str(model.sympy())
    assert "within 1e-06 of the range" in tex  # faithful on the training rows of the data file


def test_gepwb_predict_writes_rows_plus_y_pred(steady, tmp_path: Path) -> None:
    out, data = steady
    pred = tmp_path / "pred.csv"
    assert main(["predict", str(out), "--data", str(data), "--out", str(pred)]) == 0
    with pred.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    with data.open(newline="") as fh:
        original = list(csv.DictReader(fh))
    assert [r["label"] for r in rows] == [r["label"] for r in original]  # text columns kept
    mod = formula_py(out)
    cols = columns(data)
    codes = gepwb.load_run(out).code_names
    expected = mod.model(**{c: cols[f] for c, f in zip(codes, FEATURES, strict=True)})
    np.testing.assert_allclose([float(r["y_pred"]) for r in rows], expected, rtol=1e-9,
                               atol=1e-12)


def test_load_run_refuses_non_runs(tmp_path: Path) -> None:
    with pytest.raises(GepwbError, match="not found"):
        gepwb.load_run(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(GepwbError, match="formula.json"):
        gepwb.load_run(tmp_path / "empty")


def test_narx_run_predicts_its_free_run(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    u = np.repeat(rng.uniform(20, 80, 30), 8)
    y = np.zeros(u.size)
    for t in range(1, u.size):
        y[t] = 0.8 * y[t - 1] + 0.2 * u[t - 1]
    data = tmp_path / "rec.csv"
    data.write_text("throttle_pct,torque_nm\n" + "".join(
        f"{a!r},{b!r}\n" for a, b in zip(u.tolist(), y.tolist(), strict=True)))
    out = tmp_path / "narx"
    assert main(["evolve-narx", "--data", str(data), "--input", "throttle_pct", "--output",
                 "torque_nm", "--na", "1", "--nb", "1", "--generations", "15", "--runs", "1",
                 "--evaluator", "numpy", "--no-progress", "--out", str(out)]) == 0
    model = gepwb.load_run(out)
    assert model.kind == "narx" and model.max_lag == 1
    with (out / "predictions.csv").open() as fh:
        rec = [r for r in csv.DictReader(fh) if r["split"] == "train"]
    recorded = np.array([float(r["y_free_run"]) if r["y_free_run"] else np.nan for r in rec])
    sim = model.predict({"throttle_pct": u, "torque_nm": y})
    np.testing.assert_allclose(sim, recorded, rtol=1e-9, atol=1e-12)
    pred = tmp_path / "pred.csv"
    assert main(["predict", str(out), "--data", str(data), "--out", str(pred)]) == 0
    with pred.open() as fh:
        got = [float(r["y_pred"]) if r["y_pred"] else np.nan for r in csv.DictReader(fh)]
    np.testing.assert_allclose(got, recorded, rtol=1e-9, atol=1e-12)
    params = json.loads((out / "parameters.json").read_text())
    assert params["regressors"] == model.feature_names


def test_narx_free_run_stops_at_the_training_records_bound(tmp_path: Path) -> None:
    from gepwb.data import file_sha256
    from gepwb.export import formula_to_json

    train = tmp_path / "train.csv"
    train.write_text("u,y\n" + "".join(f"0.0,{float(v)!r}\n" for v in range(11)))  # max |y| 10
    f = Formula((("f", "mul", (("c", 2.0), ("x", 0))), ("f", "mul", (("c", 0.0), ("x", 1)))),
                "add", ("y_lag1", "u_lag1"), 0.0, 1.0)
    run = tmp_path / "run"
    run.mkdir()
    (run / "parameters.json").write_text(json.dumps(
        {"na": 1, "nb": 1, "nk": 1, "formula_json": json.loads(formula_to_json(f))}))
    (run / "manifest.json").write_text(json.dumps(
        {"model": "GEPNARX", "parameters": {"input": "u", "output": "y"},
         "data_files": {"train": {"path": str(train), "sha256": file_sha256(train)}}}))
    model = gepwb.load_run(run)
    sim = model.simulate(np.zeros(20), [1.0])
    # y(t) = 2 y(t-1) from 1: 2^13 = 8192 is within 1000 x 10, 2^14 = 16384 is not
    np.testing.assert_array_equal(sim[:14], 2.0 ** np.arange(14))
    assert np.all(np.isnan(sim[14:]))
    train.write_text(train.read_text() + "0.0,11.0\n")  # changed record: no bound, inf only
    assert np.isfinite(gepwb.load_run(run).simulate(np.zeros(20), [1.0])).all()
