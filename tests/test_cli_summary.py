"""The console script's summary: its lines, its ``--json`` object, a clean stderr, --split-seed.

Each test runs the installed ``gepwb`` console script in a subprocess from an empty folder on
the bundled ``steady_state_81`` (addressed by name), with small settings. The summary's
numbers are checked against the run folder the same command wrote (metrics.json,
predictions.csv), and the printed formula is evaluated on the data to show it is the model.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

FEATURES = ("spark_advance_deg", "throttle_pct", "speed_rpm")
SMALL = ["--generations", "30", "--population", "20", "--head", "4", "--genes", "2"]


def gepwb_command() -> list[str]:
    script = Path(sys.executable).with_name("gepwb")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "gepwb.cli.main"]


def run_gepwb(cwd: Path, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    return subprocess.run([*gepwb_command(), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def evolve(cwd: Path, out: str, *extra: str) -> subprocess.CompletedProcess:
    return run_gepwb(cwd, "evolve", "--data", "steady_state_81", "--target", "torque_nm",
                     "--features", ",".join(FEATURES), "--test-size", "18", *SMALL,
                     "--out", out, *extra)


def steady_columns() -> dict[str, np.ndarray]:
    from gepwb.bundled import resolve_data

    with resolve_data("steady_state_81").open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in (*FEATURES, "torque_nm")}


def split_rows(folder: Path) -> dict[str, list[int]]:
    with (folder / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    return {s: [int(r["row"]) for r in rows if r["split"] == s] for s in ("train", "test")}


def assert_clean_stderr(err: str) -> None:
    for needle in ("Warning", "warnings.warn", "Traceback"):
        assert needle not in err, err


@pytest.fixture(scope="module")
def text_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess]:
    cwd = tmp_path_factory.mktemp("summary")
    res = evolve(cwd, "r", "--runs", "2")
    assert res.returncode == 0, res.stderr
    return cwd, res


def test_summary_lines_match_the_run_folder(text_run) -> None:
    cwd, res = text_run
    lines = res.stdout.strip().splitlines()
    assert lines[0].startswith("gepwb evolve: torque_nm from spark_advance_deg")
    fields = dict(ln.strip().split(": ", 1) for ln in lines[1:])
    keys = [k for k in fields if k != "protected"]  # named when protected functions occur
    assert keys == ["formula", "size", "train", "test", "pareto", "choice", "runs", "time",
                    "folder"]
    with (cwd / "r" / "pareto.csv").open() as fh:  # the trade-off line reads pareto.csv's rows
        front = list(csv.DictReader(fh))
    chosen = next(r for r in front if r["chosen"] == "1")
    assert fields["pareto"].startswith(f"{len(front)} models in pareto.csv")
    assert f"chosen {chosen['complexity']}: {float(chosen['train_loss']):.4g}" in fields["pareto"]
    sizes = {int(r["complexity"]): float(r["train_loss"]) for r in front}
    if "; simpler " in fields["pareto"]:
        shown = [p.split(": ") for p in fields["pareto"].split("; simpler ")[1].split(", ")]
        assert all(int(c) < int(chosen["complexity"]) for c, _ in shown)
        assert all(f"{sizes[int(c)]:.4g}" == v for c, v in shown)
    # the choice line: the default rule's choice beside the model of lowest validation loss
    assert fields["choice"].startswith("accurate: chosen ")
    assert (f"chosen {chosen['complexity']} nodes, train {float(chosen['train_loss']):.4g} / "
            f"validation {float(chosen['validation_loss']):.4g}") in fields["choice"]
    accurate = min(front, key=lambda r: (float(r["validation_loss"]), int(r["complexity"])))
    if accurate is not chosen and accurate["complexity"] != chosen["complexity"]:
        assert (f"most accurate on the carve-out {accurate['complexity']} nodes, train "
                f"{float(accurate['train_loss']):.4g} / validation "
                f"{float(accurate['validation_loss']):.4g}") in fields["choice"]
    metrics = json.loads((cwd / "r" / "metrics.json").read_text())
    for split, n in (("train", 63), ("test", 18)):
        assert f"R {metrics[split]['R']:.5g}" in fields[split]
        assert f"RMSE {metrics[split]['RMSE']:.5g}" in fields[split]
        assert f"({n} rows)" in fields[split]
    assert fields["folder"] == "r"
    evolution = json.loads((cwd / "r" / "evolution.json").read_text())
    assert fields["runs"].startswith("2 runs + 2 compact, final losses ")  # 2 by default
    best = evolution["best_run"]
    assert fields["runs"].endswith(f"is from {'compact ' if best >= 2 else ''}run {best}")
    assert f"{evolution['n_evaluations']:,} evaluations" in fields["time"]
    assert_clean_stderr(res.stderr)


def test_printed_formula_reproduces_the_predictions(text_run) -> None:
    cwd, res = text_run
    line = next(ln for ln in res.stdout.splitlines() if ln.strip().startswith("formula: "))
    lhs, rhs = line.strip().split(": ", 1)[1].split(" = ", 1)
    assert lhs == "torque_nm"
    expr = sp.sympify(rhs, locals={f: sp.Symbol(f) for f in FEATURES})
    cols = steady_columns()
    fn = sp.lambdify([sp.Symbol(f) for f in FEATURES], expr, "numpy")
    with np.errstate(all="ignore"):
        got = np.broadcast_to(np.asarray(fn(*(cols[f] for f in FEATURES)), float), (81,))
    with (cwd / "r" / "predictions.csv").open() as fh:
        pred = np.array([float(r["y_pred"]) for r in csv.DictReader(fh)])
    # constants rounded "faithfully": within 1e-5 of the predictions' range
    assert np.max(np.abs(got - pred)) <= 1e-5 * np.ptp(pred) + 1e-12


def test_json_is_one_object_with_formula_test_r_and_folder(tmp_path: Path) -> None:
    res = evolve(tmp_path, "j", "--json")
    assert res.returncode == 0, res.stderr
    obj = json.loads(res.stdout)  # the whole of stdout is one JSON object
    metrics = json.loads((tmp_path / "j" / "metrics.json").read_text())
    assert obj["test"]["R"] == pytest.approx(metrics["test"]["R"], rel=1e-12)
    assert obj["train"]["RMSE"] == pytest.approx(metrics["train"]["RMSE"], rel=1e-12)
    assert obj["folder"] == "j" and (tmp_path / obj["folder"] / "formula.json").is_file()
    assert isinstance(obj["formula"], str) and obj["size"] >= 1
    with (tmp_path / "j" / "pareto.csv").open() as fh:  # one count of nodes everywhere
        chosen = [r for r in csv.DictReader(fh) if r["chosen"] == "1"]
    assert [int(r["complexity"]) for r in chosen] == [obj["size"]]
    assert obj["evaluations"] > 0 and obj["seconds"] > 0
    assert obj["runs"] == len(obj["run_losses"]) == len(obj["compact_runs"])
    assert 0 <= obj["best_run"] < obj["runs"]
    assert_clean_stderr(res.stderr)


def test_quiet_leaves_stderr_empty(tmp_path: Path) -> None:
    res = evolve(tmp_path, "q", "--quiet")
    assert res.returncode == 0 and res.stderr == ""
    assert "formula" in res.stdout


def test_split_seed_fixes_the_split_while_seed_varies_the_evolution(tmp_path: Path) -> None:
    a = evolve(tmp_path, "a", "--seed", "3", "--json", "-q")
    b = evolve(tmp_path, "b", "--seed", "4", "--split-seed", "3", "--json", "-q")
    c = evolve(tmp_path, "c", "--seed", "4", "--json", "-q")
    assert a.returncode == b.returncode == c.returncode == 0
    assert split_rows(tmp_path / "a") == split_rows(tmp_path / "b")  # same split
    assert split_rows(tmp_path / "b") != split_rows(tmp_path / "c")  # split follows --seed
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert (jb["seed"], jb["split_seed"]) == (4, 3)
    assert ja["formula"] != jb["formula"]  # another evolution on the same rows


def test_help_shows_defaults_and_what_jobs_parallelises() -> None:
    res = run_gepwb(Path.cwd(), "evolve", "--help")
    text = " ".join(res.stdout.split())
    # the CLI's defaults are the estimator's (one record of them): read from its signature
    import inspect

    from gepwb.engine.regressor import GEPRegressor
    sig = inspect.signature(GEPRegressor).parameters
    gens, pop, runs = (sig[k].default for k in ("generations", "population", "n_runs"))
    assert f"--generations GENERATIONS generations per run (default: {gens})" in text
    assert f"--population POPULATION chromosomes in the population (default: {pop})" in text
    assert f"is kept (default: {runs})" in text
    assert "parallelises across --runs (one run uses several cores only on large data" in text
    narx = " ".join(run_gepwb(Path.cwd(), "evolve-narx", "--help").stdout.split())
    for flag in ("--fitness", "--linker", "--constants", "--checkpoint", "--no-progress",
                 "--backend", "--evaluator"):
        assert flag in narx and flag in text
    assert "(default: 1000)" in narx  # its own generations default


def test_evolve_narx_summary_and_json(tmp_path: Path) -> None:
    base = ["evolve-narx", "--data", "prbs_2000", "--validate", "square_wave", "--input",
            "throttle_pct", "--output", "torque_nm", "--runs", "1", *SMALL]
    res = run_gepwb(tmp_path, *base, "--out", "n")
    assert res.returncode == 0, res.stderr
    fields = dict(ln.strip().split(": ", 1) for ln in res.stdout.strip().splitlines()[1:])
    metrics = json.loads((tmp_path / "n" / "metrics.json").read_text())
    for split in ("train", "validation"):
        for mode in ("one_step", "free_run"):
            block = metrics[split][mode]
            text = fields[f"{split} {mode}"]
            assert text.startswith("diverged") if block.get("diverged") else \
                text.startswith(f"R {block['R']:.5g}  RMSE {block['RMSE']:.5g}")
    assert fields["formula"].startswith("torque_nm(t) = ") and fields["folder"] == "n"
    assert_clean_stderr(res.stderr)
    res = run_gepwb(tmp_path, *base, "--out", "j", "--json", "-q")
    obj = json.loads(res.stdout)
    assert obj["validation"]["one_step"]["R"] == pytest.approx(
        json.loads((tmp_path / "j" / "metrics.json").read_text())["validation"]["one_step"]["R"])
    assert obj["folder"] == "j" and obj["formula"]


def test_baselines_print_the_same_shape(tmp_path: Path) -> None:
    ann = run_gepwb(tmp_path, "baseline", "ann", "--data", "steady_state_81", "--target",
                    "torque_nm", "--features", ",".join(FEATURES), "--test-size", "18",
                    "--restarts", "1", "--max-nfev", "200", "--out", "a", "--json")
    assert ann.returncode == 0, ann.stderr
    obj = json.loads(ann.stdout)
    metrics = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert obj["test"]["R"] == pytest.approx(metrics["test"]["R"]) and obj["folder"] == "a"
    ham = run_gepwb(tmp_path, "baseline", "hammerstein", "--data", "prbs_2000", "--validate",
                    "square_wave", "--input", "throttle_pct", "--output", "torque_nm",
                    "--order", "1", "--out", "h")
    assert ham.returncode == 0, ham.stderr
    lines = ham.stdout.strip().splitlines()
    assert lines[0].startswith("gepwb baseline hammerstein: torque_nm from throttle_pct")
    keys = [ln.strip().split(": ", 1)[0] for ln in lines[1:]]
    assert keys == ["train one_step", "train free_run", "validation one_step",
                    "validation free_run", "time", "folder"]
    assert_clean_stderr(ann.stderr + ham.stderr)


def test_negative_target_names_the_fix(tmp_path: Path) -> None:
    rows = ["a,b,y", *(f"{i / 10},{(i * 7 % 11) / 10},{i / 10 - 1.5}" for i in range(30))]
    (tmp_path / "neg.csv").write_text("\n".join(rows) + "\n")
    res = run_gepwb(tmp_path, "baseline", "ann", "--data", "neg.csv", "--target", "y",
                    "--features", "a,b", "--out", "o")
    assert res.returncode == 2 and not (tmp_path / "o").exists()
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("gepwb: error:") and "--normalisation minmax" in line


def test_run_bar_counts_runs_times_generations_and_keeps_its_last_line() -> None:
    import io

    from gepwb.cli.console import Console

    stream = io.StringIO()
    console = Console(stream=stream)
    bar = console.run_bar(3, 10)
    bar.on_generation(0, 1, 5.0)
    assert stream.getvalue() == ""  # not drawn before the second report (numba compiles first)
    for run in range(3):
        for gen in range(1, 8):  # each run stops early at generation 7 (a target reached)
            bar.on_generation(run, gen, 5.0 / gen)
    assert bar.n_done == 21 and bar._bar.n == 21  # 3 runs x 7 generations on the bar
    console.close_bar()
    last = stream.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert "30/30" in last and "100%" in last and "best loss 0.7143" in last
    assert stream.getvalue().endswith("\n")  # the final line stays


def test_verbose_times_the_stages(tmp_path: Path) -> None:
    res = evolve(tmp_path, "v", "--verbose", "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "exporting the formula (SymPy, LaTeX, Python, C): done in" in res.stderr
    assert "writing the run folder v: done in" in res.stderr
    assert_clean_stderr(res.stderr)


def test_finer_engine_flags_reach_the_engine_and_their_help_matches_its_defaults(
        tmp_path: Path, capsys) -> None:
    from gepwb.cli.main import main
    from gepwb.cli.options import RATE_NAMES
    from gepwb.engine.regressor import GEPRegressor

    defaults = GEPRegressor().get_params()
    assert set(RATE_NAMES) <= set(defaults)
    with pytest.raises(SystemExit):
        main(["evolve", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default: the engine's, {defaults['tournament_size']})" in text
    assert f"(default: the engine's, {defaults['checkpoint_every']})" in text
    lo, hi = defaults["constant_range"]
    assert f"(default: the engine's, {lo:g},{hi:g})" in text
    args = ["evolve", "--data", "steady_state_81", "--target", "torque_nm", "--features",
            ",".join(FEATURES), *SMALL, "--tournament-size", "5", "--constant-range=-2,3",
            "--rates", "mutation=0.2,one_point=0.5", "--quiet", "--out", str(tmp_path / "f")]
    assert main(args) == 0
    manifest = json.loads((tmp_path / "f" / "manifest.json").read_text())
    reg = manifest["parameters"]["regressor"]
    assert (reg["tournament_size"], reg["mutation"], reg["one_point"]) == (5, 0.2, 0.5)
    assert reg["constant_range"] == [-2.0, 3.0]
    assert "--rates mutation=0.2,one_point=0.5" in manifest["command"]
    with pytest.raises(SystemExit) as stop:  # argparse refuses it
        main([*args[:-1], str(tmp_path / "g"), "--rates", "mutaton=0.2"])
    assert stop.value.code == 2 and "unknown rate 'mutaton'" in capsys.readouterr().err
    assert not (tmp_path / "g").exists()


def test_ann_normalisation_choices_are_the_models() -> None:
    from baselines.ann import NORMALISATIONS
    from gepwb.cli import baseline_ann

    assert baseline_ann.NORMALISATIONS == NORMALISATIONS
