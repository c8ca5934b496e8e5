"""Floor 3: fit, score and write the run folder of a dynamic (u -> y) baseline.

One workflow for every :class:`gepwb.dynamic_model.DynamicModel` (Hammerstein, NARX sigmoidnet,
FFNN, RBF, Elman, GEP-NARX): ``fit(u, y)``, ``predict(u, y)`` (one-step-ahead),
``simulate(u, y_init)`` (free run, NaN from the sample where it diverged), ``max_lag_`` and
``parameters_dict()``; scored by :func:`gepwb.dynamic_model.evaluate`.

The run folder (built in :func:`gepwb.runfolder.staged_dir`, so nothing is half-written):

- ``manifest.json``: command, parameters, versions, data files with their SHA-256;
- ``metrics.json``: ``{"train": {"one_step": S, "free_run": S}, "validation": {...}}`` where S
  holds R (Eq. 8.3), MSE (Eq. 8.4/8.16), MAE (plain), MAPE (divides by the measurement) and
  RMSE, scored on samples ``max_lag_`` on; a diverged free run is
  ``{"diverged": true, "diverged_at": sample, "R": null, ...}`` (never NaN numbers);
- ``predictions.csv``: ``row, split, y_true, y_one_step, y_free_run`` (row = index in that
  split's CSV; the first ``max_lag_`` rows are the measured initial conditions, not scored;
  free-run cells after a divergence are empty);
- ``parameters.json``: ``model.parameters_dict()``;
- ``metrics.json`` also holds, per split, ``residuals``: the residual autocorrelation and
  input-residual cross-correlation with their 95 % band (:mod:`gepwb.residuals`), for the
  one-step and the free-run residuals;
- ``plot_train.png`` (and ``plot_validation.png``): measured vs one-step vs free run, the shape
  of Figs 8.17-8.19 and 8.22-8.33, with the input underneath; ``residuals_train.png`` (and
  ``residuals_validation.png``): the residual tests;
- ``sweep.csv`` when sweep rows are given (``--sweep``).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import DataError, atomic_write_bytes, file_sha256, write_csv, write_json
from gepwb.dynamic import as_inputs
from gepwb.dynamic_model import evaluate, free_run_block, score_block
from gepwb.errors import GepwbError
from gepwb.residuals import residual_tests
from gepwb.runfolder import staged_dir, write_manifest

__all__ = ["PREDICTION_COLUMNS", "dynamic_plot_png", "evaluate", "free_run_block",
           "run_dynamic", "score_block", "write_sweep"]

PREDICTION_COLUMNS = ["row", "split", "y_true", "y_one_step", "y_free_run"]


def _record(name: str, pair: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    try:
        u, y = pair
    except (TypeError, ValueError):
        raise GepwbError(f"{name} must be a (u, y) pair") from None
    U = as_inputs(u)
    y = np.asarray(y, dtype=float).ravel()
    if U.shape[0] != y.shape[0]:
        raise DataError(f"{name}: input has {U.shape[0]} samples but output has {y.size}")
    for label, v in (("input", U), ("output", y)):
        if not np.all(np.isfinite(v)):
            raise DataError(f"{name} {label} has non-finite values")
    return (U[:, 0] if U.shape[1] == 1 else U), y


def _figure(height: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(9.0, height), dpi=100)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def dynamic_plot_png(y: np.ndarray, y1: np.ndarray, ys: np.ndarray, *, title: str,
                     ylabel: str = "y", max_lag: int = 0, u: np.ndarray | None = None) -> bytes:
    """Measured vs one-step vs free-run (Figs 8.17-8.19 style), the input underneath."""
    t = np.arange(y.size)
    panels = 2 if u is None else 3
    fig = _figure(2.6 * panels)
    for i, (pred, label) in enumerate(((y1, "one-step-ahead"), (ys, "free-run simulation"))):
        ax = fig.add_subplot(panels, 1, i + 1)
        ax.plot(t, y, "k-", lw=1.0, label="measured")
        ax.plot(t[max_lag:], pred[max_lag:], ":", color="tab:red", lw=1.4, label=label)
        ax.set_ylabel(ylabel)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, alpha=0.3)
    if u is not None:
        ax = fig.add_subplot(panels, 1, 3, sharex=ax)
        ax.plot(t, as_inputs(u), lw=0.9)
        ax.set_ylabel("input")
        ax.grid(True, alpha=0.3)
    ax.set_xlabel("sample")
    fig.suptitle(title)
    fig.tight_layout()
    return _png(fig)


def residual_tests_block(u: np.ndarray, y: np.ndarray, res: Mapping[str, Any], m: int
                         ) -> dict[str, Any]:
    """:func:`gepwb.residuals.residual_tests` of the one-step and free-run residuals from
    sample ``m`` on (None for a diverged free run)."""
    U = as_inputs(u)[m:]
    free = res["free_run"][m:]
    return {"one_step": residual_tests(U, y[m:] - res["one_step"][m:]),
            "free_run": residual_tests(U, y[m:] - free) if np.all(np.isfinite(free)) else None}


def residual_plot_png(tests: Mapping[str, Any], *, title: str) -> bytes:
    """Residual autocorrelation and input-residual cross-correlation with the 95 % band."""
    fig = _figure(6.0)
    for i, key in enumerate(("autocorrelation", "cross_correlation")):
        ax = fig.add_subplot(2, 1, i + 1)
        band = None
        for mode, style in (("one_step", "o-"), ("free_run", "s--")):
            t = tests.get(mode)
            if t is None:
                continue
            band = t["band"]
            block = t[key] if key == "autocorrelation" else t[key][0]
            ax.plot(block["lags"], block["values"], style, ms=3, lw=0.8,
                    label=mode.replace("_", "-"))
        if band is not None:
            ax.axhspan(-band, band, color="tab:blue", alpha=0.12, label="95 % band")
        ax.set_ylabel("r_ee(k)" if i == 0 else "r_ue(k)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel("lag k")
    fig.suptitle(title)
    fig.tight_layout()
    return _png(fig)


def write_sweep(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """``sweep.csv`` from dict rows (columns: union of keys in first-seen order; None -> empty)."""
    if not rows:
        raise GepwbError("sweep produced no rows")
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    table = []
    for row in rows:
        cells = []
        for k in columns:
            v = row.get(k)
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                cells.append("")
            elif isinstance(v, (list, tuple)):
                cells.append(";".join(str(x) for x in v))
            else:
                cells.append(str(v).replace(",", ";").replace("\n", " ")
                             if isinstance(v, str) else v)
        table.append(cells)
    return write_csv(path, columns, table)


def _prediction_rows(split: str, y: np.ndarray, res: Mapping[str, Any]) -> list[list[Any]]:
    rows = []
    for i in range(y.size):
        yf = float(res["free_run"][i])
        rows.append([i, split, float(y[i]), float(res["one_step"][i]),
                     yf if math.isfinite(yf) else ""])
    return rows


def run_dynamic(
    model: Any,
    train: tuple[np.ndarray, np.ndarray],
    validation: tuple[np.ndarray, np.ndarray] | None,
    out_dir: str | os.PathLike[str],
    *,
    command: str,
    parameters: Mapping[str, Any],
    data_files: Mapping[str, str | os.PathLike[str]] | None = None,
    sweep_rows: Sequence[Mapping[str, Any]] | None = None,
    output_name: str = "y",
    extra_text: Any = None,
) -> dict[str, Any]:
    """Fit ``model`` on ``train``, score one-step and free run on train (and validation), and
    write the run folder at ``out_dir``. Returns ``{"metrics", "parameters", "out_dir"}``.
    ``extra_text(model)``, if given, maps more file names of the folder to their text."""
    u_tr, y_tr = _record("train", train)
    records = {"train": (u_tr, y_tr)}
    if validation is not None:
        records["validation"] = _record("validation", validation)
    model.fit(u_tr, y_tr)
    results = {split: evaluate(model, u, y, split) for split, (u, y) in records.items()}
    m = int(model.max_lag_)
    metrics = {split: {**res["scores"],
                       "residuals": residual_tests_block(*records[split], res, m)}
               for split, res in results.items()}
    params_out = model.parameters_dict()
    texts = dict(extra_text(model)) if extra_text is not None else {}
    files = {k: {"path": str(v), "sha256": file_sha256(v)} for k, v in (data_files or {}).items()}
    with staged_dir(out_dir) as stage:
        write_manifest(stage, command=command, parameters=parameters, extra={
            "model": type(model).__name__, "data_files": files, "max_lag": int(model.max_lag_),
            "n_samples": {s: int(rec[1].size) for s, rec in records.items()},
            "scored_from_sample": int(model.max_lag_),
        })
        write_json(stage / "metrics.json", metrics)
        rows: list[list[Any]] = []
        for split, (_, y) in records.items():
            rows += _prediction_rows(split, y, results[split])
        write_csv(stage / "predictions.csv", PREDICTION_COLUMNS, rows)
        write_json(stage / "parameters.json", params_out)
        for name, text in texts.items():
            atomic_write_bytes(stage / name, text.encode("utf-8"))
        for split, (u, y) in records.items():
            res = results[split]
            png = dynamic_plot_png(y, res["one_step"], res["free_run"], ylabel=output_name,
                                   max_lag=m, u=u, title=f"{type(model).__name__}: {split}")
            atomic_write_bytes(stage / f"plot_{split}.png", png)
            png = residual_plot_png(metrics[split]["residuals"],
                                    title=f"{type(model).__name__}: {split} residuals")
            atomic_write_bytes(stage / f"residuals_{split}.png", png)
        if sweep_rows is not None:
            write_sweep(stage / "sweep.csv", sweep_rows)
    return {"metrics": metrics, "parameters": params_out, "out_dir": str(out_dir)}
