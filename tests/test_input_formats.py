"""CSV input as people have it: BOM, ``;`` separators and decimal commas, quoted headers,
names that are not identifiers, other encodings, corrupt sidecars, extreme magnitudes.

Each file is written here byte by byte, and the values read back are compared with the
numbers that were written.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from gepwb.cli.main import main
from gepwb.data import DataError, csv_separator, detect_separator, read_csv

VALUES = np.array([[1.5, -2.0, 3.25], [4.0, 5.5, -6.75], [7.125, 8.0, 9.5]])


def write(path: Path, text: str, encoding: str = "utf-8", bom: bool = False) -> Path:
    data = text.encode(encoding)
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + data)
    return path


def table(sep: str = ",", header: str = "a,b,c", decimal: str = ".") -> str:
    rows = [sep.join(repr(float(v)).replace(".", decimal) for v in r) for r in VALUES]
    return "\n".join([header.replace(",", sep), *rows]) + "\n"


def test_utf8_bom_does_not_hide_the_first_column(tmp_path: Path) -> None:
    ds = read_csv(write(tmp_path / "bom.csv", table(), bom=True), require=["a", "b", "c"])
    assert ds.columns == ["a", "b", "c"]
    np.testing.assert_array_equal(ds.values, VALUES)


def test_utf16_with_bom_reads(tmp_path: Path) -> None:
    p = tmp_path / "u16.csv"
    p.write_bytes(table().encode("utf-16"))
    np.testing.assert_array_equal(read_csv(p, require=["a"]).values, VALUES)


@pytest.mark.parametrize("sep", [";", "\t", "|"])
def test_separator_is_detected(tmp_path: Path, sep: str) -> None:
    p = write(tmp_path / "t.csv", table(sep))
    assert detect_separator(p.read_text().splitlines()[0]) == sep
    np.testing.assert_array_equal(read_csv(p, require=["a", "b", "c"]).values, VALUES)


def test_semicolons_with_decimal_commas(tmp_path: Path) -> None:
    p = write(tmp_path / "eu.csv", table(";", decimal=","))
    np.testing.assert_array_equal(read_csv(p, require=["a", "b", "c"]).values, VALUES)


def test_explicit_separator_wins(tmp_path: Path) -> None:
    p = write(tmp_path / "t.csv", "a;b,c\n1;2,3\n")
    assert read_csv(p, sep=",").columns == ["a;b", "c"]
    with csv_separator(","):
        assert read_csv(p).columns == ["a;b", "c"]
    assert read_csv(p, sep=";").columns == ["a", "b,c"]


def test_quoted_headers_with_spaces_and_units(tmp_path: Path) -> None:
    header = '"Speed (rpm)", "Torque [N m]","fuel, g/s"'
    p = write(tmp_path / "q.csv", "\n".join([header, *("1,2,3", "4,5,6")]) + "\n")
    ds = read_csv(p, require=["Speed (rpm)", "Torque [N m]", "fuel, g/s"])
    assert ds.columns == ["Speed (rpm)", "Torque [N m]", "fuel, g/s"]
    np.testing.assert_array_equal(ds.column("fuel, g/s"), [3.0, 6.0])


@pytest.mark.parametrize("encoding, needle", [("latin-1", "not UTF-8"), ("cp1252", "not UTF-8")])
def test_other_encodings_are_one_line_errors(tmp_path: Path, encoding: str, needle: str) -> None:
    p = write(tmp_path / "enc.csv", "Drehzahl \u00e4,b\n1,2\n", encoding=encoding)
    with pytest.raises(DataError, match=needle) as info:
        read_csv(p)
    assert "\n" not in str(info.value) and "offset 9" in str(info.value)


def test_binary_file_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "x.csv"
    p.write_bytes(b"a,b\n\x00\x01\x02\n")
    with pytest.raises(DataError, match="not a text file"):
        read_csv(p)


@pytest.mark.parametrize("text, needle", [("{not json", "not valid JSON (line 1"),
                                          ("[1, 2]", "JSON object"),
                                          ("\xff", "not UTF-8")])
def test_corrupt_sidecar_is_one_line(tmp_path: Path, text: str, needle: str) -> None:
    p = write(tmp_path / "d.csv", table())
    (tmp_path / "d.meta.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(DataError, match=re.escape(needle)):
        read_csv(p)


@pytest.mark.parametrize("scale, needle", [(1e300, "divide by 1e+300"),
                                           (1e-300, "multiply by 1e+300")])
def test_extreme_magnitudes_are_refused_with_a_rescaling_hint(tmp_path: Path, scale: float,
                                                               needle: str) -> None:
    text = "a,b\n" + "".join(f"{i!r},{(i + 1) * scale!r}\n" for i in range(4))
    p = write(tmp_path / "big.csv", text)
    with pytest.raises(DataError, match=re.escape(needle)):
        read_csv(p, require=["a", "b"])
    assert read_csv(p, require=["a"]).n_rows == 4  # only the required columns are checked


def test_trailing_separator_and_blank_lines(tmp_path: Path) -> None:
    p = write(tmp_path / "t.csv", "a,b,\n1,2,\n\n3,4,\n")
    ds = read_csv(p, require=["a", "b"])
    assert ds.columns == ["a", "b"]
    np.testing.assert_array_equal(ds.values, [[1, 2], [3, 4]])


def test_evolve_on_a_bom_semicolon_file_with_unit_names(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    x, z = rng.uniform(1, 3, 30), rng.uniform(-1, 1, 30)
    y = 2 * x + z
    lines = ["Speed (rpm);load %;y [-]"] + [
        ";".join(f"{v!r}".replace(".", ",") for v in r)
        for r in np.column_stack([x, z, y]).tolist()]
    data = write(tmp_path / "eu.csv", "\n".join(lines) + "\n", bom=True)
    out = tmp_path / "run"
    assert main(["evolve", "--data", str(data), "--target", "y [-]", "--features",
                 "Speed (rpm),load %", "--generations", "10", "--population", "20",
                 "--evaluator", "numpy", "--no-progress", "--out", str(out)]) == 0
    tex = (out / "formula.tex").read_text()
    assert r"\mathrm{y\ [-]} =" in tex
    assert "def model(*, Speed_rpm, load):" in (out / "formula.py").read_text()
    assert "double model(double Speed_rpm, double load)" in (out / "formula.c").read_text()
