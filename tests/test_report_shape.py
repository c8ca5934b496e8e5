"""The report's shape section (gepwb.workflows.report_shape): the constrained and the
unconstrained torque model side by side, with partial-dependence curves.

Small fits only (a module-scoped pair); the partial dependence is checked against its
definition (the mean over the rows, computed here by a loop), and the constrained model's
curve along the constrained feature must not fall (an average of nondecreasing functions).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gepwb.errors import GepwbError
from gepwb.workflows import report_shape as rs
from gepwb.workflows.report_steady import FEATURES, fit_steady, split

CSV = str(Path(__file__).resolve().parents[1] / "datasets" / "steady_state_81.csv")
PARAMS = {"generations": 30, "population": 30, "n_runs": 1, "compact_runs": 0}


@pytest.fixture(scope="module")
def fits() -> tuple[dict, dict, dict]:
    shape = rs.symbol_constraints(["increasing:throttle_pct"])
    plain = fit_steady(CSV, rs.TARGET, "GEP", PARAMS, 0, 18)
    shaped = rs.fit_shaped(CSV, PARAMS, 0, 18, shape)
    tr, te = split(81, 18, 0)
    ctx = {"command": "gepwb report --shape increasing:throttle_pct", "seed": 0,
           "train_idx": tr, "test_idx": te}
    R = {"steady": {rs.TARGET: {"GEP": plain}}, "shape": {rs.TARGET: {"GEP": shaped}},
         "shape_constraints": shape}
    return ctx, R, shaped


def test_constraints_in_the_reports_symbols() -> None:
    assert rs.symbol_constraints(["increasing:throttle_pct", "concave:n", "positive",
                                  "bounds:0,200"]) == ["increasing:TP", "concave:n",
                                                       "positive", "bounds:0,200"]
    with pytest.raises(GepwbError) as err:
        rs.symbol_constraints(["increasing:rpm"])
    assert "\n" not in str(err.value) and "throttle_pct" in str(err.value)


def test_partial_dependence_is_the_mean_over_the_rows() -> None:
    class Model:
        def predict(self, X: np.ndarray) -> np.ndarray:
            return X[:, 0] * X[:, 1] + np.sin(X[:, 2])

    X = np.random.default_rng(1).uniform(0.0, 3.0, (20, 3))
    grid, pd = rs.partial_dependence(Model(), X, 1, n=7)
    want = [np.mean([Model().predict(np.r_[x[0], g, x[2]][None, :])[0] for x in X])
            for g in grid]
    np.testing.assert_allclose(pd, want, rtol=1e-12)
    assert grid[0] == X[:, 1].min() and grid[-1] == X[:, 1].max()


def test_section_sets_the_two_models_side_by_side(fits) -> None:
    from gepwb.report.doc import Figure, Table

    ctx, R, shaped = fits
    assert shaped["shape"] and all(r["verdict"] in ("certified", "sampled")
                                   for r in shaped["shape"])
    blocks = rs.section(ctx, R)
    table = next(b for b in blocks if isinstance(b, Table))
    assert [row[0] for row in table.rows] == ["GEP", "GEP, increasing:TP"]
    assert "increasing:TP" in table.rows[1][-1] and table.rows[0][-1] == "—"
    fig = next(b for b in blocks if isinstance(b, Figure))
    assert fig.svg.startswith("<svg") and fig.name == "shape_partial_dependence"
    ds_x = np.genfromtxt(CSV, delimiter=",", names=True)
    X = np.column_stack([ds_x[f] for f in FEATURES])[ctx["train_idx"]]
    _, pd = rs.partial_dependence(shaped["model"], X, 1)
    assert np.all(np.diff(pd) >= -1e-9 * np.ptp(pd))
    part = rs.json_part(R)
    assert part["constraints"] == ["increasing:TP"] and part["verdicts"] == shaped["shape"]


@pytest.mark.slow
def test_report_with_shape_has_the_section(tmp_path: Path) -> None:
    """`gepwb report --quick --no-dynamic --no-bench --shape increasing:throttle_pct`."""
    import json

    from gepwb.cli.main import main

    out = tmp_path / "rep"
    rc = main(["report", "--quick", "--no-dynamic", "--no-bench", "--quiet",
               "--shape", "increasing:throttle_pct", "--out", str(out)])
    assert rc == 0
    md = (out / "report.md").read_text()
    assert "## Shape constraints" in md and "figure_shape_partial_dependence.svg" in md
    rec = json.loads((out / "report.json").read_text())
    assert rec["shape"]["constraints"] == ["increasing:TP"]
    assert rec["shape"]["verdicts"][0]["verdict"] in ("certified", "sampled")
    assert json.loads((out / "manifest.json").read_text())["parameters"]["shape"] == \
        ["increasing:TP"]
