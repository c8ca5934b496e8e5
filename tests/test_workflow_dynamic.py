"""The dynamic-baseline run folder (gepwb.workflows.dynamic_run) and CLI (gepwb baseline ...)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from baselines.hammerstein import HammersteinModel
from gepwb.cli import baseline_dynamic
from gepwb.cli.main import main
from gepwb.data import write_csv
from gepwb.errors import GepwbError
from gepwb.params import ParamsMixin
from gepwb.workflows.dynamic_run import run_dynamic, write_sweep

DEN = [1.0, -1.2, 0.5, -0.1, 0.02]
NUM = [0.0, 0.3, 0.2, 0.1]


def record(n, seed, levels=None, noise=0.05):
    rng = np.random.default_rng(seed)
    u = rng.uniform(10, 90, n) if levels is None else rng.choice(levels, size=n)
    y = lfilter(NUM, DEN, u - 0.004 * u**2) + noise * rng.standard_normal(n)
    return u, y


def strict_json(path: Path):
    def no_nan(text):
        raise AssertionError(f"non-standard JSON constant {text} in {path.name}")

    return json.loads(path.read_text(), parse_constant=no_nan)


def write_record(path: Path, u, y):
    write_csv(path, ["time_s", "throttle_pct", "torque_nm"],
              np.column_stack([0.01 * np.arange(u.size), u, y]))
    return path


class PersistenceModel(ParamsMixin):
    """y(t) = y(t-1); its free run 'diverges' (NaN) from sample ``nan_from`` when given."""

    def __init__(self, *, na=1, nb=1, nk=1, nan_from=None, random_state=0):
        self.na, self.nb, self.nk, self.nan_from, self.random_state = na, nb, nk, nan_from, \
            random_state

    def fit(self, u, y):
        self.max_lag_ = 1
        return self

    def predict(self, u, y):
        return np.concatenate([y[:1], y[:-1]])

    def simulate(self, u, y_init):
        ys = np.full(len(u), float(y_init[0]))
        if self.nan_from is not None:
            ys[self.nan_from:] = np.nan
        return ys

    def parameters_dict(self):
        return {"model": "persistence"}


def test_run_folder_has_exact_files_and_structure(tmp_path):
    train, val = record(800, 1), record(500, 2)
    out = tmp_path / "run"
    res = run_dynamic(HammersteinModel(), train, val, out, command="test", parameters={"x": 1},
                      data_files=None)
    assert sorted(p.name for p in out.iterdir()) == sorted([
        "manifest.json", "metrics.json", "predictions.csv", "parameters.json",
        "plot_train.png", "plot_validation.png", "residuals_train.png",
        "residuals_validation.png"])
    metrics = strict_json(out / "metrics.json")
    assert set(metrics) == {"train", "validation"}
    for split in metrics:
        assert set(metrics[split]) == {"one_step", "free_run", "residuals"}
        assert set(metrics[split]["one_step"]) == {"R", "MSE", "MAE", "MAPE", "RMSE"}
        assert set(metrics[split]["free_run"]) == {"diverged", "R", "MSE", "MAE", "MAPE", "RMSE"}
        assert metrics[split]["free_run"]["R"] > 0.999
    assert metrics == res["metrics"]
    with (out / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["row", "split", "y_true", "y_one_step", "y_free_run"]
    assert [r["split"] for r in rows].count("train") == 800
    assert [r["split"] for r in rows].count("validation") == 500
    # the scored MSE is recomputed from the CSV (samples from max_lag = 4 on)
    tr = [r for r in rows if r["split"] == "train"][4:]
    mse = np.mean([(float(r["y_true"]) - float(r["y_free_run"])) ** 2 for r in tr])
    assert mse == pytest.approx(metrics["train"]["free_run"]["MSE"], rel=1e-9)
    params = strict_json(out / "parameters.json")
    assert {"a", "b", "gamma", "roots"} <= set(params)
    manifest = strict_json(out / "manifest.json")
    assert manifest["command"] == "test" and manifest["max_lag"] == 4
    assert (out / "plot_train.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # residual tests: lags 1..25 (autocorrelation), -25..25 (cross-correlation), 95 % band
    tests = metrics["validation"]["residuals"]["one_step"]
    assert tests["autocorrelation"]["lags"] == list(range(1, 26))
    assert tests["cross_correlation"][0]["lags"] == list(range(-25, 26))
    assert tests["band"] == pytest.approx(1.959964 / np.sqrt(500 - 4), rel=1e-6)


def test_diverged_free_run_is_flagged_with_null_scores(tmp_path):
    u, y = record(300, 3)
    run_dynamic(PersistenceModel(nan_from=120), (u, y), None, tmp_path / "d", command="t",
                parameters={})
    metrics = strict_json(tmp_path / "d" / "metrics.json")
    assert set(metrics) == {"train"}
    fr = metrics["train"]["free_run"]
    assert fr["diverged"] is True and fr["diverged_at"] == 120
    assert all(fr[k] is None for k in ("R", "MSE", "MAE", "MAPE", "RMSE"))
    assert metrics["train"]["one_step"]["MSE"] == pytest.approx(np.mean(np.diff(y) ** 2))
    with (tmp_path / "d" / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[119]["y_free_run"] != "" and rows[120]["y_free_run"] == ""


def test_failure_leaves_no_folder(tmp_path):
    train = record(300, 1)
    with pytest.raises(GepwbError, match="too short"):
        run_dynamic(HammersteinModel(), train, record(4, 2), tmp_path / "x", command="t",
                    parameters={})
    assert not (tmp_path / "x").exists()
    unstable = HammersteinModel(na=1, nb=1, order=1)
    u = np.random.default_rng(0).uniform(0, 1, 300)
    y = lfilter([0, 1.0], [1.0, -1.05], u)  # pole at 1.05
    with pytest.raises(GepwbError, match="unstable"):
        run_dynamic(unstable, (u, y), None, tmp_path / "u", command="t", parameters={})
    assert not any(tmp_path.iterdir())


def test_sweep_csv(tmp_path):
    path = write_sweep(tmp_path / "sweep.csv", [{"order": 1, "MSE": 2.5, "note": "a, b"},
                                                 {"order": 2, "MSE": None, "x": True}])
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["order", "MSE", "note", "x"]
    assert rows[1]["MSE"] == "" and rows[0]["note"] == "a; b"


def cli(args, capsys):
    code = main(args)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_hammerstein_run_and_sweep(tmp_path, capsys):
    tr = write_record(tmp_path / "tr.csv", *record(600, 1))
    va = write_record(tmp_path / "va.csv", *record(400, 2))
    out = tmp_path / "run"
    code, stdout, err = cli(["baseline", "hammerstein", "--data", str(tr), "--validate", str(va),
                             "--input", "throttle_pct", "--output", "torque_nm", "--order", "2",
                             "--na", "4", "--nb", "3", "--sweep", "--seed", "1",
                             "--out", str(out)], capsys)
    assert code == 0, err
    assert "validation free_run" in stdout
    assert (out / "sweep.csv").is_file()
    manifest = strict_json(out / "manifest.json")
    assert set(manifest["data_files"]) == {"train", "validation"}
    assert manifest["parameters"]["order"] == 2


@pytest.mark.parametrize("case, match", [
    ("column", "column 'torque' not found"),
    ("nan", "non-finite"),
    ("short", "too short"),
    ("two_level", "distinct levels"),
    ("option", "takes no option --hidden"),
])
def test_cli_errors_exit_2_with_one_line(tmp_path, capsys, case, match):
    u, y = record(300, 1, levels=[30.0, 70.0] if case == "two_level" else None)
    if case == "nan":
        y[50] = np.nan
    if case == "short":
        u, y = u[:6], y[:6]
    path = write_record(tmp_path / "d.csv", u, y)
    args = ["baseline", "hammerstein", "--data", str(path), "--input", "throttle_pct",
            "--output", "torque" if case == "column" else "torque_nm", "--out",
            str(tmp_path / "o")]
    if case == "option":
        args += ["--hidden", "5"]
    code, _, err = cli(args, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gepwb: error:") and match in lines[0]
    assert not (tmp_path / "o").exists()


def test_cli_missing_model_module_breaks_only_its_command(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(baseline_dynamic.MODELS, "elman",
                        ("baselines.no_such_module", "ElmanNARX", "x"))
    path = write_record(tmp_path / "d.csv", *record(300, 1))
    code, _, err = cli(["baseline", "elman", "--data", str(path), "--input", "throttle_pct",
                        "--output", "torque_nm", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "not available" in err and len(err.strip().splitlines()) == 1


def test_model_options_are_the_parameters_of_that_name():
    import argparse

    parser = argparse.ArgumentParser()
    baseline_dynamic.register(parser.add_subparsers())
    args = parser.parse_args(["hammerstein", "--data", "d.csv", "--input", "u", "--output", "y",
                              "--na", "3", "--nb", "2", "--forgetting", "0.99", "--seed", "5",
                              "--out", "o"])
    params = baseline_dynamic.model_params(args)
    assert params == {"na": 3, "nb": 2, "forgetting": 0.99, "random_state": 5}
    model = baseline_dynamic.build(HammersteinModel, params)
    assert (model.na, model.nb, model.forgetting, model.order) == (3, 2, 0.99, 2)
    with pytest.raises(GepwbError, match="takes no option --hidden, --max-nfev"):
        baseline_dynamic.build(HammersteinModel, {"hidden": 4, "max_nfev": 3})
    args = parser.parse_args(["rbf", "--data", "d.csv", "--input", "a,b", "--output", "y",
                              "--hidden", "7", "--out", "o"])
    assert args.input == ["a", "b"]
    assert baseline_dynamic.model_params(args) == {"hidden": 7, "random_state": 0}


def test_cli_several_inputs_and_focus(tmp_path, capsys):
    rng = np.random.default_rng(4)
    n = 500
    a = np.repeat(rng.uniform(0, 1, n // 5), 5)
    b = np.repeat(rng.uniform(0, 1, n // 10), 10)
    y = lfilter([0.0, 0.5], [1.0, -0.7], a) + lfilter([0.0, 0.3], [1.0, -0.7], b)
    path = tmp_path / "two.csv"
    write_csv(path, ["a", "b", "y"], np.column_stack([a, b, y]))
    out = tmp_path / "run"
    code, _, err = cli(["baseline", "narx", "--data", str(path), "--input", "a,b", "--output",
                        "y", "--na", "1", "--nb", "1", "--hidden", "0", "--focus", "prediction",
                        "--out", str(out)], capsys)
    assert code == 0, err
    params = strict_json(out / "parameters.json")
    assert params["regressors"] == ["y_lag1", "u1_lag1", "u2_lag1"]
    metrics = strict_json(out / "metrics.json")
    assert metrics["train"]["free_run"]["RMSE"] < 1e-6
    assert len(metrics["train"]["residuals"]["one_step"]["cross_correlation"]) == 2
    manifest = strict_json(out / "manifest.json")
    assert manifest["parameters"]["focus"] == "prediction"


def test_cli_select_orders_uses_the_training_record_only(tmp_path, capsys):
    tr = write_record(tmp_path / "tr.csv", *record(500, 1))
    va = write_record(tmp_path / "va.csv", *record(300, 2))
    base = ["baseline", "hammerstein", "--data", str(tr), "--input", "throttle_pct", "--output",
            "torque_nm", "--order", "2", "--select-orders"]
    outs = []
    for extra in ([], ["--validate", str(va)]):
        out = tmp_path / f"run{len(outs)}"
        code, _, err = cli([*base, *extra, "--out", str(out)], capsys)
        assert code == 0, err
        outs.append(out)
    p0, p1 = (strict_json(o / "parameters.json") for o in outs)
    assert p0 == p1  # the validation record is never used to fit or to select
    chosen = strict_json(outs[0] / "manifest.json")["parameters"]["selected_orders"]
    assert chosen["na"] == chosen["nb"] >= 3  # the system (DEN, NUM) is 4th order
