"""The datasets in datasets/ and datasets/bench/ are exactly what their documented commands
produce: each is regenerated from its seed into a temporary folder and compared byte for byte
(CSV and its .meta.json). The commands are the ones datasets/README.md gives."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from gepwb.cli.main import main

DATASETS = Path(__file__).resolve().parent.parent / "datasets"
COMMANDS = {
    "steady_state_81": "gepwb rig steady --seed 0 --out datasets --name steady_state_81",
    "prbs_2000": "gepwb rig prbs --seed 0 --out datasets --name prbs_2000",
    "square_wave": "gepwb rig square --seed 1 --out datasets --name square_wave",
}


def test_readme_gives_these_commands():
    readme = (DATASETS / "README.md").read_text()
    for cmd in COMMANDS.values():
        assert cmd in readme


@pytest.mark.parametrize("stem", sorted(COMMANDS))
def test_dataset_regenerates_identically(stem, tmp_path):
    argv = shlex.split(COMMANDS[stem])[1:]
    argv[argv.index("--out") + 1] = str(tmp_path)
    assert main(argv) == 0
    for suffix in (".csv", ".meta.json"):
        fresh = (tmp_path / f"{stem}{suffix}").read_bytes()
        stored = (DATASETS / f"{stem}{suffix}").read_bytes()
        assert fresh == stored, f"datasets/{stem}{suffix} differs from a fresh regeneration"


BENCH_COMMAND = "python -m rig.make_bench_datasets --seed 0 --out datasets/bench"
BENCH_STEMS = ("steady_state_81", "prbs_2000", "square_wave")


def test_readme_gives_the_bench_command():
    assert BENCH_COMMAND in (DATASETS / "README.md").read_text()


def test_bench_datasets_regenerate_identically(tmp_path):
    from rig import make_bench_datasets

    argv = shlex.split(BENCH_COMMAND)[3:]
    argv[argv.index("--out") + 1] = str(tmp_path)
    assert make_bench_datasets.main(argv) == 0
    for stem in BENCH_STEMS:
        for suffix in (".csv", ".meta.json"):
            fresh = (tmp_path / f"{stem}{suffix}").read_bytes()
            stored = (DATASETS / "bench" / f"{stem}{suffix}").read_bytes()
            assert fresh == stored, f"datasets/bench/{stem}{suffix} differs from a regeneration"


def test_bench_command_rejects_bad_options_without_writing(tmp_path, capsys):
    from rig import make_bench_datasets

    target = tmp_path / "a_file"
    target.write_text("x")
    assert make_bench_datasets.main(["--out", str(target)]) == 2
    assert make_bench_datasets.main(["--seed", "-1", "--out", str(tmp_path / "new")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("gepwb: error: ") for line in err)
    assert target.read_text() == "x" and not (tmp_path / "new").exists()
