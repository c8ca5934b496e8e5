"""Issue 22: faults a hostile user finds (full disks, hangs, bad numbers, two runs at once).

Each test runs the real ``gepwb`` console script as a user would type it and names the defect
it guards. The tmpfs cases mount a small filesystem and need root (skipped otherwise).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from test_fault_injection import ENV, GEPWB, gepwb, one_line_error, snapshot, write_data

QUICK = ["--generations", "3", "--population", "10", "--head", "3", "--genes", "2",
         "--runs", "1", "--compact-runs", "0", "--no-progress", "--evaluator", "numpy"]


def evolve(out: str, *extra: str, data: str = "data.csv", features: str = "x1,x2",
           target: str = "y") -> list[str]:
    return ["evolve", "--data", data, "--target", target, "--features", features, *QUICK,
            "--out", out, *extra]


def refused(work: Path, args: list[str], needle: str, *, seconds: float = 30) -> str:
    """One-line error, exit 2, nothing changed, within ``seconds``."""
    before = snapshot(work)
    t0 = time.perf_counter()
    res = gepwb(*args, cwd=work)
    assert time.perf_counter() - t0 < seconds, "refused too late"
    line = one_line_error(res, needle)
    assert snapshot(work) == before
    return line


@pytest.fixture()
def work(tmp_path: Path) -> Path:
    write_data(tmp_path / "data.csv")
    return tmp_path


@pytest.fixture(scope="module")
def template_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny evolve run, copied for each test that tampers with a run folder."""
    work = tmp_path_factory.mktemp("template")
    write_data(work / "data.csv")
    res = gepwb(*evolve("run"), cwd=work)
    assert res.returncode == 0, res.stderr
    return work / "run"


@pytest.fixture()
def run_folder(work: Path, template_run: Path) -> Path:
    shutil.copytree(template_run, work / "run")
    return work / "run"


def mount_tmpfs(folder: Path, size: str, *options: str) -> None:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    folder.mkdir()
    opts = ",".join([*options, f"size={size}"])
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(folder)],
                         capture_output=True, text=True)
    if res.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")


@pytest.fixture()
def tmpfs(work: Path):
    """A factory of small tmpfs mounts under ``work``, unmounted afterwards."""
    mounted: list[Path] = []

    def make(name: str, size: str, *options: str) -> Path:
        folder = work / name
        mount_tmpfs(folder, size, *options)
        mounted.append(folder)
        return folder

    yield make
    for folder in mounted:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


# ----------------------------------------------------------------------------- 1. full disk


def test_defect1_a_full_disk_is_refused_before_the_fit(work: Path, tmpfs) -> None:
    """Defect 1 (40 kB tmpfs): refused at once, before the fit, in one line."""
    tmpfs("small", "40k")
    args = evolve("small/run")
    args[args.index("--generations") + 1] = "100000"  # would run for an hour
    line = refused(work, args, "not enough free space for the output folder small/run",
                   seconds=20)
    assert "needed" in line and "free" in line
    assert not any((work / "small").iterdir())


@pytest.mark.parametrize("command", [
    ["baseline", "ann", "--data", "data.csv", "--target", "y", "--features", "x1,x2"],
    ["evolve-narx", "--data", "data.csv", "--input", "x1", "--output", "y"],
    ["report"],
])
def test_defect1_every_run_folder_command_checks_the_free_space_first(
        work: Path, tmpfs, command: list[str]) -> None:
    """Defect 1 beyond evolve: every command that writes a run folder is refused before it
    computes anything when the disk cannot hold the folder (preflight's space check)."""
    tmpfs("small", "40k")
    line = refused(work, [*command, "--out", "small/run"],
                   "not enough free space for the output folder small/run", seconds=20)
    assert "needed" in line and "free" in line
    assert not any((work / "small").iterdir())


def test_defect1_a_disk_that_fills_during_the_fit_keeps_formula_and_metrics(
        work: Path, tmpfs) -> None:
    """Defect 1: the disk fills while the fit runs; formula.json and metrics.json are kept in
    a folder that exists afterwards, and the one-line error names it."""
    disk = tmpfs("disk", "1m")
    # the checkpoint (beside, on the real disk) appears after the first generation: the space
    # check is passed and the fit is running
    args = evolve("disk/run", "--checkpoint", "ck", "--checkpoint-every", "1")
    args[args.index("--generations") + 1] = "400"
    proc = subprocess.Popen([GEPWB, *args], cwd=work, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (work / "ck").exists():
        assert time.time() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    try:  # fill the disk to the last block
        with open(disk / "filler", "wb", buffering=0) as fh:
            while True:
                fh.write(b"\0" * 4096)
    except OSError:
        pass
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 2, err
    line = one_line_error(subprocess.CompletedProcess(args, 2, "", err), "writing failed")
    m = re.search(r"kept (?:the fit|formula\.json and metrics\.json) in (\S+)", line)
    assert m, line
    kept = Path(m.group(1).rstrip(";,)"))
    try:
        assert (kept / "formula.json").is_file() and (kept / "metrics.json").is_file(), line
        json.loads((kept / "formula.json").read_text())
        assert "train" in json.loads((kept / "metrics.json").read_text())
    finally:
        if kept.parent == Path(tempfile.gettempdir()):
            shutil.rmtree(kept, ignore_errors=True)


# ----------------------------------------------------------------------------- 2. hangs


def test_defect2_a_fifo_manifest_with_overwrite_does_not_hang(work: Path, run_folder: Path) \
        -> None:
    """Defect 2: an earlier run whose manifest.json is a FIFO, --overwrite: no blocking read."""
    (run_folder / "manifest.json").unlink()
    os.mkfifo(run_folder / "manifest.json")
    refused(work, evolve("run", "--overwrite"), "not a gepwb run folder", seconds=20)


@pytest.mark.parametrize("case", ["fifo", "folder", "device"])
def test_defect6_data_that_is_not_a_file_is_named_as_what_it_is(work: Path, case: str) -> None:
    """Defect 6: --data naming a folder, a FIFO or a device is not "data file not found"."""
    if case == "fifo":
        os.mkfifo(work / "pipe.csv")
        refused(work, evolve("run", data="pipe.csv"), "is not a regular file (it is a FIFO)")
    elif case == "folder":
        (work / "steady_state_81").mkdir()  # also the name of a bundled dataset
        refused(work, evolve("run", data="steady_state_81"), "is a folder, not a file")
    else:
        refused(work, evolve("run", data="/dev/zero"), "is not a regular file (it is a device)")


def test_defect2_jobs_1000_is_capped_with_a_note(work: Path) -> None:
    """Defect 2: --jobs 1000 with --runs 2 starts no more workers than runs and cores."""
    args = evolve("run", "--jobs", "1000")
    args[args.index("--runs") + 1] = "2"
    t0 = time.perf_counter()
    res = gepwb(*args, cwd=work)
    assert res.returncode == 0, res.stderr
    assert "--jobs 1000 capped at" in res.stderr
    assert time.perf_counter() - t0 < 120


def _formula(run_folder: Path) -> dict:
    return json.loads((run_folder / "formula.json").read_text())


def test_defect2_export_of_a_huge_formula_json_refuses_fast(work: Path, run_folder: Path) \
        -> None:
    """Defect 2: genes repeated 20,000 times (MBs): export python|c refuses, no hang."""
    obj = _formula(run_folder)
    obj["genes"] = obj["genes"] * 20000
    (run_folder / "formula.json").write_text(json.dumps(obj))
    for fmt in ("python", "c"):
        refused(work, ["export", "run", "--format", fmt], "nodes (the limit", seconds=15)
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "p.csv"], "nodes",
            seconds=15)


def test_defect3_a_formula_nested_100000_levels_is_refused(work: Path, run_folder: Path) \
        -> None:
    """Defect 3: 100,000 nesting levels: a one-line limit error (exit 2), and load_run raises
    a GepwbError, never a RecursionError."""
    obj = _formula(run_folder)
    obj["genes"] = ["@"]
    text = json.dumps(obj).replace('"@"', '["f", "sin", [' * 100000 + '["x", 0]' + "]]" * 100000)
    (run_folder / "formula.json").write_text(text)
    refused(work, ["export", "run", "--format", "c"], "beyond the limit")
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "p.csv"], "beyond the limit")
    _load_run_refuses(run_folder, "beyond the limit")


def test_defect2_a_formula_of_2000_levels_is_refused_by_the_sympy_formats(
        work: Path, run_folder: Path) -> None:
    """Defect 2's slow export: a formula nested 1,990 levels (within load's limit) made the
    SymPy-based formats run for minutes (SymPy simplifies each function over its whole
    argument); latex and sympy now refuse it at once naming the limit and the formats that
    render it."""
    obj = _formula(run_folder)
    obj["genes"] = ["@"]
    text = json.dumps(obj).replace('"@"', '["f", "sin", [' * 1990 + '["x", 0]' + "]]" * 1990)
    (run_folder / "formula.json").write_text(text)
    for fmt in ("latex", "sympy"):
        line = refused(work, ["export", "run", "--format", fmt], "beyond the limit of 500",
                       seconds=20)
        assert "--format python or c" in line


def _load_run_refuses(folder: Path, needle: str) -> None:
    code = ("import sys, gepwb\nfrom gepwb.errors import GepwbError\n"
            f"try:\n    gepwb.load_run({str(folder)!r})\n"
            "except GepwbError as exc:\n    print('GEPWB', exc)\n"
            "except BaseException as exc:\n    print('RAW', type(exc).__name__)\n")
    res = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True,
                         timeout=60)
    assert res.stdout.startswith("GEPWB") and needle in res.stdout, (res.stdout, res.stderr)


@pytest.mark.parametrize("where, value, needle", [
    ("intercept", "NaN", "NaN"),
    ("intercept", "Infinity", "Infinity"),
    ("intercept", "-Infinity", "Infinity"),
    ("intercept", "1e308", "at most 1e+150"),
    ("intercept", "1e999", "beyond the float range"),
    ("intercept", '"inf"', "finite"),
    ("slope", "NaN", "NaN"),
    ("intercept", "1" * 5000, "5,000 characters"),
    ("constant", "NaN", "NaN"),
    ("constant", "1e308", "at most 1e+150"),
    ("constant", "1" * 5000 + ".5", "characters"),
])
def test_defect3_4_bad_numbers_in_formula_json(work: Path, run_folder: Path, where: str,
                                               value: str, needle: str) -> None:
    """Defects 3 and 4: NaN, Infinity, 1e308 or 5,000-digit numbers in formula.json are
    refused by export, predict and load_run (no NaN predictions, no raw ValueError)."""
    text = (run_folder / "formula.json").read_text()
    if where == "constant":
        text, n = re.subn(r'\["c", [^\]]+\]', f'["c", {value}]', text, count=1)
        assert n == 1, text
    else:
        text = re.sub(rf'"{where}": [^,\n]+', f'"{where}": {value}', text)
    (run_folder / "formula.json").write_text(text)
    refused(work, ["export", "run", "--format", "c"], needle)
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "p.csv"], needle)
    _load_run_refuses(run_folder, needle)


@pytest.mark.parametrize("flags, needle", [
    (["--seed", "-1"], "a seed must be an integer from 0 to"),
    (["--seed", "99999999999"], "a seed must be an integer from 0 to"),
    (["--split-seed", "-3"], "--split-seed"),
    (["--constant-range=-inf,inf"], "expected finite LO,HI"),
    (["--constant-range=-1e308,1e308"], "magnitude at most"),
    (["--target-fitness", "nan"], "expected a finite number"),
    (["--target-fitness", "inf"], "expected a finite number"),
    (["--test-frac", "nan"], "--test-frac"),
    (["--rates", "mutation=nan"], "must be in [0, 1]"),
    (["--test-size", "9" * 30], "below 10**18"),
])
def test_defect3_number_flags_are_checked(work: Path, flags: list[str], needle: str) -> None:
    """Defect 3: --seed -1, --constant-range=-inf,inf, --target-fitness nan and other number
    flags: a one-line usage error, not an internal error or a silent acceptance."""
    refused(work, evolve("run", *flags), needle, seconds=15)


@pytest.mark.parametrize("args, needle", [
    (["rig", "prbs", "--speed", "inf", "--out", "rec"], "--speed"),
    (["simulate", "mvem", "--duration", "nan", "--out", "sim"], "--duration"),
    (["baseline", "ann", "--data", "data.csv", "--target", "y", "--features", "x1,x2",
      "--weight-decay", "nan", "--out", "ann"], "--weight-decay"),
])
def test_defect3_number_flags_of_other_commands(work: Path, args: list[str], needle: str) \
        -> None:
    """Defect 3, every command: a non-finite number flag is refused in one line."""
    refused(work, args, needle, seconds=15)


# ----------------------------------------------------------------------------- 5. late check


def test_defect5_a_checkpoint_in_an_impossible_place_is_refused_at_once(work: Path) -> None:
    """Defect 5: --checkpoint where nothing can be written fails before the first generation,
    and the message says "checkpoint"."""
    args = evolve("run", "--checkpoint", "/proc/gepwb-test/ck")
    args[args.index("--generations") + 1] = "100000"
    refused(work, args, "checkpoint /proc/gepwb-test/ck: cannot write in", seconds=20)


def test_defect5_a_checkpoint_on_a_read_only_filesystem_is_refused_at_once(
        work: Path, tmpfs) -> None:
    """Defect 5 as the issue met it: a read-only place (a read-only tmpfs, even for root)."""
    tmpfs("ro", "64k", "ro")
    args = evolve("run", "--checkpoint", "ro/ck")
    args[args.index("--generations") + 1] = "100000"
    refused(work, args, "checkpoint ro/ck: cannot write in", seconds=20)
    refused(work, evolve("ro/run"), "output folder ro/run: cannot write in", seconds=20)
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "ro/p.csv"],
            "output file ro/p.csv: cannot write in")  # the output is checked first


def test_defect5_unwritable_predict_and_json_outputs_are_named(work: Path, run_folder: Path) \
        -> None:
    """Defect 5: predict --out and --json FILE in impossible places, named in the message."""
    refused(work, ["predict", "run", "--data", "data.csv", "--out", "/proc/gepwb-x/p.csv"],
            "output file /proc/gepwb-x/p.csv: cannot create")
    refused(work, ["bench", "ferreira", "--runs", "1", "--json", "/proc/gepwb-x/b.json"],
            "--json file /proc/gepwb-x/b.json: cannot create")


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_defect2_a_checkpoint_that_is_not_a_file_is_refused(work: Path, kind: str) -> None:
    """Defect 2: a checkpoint path that is a FIFO (would block) or a folder: refused at once."""
    if kind == "fifo":
        os.mkfifo(work / "ck")
        refused(work, evolve("run", "--checkpoint", "ck"), "checkpoint ck is not a regular file")
    else:
        (work / "ck").mkdir()
        refused(work, evolve("run", "--checkpoint", "ck"), "checkpoint ck is a folder")


# ----------------------------------------------------------------------------- two runs, orphans


def test_two_runs_to_one_out_the_second_refuses_naming_the_first(work: Path) -> None:
    """Also seen: two evolve --overwrite runs to one folder both exit 0; now the second refuses
    at once, naming the first's PID, and the first finishes."""
    args = evolve("run")
    args[args.index("--generations") + 1] = "300"
    first = subprocess.Popen([GEPWB, *args], cwd=work, env=ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 30
    while not (work / ".run.gepwb-lock").exists():
        assert time.time() < deadline and first.poll() is None, first.communicate()
        time.sleep(0.05)
    t0 = time.perf_counter()
    second = gepwb(*evolve("run", "--overwrite"), cwd=work)
    assert time.perf_counter() - t0 < 20
    one_line_error(second, f"another gepwb command (PID {first.pid}) is writing run")
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert (work / "run" / "formula.json").is_file()
    assert not (work / ".run.gepwb-lock").exists()  # released
    again = gepwb(*evolve("run", "--overwrite"), cwd=work)
    assert again.returncode == 0, again.stderr


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, frontier = set(), {pid}
    while frontier:
        frontier = {c for c, p in parents.items() if p in frontier} - out
        out |= frontier
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_workers_end_with_their_parent_on_sigkill(work: Path) -> None:
    """Also seen: after SIGKILL of a --jobs 2 run its workers lived on as orphans; now none
    is left 10 s later."""
    args = evolve("run", "--jobs", "2")
    args[args.index("--runs") + 1] = "2"
    args[args.index("--generations") + 1] = "100000"
    proc = subprocess.Popen([GEPWB, *args], cwd=work, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 60
    kids: set[int] = set()
    while len(kids) < 2:  # both workers started (and the resource trackers)
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.5)
        kids = {k for k in _children(proc.pid) if "LokyProcess" in _cmdline(k)}
    time.sleep(2)  # working on their runs
    everyone = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while any(_alive(k) for k in everyone) and time.time() < deadline:
        time.sleep(0.2)
    left = [k for k in everyone if _alive(k)]
    for k in left:
        os.kill(k, signal.SIGKILL)
    assert not left, f"orphans after 10 s: {left}"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


# ----------------------------------------------------------------------------- notes


def test_a_resumed_checkpoint_is_said(work: Path) -> None:
    """Also seen: no note said that a run resumed from its checkpoint."""
    first = gepwb(*evolve("run", "--checkpoint", "ck"), cwd=work)
    assert first.returncode == 0, first.stderr
    assert "resumed" not in first.stderr
    args = evolve("run2", "--checkpoint", "ck")
    args[args.index("--generations") + 1] = "5"
    res = gepwb(*args, cwd=work)
    assert res.returncode == 0, res.stderr
    assert "note: resumed from checkpoint ck (generation 3)" in res.stderr


def test_too_few_rows_for_the_formula_size_is_said(work: Path) -> None:
    """Also seen: a fit on 5 rows gave an 89-node formula without a word."""
    write_data(work / "five.csv", n=5)
    args = evolve("run", data="five.csv")
    args[args.index("--head") + 1] = "8"
    args[args.index("--genes") + 1] = "3"
    res = gepwb(*args, cwd=work)
    assert res.returncode == 0, res.stderr
    size = int(re.search(r"size: (\d+) nodes", res.stdout).group(1))
    if size > 5:
        assert f"the formula has {size} nodes but the fit had only 5 training rows" \
            in res.stderr
    else:
        assert "training rows" not in res.stderr


def test_an_emoji_column_is_refused_with_the_rule(work: Path) -> None:
    """Also seen: an emoji column was refused though no rule said so; the message states it."""
    write_data(work / "emoji.csv", header="x1,x\U0001F600,y")
    line = refused(work, evolve("run", data="emoji.csv", features="x1,x\U0001F600"),
                   "holds characters a column name cannot have")
    assert "emoji" in line and "letters, digits, spaces" in line


def test_predict_refuses_a_formula_finite_nowhere(work: Path, run_folder: Path) -> None:
    """Defect 4 (silent wrong result): a formula whose every prediction overflows is refused,
    not written as a column of empty cells."""
    obj = _formula(run_folder)
    obj["genes"] = [["f", "exp", [["f", "exp", [["x", 0]]]]]]
    (run_folder / "formula.json").write_text(json.dumps(obj))
    (work / "far.csv").write_text("x1,x2\n1000.0,1.0\n2000.0,2.0\n")
    refused(work, ["predict", "run", "--data", "far.csv", "--out", "p.csv"],
            "no finite prediction on any of the 2 rows")


# ----------------------------------------------------------------------------- large inputs


def test_the_fast_csv_reader_gives_the_general_readers_values(tmp_path: Path) -> None:
    """Large inputs: numpy's reader (large plain files) and the general one agree to the bit;
    files it cannot take (text, quotes, decimal commas) fall back to the general reader."""
    from gepwb import data as gd

    rng = np.random.default_rng(5)
    values = rng.normal(size=(300, 3)) * 10.0 ** rng.integers(-5, 5, size=(300, 3))
    lines = ["\ufeffa, b ,c"] + [", ".join(repr(float(v)) for v in row) for row in values]
    lines[7] = "1, 2,  3"
    raw = ("\n\n".join(lines) + "\n").encode("utf-8")
    fast = gd._fast_values(raw, None, minimum=0)
    assert fast is not None
    header, sep, got = fast
    slow_header, rows, _ = gd._parse_table(gd.decode_text(raw, tmp_path), tmp_path, None)
    assert header == slow_header == ["a", "b", "c"]
    want = gd._cell_values(slow_header, rows, sep, set(header), tmp_path)
    assert got.tobytes() == want.tobytes()
    for bad in (b'a,b\n"1",2\n', b"a,b\n1,two\n", b"a;b\n1,5;2\n", b"a,b\r\n1,2\r\n",
                b"a,b\n1,2\n3\n", b"a,b\n1,\n"):
        assert gd._fast_values(bad, None, minimum=0) is None


@pytest.mark.slow
def test_a_million_row_csv_loads_to_the_values_written(tmp_path: Path) -> None:
    """Large inputs: a 1,000,000-row, 4-column CSV loads whole, each value the one written.

    Its time and memory are benchmark figures (``python tools/bench_large_input.py``), not
    asserted here.
    """
    rng = np.random.default_rng(0)
    want = rng.uniform(-3, 3, (1_000_000, 4))
    path = tmp_path / "big.csv"
    np.savetxt(path, want, delimiter=",", fmt="%.9g", header="a,b,c,y", comments="")
    from gepwb.data import read_csv

    ds = read_csv(path, require=["a", "b", "c", "y"])
    assert ds.values.shape == (1_000_000, 4)
    assert list(ds.columns) == ["a", "b", "c", "y"]
    # %.9g keeps 9 significant digits: each value within half a unit of the 9th digit
    np.testing.assert_allclose(ds.values, want, rtol=5e-9, atol=0)


@pytest.mark.parametrize("raw", [
    b"a,b\n1_000,2\n", b"a,b\n0x10,2\n", b"a,b\n1 ,2 \n", b"a\tb\n1\t 2\n",
    b"a,b\nnan,inf\n-Infinity,NaN\n", b"a,b\n+1,-2\n", b"a,b\n.5,5.\n", b"a,b\n#1,2\n",
    b"a;b\n1;2\n", b"a|b\n1|2\n", b"a,b\n1,2\n\n3,4\n", b"a,b\n1,2\n   \n3,4\n",
    "a,b\n\u0661,2\n".encode(), "a,b\n\uff11,2\n".encode(), "a,b\n1\u00a0,2\n".encode(),
])
def test_the_fast_csv_reader_never_differs(tmp_path: Path, raw: bytes) -> None:
    """Large inputs: on every odd cell the fast reader either agrees to the bit or steps
    aside (underscores, hex, comments, other digits are the general reader's)."""
    from gepwb import data as gd

    fast = gd._fast_values(raw, None, minimum=0)
    header, rows, sep = gd._parse_table(gd.decode_text(raw, tmp_path), tmp_path, None)
    if fast is not None:
        assert fast[0] == header
        assert fast[2].tobytes() == gd._cell_values(header, rows, sep, set(), tmp_path).tobytes()


def test_adversarial_sockets_sidecars_and_foreign_lock_files(work: Path) -> None:
    """Adversarial pass: a socket as data, a FIFO sidecar, a user's file at the lock's name
    (never overwritten or removed), a huge population and an astronomic simulation."""
    import socket

    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(work / "sock.csv"))
        refused(work, evolve("run", data="sock.csv"), "is not a regular file (it is a socket)")
    finally:
        sock.close()
    write_data(work / "m.csv")
    os.mkfifo(work / "m.meta.json")
    refused(work, evolve("run", data="m.csv"), "metadata file m.meta.json is not a regular file")
    (work / ".mine.gepwb-lock").write_text("my notes\n")
    refused(work, evolve("mine"), "it is a file gepwb did not write")
    big = evolve("run")
    big[big.index("--head") + 1] = "1000000000"
    refused(work, big, "GB of memory")
    refused(work, ["simulate", "mvem", "--duration", "1e50", "--sample-time", "1e-50", "--out",
                   "sim"], "more than the limit of 10,000,000")


def test_the_python_apis_run_folder_writer_takes_the_lock(tmp_path: Path) -> None:
    """Two runs at once through the Python API (no command line, so no reservation): the
    staged writer locks the folder as the CLI does; a second writer, here another process
    holding it, is refused at once naming that process, and the lock goes with the commit."""
    from gepwb.runfolder import OutputError, lock_path, staged_dir

    target = tmp_path / "run"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from pathlib import Path; "
         "from gepwb.runfolder import staged_dir\n"
         f"with staged_dir({str(target)!r}) as st:\n"
         "    (st / 'a.txt').write_text('x'); print('in', flush=True); time.sleep(30)"],
        stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "in"
        with pytest.raises(OutputError, match=f"PID {holder.pid}"), staged_dir(target):
            pass
    finally:
        holder.kill()
        holder.wait()
    with staged_dir(target) as stage:
        (stage / "b.txt").write_text("y")
    assert (target / "b.txt").read_text() == "y"
    assert not lock_path(target.resolve(), "run").exists()


def test_large_inputs_predictions_csv_is_the_general_writers_text(tmp_path: Path) -> None:
    """Large inputs: predictions.csv is formatted in one pass (a million rows took a minute
    through the general CSV writer); the text is the general writer's, to the byte, on odd
    values (NaN, inf, -0.0, 1e-300) and unsorted test rows."""
    from gepwb.data import write_csv
    from gepwb.workflows.steady_run import predictions_text

    rng = np.random.default_rng(0)
    n = 500
    y = rng.normal(size=n) * 10.0 ** rng.uniform(-300, 300, n)
    y[::7] = -0.0
    p = y * 1.5
    p[::3], p[1::5] = np.nan, -np.inf
    perm = rng.permutation(n)
    tr, te = np.sort(perm[:300]), perm[300:]
    rows = [(int(i), "train", float(y[i]), float(p[i])) for i in tr]
    rows += [(int(i), "test", float(y[i]), float(p[i])) for i in te]
    rows.sort(key=lambda row: row[0])
    write_csv(tmp_path / "p.csv", ["row", "split", "y_true", "y_pred"], rows)
    assert (tmp_path / "p.csv").read_text() == predictions_text(y, p, tr, te)
