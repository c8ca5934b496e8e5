"""``gepwb report``: one folder comparing GEP with the baselines, beside the thesis.

It runs :func:`gepwb.workflows.compare.compare_steady` and, when dynamic records are given,
:func:`gepwb.workflows.compare.compare_dynamic`, and writes (all or nothing, via a staging
folder) ``report.md`` with the tables and the thesis's published numbers, ``report.json`` with
every row, and the figures it refers to: measured vs predicted torque and BSFC for GEP and the
ANN, and the validation record with each dynamic model's free-run simulation.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import atomic_write_bytes, atomic_write_text, read_csv, split_indices, write_json
from gepwb.runfolder import staged_dir, write_manifest
from gepwb.workflows.compare import (
    STEADY_FEATURES,
    compare_dynamic,
    compare_steady,
    default_dynamic_models,
    format_table,
)

STEADY_COLUMNS = ["model", "target", "test_R", "test_MSE", "test_MAPE", "thesis_test_R",
                  "thesis_test_MSE", "thesis_test_MAPE"]
DYNAMIC_COLUMNS = ["model", "validation_one_step_R", "validation_one_step_MSE",
                   "validation_free_run_R", "validation_free_run_MSE", "thesis_test_R"]


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _free_run_figure(models: dict[str, Any], u: np.ndarray, y: np.ndarray) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 2.2 * len(models)), dpi=90)
    for k, (name, model) in enumerate(models.items()):
        ax = fig.add_subplot(len(models), 1, k + 1)
        sim = model.simulate(u, y[: model.max_lag_])
        ax.plot(y, color="k", lw=1.0, label="measured")
        ax.plot(sim, color="tab:red", lw=0.9, label=f"{name} free run")
        ax.legend(loc="upper right", fontsize=8)
        ax.set_ylabel("torque [Nm]")
    fig.axes[-1].set_xlabel("sample")
    fig.tight_layout()
    return _png(fig)


def _markdown(steady: list[dict], dynamic: list[dict] | None, sources: dict[str, str]) -> str:
    lines = ["# gepwb report: GEP and the baselines", "",
             "Data: " + ", ".join(f"{k} `{v}`" for k, v in sources.items()), "",
             "## Steady state (test set of the 63/18 split; Tables 8.2 and 8.5 beside)", "",
             "```", format_table(steady, STEADY_COLUMNS), "```", "",
             "![steady](steady_parity.png)", ""]
    if dynamic is not None:
        lines += ["## Dynamic: throttle -> torque (validation record; Table 8.13 beside)", "",
                  "One-step-ahead and free-run simulation are scored separately.", "",
                  "```", format_table(dynamic, DYNAMIC_COLUMNS), "```", "",
                  "![free runs](dynamic_free_run.png)", ""]
    lines += ["The rig emulator's data are smoother than a real engine's, so compare the models",
              "with one another rather than with the thesis's absolute figures.", ""]
    return "\n".join(lines)


def _steady_figure(csv: str, rows: list[dict], seed: int, test_size: int) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    ds = read_csv(csv)
    _, te = split_indices(ds.n_rows, test_size=test_size, seed=seed)
    targets = list(dict.fromkeys(r["target"] for r in rows))
    fig = Figure(figsize=(5 * len(targets), 4.5), dpi=90)
    for k, target in enumerate(targets):
        ax = fig.add_subplot(1, len(targets), k + 1)
        y = ds.column(target)[te]
        for r in rows:
            if r["target"] == target:
                ax.scatter(y, np.asarray(r["test_pred"]), s=18, label=r["model"])
        lo, hi = float(y.min()), float(y.max())
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_xlabel(f"measured {target}")
        ax.set_ylabel("predicted (test set)")
        ax.legend()
    fig.tight_layout()
    return _png(fig)


def write_report(out_dir: str | os.PathLike[str], *, steady_csv: str,
                 train_csv: str | None = None, validation_csv: str | None = None,
                 seed: int = 0, generations: int = 2000, n_runs: int = 4,
                 test_size: int = 18) -> Path:
    """Run the comparisons and write the report folder; returns its path."""
    steady = compare_steady(steady_csv, features=STEADY_FEATURES, test_size=test_size,
                            seed=seed, generations=generations, n_runs=n_runs,
                            keep_predictions=True)
    dynamic = models = None
    sources = {"steady": steady_csv}
    if train_csv and validation_csv:
        models = default_dynamic_models(seed)
        dynamic = compare_dynamic(train_csv, validation_csv, seed=seed, models=models)
        sources.update(train=train_csv, validation=validation_csv)
    with staged_dir(out_dir) as stage:
        write_manifest(stage, command="gepwb report", parameters={
            "seed": seed, "generations": generations, "runs": n_runs, "test_size": test_size,
            **sources}, data_file=steady_csv)
        atomic_write_bytes(stage / "steady_parity.png",
                           _steady_figure(steady_csv, steady, seed, test_size))
        if models is not None:
            va = read_csv(validation_csv, require=["throttle_pct", "torque_nm"])
            atomic_write_bytes(stage / "dynamic_free_run.png", _free_run_figure(
                models, va.column("throttle_pct"), va.column("torque_nm")))
        table_rows = [{k: v for k, v in r.items() if k != "test_pred"} for r in steady]
        write_json(stage / "report.json", {"steady": table_rows, "dynamic": dynamic})
        atomic_write_text(stage / "report.md", _markdown(table_rows, dynamic, sources))
    return Path(out_dir)
