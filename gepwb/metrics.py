"""Floor 1: one vocabulary for scores, with the thesis's definitions.

- ``r``: Pearson correlation coefficient, Eq. 8.3 (= Eq. 8.37).
- ``mse``: mean squared error, Eq. 8.4 (= Eq. 8.16).
- ``mae``: plain mean absolute error, mean |d - y| (in the target's unit).
- ``mrae``: the thesis's "MAE" of Eq. 8.5, which is a mean *relative* absolute error,
  mean |d - y| / |d|; named apart so the two are never confused.
- ``mape``: mean absolute percentage error, 100 * mean |d - y| / |d|. Eq. 8.38 divides by the
  prediction; we use the usual definition, which divides by the measurement ``d``.
- ``rmse`` and ``r2`` (coefficient of determination, 1 - SS_res / SS_tot) for convenience.

``d`` is always the measurement (y_true) and ``y`` the model output (y_pred).
"""

from __future__ import annotations

import math

import numpy as np

SCORE_KEYS = ("R", "MSE", "MAE", "MAPE")


def _pair(y_true: np.ndarray, y_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(y_true, dtype=float).ravel()
    y = np.asarray(y_pred, dtype=float).ravel()
    if d.shape != y.shape:
        raise ValueError(f"y_true has {d.size} values but y_pred has {y.size}")
    if d.size == 0:
        raise ValueError("no values to score")
    return d, y


def r(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Pearson correlation, Eq. 8.3. NaN when either side is constant or non-finite."""
    d, y = _pair(y_true, y_pred)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(y))):
        return math.nan
    dd, yy = d - d.mean(), y - y.mean()
    # numpy's own sum of products, not BLAS: OpenBLAS splits a dot product of more than 10,000
    # values over its threads, so a joblib worker (fewer threads) got other last bits
    den = math.sqrt(float(np.einsum("i,i->", dd, dd)) * float(np.einsum("i,i->", yy, yy)))
    return float(np.einsum("i,i->", dd, yy) / den) if den > 0 else math.nan


def mse(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean squared error, Eq. 8.4."""
    d, y = _pair(y_true, y_pred)
    return float(np.mean((d - y) ** 2))


def rmse(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    return math.sqrt(mse(y_true, y_pred))


def mae(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Plain mean absolute error, mean |d - y|."""
    d, y = _pair(y_true, y_pred)
    return float(np.mean(np.abs(d - y)))


def mrae(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """The thesis's Eq. 8.5 "MAE": mean relative absolute error, mean |d - y| / |d|."""
    d, y = _pair(y_true, y_pred)
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(np.mean(np.abs(d - y) / np.abs(d)))


def mape(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean absolute percentage error in percent, dividing by the measurement (cf. Eq. 8.38)."""
    return 100.0 * mrae(y_true, y_pred)


def r2(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Coefficient of determination 1 - SS_res / SS_tot."""
    d, y = _pair(y_true, y_pred)
    ss_tot = float(np.sum((d - d.mean()) ** 2))
    ss_res = float(np.sum((d - y) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan


def scores(y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, float]:
    """The standard score block of a run folder: R, MSE, MAE, MAPE, plus RMSE and R2."""
    return {
        "R": r(y_true, y_pred),
        "MSE": mse(y_true, y_pred),
        "MAE": mae(y_true, y_pred),
        "MAPE": mape(y_true, y_pred),
        "RMSE": rmse(y_true, y_pred),
        "R2": r2(y_true, y_pred),
    }
