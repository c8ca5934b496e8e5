"""GEP-NARX with several inputs, end to end: ``gepwb evolve-narx --input a,b --nb 2,1 --nk 1,2``
recovers a known two-input system in free run; the run folder's formula.py, ``gepwb predict``
and ``gepwb export`` handle every input; the model does not depend on ``--validate`` or
``--jobs``; bad input is refused in one line with nothing written."""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gepwb
from gepwb.engine.narx import GEPNARX

REPO = Path(gepwb.__file__).resolve().parents[1]
ORDERS = ["--na", "1", "--nb", "2,1", "--nk", "1,2"]


def system(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y(t) = 0.5 y(t-1) + 0.5 a(t-1) - 0.5 a(t-2) b(t-2): input a with lags 1, 2 (nb 2,
    nk 1), input b with lag 2 (nb 1, nk 2); a and b random staircases."""
    rng = np.random.default_rng(seed)
    a = np.repeat(rng.uniform(-1, 1, n // 8 + 1), 8)[:n]
    b = np.repeat(rng.uniform(-1, 1, n // 5 + 1), 5)[:n]
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 0.5 * y[t - 1] + 0.5 * a[t - 1] - 0.5 * a[t - 2] * b[t - 2]
    return a, b, y


def write(path: Path, a: np.ndarray, b: np.ndarray, y: np.ndarray) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["flow", "speed", "temp"])
        w.writerows(zip(a.tolist(), b.tolist(), y.tolist(), strict=True))
    return path


def run_gepwb(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    env.pop("GEPWB_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "gepwb.cli.main", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def evolve(folder: Path, out: str, *extra: str, validate: bool = True,
           orders: list[str] = ORDERS, generations: str = "300"
           ) -> subprocess.CompletedProcess:
    val = ["--validate", "val.csv"] if validate else []
    proc = run_gepwb("evolve-narx", "--data", "train.csv", *val, "--input", "flow,speed",
                     "--output", "temp", *orders, "--functions", "+,-,*", "--generations",
                     generations, "--seed", "0", "--no-progress", *extra, "--out", out,
                     cwd=folder)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def predictions(folder: Path, split: str) -> dict[str, np.ndarray]:
    with open(folder / "predictions.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["split"] == split]
    return {k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])
            for k in ("y_true", "y_one_step", "y_free_run")}


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> tuple[Path, dict[str, np.ndarray]]:
    folder = tmp_path_factory.mktemp("multi")
    a, b, y = system(500, 0)
    av, bv, yv = system(400, 1)
    write(folder / "train.csv", a, b, y)
    write(folder / "val.csv", av, bv, yv)
    evolve(folder, "run")
    return folder, {"a": av, "b": bv, "y": yv}


def test_two_input_system_recovered_in_free_run(fitted):
    folder, val = fitted
    run = folder / "run"
    params = json.loads((run / "parameters.json").read_text())
    assert (params["na"], params["nb"], params["nk"]) == (1, [2, 1], [1, 2])
    assert params["regressors"] == ["y_lag1", "u1_lag1", "u1_lag2", "u2_lag2"]
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["parameters"]["inputs"] == ["flow", "speed"]
    p = predictions(run, "validation")
    yv = val["y"]
    assert np.allclose(p["y_true"], yv)
    assert np.array_equal(p["y_free_run"][:2], yv[:2])  # max_lag 2: measured start
    rmse = float(np.sqrt(np.mean((p["y_free_run"][2:] - yv[2:]) ** 2)))
    assert rmse < 0.01 * float(np.std(yv))
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["validation"]["free_run"]["RMSE"] == pytest.approx(rmse, rel=1e-6, abs=1e-12)


def test_formula_py_simulates_the_free_run_of_predictions_csv(fitted):
    folder, val = fitted
    run = folder / "run"
    spec = importlib.util.spec_from_file_location("multi_formula", run / "formula.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    p = predictions(run, "validation")
    sim = mod.simulate(y_init=val["y"][:2], flow=val["a"], speed=val["b"])
    assert sim.shape == val["y"].shape and np.array_equal(sim[:2], val["y"][:2])
    assert np.max(np.abs(sim - p["y_free_run"])) < 1e-6
    a, b, y = val["a"], val["b"], val["y"]
    step = mod.model(y_lag1=y[1:-1], u1_lag1=a[1:-1], u1_lag2=a[:-2], u2_lag2=b[:-2])
    assert np.max(np.abs(step - p["y_one_step"][2:])) < 1e-6
    with pytest.raises(ValueError, match="same length"):
        mod.simulate(y_init=y[:2], flow=a, speed=b[:-1])
    tex = (run / "formula.tex").read_text()
    for name in ("{temp}{\\left(t - 1 \\right)}", "{flow}{\\left(t - 1 \\right)}",
                 "{flow}{\\left(t - 2 \\right)}", "{speed}{\\left(t - 2 \\right)}"):
        assert name in tex
    c_src = (run / "formula.c").read_text()
    assert "int simulate(int n, double *y, const double *flow, const double *speed)" in c_src
    assert "flow[t - 2]" in c_src and "speed[t - 2]" in c_src


def test_predict_and_export_accept_the_run(fitted):
    folder, val = fitted
    run = folder / "run"
    proc = run_gepwb("predict", "run", "--data", "val.csv", "--out", "pred.csv", cwd=folder)
    assert proc.returncode == 0, proc.stderr
    with open(folder / "pred.csv", newline="") as fh:
        got = np.array([float(r["y_pred"]) for r in csv.DictReader(fh)])
    free = predictions(run, "validation")["y_free_run"]
    assert np.allclose(got, free, rtol=1e-12, atol=1e-12)
    model = gepwb.load_run(run)
    assert model.kind == "narx" and model.inputs == ["flow", "speed"]
    assert model.input_names == ["flow", "speed", "temp"]
    sim = model.predict({"flow": val["a"], "speed": val["b"], "temp": val["y"]})
    assert np.allclose(sim, free, rtol=1e-12, atol=1e-12)
    one = model.one_step(np.column_stack([val["a"], val["b"]]), val["y"])
    assert np.allclose(one, predictions(run, "validation")["y_one_step"], atol=1e-12)
    proc = run_gepwb("export", "run", "--format", "c", cwd=folder)
    assert proc.returncode == 0 and "u2_lag2" in proc.stdout, proc.stderr
    from gepwb.workflows.export import render

    for fmt in ("python", "sympy", "latex"):
        assert render(run, fmt).strip(), fmt
    # the run's inputs are all needed
    from gepwb.data import DataError
    from gepwb.workflows.predict import predict_csv

    (folder / "short.csv").write_text("flow,temp\n" + "\n".join(
        f"{x},{z}" for x, z in zip(val["a"], val["y"], strict=True)) + "\n")
    with pytest.raises(DataError, match="speed"):
        predict_csv(run, folder / "short.csv", folder / "p2.csv")
    assert not (folder / "p2.csv").exists()


def test_model_identical_without_validate_and_with_two_jobs(fitted):
    folder, _ = fitted
    evolve(folder, "run_nv", "--jobs", "2", validate=False)
    assert (folder / "run_nv" / "formula.json").read_text() == \
        (folder / "run" / "formula.json").read_text()


def test_orders_chosen_per_input_on_the_training_record(fitted):
    folder, _ = fitted
    small = ("--runs", "1", "--population", "20")
    evolve(folder, "sel", *small, orders=[], generations="20")
    evolve(folder, "sel_nv", *small, orders=[], generations="20", validate=False)
    p1 = json.loads((folder / "sel" / "parameters.json").read_text())
    p2 = json.loads((folder / "sel_nv" / "parameters.json").read_text())
    assert p1 == p2
    assert isinstance(p1["nb"], list) and len(p1["nb"]) == 2
    assert isinstance(p1["nk"], list) and len(p1["nk"]) == 2


def test_select_orders_finds_each_inputs_delay():
    """The surrogate search on two inputs gives each input its own nb and nk, and the lags
    chosen hold every lag the system uses (a(t-1), a(t-2), b(t-2))."""
    a, b, y = system(600, 2)
    chosen, rows = GEPNARX.select_orders(np.column_stack([a, b]), y)
    assert isinstance(chosen["nb"], tuple) and len(chosen["nb"]) == 2
    k_b = range(chosen["nk"][1], chosen["nk"][1] + chosen["nb"][1])
    k_a = range(chosen["nk"][0], chosen["nk"][0] + chosen["nb"][0])
    assert 2 in k_b and 1 in k_a and 2 in k_a
    assert min(r["tail_free_run_MSE"] for r in rows) < 1e-12


@pytest.mark.parametrize("args, words", [
    (["--input", "flow,nope"], "nope"),
    (["--input", "flow,speed", "--nb", "1,2,3"], "--nb gives 3 values for 2 input"),
    (["--input", "flow,speed", "--nk", "1,x"], "--nk"),
    (["--input", "flow,flow"], "twice"),
    (["--input", "flow,temp"], "also given as an input"),
    (["--input", "flow,speed", "--warm-start", "0,2"], "--warm-start"),
])
def test_bad_multi_input_is_refused(tmp_path, args, words):
    a, b, y = system(60, 0)
    write(tmp_path / "train.csv", a, b, y)
    proc = run_gepwb("evolve-narx", "--data", "train.csv", *args, "--output", "temp",
                     "--generations", "2", "--population", "10", "--out", "run", cwd=tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("gepwb") and words in lines[0], lines
    assert {p.name for p in tmp_path.iterdir()} == {"train.csv"}
