"""gepwb.runfolder: targets checked before any computation, replaced only when they are
earlier gepwb runs, staged all-or-nothing, salvaged after a late failure, umask respected."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from gepwb import runfolder as rf
from gepwb.data import atomic_write_text, current_umask, write_json
from gepwb.errors import GepwbError


def make_run(folder: Path, files: dict[str, str] | None = None) -> Path:
    with rf.staged_dir(folder) as stage:
        rf.write_manifest(stage, command="gepwb test", parameters={"seed": 1})
        for name, text in (files or {"metrics.json": "{}\n"}).items():
            atomic_write_text(stage / name, text)
    return folder


@pytest.fixture(autouse=True)
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_run_folder_is_identified_by_its_manifest(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run")
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["format"] == rf.RUN_FORMAT and manifest["files"] == ["metrics.json"]
    assert rf.is_run_folder(run) and rf.foreign_entries(run) == []
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "manifest.json").write_text('{"format": "something else"}')
    assert not rf.is_run_folder(tmp_path / "user")
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    write_json(legacy / "manifest.json", {"command": "gepwb evolve", "versions": {}})
    (legacy / "parity.png").write_bytes(b"png")
    assert rf.is_run_folder(legacy) and rf.foreign_entries(legacy) == []
    (legacy / "thesis.docx").write_bytes(b"mine")
    assert rf.foreign_entries(legacy) == ["thesis.docx"]


@pytest.mark.parametrize("case, needle", [
    ("user folder", "not a gepwb run folder"),
    ("plain file", "not a folder"),
    ("symlink", "symbolic link"),
    ("cwd", "current folder"),
    ("parent of cwd", "above the current"),
    ("input inside", "holds the input file"),
    ("input itself", "is an input file"),
    ("under a file", "is not a folder"),
    ("earlier run", "pass --overwrite"),
    ("foreign file in run", "did not write"),
])
def test_check_target_refusals(tmp_path: Path, case: str, needle: str) -> None:
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "a.txt").write_text("mine")
    (tmp_path / "file").write_text("mine")
    (tmp_path / "link").symlink_to(tmp_path / "user")
    make_run(tmp_path / "run")
    make_run(tmp_path / "run2")
    (tmp_path / "run2" / "notes.txt").write_text("mine")
    targets = {
        "user folder": ("user", {}), "plain file": ("file", {}), "symlink": ("link", {}),
        "cwd": (".", {}), "parent of cwd": ("..", {}),
        "input inside": ("user", {"inputs": ["user/a.txt"], "overwrite": True}),
        "input itself": ("file", {"inputs": ["file"]}),
        "under a file": ("file/run", {}), "earlier run": ("run", {}),
        "foreign file in run": ("run2", {"overwrite": True}),
    }
    target, kw = targets[case]
    with pytest.raises(rf.OutputError, match=needle):
        rf.check_target(target, **kw)
    with pytest.raises(rf.OutputError):  # reserve refuses the same, creating nothing
        rf.reserve(target, **kw)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "link", "run", "run2",
                                                          "user"]


def test_reserve_creates_the_stage_first_and_release_removes_all(tmp_path: Path) -> None:
    res = rf.reserve("a/b/run")
    assert res.stage is not None and res.stage.is_dir() and res.stage.parent == tmp_path / "a/b"
    rf.release(res)
    assert list(tmp_path.iterdir()) == []  # the parents it created are gone too


def test_reservation_is_used_by_staged_dir_and_needs_overwrite(tmp_path: Path) -> None:
    make_run(tmp_path / "run", {"metrics.json": "old\n"})
    with pytest.raises(rf.OutputError, match="--overwrite"):
        rf.reserve("run")
    with rf.reserved("run", overwrite=True):
        make_run(tmp_path / "run", {"metrics.json": "new\n"})
    assert (tmp_path / "run" / "metrics.json").read_text() == "new\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_unwritable_parent_is_found_at_reservation(tmp_path: Path) -> None:
    with pytest.raises(rf.OutputError, match="cannot"):
        rf.reserve("/proc/gepwb-nope/run")


def test_files_kind_is_all_or_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "b.csv").write_text("mine")
    with pytest.raises(rf.OutputError, match="b.csv exists"):
        with rf.reserved("out", kind="files"), rf.staged_dir("out") as stage:
            (stage / "a.csv").write_text("new")
            (stage / "b.csv").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["b.csv"]  # a.csv was not moved in either
    assert (out / "b.csv").read_text() == "mine"
    with pytest.raises(rf.OutputError, match="b.csv exists"):  # named files: found up front
        rf.reserve("out", kind="files", files=["b.csv"])


def test_a_late_failure_keeps_the_fit(tmp_path: Path) -> None:
    with pytest.raises(GepwbError, match="kept the fit .* without parity.png"):
        with rf.staged_dir("run", keep=("formula.json", "metrics.json"),
                           expected=("formula.json", "metrics.json", "parity.png")) as stage:
            rf.write_manifest(stage, command="gepwb test", parameters={})
            write_json(stage / "formula.json", {"x": 1})
            write_json(stage / "metrics.json", {})
            raise OSError(28, "No space left on device")
    assert rf.is_run_folder(tmp_path / "run")
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "formula.json", "manifest.json", "metrics.json"]


def test_an_early_failure_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(ZeroDivisionError):
        with rf.staged_dir("x/run", keep=("formula.json",)) as stage:
            write_json(stage / "metrics.json", {})
            1 / 0  # noqa: B018
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077])
def test_files_and_folders_follow_the_umask(tmp_path: Path, mask: int) -> None:
    old = os.umask(mask)
    try:
        assert current_umask() == mask
        make_run(tmp_path / "run")
        assert stat.S_IMODE((tmp_path / "run").stat().st_mode) == 0o777 & ~mask
        for p in (tmp_path / "run").iterdir():
            assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    finally:
        os.umask(old)


def test_a_target_that_appears_during_the_run_is_not_replaced_and_the_fit_is_kept(
        tmp_path: Path) -> None:
    with pytest.raises(GepwbError, match="could not put the run at .* it is kept in"):
        with rf.staged_dir("run", keep=("formula.json",)) as stage:
            write_json(stage / "formula.json", {"x": 1})
            (tmp_path / "run").mkdir()  # the user makes a folder of that name meanwhile
            (tmp_path / "run" / "mine.txt").write_text("mine")
    assert [p.name for p in (tmp_path / "run").iterdir()] == ["mine.txt"]
    (kept,) = [p for p in tmp_path.iterdir() if p.name.startswith("run.unsaved-")]
    assert (kept / "formula.json").is_file()


def test_staging_left_by_a_killed_process_is_cleaned_and_a_live_ones_kept(tmp_path: Path) -> None:
    import subprocess
    import sys

    script = ("import os, sys; sys.path.insert(0, os.getcwd()); from gepwb import runfolder as rf; "
              "r = rf.reserve(sys.argv[1]); print(r.stage, flush=True); os.kill(os.getpid(), 9)")
    res = subprocess.run([sys.executable, "-c", script, str(tmp_path / "run")],
                         capture_output=True, text=True, cwd=Path(rf.__file__).parents[1])
    stale = Path(res.stdout.strip())
    assert stale.is_dir() and res.returncode == -9
    other = tmp_path / ".run.otherhost-1.abc.staging"
    other.mkdir()
    live = rf.reserve(tmp_path / "run")  # our own stage; the killed one is removed
    assert not stale.exists() and other.is_dir() and live.stage.is_dir()
    rf.release(live)


def make_tree_run(folder: Path, text: str = "old") -> Path:
    """A run folder with files in sub-folders, as the report or a multi-part run writes it."""
    with rf.staged_dir(folder) as stage:
        rf.write_manifest(stage, command="gepwb test", parameters={})
        (stage / "figures" / "deep").mkdir(parents=True)
        atomic_write_text(stage / "report.md", f"{text}\n")
        atomic_write_text(stage / "figures" / "a.svg", f"<svg>{text}</svg>\n")
        atomic_write_text(stage / "figures" / "deep" / "b.svg", f"<svg>{text}</svg>\n")
    return folder


def test_the_manifest_lists_every_file_of_the_tree_and_overwrite_replaces_it(
        tmp_path: Path) -> None:
    run = make_tree_run(tmp_path / "run")
    listed = json.loads((run / "manifest.json").read_text())["files"]
    assert listed == ["figures/a.svg", "figures/deep/b.svg", "report.md"]
    assert rf.foreign_entries(run) == []
    with rf.reserved("run", overwrite=True):
        make_tree_run(tmp_path / "run", "new")
    assert (run / "figures" / "deep" / "b.svg").read_text() == "<svg>new</svg>\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no stage or old copy left


@pytest.mark.parametrize("case, named", [
    ("file in a sub-folder", "figures/notes.txt"),
    ("file two levels down", "figures/deep/mine.csv"),
    ("empty folder of the user's", "drafts"),
    ("folder of the user's in a sub-folder", "figures/mine"),
    ("symbolic link in a sub-folder", "figures/link.svg"),
    ("listed file replaced by a folder", "figures/a.svg"),
])
def test_a_tree_with_anything_gepwb_did_not_write_is_never_replaced(
        tmp_path: Path, case: str, named: str) -> None:
    run = make_tree_run(tmp_path / "run")
    mine = tmp_path / "mine.txt"
    mine.write_text("mine")
    if case == "file in a sub-folder":
        (run / "figures" / "notes.txt").write_text("mine")
    elif case == "file two levels down":
        (run / "figures" / "deep" / "mine.csv").write_text("mine")
    elif case == "empty folder of the user's":
        (run / "drafts").mkdir()
    elif case == "folder of the user's in a sub-folder":
        (run / "figures" / "mine").mkdir()
        (run / "figures" / "mine" / "x.txt").write_text("mine")
    elif case == "symbolic link in a sub-folder":
        (run / "figures" / "link.svg").symlink_to(mine)
    else:
        (run / "figures" / "a.svg").unlink()
        (run / "figures" / "a.svg").mkdir()
        (run / "figures" / "a.svg" / "x.txt").write_text("mine")
    before = sorted(str(p.relative_to(run)) for p in run.rglob("*"))
    assert named in rf.foreign_entries(run)
    with pytest.raises(rf.OutputError, match=f"did not write \\({named}") as err:
        rf.reserve("run", overwrite=True)
    assert "\n" not in str(err.value)
    with pytest.raises(rf.OutputError, match=named):  # the Python API refuses the same
        make_tree_run(tmp_path / "run", "new")
    assert sorted(str(p.relative_to(run)) for p in run.rglob("*")) == before
    assert (run / "report.md").read_text() == "old\n" and mine.read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt", "run"]


def test_a_file_added_during_the_run_stops_the_replacement(tmp_path: Path) -> None:
    run = make_tree_run(tmp_path / "run")
    with pytest.raises(rf.OutputError, match="figures/late.txt"):
        with rf.reserved("run", overwrite=True), rf.staged_dir("run") as stage:
            atomic_write_text(stage / "report.md", "new\n")
            (run / "figures" / "late.txt").write_text("mine")  # after the reservation's check
    assert (run / "figures" / "late.txt").read_text() == "mine"
    assert (run / "report.md").read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_legacy_run_folder_with_a_sub_folder_is_not_replaced(tmp_path: Path) -> None:
    legacy = tmp_path / "legacy"
    (legacy / "plots").mkdir(parents=True)
    write_json(legacy / "manifest.json", {"command": "gepwb evolve", "versions": {}})
    (legacy / "metrics.json").write_text("{}")
    (legacy / "plots" / "parity.png").write_bytes(b"png")
    assert rf.foreign_entries(legacy) == ["plots"]
    with pytest.raises(rf.OutputError, match="did not write \\(plots\\)"):
        rf.check_target("legacy", overwrite=True)
