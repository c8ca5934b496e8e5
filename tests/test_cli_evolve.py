"""``gepwb evolve`` and ``gepwb export``: run folder files, exact exports, one-line errors.

Tiny runs (population 20, 10 generations). The exported files are checked against the run's
own predictions.csv (formula.py to 1e-9 relative, formula.txt through SymPy, formula.c through
gcc), and every bad input must give exit code 2, one line on stderr and no folder.
"""

from __future__ import annotations

import csv
import ctypes
import importlib.util
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from gepwb.cli.main import main

FEATURES = ("speed_rpm", "torque_nm")
TARGET = "fuel_g_per_s"


def write_table(path: Path, n: int = 81, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    speed = rng.uniform(1000.0, 4000.0, n)
    torque = rng.uniform(10.0, 90.0, n)
    fuel = 0.05 + 2.0e-5 * speed * torque / 10.0 + rng.normal(0.0, 0.01, n)
    lines = [",".join((*FEATURES, TARGET, "label"))]
    lines += [
        f"{s!r},{t!r},{f!r},pt{i}"
        for i, (s, t, f) in enumerate(
            zip(speed.tolist(), torque.tolist(), fuel.tolist(), strict=True)
        )
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def evolve_args(data: Path, out: Path, *extra: str) -> list[str]:
    return [
        "evolve", "--data", str(data), "--target", TARGET, "--features", ",".join(FEATURES),
        "--test-size", "18", "--seed", "3", "--generations", "10", "--population", "20",
        "--head", "4", "--genes", "2", "--linker", "add",
        "--functions", "add,sub,mul,div,sqrt,ln", "--jobs", "1", "--out", str(out), *extra,
    ]  # fmt: skip


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("evolve")
    data = write_table(d / "table.csv")
    out = d / "run"
    assert main(evolve_args(data, out, "--no-progress")) == 0
    return out


def read_predictions(folder: Path) -> dict[str, np.ndarray]:
    with (folder / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {
        "row": np.array([int(r["row"]) for r in rows]),
        "split": np.array([r["split"] for r in rows]),
        "y_true": np.array([float(r["y_true"]) for r in rows]),
        "y_pred": np.array([float(r["y_pred"]) for r in rows]),
    }


def input_columns(folder: Path) -> dict[str, np.ndarray]:
    data = Path(json.loads((folder / "manifest.json").read_text())["data_file"])
    with data.open() as fh:
        rows = list(csv.DictReader(fh))
    return {f: np.array([float(r[f]) for r in rows]) for f in FEATURES}


# ----------------------------------------------------------------------------- run folder


def test_run_folder_holds_every_file(run_dir: Path) -> None:
    for name in (
        "manifest.json",
        "metrics.json",
        "predictions.csv",
        "formula.tex",
        "formula.py",
        "formula.txt",
        "formula.c",
        "formula.json",
        "history.csv",
        "parity.png",
    ):
        assert (run_dir / name).is_file(), name
    assert (run_dir / "parity.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    for split in ("train", "test"):
        assert {"R", "MSE", "MAE", "MAPE"} <= set(metrics[split])
    manifest = json.loads((run_dir / "manifest.json").read_text())
    assert manifest["target"] == TARGET and manifest["features"] == list(FEATURES)
    assert (manifest["n_train"], manifest["n_test"]) == (63, 18)  # the thesis's 63/18 split
    assert "--test-size 18" in manifest["command"]
    pred = read_predictions(run_dir)
    assert list(pred["row"]) == list(range(81))
    assert (pred["split"] == "train").sum() == 63 and (pred["split"] == "test").sum() == 18
    with (run_dir / "history.csv").open() as fh:
        history = list(csv.DictReader(fh))
    assert 1 <= len(history) <= 11


def test_metrics_agree_with_predictions(run_dir: Path) -> None:
    pred = read_predictions(run_dir)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    for split in ("train", "test"):
        m = pred["split"] == split
        err = pred["y_true"][m] - pred["y_pred"][m]
        assert metrics[split]["MSE"] == pytest.approx(np.mean(err**2), rel=1e-9)
        r = np.corrcoef(pred["y_true"][m], pred["y_pred"][m])[0, 1]
        assert metrics[split]["R"] == pytest.approx(r, rel=1e-9)


def test_formula_py_reproduces_predictions(run_dir: Path) -> None:
    src = (run_dir / "formula.py").read_text()
    imports = [ln for ln in src.splitlines() if ln.startswith(("import ", "from "))]
    assert imports == ["import numpy as np"]  # numpy only
    spec = importlib.util.spec_from_file_location("formula_under_test", run_dir / "formula.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    got = module.model(**input_columns(run_dir))
    np.testing.assert_allclose(got, read_predictions(run_dir)["y_pred"], rtol=1e-9, atol=0)


def test_formula_txt_through_sympy_gives_the_predictions(run_dir: Path) -> None:
    text = (run_dir / "formula.txt").read_text().strip()
    expr = sp.parse_expr(text)
    assert {s.name for s in expr.free_symbols} <= set(FEATURES)
    symbols = [sp.Symbol(f) for f in FEATURES]
    fn = sp.lambdify(symbols, expr, "numpy")
    cols = input_columns(run_dir)
    with np.errstate(all="ignore"):
        got = np.broadcast_to(np.asarray(fn(*(cols[f] for f in FEATURES)), float), (81,))
    np.testing.assert_allclose(got, read_predictions(run_dir)["y_pred"], rtol=1e-9, atol=1e-12)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not found")
def test_formula_c_compiles_and_gives_the_predictions(run_dir: Path, tmp_path: Path) -> None:
    lib = tmp_path / "libformula.so"
    cmd = [
        "gcc",
        "-std=c99",
        "-O2",
        "-Wall",
        "-Werror",
        "-shared",
        "-fPIC",
        str(run_dir / "formula.c"),
        "-o",
        str(lib),
        "-lm",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    fn = ctypes.CDLL(str(lib)).model
    fn.restype = ctypes.c_double
    fn.argtypes = [ctypes.c_double, ctypes.c_double]
    cols = input_columns(run_dir)
    got = np.array([fn(a, b) for a, b in zip(cols[FEATURES[0]], cols[FEATURES[1]], strict=True)])
    np.testing.assert_allclose(got, read_predictions(run_dir)["y_pred"], rtol=1e-9, atol=0)


def test_same_seed_same_run_and_a_progress_bar(run_dir: Path, tmp_path: Path, capsys) -> None:
    data = Path(json.loads((run_dir / "manifest.json").read_text())["data_file"])
    assert main(evolve_args(data, tmp_path / "again")) == 0
    err = capsys.readouterr().err
    assert "%|" in err or "it/s" in err or "gen" in err  # tqdm's bar on stderr
    assert (tmp_path / "again" / "formula.txt").read_text() == (run_dir / "formula.txt").read_text()
    a, b = read_predictions(run_dir), read_predictions(tmp_path / "again")
    np.testing.assert_array_equal(a["y_pred"], b["y_pred"])


# ----------------------------------------------------------------------------- export


@pytest.mark.parametrize(
    ("fmt", "file"),
    [("latex", "formula.tex"), ("python", "formula.py"), ("sympy", "formula.txt"),
     ("c", "formula.c")],
)  # fmt: skip
def test_export_prints_each_format(run_dir: Path, fmt: str, file: str, capsys) -> None:
    assert main(["export", str(run_dir), "--format", fmt]) == 0
    out = capsys.readouterr().out
    assert out.strip() == (run_dir / file).read_text().strip()


def test_export_errors(tmp_path: Path, capsys) -> None:
    assert main(["export", str(tmp_path / "nope"), "--format", "latex"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gepwb: error:") and "not found" in err[0]
    (tmp_path / "empty").mkdir()
    assert main(["export", str(tmp_path / "empty"), "--format", "python"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "formula.json" in err[0]


# ----------------------------------------------------------------------------- errors


def _bad_inputs(tmp: Path) -> dict[str, tuple[Path, list[str], str]]:
    good = write_table(tmp / "good.csv")
    text = good.read_text().splitlines()
    nan = tmp / "nan.csv"
    nan.write_text("\n".join([text[0], *text[1:5], "1.0,nan,0.3,x", *text[5:]]) + "\n")
    const = tmp / "const.csv"
    rows = [line.split(",") for line in text[1:]]
    const.write_text("\n".join([text[0]] + [f"{r[0]},{r[1]},0.25,{r[3]}" for r in rows]) + "\n")
    few = tmp / "few.csv"
    few.write_text("\n".join(text[:6]) + "\n")  # 5 rows, 4 for test leaves 1 for training
    return {
        "missing file": (tmp / "absent.csv", [], "not found"),
        "missing column": (good, ["--features", "speed_rpm,rpm_typo"], "rpm_typo"),
        "non-numeric column": (good, ["--features", "speed_rpm,label"], "label"),
        "nan": (nan, [], "non-finite"),
        "too few rows": (few, ["--test-size", "4"], "too few rows"),
        "constant target": (const, [], "constant"),
        "unknown function": (good, ["--functions", "add,frobnicate"], "frobnicate"),
        "target is a feature": (good, ["--features", f"speed_rpm,{TARGET}"], TARGET),
    }


@pytest.mark.parametrize(
    "case",
    ["missing file", "missing column", "non-numeric column", "nan", "too few rows",
     "constant target", "unknown function", "target is a feature"],
)  # fmt: skip
def test_bad_input_one_line_exit_2_no_folder(tmp_path: Path, capsys, case: str) -> None:
    data, extra, needle = _bad_inputs(tmp_path)[case]
    out = tmp_path / "results" / "run"
    args = evolve_args(data, out, "--no-progress")
    for flag, value in zip(extra[::2], extra[1::2], strict=True):
        args[args.index(flag) + 1] = value
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("gepwb: error:") and needle in err[0]
    assert not out.exists()
    leftovers = list(out.parent.iterdir()) if out.parent.exists() else []
    assert leftovers == []


@pytest.mark.parametrize(
    "extra",
    [
        ["--linker", "mul", "--no-linear-scaling", "--fitness", "mae", "--no-constants"],
        ["--selection", "roulette", "--fitness", "r2", "--runs", "2", "--test-frac", "0.25"],
    ],
)
def test_other_settings_still_export_exactly(run_dir: Path, tmp_path: Path, extra) -> None:
    data = Path(json.loads((run_dir / "manifest.json").read_text())["data_file"])
    args = evolve_args(data, tmp_path / "run", "--no-progress")
    if "--test-frac" in extra:  # the split options exclude each other
        i = args.index("--test-size")
        del args[i : i + 2]
    assert main(args + extra) == 0  # argparse: a later option overrides an earlier one
    out = tmp_path / "run"
    pred = read_predictions(out)["y_pred"]
    spec = importlib.util.spec_from_file_location("formula_other", out / "formula.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    np.testing.assert_allclose(module.model(**input_columns(out)), pred, rtol=1e-9, atol=0)
    expr = sp.parse_expr((out / "formula.txt").read_text().strip())
    fn = sp.lambdify([sp.Symbol(f) for f in FEATURES], expr, "numpy")
    cols = input_columns(out)
    got = np.broadcast_to(np.asarray(fn(*(cols[f] for f in FEATURES)), float), pred.shape)
    np.testing.assert_allclose(got, pred, rtol=1e-9, atol=1e-12)
    manifest = json.loads((out / "manifest.json").read_text())
    assert all(e in manifest["command"] for e in extra if e.startswith("--"))
