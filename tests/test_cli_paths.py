"""README's command-line paths, each run once as the real console script on small budgets.

Each test runs ``gepwb ...`` in a subprocess (the installed console script next to the
interpreter, else ``python -m gepwb.cli.main``) against the checkout that the tests import, and
asserts on the exit code, the files written and the metrics, with thresholds a regression
would cross: a one-step NARX model of the rig's torque that is not almost exact, or a free run
far below README's figures, means something broke. Nothing here reads summary wording.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

import gepwb

REPO = Path(gepwb.__file__).resolve().parents[1]
DATA = REPO / "datasets"
DYNAMIC = ["--data", str(DATA / "prbs_2000.csv"), "--validate", str(DATA / "square_wave.csv"),
           "--input", "throttle_pct", "--output", "torque_nm"]


def gepwb_argv() -> list[str]:
    script = Path(sys.executable).with_name("gepwb")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gepwb.cli.main"]


def run_gepwb(*args: str, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    return subprocess.run([*gepwb_argv(), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def ok(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_bench_ferreira_pinned_success_count(tmp_path):
    # README: "gepwb bench ferreira --runs 100" gives 99/100 (seed 2001, the default). Any
    # change to the operators, the selection, the fitness or how the random numbers are
    # consumed moves this count: a change that is meant must update README and this pin.
    out = tmp_path / "ferreira.json"
    proc = run_gepwb("bench", "ferreira", "--runs", "100", "--seed", "2001", "--json",
                     str(out), cwd=tmp_path)
    ok(proc)
    res = json.loads(out.read_text())
    assert res["runs"] == 100
    assert res["successes"] == 99


def test_bench_ferreira_seed_2_exports_every_formula(tmp_path):
    # seed 2 has a formula whose SymPy form divides a concrete Float by a concrete zero (a
    # protected division that must become 1, not a ZeroDivisionError); 100/100 succeed
    out = tmp_path / "ferreira.json"
    ok(run_gepwb("bench", "ferreira", "--runs", "100", "--seed", "2", "--json", str(out),
                 cwd=tmp_path))
    res = json.loads(out.read_text())
    assert res["successes"] == 100 and len(res["formulas"]) == 100


@pytest.mark.slow
def test_bench_ferreira_seeds_1_to_10(tmp_path):
    # README: "same, seeds 1-10: 995/1000 successes"
    total = 0
    for seed in range(1, 11):
        out = tmp_path / f"ferreira-{seed}.json"
        ok(run_gepwb("bench", "ferreira", "--runs", "100", "--seed", str(seed), "--json",
                     str(out), cwd=tmp_path))
        total += json.loads(out.read_text())["successes"]
    assert total == 995


def free_run(block: dict) -> dict:
    return block.get("free_run") or block["free-run"]


def one_step(block: dict) -> dict:
    return block.get("one_step") or block["one-step"]


def test_evolve_narx_small_budget(tmp_path):
    out = tmp_path / "narx"
    proc = run_gepwb("evolve-narx", *DYNAMIC, "--na", "2", "--nb", "2", "--nk", "1",
                     "--generations", "30", "--population", "30", "--seed", "0",
                     "--out", str(out), cwd=tmp_path)
    ok(proc)
    for name in ("metrics.json", "predictions.csv", "manifest.json"):
        assert (out / name).is_file(), name
    m = json.loads((out / "metrics.json").read_text())
    val = m["validation"]
    # one step ahead, y(t-1) alone explains almost everything: anything below 0.99 is broken
    assert one_step(val)["R"] > 0.99
    assert math.isfinite(one_step(val)["MSE"]) and one_step(val)["MSE"] < 10.0
    fr = free_run(val)
    assert fr.get("diverged") is not True
    # 30 generations give 0.74 here (README, full budget: 0.9895)
    assert math.isfinite(fr["R"]) and fr["R"] > 0.5
    # the predictions cover both records (2000 + 1000 rows)
    rows = (out / "predictions.csv").read_text().splitlines()
    assert len(rows) - 1 == 3000


def dynamic_validation(metrics: dict) -> tuple[dict, dict]:
    val = metrics["validation"]
    return one_step(val), free_run(val)


# README's figures (free-run R on the square-wave validation record): NARX sigmoidnet 0.9990,
# FFNN 0.9987, Elman 0.9988, RBF 0.752.  Thresholds sit a little below them.
BASELINES = [("narx", 0.995), ("ffnn", 0.995), ("elman", 0.995), ("rbf", 0.70)]


@pytest.mark.slow
@pytest.mark.parametrize("model, min_free_run_r", BASELINES)
def test_dynamic_baselines_reach_readme_figures(tmp_path, model, min_free_run_r):
    out = tmp_path / model
    proc = run_gepwb("baseline", model, *DYNAMIC, "--seed", "0", "--out", str(out),
                     cwd=tmp_path)
    ok(proc)
    m = json.loads((out / "metrics.json").read_text())
    step, fr = dynamic_validation(m)
    assert step["R"] > 0.99
    assert fr.get("diverged") is not True
    assert fr["R"] > min_free_run_r, fr
    assert (out / "predictions.csv").is_file()


def rows_of(report: dict, part: str) -> list[dict]:
    rows = report[part]
    return rows if isinstance(rows, list) else list(rows.values())


@pytest.mark.slow
def test_report_small_budget(tmp_path):
    out = tmp_path / "report"
    proc = run_gepwb("report", "--steady", str(DATA / "steady_state_81.csv"),
                     "--train", str(DATA / "prbs_2000.csv"),
                     "--validate", str(DATA / "square_wave.csv"),
                     "--generations", "20", "--runs", "1", "--seed", "0",
                     "--out", str(out), cwd=tmp_path)
    ok(proc)
    assert (out / "report.md").is_file() and (out / "report.md").stat().st_size > 200
    report = json.loads((out / "report.json").read_text())
    assert list(out.glob("figure_*.svg")), "no figures"
    steady = rows_of(report, "steady")
    by = {(r["model"].lower(), r["target"]): r for r in steady}
    # the ANN fits the rig's smooth steady map almost exactly (README: test R 0.9999, 0.9998)
    assert by[("ann", "torque_nm")]["test_R"] > 0.995
    assert by[("ann", "bsfc_g_per_kwh")]["test_R"] > 0.995
    # 20 generations of GEP already correlate well on both targets. The bound was 0.5 for BSFC
    # while the final choice took the simplest model within 2 % on a 12-row validation
    # carve-out alone, among an archive crowded by blow-ups (test R 0.59 on seed 0); with an
    # archive of valid models only, the choice on every training row, constant optimisation
    # and the envelope gate, seed 0 gives 0.96 (BSFC) and 0.98 (torque) and seeds 0-3 at least
    # 0.92 (measured with GEPRegressor at the report's budget, 2026-12-15)
    assert by[("gep", "torque_nm")]["test_R"] > 0.9
    assert by[("gep", "bsfc_g_per_kwh")]["test_R"] > 0.9
    dynamic = {r["model"].lower(): r for r in rows_of(report, "dynamic")}
    assert dynamic["hammerstein"]["validation_free_run_R"] > 0.99
    assert dynamic["narx"]["validation_free_run_R"] > 0.995
