"""``gepwb report --quick``: the files it writes, self-containment, contents, numbers, bad input.

The report is made once per module (about a minute) from the bundled datasets; every check
reads the files it wrote. The numbers are checked against an independent recomputation from
the CSVs and the predictions stored in report.json (plain numpy, not gepwb.metrics).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def gepwb(*args: str, cwd: Path = ROOT, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gepwb.cli.main", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "quick"
    proc = gepwb("report", "--quick", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out


class Loads(HTMLParser):
    """Every attribute that could make the page load something, by element."""

    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []
        self.tags: dict[str, int] = {}
        self.style = ""
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        self.tags[tag] = self.tags.get(tag, 0) + 1
        self._in_style = tag == "style"
        for name, value in attrs:
            if name in ("src", "href", "xlink:href", "srcset", "poster", "data", "action",
                        "formaction", "background") and value is not None:
                self.refs.append((tag, name, value))
            if name == "style" and value and "url(" in value:
                self.refs.append((tag, name, value))

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.style += data


def test_html_is_self_contained(report):
    p = Loads()
    p.feed((report / "report.html").read_text(encoding="utf-8"))
    for tag in ("script", "link", "img", "iframe", "object", "embed", "image"):
        assert tag not in p.tags, f"<{tag}> in the page"
    for tag, name, value in p.refs:
        if tag == "a" and name == "href":
            assert not value.lower().startswith("javascript:")
        else:  # only references inside the page (matplotlib's <use xlink:href="#...">)
            assert value.startswith("#"), (tag, name, value)
    assert "url(" not in p.style and "@import" not in p.style
    assert p.tags.get("svg", 0) >= 6 and p.tags.get("math", 0) >= 10


def test_html_and_markdown_carry_the_tables_equations_and_thesis_numbers(report):
    page = (report / "report.html").read_text(encoding="utf-8")
    md = (report / "report.md").read_text(encoding="utf-8")
    for text in (page, md):
        for heading in ("Steady state", "Dynamics", "Thesis audit", "Honest data",
                        "Provenance"):
            assert heading in text
        for table in ("8.1", "8.2", "8.5", "8.6", "8.7", "8.8", "8.10", "8.11", "8.12",
                      "8.13"):
            assert f"Table {table} " in text
        for published in ("0.99505", "0.9869", "0.97317", "151.31", "42.596", "0.99172"):
            assert published in text, published
        assert "thesis configuration" in text and "roulette" in text
        assert "UNSTABLE" in text and "one-step" in text and "free-run" in text
    assert md.count("$$") >= 20
    for name in re.findall(r"\]\((figure_[\w]+\.svg)\)", md):
        assert (report / name).read_text().startswith("<svg")
    assert len(re.findall(r"\]\((figure_[\w]+\.svg)\)", md)) >= 6
    assert "<mfrac>" in page and "logsig" in page  # formulas laid out, ANN closed form


def _r(a, b):
    return float(np.corrcoef(a, b)[0, 1])


def test_json_numbers_agree_with_an_independent_recomputation(report):
    from gepwb.data import file_sha256, read_csv

    rep = json.loads((report / "report.json").read_text())
    data = rep["data"]
    ds = read_csv(ROOT / data["steady"]["path"])
    assert data["steady"]["sha256"] == file_sha256(ROOT / data["steady"]["path"])
    test = np.asarray(rep["split"]["test"])
    assert test.size == 18 and len(rep["split"]["train"]) == 63
    for target, fits in rep["fits"]["steady"].items():
        y = ds.column(target)[test]
        for fit in fits.values():
            pred = np.asarray(fit["pred"])[test]
            got = fit["test"]
            assert got["R"] == pytest.approx(_r(y, pred), rel=1e-9)
            assert got["MSE"] == pytest.approx(np.mean((y - pred) ** 2), rel=1e-9)
            assert got["MAPE"] == pytest.approx(100 * np.mean(np.abs((y - pred) / y)), rel=1e-9)
    tables = rep["tables"]
    for key in ("table_8_1", "table_8_2", "table_8_5", "table_8_6", "table_8_7", "table_8_8",
                "table_8_10", "table_8_11", "table_8_12", "table_8_13", "honest_data"):
        assert key in tables, key
        assert "seed" in tables[key]["source"] or "no seed" in tables[key]["source"]
    row = next(r for r in tables["table_8_2"]["rows"] if r[:2] == ["T", "test"])
    assert row[5] == 0.99505 and row[7] == 1.74
    assert rep["budget"]["quick"] is True and rep["versions"]["numpy"]
    rows = {(r["model"], r["target"]): r for r in rep["steady"]}
    assert rows[("ANN", "torque_nm")]["thesis_test_R"] == 0.99505
    assert rows[("GEP", "torque_nm")]["test_R"] == rep["fits"]["steady"]["torque_nm"]["GEP"][
        "test"]["R"]
    assert {r["model"] for r in rep["dynamic"]} == {"hammerstein", "narx", "ffnn", "rbf",
                                                    "elman", "gep"}
    # Table 8.1 as measured from the CSV
    t81 = {r[0]: r for r in tables["table_8_1"]["rows"]}
    assert t81["torque_nm"][3] == ds.column("torque_nm").min()
    assert t81["torque_nm"][4] == ds.column("torque_nm").max()


def test_audit_evidence_is_computed(report):
    rep = json.loads((report / "report.json").read_text())
    audit = rep["audit"]
    a = np.array([1.0, -1.1935, 0.1138, 0.0635, -0.0791])  # Table 8.6, A = 1 + sum a_i q^-i
    assert audit["table_8_6"]["thesis"]["max_abs_root"] == pytest.approx(
        max(abs(np.roots(a))), rel=1e-9)
    assert audit["table_8_6"]["thesis"]["stable"] is False
    assert audit["two_level"]["n_levels"] == 2 and audit["two_level"]["rank_1_u_u2"] == 2
    assert "U12" in audit["u12_error"]
    assert audit["thesis_formulas"]["ann_torque"]["max"] < 30.0
    assert audit["aliasing"]["periods_rpm"]["sin(2.99 n)"] == pytest.approx(2 * np.pi / 2.99)
    assert audit["eq_3_27"]["energy_drift_printed"] > 1e3 * audit["eq_3_27"][
        "energy_drift_derived"]


def test_both_focuses_stand_side_by_side(report):
    rep = json.loads((report / "report.json").read_text())
    rows = rep["dynamic_focus"]
    by = {(r["model"], r["focus"]): r for r in rows}
    for kind in ("hammerstein", "narx", "ffnn", "gep"):  # the models with a focus option
        sim, pred = by[(kind, "simulation")], by[(kind, "prediction")]
        assert sim["chosen"] != pred["chosen"]  # one of them is Table 8.13's model
        assert {k: v for k, v in sim["params"].items() if k != "focus"} == {
            k: v for k, v in pred["params"].items() if k != "focus"}
        assert sim["validation_free_run_MSE"] != pred["validation_free_run_MSE"]  # two fits
        chosen = sim if sim["chosen"] else pred
        dyn = next(r for r in rep["dynamic"] if r["model"] == kind)
        assert chosen["validation_free_run_MSE"] == dyn["validation_free_run_MSE"]
    fixed = {r["model"]: r["focus"] for r in rows if r["model"] in ("rbf", "elman")}
    assert fixed == {"rbf": "one-step (OLS, no option)",
                     "elman": "one-step, recurrent (no option)"}  # one fit each
    table = rep["tables"]["dynamic_focus"]
    assert len(table["rows"]) == len(rows) == 10
    focus_col = table["columns"].index("fitted on (focus)")
    assert {r[focus_col] for r in table["rows"]} >= {"simulation", "prediction"}
    for mode in ("one-step", "free-run"):  # both scores, labelled, on both records
        assert f"train {mode} R" in table["columns"]
        assert f"validation {mode} R" in table["columns"]
    assert "fit s" in table["columns"] and "orders" in table["columns"]
    md = (report / "report.md").read_text(encoding="utf-8")
    assert "Both focuses side by side" in md and "figure_free_run_focus.svg" in md
    settings = rep["tables"]["dynamic_settings"]["rows"]
    assert sum("focus" in r[0] for r in settings) == 4  # the other-focus fits' settings too


def test_the_pareto_figure_marks_the_chosen_model(report):
    rep = json.loads((report / "report.json").read_text())
    assert "pareto" in rep["figures"]
    svg = (report / "figure_pareto.svg").read_text()
    assert svg.startswith("<svg") and svg.count('id="axes_') >= 2  # one panel per target
    for key in ("pareto_t", "pareto_bsfc"):
        rows = rep["tables"][key]["rows"]
        assert sum(r[3] == "yes" for r in rows) == 1
        complexity = [r[0] for r in rows]
        train = [r[1] for r in rows]
        # a front: sorted by complexity, the training loss never rises with it
        order = np.argsort(complexity, kind="stable")
        assert all(np.diff(np.asarray(train)[order]) <= 1e-12)


def test_inline_marks_and_column_alignment():
    from gepwb.report import html, markdown
    from gepwb.report.doc import Document, Table

    # a formula in a code span keeps its ** (it was read as bold before)
    assert html.inline("**b** `x**2 + y**3` 3×10^5") == (
        "<b>b</b> <code>x**2 + y**3</code> 3×10<sup>5</sup>")
    t = Table("t", ["model", "set", "R", "version"],
              [["GEP", "train", 0.5, "1.2.3"], ["ANN", "test", None, "2.13.0+cpu"]])
    page = html.render(Document("d", [t]))
    # text columns (every cell a string) are left-aligned with their header; numbers right
    assert '<th class="t">set</th><th>R</th><th class="t">version</th>' in page
    assert '<td class="t">1.2.3</td>' in page and "<td>0.5</td>" in page
    assert "|:---|:---|---:|:---|" in markdown.render(Document("d", [t]))


def test_a_long_formula_continues_on_more_lines():
    import sympy as sp

    from gepwb.report.equations import LINE_WIDTH, _chunks, equation

    SA, TP, n = sp.symbols("SA TP n")
    expr = sum(sp.Float(1.5 + k) * (SA - k * TP) ** 2 / (n + k) for k in range(12)) - 7 * SA
    chunks = _chunks(expr)
    assert len(chunks) > 2 and sp.simplify(sum(sp.Add(*c) for c in chunks) - expr) == 0
    assert all(len(str(sp.Add(*c))) <= LINE_WIDTH + 40 for c in chunks)
    eq = equation("long", "T", expr, digits=None)
    assert len(eq.latex) == len(eq.mathml) == len(chunks)
    assert eq.latex[0].startswith("T = ") and eq.latex[1].startswith(r"\quad ")
    assert len(equation("short", "T", SA + TP).latex) == 1


def test_bad_input_is_one_line_and_writes_nothing(tmp_path):
    out = tmp_path / "r"
    proc = gepwb("report", "--quick", "--steady", str(tmp_path / "missing.csv"),
                 "--out", str(out))
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("gepwb: error:") and proc.stderr.count("\n") == 1
    assert not out.exists()


# ----------------------------------------------------------------------------- a real browser
CHROMIUM = next((c for c in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(c)), None)
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="no headless Chromium on PATH (Debian: apt-get install chromium)")


def _screenshot(page: Path, png: Path, size: str) -> np.ndarray:
    proc = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                           "--hide-scrollbars", f"--window-size={size}",
                           f"--screenshot={png}", page.as_uri()],
                          capture_output=True, text=True, timeout=180)
    assert png.is_file(), proc.stderr[-2000:]
    from matplotlib.image import imread

    img = imread(png)
    return img[..., :3].mean(axis=2) if img.ndim == 3 else img


def _ink_height(gray: np.ndarray) -> int:
    rows = np.flatnonzero((gray < 0.6).any(axis=1))
    return int(rows[-1] - rows[0] + 1) if rows.size else 0


@needs_chromium
def test_chromium_renders_the_page_and_lays_out_the_mathml(report, tmp_path):
    shot = _screenshot(report / "report.html", tmp_path / "page.png", "1280,6000")
    dark = float(np.mean(shot < 0.5))
    assert shot.std() > 0.05 and 0.005 < dark < 0.5, (shot.std(), dark)
    # one equation with a fraction, alone on a page: laid out as MathML it is taller than
    # the same symbols set as one line of text (a browser without MathML shows one line)
    page = (report / "report.html").read_text(encoding="utf-8")
    maths = re.findall(r"<math [^>]*>.*?</math>", page, flags=re.S)
    eq = next(m for m in maths if "<mfrac>" in m)
    text = re.sub(r"<[^>]+>", " ", eq)
    style = "<style>body{font-size:40px;margin:20px;background:#fff}</style>"
    (tmp_path / "math.html").write_text(f"<!DOCTYPE html><meta charset=utf-8>{style}{eq}")
    (tmp_path / "text.html").write_text(f"<!DOCTYPE html><meta charset=utf-8>{style}"
                                        f"<p style='white-space:nowrap'>{text}</p>")
    h_math = _ink_height(_screenshot(tmp_path / "math.html", tmp_path / "m.png", "3000,800"))
    h_text = _ink_height(_screenshot(tmp_path / "text.html", tmp_path / "t.png", "3000,800"))
    assert h_text > 0 and h_math > 1.4 * h_text, (h_math, h_text)


def _same(a, b, where: str = "") -> None:
    """Equal, floats to 1e-4 relative. Not bit-identical: a BLAS call in a one-thread worker
    rounds the last digits differently from the same call in the multi-threaded parent, and a
    Levenberg-Marquardt fit stopped after a few evaluations (the quick NARX sweep) carries that
    to ~1e-6; a wrong seed or task order would differ in the first digits."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _same(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-4, abs=1e-8), where
    else:
        assert a == b, where


def _without_timing(obj):
    if isinstance(obj, dict):
        return {k: _without_timing(v) for k, v in obj.items() if k != "fit_seconds"}
    if isinstance(obj, list):
        return [_without_timing(v) for v in obj]
    return obj


@pytest.mark.slow
def test_two_workers_give_the_same_report(report, tmp_path):
    """Every number of report.json, GEP rows included, is the same to the bit with two workers.
    (It was not while the fits used scipy's MINPACK, which reads past its Jacobian array:
    tests/test_determinism.py, gepwb/levmar.py.)"""
    out = tmp_path / "two"
    proc = gepwb("report", "--quick", "--jobs", "2", "--out", str(out), timeout=900)
    assert proc.returncode == 0, proc.stderr

    def load(folder):  # the command line (quoted in every table's source) differs, by design
        text = (folder / "report.json").read_text()
        command = json.dumps(json.loads(text)["command"])[1:-1]
        return json.loads(text.replace(command, "<command>"))

    def untimed(obj):  # fit_seconds fields, and the "fit s"/"fit seconds" columns of tables
        if isinstance(obj, dict) and isinstance(obj.get("columns"), list) and "rows" in obj:
            keep = [i for i, c in enumerate(obj["columns"]) if not str(c).startswith("fit s")]
            obj = {**obj, "columns": [obj["columns"][i] for i in keep],
                   "rows": [[row[i] for i in keep] for row in obj["rows"]]}
        if isinstance(obj, dict):
            return {k: untimed(v) for k, v in obj.items()}
        return [untimed(v) for v in obj] if isinstance(obj, list) else obj

    one, two = load(report), load(out)
    assert one.keys() == two.keys()
    assert (one["jobs"], two["jobs"]) == (1, 2)
    for key in sorted(set(one) - {"seconds", "jobs"}):
        a, b = untimed(_without_timing(one[key])), untimed(_without_timing(two[key]))
        _same(a, b, key)  # names the first field that differs by more than rounding
        # then to the bit (repr of a float is exact; NaN equals NaN here)
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True), key
