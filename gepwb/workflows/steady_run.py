"""Floor 3: the run folder of a steady-state model (GEP ``evolve`` or the ANN baseline).

One writer for every steady-state run, so that all of them hold the same files (design.md,
"Data conventions"): ``manifest.json``, ``metrics.json`` (``{"train": scores, "test": scores}``
with the thesis's R of Eq. 8.3, MSE of Eq. 8.4, MAE, MAPE, plus RMSE and R2),
``predictions.csv`` (``row, split, y_true, y_pred``; row = index in the input CSV), the formula
files when given, ``history.csv`` when given, extra JSON/text files and ``parity.png``
(measured vs predicted, as in the thesis's Figs 8.2-8.5). Everything is built inside
:func:`gepwb.runfolder.staged_dir`, so a failure leaves no folder behind.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.atomic import json_text
from gepwb.data import atomic_write_bytes, atomic_write_text, write_csv, write_json
from gepwb.errors import GepwbError
from gepwb.metrics import scores
from gepwb.runfolder import staged_dir, write_manifest

RESERVED_NAMES = frozenset(
    {
        "manifest.json",
        "metrics.json",
        "predictions.csv",
        "formula.tex",
        "formula.py",
        "formula.txt",
        "formula.c",
        "history.csv",
        "parity.png",
    }
)


def _indices(name: str, idx: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(idx if idx is not None else [], dtype=np.int64).ravel()
    if arr.size and (arr.min() < 0 or arr.max() >= n):
        raise GepwbError(f"{name} holds indices outside 0..{n - 1}")
    return arr


def _check_inputs(
    y: np.ndarray, y_pred: np.ndarray, train_idx: np.ndarray, test_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    y = np.asarray(y, dtype=float).ravel()
    y_pred = np.asarray(y_pred, dtype=float).ravel()
    if y.shape != y_pred.shape:
        raise GepwbError(f"y has {y.size} values but y_pred has {y_pred.size}")
    tr = _indices("train_idx", train_idx, y.size)
    te = _indices("test_idx", test_idx, y.size)
    if tr.size == 0:
        raise GepwbError("no training rows to write")
    if np.intersect1d(tr, te).size:
        raise GepwbError("train and test indices overlap")
    return y, y_pred, tr, te


def predictions_text(y: np.ndarray, y_pred: np.ndarray, tr: np.ndarray, te: np.ndarray) -> str:
    """``predictions.csv``: ``row,split,y_true,y_pred`` in row order (training before test
    on a tie), the values in round-trip repr; the text :func:`gepwb.data.write_csv` gives,
    formatted in one pass (a million rows in seconds, not a minute)."""
    idx = np.concatenate([tr, te]).astype(np.int64)
    train = np.concatenate([np.ones(tr.size, dtype=bool), np.zeros(te.size, dtype=bool)])
    order = np.argsort(idx, kind="stable")
    idx, train = idx[order], train[order]
    lines = ["row,split,y_true,y_pred"]
    lines += [f"{i},{'train' if t else 'test'},{a!r},{b!r}" for i, t, a, b in
              zip(idx.tolist(), train.tolist(), y[idx].tolist(), y_pred[idx].tolist(),
                  strict=True)]
    return "\n".join(lines) + "\n"


def split_scores(
    y: np.ndarray, y_pred: np.ndarray, train_idx: np.ndarray, test_idx: np.ndarray
) -> dict[str, dict[str, float]]:
    """``{"train": scores, "test": scores}``; ``test`` is ``{}`` without a test set."""
    y, y_pred, tr, te = _check_inputs(y, y_pred, train_idx, test_idx)
    return {
        "train": scores(y[tr], y_pred[tr]),
        "test": scores(y[te], y_pred[te]) if te.size else {},
    }


def _safe_name(name: str) -> str:
    if not name or os.sep in name or name.startswith(".") or (os.altsep and os.altsep in name):
        raise GepwbError(f"bad extra file name {name!r}")
    if name in RESERVED_NAMES:
        raise GepwbError(f"extra file name {name!r} clashes with a standard run-folder file")
    return name


def parity_png(
    y: np.ndarray,
    y_pred: np.ndarray,
    train_idx: np.ndarray,
    test_idx: np.ndarray,
    *,
    target: str,
    title: str | None = None,
) -> bytes:
    """PNG bytes of measured vs predicted, train and test marked, with the 1:1 line."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.0, 5.0), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    ax.scatter(y[train_idx], y_pred[train_idx], s=18, marker="o", label="train", alpha=0.8)
    if len(test_idx):
        ax.scatter(y[test_idx], y_pred[test_idx], s=30, marker="^", label="test", alpha=0.9)
    finite = np.concatenate([y[np.isfinite(y)], y_pred[np.isfinite(y_pred)]])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    pad = 0.02 * (hi - lo or 1.0)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k--", lw=1, label="1:1")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(f"measured {target}")
    ax.set_ylabel(f"predicted {target}")
    ax.set_title(title or f"{target}: measured vs predicted")
    ax.legend(loc="upper left")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def write_steady_run(
    out_dir: str | os.PathLike[str],
    *,
    command: str,
    parameters: Mapping[str, Any],
    data_file: str | os.PathLike[str] | None,
    target: str,
    features: Sequence[str],
    y: np.ndarray,
    y_pred: np.ndarray,
    train_idx: np.ndarray,
    test_idx: np.ndarray,
    formula_tex: str | None = None,
    formula_py: str | None = None,
    formula_txt: str | None = None,
    formula_c: str | None = None,
    history: tuple[list[str], list[list]] | None = None,
    extra_json: Mapping[str, Mapping[str, Any]] | None = None,
    extra_text: Mapping[str, str] | None = None,
    title: str | None = None,
) -> Path:
    """Write a steady-state run folder at ``out_dir`` all-or-nothing; return its path.

    ``y`` and ``y_pred`` cover every row of the input CSV (index = row); ``train_idx`` and
    ``test_idx`` pick the splits (``test_idx`` may be empty). ``history`` is
    ``(columns, rows)`` for ``history.csv``; ``extra_json`` / ``extra_text`` map file names to
    contents.
    """
    y, y_pred, tr, te = _check_inputs(y, y_pred, train_idx, test_idx)
    metrics = split_scores(y, y_pred, tr, te)
    extra_json = dict(extra_json or {})
    extra_text = dict(extra_text or {})
    for name in [*extra_json, *extra_text]:
        _safe_name(name)
    if history is not None:
        cols, rows = history
        if any(len(r) != len(cols) for r in rows):
            raise GepwbError("history rows do not match its columns")

    keep = ("metrics.json", "formula.json") if "formula.json" in extra_text else ()
    expected = ["predictions.csv", *(n for n, t in (("formula.tex", formula_tex),
                ("formula.py", formula_py), ("formula.txt", formula_txt), ("formula.c", formula_c))
                if t is not None), *(["history.csv"] if history is not None else []),
                *extra_json, "parity.png"]
    rescue = {"formula.json": extra_text["formula.json"],
              "metrics.json": json_text(metrics)} \
        if keep else None
    with staged_dir(out_dir, keep=keep, expected=expected, rescue=rescue) as stage:
        write_manifest(
            stage,
            command=command,
            parameters=parameters,
            data_file=data_file,
            extra={
                "target": target,
                "features": list(features),
                "n_rows": int(y.size),
                "n_train": int(tr.size),
                "n_test": int(te.size),
            },
        )
        write_json(stage / "metrics.json", metrics)
        for name, text in extra_text.items():  # formula.json early: a later failure keeps it
            atomic_write_text(stage / name, text)
        atomic_write_text(stage / "predictions.csv", predictions_text(y, y_pred, tr, te))
        for name, text in (
            ("formula.tex", formula_tex),
            ("formula.py", formula_py),
            ("formula.txt", formula_txt),
            ("formula.c", formula_c),
        ):
            if text is not None:
                atomic_write_text(stage / name, text if text.endswith("\n") else text + "\n")
        if history is not None:
            write_csv(stage / "history.csv", list(history[0]), [list(r) for r in history[1]])
        for name, obj in extra_json.items():
            write_json(stage / name, obj)
        atomic_write_bytes(
            stage / "parity.png", parity_png(y, y_pred, tr, te, target=target, title=title)
        )
    return Path(out_dir)
