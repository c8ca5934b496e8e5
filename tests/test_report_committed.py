"""The committed report (results/replication/) matches what its command produces.

Checked here (honestly, not everything): the data files' SHA-256 are the committed datasets';
every deterministic number that needs no long fit is recomputed and must agree (Table 8.1,
the thesis's formulas on our data, the audit's evidence, the Hammerstein Tables 8.7/8.8, the
published Table 8.6 model); the steady ANN and default GEP torque fits are re-run with the
budget recorded in report.json and must give the same scores; and report.md shows the numbers
of report.json's tables. The neural and NARX sweeps (minutes) are not re-run here: the full
check is ``python tools/check_replication.py`` (it regenerates the report and compares every
value of report.json; its comparison is tested here on edited copies).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from gepwb.data import file_sha256
from gepwb.report.doc import cell_text
from gepwb.workflows import report_audit, report_dynamic, report_steady

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "results" / "replication"


@pytest.fixture(scope="module")
def rep() -> dict:
    return json.loads((FOLDER / "report.json").read_text())


def path(rep: dict, key: str) -> str:
    return str(ROOT / rep["data"][key]["path"])


def close(a, b, rel: float = 1e-9) -> None:
    if isinstance(a, dict):
        for k, v in a.items():
            if k in b:
                close(v, b[k], rel)
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            close(x, y, rel)
    elif isinstance(a, float) or isinstance(b, float):
        if a is None or b is None:
            assert a is None and b is None
        else:
            assert a == pytest.approx(b, rel=rel, abs=1e-12)
    else:
        assert a == b


def test_readme_gives_the_command_and_the_report_is_the_default(rep):
    readme = (FOLDER / "README.md").read_text()
    assert f"```\n{rep['command']}\n```" in readme
    assert rep["command"].startswith("gepwb report") and "--quick" not in rep["command"]
    assert rep["budget"]["quick"] is False and rep["seed"] == 0


def test_data_are_the_committed_datasets(rep):
    for key, d in rep["data"].items():
        assert d["path"].startswith("datasets/"), d
        assert file_sha256(ROOT / d["path"]) == d["sha256"], key


def test_deterministic_numbers_recomputed(rep):
    steady = path(rep, "steady")
    close(rep["ranges"], report_steady.ranges(steady))
    close(rep["audit"]["thesis_formulas"], report_steady.thesis_formulas(steady))
    al = {k: v for k, v in report_audit.aliasing().items() if not isinstance(v, np.ndarray)}
    close(rep["audit"]["aliasing"], json.loads(json.dumps(al)))
    close(rep["audit"]["two_level"], report_dynamic.two_level_evidence(path(rep, "train")))
    pub = report_dynamic.published_hammerstein(path(rep, "validation"))
    for sign in ("thesis", "flipped"):
        got = rep["audit"]["table_8_6"][sign]
        assert got["max_abs_root"] == pytest.approx(pub[sign]["max_abs_root"], rel=1e-12)
        assert got["diverged_at"] == pub[sign]["diverged_at"] and got["stable"] is False


def test_hammerstein_tables_recomputed(rep):
    args = {"train_csv": path(rep, "train"), "val_csv": path(rep, "validation"),
            "samples": rep["budget"]["samples"], "seed": rep["seed"]}
    lin = [report_dynamic.sweep_entry("hammerstein", {"na": m, "nb": m}, {"order": 1}, **args)[0]
           for m in range(1, 8)]
    poly = [report_dynamic.sweep_entry("hammerstein", {"order": k},
                                       {"na": 4, "nb": 4, "nk": 0, "allow_unstable": True},
                                       **args)[0] for k in range(1, 5)]
    for mine, theirs in ((lin, rep["sweeps"]["hammerstein_linear"]),
                         (poly, rep["sweeps"]["hammerstein_poly"])):
        for a, b in zip(mine, theirs, strict=True):
            a = {k: v for k, v in a.items() if k != "fit_seconds"}
            # BLAS/LAPACK per CPU: 1.5e-7 measured under OpenBLAS's Sandybridge kernels
            # (tools/portability_check.py), so 1e-6
            close(json.loads(json.dumps(a, default=float)),
                  {k: v for k, v in b.items() if k != "fit_seconds"}, rel=1e-6)


@pytest.mark.parametrize("kind", ["ANN", "GEP"])
def test_steady_torque_fit_rerun_gives_the_committed_scores(rep, kind):
    params = rep["budget"]["ann" if kind == "ANN" else "gep"]
    res = report_steady.fit_steady(path(rep, "steady"), "torque_nm", kind, params,
                                   rep["seed"], rep["test_size"])
    committed = rep["fits"]["steady"]["torque_nm"][kind]
    close(committed["test"], res["test"], rel=1e-7)
    close(committed["train"], res["train"], rel=1e-7)


def test_markdown_shows_the_json_tables(rep):
    md = (FOLDER / "report.md").read_text(encoding="utf-8")
    html = (FOLDER / "report.html").read_text(encoding="utf-8")
    for key, table in rep["tables"].items():
        assert table["caption"].split(" — ")[0] in md, key
        for row in table["rows"]:
            for cell in row:
                if isinstance(cell, float):
                    text = cell_text(cell, table["digits"])
                    assert text.replace("|", "\\|") in md, (key, text)
    assert len(re.findall(r"<svg", html)) >= 6


def _check_tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("check_replication",
                                                  ROOT / "tools" / "check_replication.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_full_check_compares_every_value_but_timings_versions_and_the_folder(rep):
    """tools/check_replication.py (README: the committed copy's full check) on edited copies of
    the committed report.json: what it must catch and what it must leave out."""
    import copy

    tool = _check_tool()
    argv = tool.regenerate_command(rep["command"], Path("/tmp/x"))
    assert argv[0] == "report" and argv[-2:] == ["--out", "/tmp/x"]
    assert "--overwrite" not in argv and "results/replication" not in argv
    same, (_, largest) = tool.compare(rep, copy.deepcopy(rep))
    assert same == [] and largest == 0.0
    new = copy.deepcopy(rep)
    out_dir = "/tmp/elsewhere/report"
    new["command"] = rep["command"].replace("results/replication", out_dir)
    for t in new["tables"].values():  # the folder appears in every table's source
        t["source"] = t["source"].replace("results/replication", out_dir)
    new["seconds"] += 100
    new["versions"]["numpy"] = "0.0"
    new["fits"]["dyn"]["gep"]["fit_seconds"] += 1
    col = new["tables"]["dynamic_settings"]["columns"].index("fit seconds")
    new["tables"]["dynamic_settings"]["rows"][0][col] += 1
    assert tool.compare(rep, new)[0] == []  # none of those is a result
    r = new["tables"]["table_8_13"]["rows"][0]
    r[3] = r[3] * (1 + 1e-12)  # one number, in its last digits
    new["fits"]["steady"]["torque_nm"]["GEP"]["formula"]["sympy"] += " + 1"
    new["sweeps"]["narx"].pop()
    found, (where, largest) = tool.compare(rep, new)
    paths = [f[0] for f in found]
    assert paths == ["/fits/steady/torque_nm/GEP/formula/sympy", "/sweeps/narx (length)",
                     "/tables/table_8_13/rows[0][3]"]
    assert where == "/tables/table_8_13/rows[0][3]" and 0 < largest < 1e-11
    assert [f[0] for f in tool.compare(rep, new, rel=1e-9)[0]] == paths[:2]
