"""Bundled datasets by name from any folder: ``gepwb datasets``, ``--data NAME``, "not found".

The expectations come from the files themselves (``datasets/*.csv`` of the checkout, read with
the csv module), not from the code under test.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from gepwb.bundled import list_bundled, resolve_data
from gepwb.cli.main import main
from gepwb.data import DataError

REPO_DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def file_facts(path: Path) -> tuple[int, list[str]]:
    with path.open() as fh:
        rows = list(csv.reader(fh))
    return len(rows) - 1, rows[0]


def test_every_bundled_csv_is_listed_with_its_rows_and_columns(capsys) -> None:
    files = [*REPO_DATASETS.glob("*.csv"), *REPO_DATASETS.glob("*/*.csv")]  # bench/ too
    expected = {p.relative_to(REPO_DATASETS).with_suffix("").as_posix(): file_facts(p)
                for p in files}
    assert {"steady_state_81", "prbs_2000", "square_wave"} <= set(expected)
    assert main(["datasets", "--json"]) == 0
    listed = {d["name"]: d for d in json.loads(capsys.readouterr().out)["datasets"]}
    assert set(listed) == set(expected)
    for name, (n_rows, header) in expected.items():
        assert listed[name]["rows"] == n_rows and listed[name]["columns"] == header
    assert main(["datasets"]) == 0
    text = capsys.readouterr().out
    assert all(name in text for name in expected)
    assert {d.name for d in list_bundled()} == set(expected)


@pytest.mark.parametrize("spec", ["steady_state_81", "steady_state_81.csv"])
def test_a_name_resolves_from_any_folder(spec: str, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    path = resolve_data(spec)
    assert path.read_bytes() == (REPO_DATASETS / "steady_state_81.csv").read_bytes()


def test_a_bench_record_resolves_by_its_folder_name(tmp_path: Path, monkeypatch) -> None:
    bench = sorted(REPO_DATASETS.glob("bench/*.csv"))
    if not bench:
        pytest.skip("no bench-like records in this checkout")
    monkeypatch.chdir(tmp_path)
    assert resolve_data(f"bench/{bench[0].stem}").read_bytes() == bench[0].read_bytes()


def test_an_existing_path_wins_over_a_bundled_name(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("steady_state_81").write_text("a,b\n1,2\n3,4\n")
    assert resolve_data("steady_state_81") == Path("steady_state_81")


@pytest.mark.parametrize("spec", ["steady_state_82", "no/such/file.csv", "prbs",
                                  "../datasets/steady_state_81"])
def test_no_match_says_not_found_and_lists_the_names(spec: str, tmp_path: Path,
                                                     monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(DataError, match="not found") as info:
        resolve_data(spec)
    assert "steady_state_81" in str(info.value)


def test_commands_say_not_found_in_one_line(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    for argv in (["evolve", "--data", "nope", "--target", "y", "--features", "x", "--out", "o"],
                 ["compare", "steady", "--data", "nope"],
                 ["datasets", "--path", "nope"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("gepwb: error:") and "not found" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_datasets_path_prints_the_file(capsys) -> None:
    assert main(["datasets", "--path", "prbs_2000"]) == 0
    out = Path(capsys.readouterr().out.strip())
    assert out.read_bytes() == (REPO_DATASETS / "prbs_2000.csv").read_bytes()


def test_compare_and_report_default_to_bundled_names() -> None:
    from gepwb.cli.main import build_parser

    parser = build_parser()
    steady = parser.parse_args(["compare", "steady"])
    dynamic = parser.parse_args(["compare", "dynamic"])
    report = parser.parse_args(["report", "--out", "x"])
    for spec in (steady.data, dynamic.data, dynamic.validate, report.steady, report.train,
                 report.validate):
        assert not Path(spec).is_absolute() and "/" not in spec  # a name, not a path
        assert resolve_data(spec).parent.name in ("datasets",)
