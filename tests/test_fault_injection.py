"""Fault injection through the real ``gepwb`` console script, one subprocess per case.

Every case asserts the exit code, that stderr is exactly one ``gepwb: error: ...`` line naming
the problem, and that nothing the user owned changed: the whole folder tree (names, kinds,
modes, SHA-256 of every file) is snapshotted before and compared after. Budgets are tiny (a
few generations, the pure-numpy evaluator) so the file stays fast.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

GEPWB = str(Path(sys.executable).with_name("gepwb"))
ENV = {**os.environ, "GEPWB_DISABLE_NUMBA": "1", "PYTHONWARNINGS": "ignore"}
ENV.pop("GEPWB_DEBUG", None)
TINY = ["--generations", "3", "--population", "10", "--head", "3", "--genes", "2",
        "--no-progress"]


def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root``: kind, mode and (files) SHA-256."""
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            rel = str(p.relative_to(root))
            if stat.S_ISREG(st.st_mode):
                out[rel] = ("file", stat.S_IMODE(st.st_mode),
                            hashlib.sha256(p.read_bytes()).hexdigest())
            else:
                out[rel] = ("dir" if stat.S_ISDIR(st.st_mode) else "other",
                            stat.S_IMODE(st.st_mode))
    return out


def gepwb(*args: str, cwd: Path, preexec=None) -> subprocess.CompletedProcess:
    return subprocess.run([GEPWB, *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                          timeout=300, preexec_fn=preexec)


def one_line_error(res: subprocess.CompletedProcess, needle: str, code: int = 2) -> str:
    assert res.returncode == code, (res.returncode, res.stderr)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith(
        "gepwb: ") or ln.startswith("gepwb: error")]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("gepwb: error: "), res.stderr
    assert "Traceback" not in res.stderr
    assert needle in lines[0], lines[0]
    return lines[0]


def write_data(path: Path, n: int = 30, *, header: str = "x1,x2,y", sep: str = ",",
               prefix: bytes = b"") -> Path:
    rng = np.random.default_rng(0)
    x1, x2 = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    y = 3 * x1**2 + np.sin(x2)
    rows = np.column_stack([x1, x2, y]).tolist()
    lines = [header] + [sep.join(repr(v) for v in row) for row in rows]
    path.write_bytes(prefix + ("\n".join(lines) + "\n").encode("utf-8"))
    return path


def evolve(data: Path | str, out: str, *extra: str, features: str = "x1,x2",
           target: str = "y") -> list[str]:
    return ["evolve", "--data", str(data), "--target", target, "--features", features, *TINY,
            "--out", out, *extra]


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    write_data(tmp_path / "data.csv")
    return tmp_path


def refused(work: Path, args: list[str], needle: str, code: int = 2) -> None:
    before = snapshot(work)
    res = gepwb(*args, cwd=work)
    one_line_error(res, needle, code)
    assert snapshot(work) == before


# ----------------------------------------------------------------------------- run folders


def test_users_own_folder_is_refused(work: Path) -> None:
    (work / "keep").mkdir()
    (work / "keep" / "thesis.docx").write_bytes(b"precious")
    refused(work, evolve("data.csv", "keep"), "not a gepwb run folder")
    refused(work, evolve("data.csv", "keep", "--overwrite"), "not a gepwb run folder")


def test_the_datas_folder_and_the_input_itself_are_refused(work: Path) -> None:
    (work / "sub").mkdir()
    write_data(work / "sub" / "d.csv")
    refused(work, evolve("sub/d.csv", "sub", "--overwrite"), "holds the input file")
    refused(work, evolve("data.csv", "data.csv", "--overwrite"), "input file")


def test_a_plain_file_at_the_target_is_refused(work: Path) -> None:
    (work / "notes").write_text("mine")
    refused(work, evolve("data.csv", "notes", "--overwrite"), "not a gepwb run folder")


def test_current_folder_is_refused_and_no_staging_left(work: Path) -> None:
    refused(work, evolve("data.csv", "."), "current folder")
    refused(work, evolve("data.csv", str(work.parent)), "above the current")


def test_dev_null_is_refused(work: Path) -> None:
    refused(work, evolve("data.csv", "/dev/null", "--overwrite"), "not a gepwb run folder")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_unwritable_target_is_found_before_any_computation(work: Path) -> None:
    t0 = time.perf_counter()
    args = evolve("data.csv", "/proc/gepwb-test/run")
    args[args.index("--generations") + 1] = "1000000"  # would run for hours
    refused(work, args, "cannot create /proc/gepwb-test")
    assert time.perf_counter() - t0 < 60


def test_earlier_run_needs_overwrite_and_foreign_files_block_it(work: Path) -> None:
    assert gepwb(*evolve("data.csv", "run"), cwd=work).returncode == 0
    refused(work, evolve("data.csv", "run"), "pass --overwrite")
    res = gepwb(*evolve("data.csv", "run", "--overwrite", "--seed", "5"), cwd=work)
    assert res.returncode == 0, res.stderr
    assert json.loads((work / "run" / "manifest.json").read_text())["parameters"]["seed"] == 5
    (work / "run" / "my_notes.txt").write_text("mine")
    refused(work, evolve("data.csv", "run", "--overwrite"), "did not write (my_notes.txt)")
    assert sorted(p.name for p in work.iterdir()) == ["data.csv", "run"]  # no staging left


def test_files_follow_the_umask(work: Path) -> None:
    def umask_027() -> None:
        os.umask(0o027)

    res = gepwb(*evolve("data.csv", "run"), cwd=work, preexec=umask_027)
    assert res.returncode == 0, res.stderr
    assert stat.S_IMODE((work / "run").stat().st_mode) == 0o750
    assert {stat.S_IMODE(p.stat().st_mode) for p in (work / "run").iterdir()} == {0o640}


def test_rig_never_overwrites_files_it_did_not_write(work: Path) -> None:
    out = work / "records"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    rig = ["rig", "prbs", "--n-samples", "40", "--out", "records"]
    assert gepwb(*rig, cwd=work).returncode == 0
    assert (out / "notes.txt").read_text() == "mine"
    refused(work, rig, "pass --overwrite")
    (out / "prbs.csv").write_text("the user's own prbs.csv\n")
    refused(work, rig, "prbs.csv exists")
    assert gepwb(*rig, "--overwrite", cwd=work).returncode == 0
    assert (out / "prbs.csv").read_text().startswith("time_s")


def test_simulate_writes_into_an_existing_folder_without_touching_other_files(work: Path) -> None:
    out = work / "sims"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    sim = ["simulate", "mvem", "--duration", "0.1", "--out", "sims"]
    assert gepwb(*sim, cwd=work).returncode == 0
    assert (out / "notes.txt").read_text() == "mine" and (out / "mvem.csv").is_file()
    refused(work, sim, "pass --overwrite")


# ----------------------------------------------------------------------------- the fit is kept


def test_disk_failure_while_writing_keeps_the_fit(work: Path) -> None:
    def small_files() -> None:  # files beyond 20 kB fail (EFBIG), as on a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    res = gepwb(*evolve("data.csv", "run"), cwd=work, preexec=small_files)
    line = one_line_error(res, "kept the fit")
    assert "parity.png" in line
    assert (work / "run" / "formula.json").is_file() and (work / "run" / "metrics.json").is_file()


def test_an_export_that_fails_after_the_fit_keeps_the_fit(work: Path) -> None:
    args = evolve("data.csv", "run")
    args[args.index("--head") + 1] = "3000"  # > 2000 expressed nodes: no SymPy / LaTeX form
    # the huge best-loss champion itself: not a simpler archived model, and not replaced by one
    # because a 3000-node formula is seldom certified over the box
    # binary functions only: a head of 3000 then expresses thousands of nodes (unary ones, in the
    # default set, make the expressed tree far shorter)
    args += ["--select-final", "best", "--envelope", "off", "--functions", "+,-,*,/",
             "--runs", "1", "--compact-runs", "0", "--no-constant-opt", "--linker", "add",
             "--genes", "4"]
    line = one_line_error(gepwb(*args, cwd=work), "without formula.txt, formula.tex")
    assert "formula.json" in line
    folder = work / "run"
    assert {"formula.json", "metrics.json", "formula.py", "formula.c"} <= {
        p.name for p in folder.iterdir()}
    pred = gepwb("predict", "run", "--data", "data.csv", "--out", "pred.csv", cwd=work)
    assert pred.returncode == 0, pred.stderr


# ----------------------------------------------------------------------------- bad input


def _bad_inputs(work: Path) -> dict[str, tuple[list[str], str]]:
    text = (work / "data.csv").read_text().splitlines()
    (work / "nan.csv").write_text("\n".join([text[0], "1.0,nan,2.0", *text[1:]]) + "\n")
    (work / "const.csv").write_text("\n".join(
        [text[0]] + [",".join([*ln.split(",")[:2], "0.25"]) for ln in text[1:]]) + "\n")
    (work / "few.csv").write_text("\n".join(text[:4]) + "\n")
    (work / "latin1.csv").write_bytes("x1,x2,y,Drehzahl (1/min) \xe4\n".encode("latin-1")
                                      + b"1,2,3,4\n5,6,7,8\n")
    (work / "huge.csv").write_text("\n".join(
        [text[0]] + [",".join([*ln.split(",")[:2], repr(float(ln.split(",")[2]) * 1e300)])
                     for ln in text[1:]]) + "\n")
    write_data(work / "meta.csv")
    (work / "meta.meta.json").write_text('{"units": {"x1": "m",')
    (work / "empty.csv").write_text("")
    (work / "text.csv").write_text("x1,x2,y\n1,2,three\n4,5,6\n")
    (work / "folder.csv").mkdir()
    return {
        "missing file": (evolve("absent.csv", "run"), "not found"),
        "a folder as data": (evolve("folder.csv", "run"), "folder.csv"),
        "empty file": (evolve("empty.csv", "run"), "empty"),
        "missing column": (evolve("data.csv", "run", features="x1,x9"), "x9"),
        "non-numeric column": (evolve("text.csv", "run"), "not numeric"),
        "nan": (evolve("nan.csv", "run"), "non-finite"),
        "too few rows": (evolve("few.csv", "run", "--test-size", "2"), "too few rows"),
        "constant target": (evolve("const.csv", "run"), "constant"),
        "unknown function": (evolve("data.csv", "run", "--functions", "add,frob"), "frob"),
        "target is a feature": (evolve("data.csv", "run", features="x1,y"), "y"),
        "undecodable file": (evolve("latin1.csv", "run"), "not UTF-8"),
        "corrupt sidecar": (evolve("meta.csv", "run"), "meta.meta.json is not valid JSON"),
        "1e300 target": (evolve("huge.csv", "run"), "rescale"),
        "bad feature name": (evolve("data.csv", "run", features="x1,x'2"), "x'2"),
        "bad target name": (evolve("data.csv", "run", target="y$"), "target name 'y$'"),
    }


CASES = ["missing file", "a folder as data", "empty file", "missing column",
         "non-numeric column", "nan", "too few rows", "constant target", "unknown function",
         "target is a feature", "undecodable file", "corrupt sidecar", "1e300 target",
         "bad feature name", "bad target name"]


@pytest.mark.parametrize("case", CASES)
def test_bad_input_one_line_exit_2_nothing_changed(work: Path, case: str) -> None:
    args, needle = _bad_inputs(work)[case]
    refused(work, args, needle)


def test_export_and_predict_refuse_a_malicious_formula_json(work: Path) -> None:
    assert gepwb(*evolve("data.csv", "run"), cwd=work).returncode == 0
    path = work / "run" / "formula.json"
    obj = json.loads(path.read_text())
    obj["feature_names"] = ["__import__('os').system('touch pwned')", "x2"]
    path.write_text(json.dumps(obj))
    for fmt in ("sympy", "latex", "python", "c"):
        refused(work, ["export", "run", "--format", fmt], "cannot have")
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "p.csv"], "cannot have")
    path.write_text('{"format": "gepwb.formula", "version": 1, "genes": [[')
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "p.csv"], "not valid JSON")
    assert not (work / "pwned").exists()


def test_predict_refuses_to_overwrite_without_overwrite(work: Path) -> None:
    assert gepwb(*evolve("data.csv", "run"), cwd=work).returncode == 0
    (work / "p.csv").write_text("mine\n")
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "p.csv"], "--overwrite")
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "data.csv", "--overwrite"],
            "input file")
    assert gepwb("predict", "run", "--data", "data.csv", "--out", "p.csv", "--overwrite",
                 cwd=work).returncode == 0


# ----------------------------------------------------------------------------- every command


def _commands(work: Path) -> dict[str, list[str]]:
    rec = work / "rec.csv"
    rec.write_text("throttle_pct,torque_nm\n" + "".join(
        f"{20 + (i // 5) % 7 * 9.0!r},{float(i % 11)!r}\n" for i in range(80)))
    return {
        "evolve-narx": ["evolve-narx", "--data", "rec.csv", "--input", "throttle_pct",
                        "--output", "torque_nm", "--generations", "2", "--out", "keep"],
        "baseline ann": ["baseline", "ann", "--data", "data.csv", "--target", "y",
                         "--features", "x1,x2", "--out", "keep"],
        "baseline hammerstein": ["baseline", "hammerstein", "--data", "rec.csv", "--input",
                                 "throttle_pct", "--output", "torque_nm", "--out", "keep"],
        "report": ["report", "--out", "keep"],
        "simulate slider-crank": ["simulate", "slider-crank", "--duration", "0.01", "--out",
                                  "keep/thesis.docx"],
        "rig steady": ["rig", "steady", "--out", "keep", "--name", "thesis"],
        "bench ferreira --json": ["bench", "ferreira", "--runs", "1", "--json",
                                  "keep/thesis.docx"],
    }


@pytest.mark.parametrize("command", ["evolve-narx", "baseline ann", "baseline hammerstein",
                                     "report", "simulate slider-crank", "rig steady",
                                     "bench ferreira --json"])
def test_every_writing_command_refuses_the_users_files(work: Path, command: str) -> None:
    (work / "keep").mkdir()
    (work / "keep" / "thesis.docx").write_bytes(b"precious")
    (work / "keep" / "thesis.csv").write_text("mine\n")
    args = _commands(work)[command]
    t0 = time.perf_counter()
    before = snapshot(work)
    res = gepwb(*args, cwd=work)
    assert res.returncode == 2, res.stderr
    line = one_line_error(res, "keep")
    assert any(w in line for w in ("not a gepwb run folder", "not a folder", "--overwrite",
                                   "not a plain file")), line
    assert snapshot(work) == before
    assert time.perf_counter() - t0 < 60  # refused before any computation


def test_an_unstable_model_is_one_line_and_writes_nothing(work: Path) -> None:
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 1, 120)
    y = np.zeros(120)
    for t in range(1, 120):
        y[t] = 1.04 * y[t - 1] + 0.5 * u[t - 1] + 0.01 * rng.normal()
    (work / "grow.csv").write_text("throttle_pct,torque_nm\n" + "".join(
        f"{a!r},{b!r}\n" for a, b in np.column_stack([u, y]).tolist()))
    refused(work, ["baseline", "hammerstein", "--data", "grow.csv", "--input", "throttle_pct",
                   "--output", "torque_nm", "--out", "run"], "unstable")


def test_a_checkpoint_inside_the_run_folder_is_refused(work: Path) -> None:
    refused(work, evolve("data.csv", "run", "--checkpoint", "run/ck"), "inside --out")


def test_bom_semicolons_and_unit_names_just_work(work: Path) -> None:
    write_data(work / "eu.csv", header="Speed (rpm);load %;y [-]", sep=";",
               prefix=b"\xef\xbb\xbf")
    before = snapshot(work)
    res = gepwb(*evolve("eu.csv", "run", features="Speed (rpm),load %", target="y [-]"),
                cwd=work)
    assert res.returncode == 0, res.stderr
    after = snapshot(work)
    assert {k: v for k, v in after.items() if not k.startswith("run")} == before
    assert "model(*, Speed_rpm, load)" in (work / "run" / "formula.py").read_text()
    pred = gepwb("predict", "run", "--data", "eu.csv", "--out", "p.csv", cwd=work)
    assert pred.returncode == 0, pred.stderr
    assert (work / "p.csv").read_text().splitlines()[0] == "Speed (rpm);load %;y [-];y_pred"
