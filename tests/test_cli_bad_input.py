"""Bad input on the real console script: one line on stderr, exit code 2, nothing left behind.

README: bad input (missing file or column, non-numeric column, NaN or inf, too few rows, a
constant target, an unstable or diverging model) prints one line ``gepwb: error: ...`` and
exits with 2; a failed run leaves nothing in the output location. Argument errors count as
bad input too. Each case runs ``gepwb`` in a subprocess in an empty folder and then checks
the folder holds only what the test put there.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import gepwb

REPO = Path(gepwb.__file__).resolve().parents[1]


def gepwb_argv() -> list[str]:
    script = Path(sys.executable).with_name("gepwb")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gepwb.cli.main"]


def run_gepwb(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), MPLBACKEND="Agg")
    env.pop("GEPWB_DEBUG", None)
    return subprocess.run([*gepwb_argv(), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def assert_refused(proc: subprocess.CompletedProcess, folder: Path, keep: set[str]) -> str:
    """Exit 2, exactly one line on stderr, no traceback, and only ``keep`` left in folder."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("gepwb"), lines[0]
    assert "error" in lines[0]
    assert "Traceback" not in proc.stderr
    left = {p.name for p in folder.iterdir()}
    assert left == keep, f"left behind: {sorted(left - keep)}"
    return lines[0]


def write_table(path: Path, rows: int = 40, target=None, bad: str | None = None) -> Path:
    rng = np.random.default_rng(0)
    x1, x2 = rng.uniform(1.0, 2.0, rows), rng.uniform(1.0, 2.0, rows)
    y = x1 * x2 if target is None else np.full(rows, float(target))
    cells = [[repr(float(a)), repr(float(b)), repr(float(c))] for a, b, c in zip(x1, x2, y,
                                                                             strict=True)]
    if bad is not None:
        cells[7][1] = bad
    path.write_text("x1,x2,y\n" + "".join(",".join(r) + "\n" for r in cells))
    return path


def evolve(data: str, out: str, *extra: str) -> list[str]:
    return ["evolve", "--data", data, "--target", "y", "--features", "x1,x2",
            "--test-size", "5", "--seed", "0", "--generations", "3", "--population", "10",
            "--jobs", "1", "--out", out, *extra]


# ----------------------------------------------------------------------------- argparse


@pytest.mark.parametrize("args", [
    ["frobnicate"],                                         # no such command
    ["evolve", "--bogus-option"],                           # unknown option
    ["evolve", "--data", "t.csv", "--target", "y", "--features", "x1,x2", "--out", "run",
     "--generations", "many"],                              # not an integer
    ["bench", "ferreira", "--runs", "0"],                   # not positive
    ["evolve-narx", "--input", "u", "--output", "y", "--out", "run"],  # --data missing
    ["baseline", "no-such-model", "--out", "run"],          # bad choice
], ids=["command", "option", "integer", "positive", "required", "choice"])
def test_argument_errors_are_one_line_and_exit_2(tmp_path, args):
    write_table(tmp_path / "t.csv")
    assert_refused(run_gepwb(*args, cwd=tmp_path), tmp_path, {"t.csv"})


# ----------------------------------------------------------------------------- data


def test_missing_data_file(tmp_path):
    proc = run_gepwb(*evolve(str(tmp_path / "absent.csv"), "run"), cwd=tmp_path)
    assert_refused(proc, tmp_path, set())


def test_missing_column(tmp_path):
    write_table(tmp_path / "t.csv")
    args = evolve("t.csv", "run")
    args[args.index("x1,x2")] = "x1,x3"
    assert_refused(run_gepwb(*args, cwd=tmp_path), tmp_path, {"t.csv"})


@pytest.mark.parametrize("bad", ["inf", "-inf", "nan", "1e999", "abc", ""])
def test_non_finite_or_non_numeric_cell(tmp_path, bad):
    write_table(tmp_path / "t.csv", bad=bad)
    line = assert_refused(run_gepwb(*evolve("t.csv", "run"), cwd=tmp_path), tmp_path,
                          {"t.csv"})
    assert "x2" in line  # the message names the column


def test_constant_target(tmp_path):
    write_table(tmp_path / "t.csv", target=3.5)
    assert_refused(run_gepwb(*evolve("t.csv", "run"), cwd=tmp_path), tmp_path, {"t.csv"})


def test_too_few_rows_for_the_split(tmp_path):
    write_table(tmp_path / "t.csv", rows=6)
    assert_refused(run_gepwb(*evolve("t.csv", "run"), cwd=tmp_path), tmp_path, {"t.csv"})


def test_failed_run_into_a_subfolder_leaves_no_trace(tmp_path):
    (tmp_path / "results").mkdir()
    write_table(tmp_path / "t.csv", bad="inf")
    proc = run_gepwb(*evolve("t.csv", "results/run"), cwd=tmp_path)
    assert_refused(proc, tmp_path, {"t.csv", "results"})
    assert list((tmp_path / "results").iterdir()) == []


# ----------------------------------------------------------------------------- models


def unstable_record(path: Path, n: int = 300) -> Path:
    """y(t) = 1.05 y(t-1) + u(t-1): an unstable system; any faithful model of it has a pole
    of magnitude 1.05, and its free run diverges."""
    rng = np.random.default_rng(0)
    u = rng.uniform(0.0, 1.0, n)
    y = np.zeros(n)
    for t in range(1, n):
        y[t] = 1.05 * y[t - 1] + u[t - 1]
    path.write_text("u,y\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(u, y,
                                                                                  strict=True)))
    return path


def test_unstable_identified_model_is_refused(tmp_path):
    unstable_record(tmp_path / "rec.csv")
    proc = run_gepwb("baseline", "hammerstein", "--order", "1", "--na", "1", "--nb", "1",
                     "--data", "rec.csv", "--input", "u", "--output", "y", "--seed", "0",
                     "--out", "run", cwd=tmp_path)
    line = assert_refused(proc, tmp_path, {"rec.csv"})
    assert "unstable" in line or "diverg" in line


def test_inf_in_a_dynamic_record(tmp_path):
    path = unstable_record(tmp_path / "rec.csv", n=100)
    lines = path.read_text().splitlines()
    lines[50] = "inf," + lines[50].split(",")[1]
    path.write_text("\n".join(lines) + "\n")
    proc = run_gepwb("baseline", "narx", "--data", "rec.csv", "--input", "u", "--output", "y",
                     "--seed", "0", "--out", "run", cwd=tmp_path)
    assert_refused(proc, tmp_path, {"rec.csv"})
    proc = run_gepwb("evolve-narx", "--data", "rec.csv", "--input", "u", "--output", "y",
                     "--generations", "2", "--population", "10", "--out", "run", cwd=tmp_path)
    assert_refused(proc, tmp_path, {"rec.csv"})
