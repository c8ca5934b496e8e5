"""The side-by-side comparison of GEP and the ANN on the rig's steady-state table."""

from __future__ import annotations

from pathlib import Path

from gepwb.workflows.compare import (
    PUBLISHED_STEADY,
    compare_dynamic,
    compare_steady,
    format_table,
)

DATA = Path(__file__).resolve().parents[1] / "datasets" / "steady_state_81.csv"


def test_compare_steady_scores_both_models_on_the_same_split():
    rows = compare_steady(str(DATA), targets=["torque_nm"], generations=30, n_runs=1)
    assert [r["model"] for r in rows] == ["GEP", "ANN"]
    ann = rows[1]
    # the thesis's ANN reached test R 0.99505 on the real engine (Table 8.2); on the rig's
    # smoother data the same network must do at least as well as the 0.99
    assert ann["test_R"] >= 0.99
    assert rows[0]["thesis_test_R"] == PUBLISHED_STEADY[("GEP", "torque_nm")]["R"]
    assert 0.0 < rows[0]["test_R"] <= 1.0
    text = format_table(rows, ["model", "target", "test_R"])
    assert text.splitlines()[0].split() == ["model", "target", "test_R"]
    assert len(text.splitlines()) == 3


def test_report_folder_holds_tables_figures_and_the_thesis_numbers(tmp_path):
    import json

    from gepwb.workflows.report import write_report

    out = write_report(tmp_path / "rep", steady_csv=str(DATA), generations=20, n_runs=1)
    names = {p.name for p in out.iterdir()}
    assert {"report.md", "report.html", "report.json", "figure_parity.svg",
            "manifest.json"} <= names
    text = (out / "report.md").read_text()
    assert "0.99505" in text and "0.9869" in text  # Tables 8.2 and 8.5 beside ours
    rows = json.loads((out / "report.json").read_text())["steady"]
    # GEP with our defaults, GEP with the thesis's Table 8.4 configuration, the ANN; T and BSFC
    assert {r["model"] for r in rows} == {"GEP", "GEP-thesis", "ANN"} and len(rows) == 6
    assert all(0.0 < r["test_R"] <= 1.0 for r in rows)
    assert (out / "figure_parity.svg").read_text().lstrip().startswith(("<?xml", "<svg"))


def test_published_gep_formulas_alias_on_the_speed_grid():
    import numpy as np

    from gepwb.workflows.compare import thesis_eq_8_1, thesis_eq_8_2

    # on the thesis's own input ranges (Table 8.3) the printed formulas land in the ranges of
    # Table 8.1 ...
    sa, tp = np.meshgrid([0.0, 5.0, 10.0], [50.0, 75.0, 100.0])
    n = np.arange(1500.0, 3501.0, 250.0)
    t = thesis_eq_8_1(sa[..., None], tp[..., None], n)
    b = thesis_eq_8_2(sa[..., None], tp[..., None], n)
    assert 35 < t.min() and t.max() < 100 and 200 < b.min() and b.max() < 500
    # ... but 8.48 sin(2.99 n) has a 2.1 rpm period: one rpm apart, torque jumps by > 10 Nm
    jump = thesis_eq_8_1(10.0, 75.0, 2001.0) - thesis_eq_8_1(10.0, 75.0, 2000.0)
    assert abs(jump) > 10.0
    assert abs(2 * np.pi / 2.99 - 2.1) < 0.01


def test_compare_dynamic_fits_both_focuses_side_by_side():
    from baselines.hammerstein import HammersteinModel
    from baselines.rbf import RBFNARX

    root = DATA.parent
    models = {"hammerstein": HammersteinModel(order=1, na=2, nb=2, nk=1),
              "rbf": RBFNARX(na=2, nb=2, hidden=5)}
    rows = compare_dynamic(str(root / "prbs_2000.csv"), str(root / "square_wave.csv"),
                           models=models)
    assert [(r["model"], r["focus"]) for r in rows] == [
        ("hammerstein", "simulation"), ("hammerstein", "prediction"),
        ("rbf", "one-step (OLS, no option)")]
    sim, pred = rows[0], rows[1]
    assert sim["settings"]["focus"] == "simulation" and pred["settings"]["focus"] == "prediction"
    assert sim["orders"] == pred["orders"] == "order=1 na=2 nb=2 nk=1"
    # the output-error refinement starts from the one-step (RLS) estimate and lowers the error
    # it minimises: the free run on the training record
    assert sim["train_free_run_MSE"] < pred["train_free_run_MSE"]
    assert all(r["fit_seconds"] > 0 for r in rows)
    only = compare_dynamic(str(root / "prbs_2000.csv"), str(root / "square_wave.csv"),
                           models={"hammerstein": HammersteinModel(order=1, na=2, nb=2)},
                           focuses=("prediction",))
    assert [r["focus"] for r in only] == ["prediction"]
    assert only[0]["validation_free_run_MSE"] == pred["validation_free_run_MSE"]
