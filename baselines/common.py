"""Helpers shared by the dynamic baselines (Hammerstein, NARX sigmoidnet, FFNN, RBF, Elman).

- hyper-parameter checks (:func:`check_int`) and simulation-input checks
  (:func:`finite_input`, :func:`check_simulation_input`);
- :class:`FittedMixin` (the "not fitted" check) and :class:`RegressorMapNARX` (``predict`` /
  ``simulate`` of a model that is a map ``_f`` from regressor rows to y(t));
- scoring of a fitted dynamic model on one record, one-step and free-run, from sample
  ``max_lag_`` on (the thesis's Tables 8.7-8.13 report both): :func:`dynamic_scores` (the full
  score block of :func:`gepwb.metrics.scores`), :func:`mse_r_scores` (MSE and R, Eqs. 8.3-8.4,
  with None where the free run diverged) and the flat sweep-row pieces :func:`table_scores`,
  :func:`score_rows`, :func:`split_records` and :func:`sweep_rows`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from baselines.lagged import Lags, check_record, free_run, one_step, scored_slice
from gepwb import metrics
from gepwb.data import DataError
from gepwb.errors import GepwbError, ModelError

#: A record to score: (split name, input u, output y).
Record = tuple[str, np.ndarray, np.ndarray]
#: scorer(model, u, y) -> flat dict of scores for one record.
Scorer = Callable[[Any, np.ndarray, np.ndarray], dict[str, Any]]


# -- input checks -----------------------------------------------------------------------------
def check_int(
    name: str, value: Any, minimum: int = 1, *, error: type[GepwbError] = GepwbError
) -> int:
    """An integer hyper-parameter (bool excluded) at least ``minimum``, else a one-line ``error``.

    ``error`` is the exception class each model has always raised for it (GepwbError for the
    FFNN and Elman, DataError for the sigmoidnet and RBF, ModelError for the Hammerstein).
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise error(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _require_finite(u: np.ndarray) -> None:
    """A one-line DataError naming the first non-finite input sample, if any."""
    if not np.all(np.isfinite(u)):
        bad = int(np.flatnonzero(~np.isfinite(u))[0])
        raise DataError(f"input signal has non-finite values (first at sample {bad})")


def finite_input(u: np.ndarray, lags: Lags) -> np.ndarray:
    """A finite 1-D input long enough for the lags, else a one-line DataError."""
    u = np.asarray(u, dtype=float).ravel()
    if u.size <= lags.max_lag:
        raise DataError(f"input of {u.size} samples is too short for max lag {lags.max_lag}")
    _require_finite(u)
    return u


def check_simulation_input(u: np.ndarray, y_init: np.ndarray, max_lag: int) -> np.ndarray:
    """A finite 1-D input longer than ``max_lag`` and ``max_lag`` finite initial outputs.

    Returns the input as a float array; raises a one-line DataError otherwise.
    """
    u = np.asarray(u, dtype=float).ravel()
    if u.size <= max_lag:
        raise DataError(f"input of {u.size} samples is too short to simulate (need > {max_lag})")
    _require_finite(u)
    y0 = np.asarray(y_init, dtype=float).ravel()[:max_lag]
    if y0.size < max_lag or not np.all(np.isfinite(y0)):
        raise DataError(f"free run needs {max_lag} finite initial outputs")
    return u


# -- model mixins -----------------------------------------------------------------------------
class FittedMixin:
    """``_check_fitted``: a ModelError unless the learned attribute ``_fitted_attribute`` is set."""

    #: a learned attribute that ``fit`` always sets.
    _fitted_attribute: str = "lags_"

    def _check_fitted(self) -> None:
        if not hasattr(self, self._fitted_attribute):
            raise ModelError(f"{type(self).__name__} is not fitted; call fit(u, y) first")


class RegressorMapNARX(FittedMixin):
    """``predict`` / ``simulate`` of a NARX model ``y(t) = _f(x(t))`` (Eq. 8.17 regressors).

    The subclass sets ``lags_``, ``max_lag_`` and ``bound_`` in ``fit`` and defines
    ``_f(phi)``, mapping a regressor matrix (or one row) to predictions.
    """

    lags_: Lags
    max_lag_: int
    bound_: float

    def _f(self, phi: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step-ahead (series-parallel) prediction from measured past outputs; the first
        ``max_lag_`` entries are the measured y."""
        self._check_fitted()
        u, y = check_record(u, y, self.lags_)
        return one_step(self._f, u, y, self.lags_)

    def simulate(self, u: np.ndarray, y_init: np.ndarray) -> np.ndarray:
        """Free-run simulation from ``y_init[:max_lag_]``; NaN from the sample it diverged on."""
        self._check_fitted()
        u = check_simulation_input(u, y_init, self.max_lag_)
        ys, _ = free_run(lambda row: self._f(row)[0], u, y_init, self.lags_, bound=self.bound_)
        return ys


# -- scoring ----------------------------------------------------------------------------------
def scored_runs(
    model: Any,
    u: np.ndarray,
    y: np.ndarray,
    *,
    simulate: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Measured y, one-step prediction and free run on the scored samples (``max_lag_`` on),
    and whether the free run diverged (a non-finite sample).

    The free run starts from the measured ``y[:max_lag_]``; ``simulate(u, y_init)`` replaces
    ``model.simulate`` (e.g. to pass ``allow_unstable=True``).
    """
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    s = scored_slice(model.max_lag_)
    one = model.predict(u, y)
    sim = (simulate or model.simulate)(u, y[: model.max_lag_])
    return y[s], one[s], sim[s], bool(np.any(~np.isfinite(sim[s])))


def dynamic_scores(model: Any, u: np.ndarray, y: np.ndarray) -> dict[str, dict[str, float]]:
    """``{"one_step": scores, "free_run": scores}`` on one record, from sample max_lag_ on.

    Each block is :func:`gepwb.metrics.scores`. A diverged free run scores NaN (never a number)
    and carries ``"diverged": True``.
    """
    y_s, one, sim, diverged = scored_runs(model, u, y)
    free = metrics.scores(y_s, sim)
    free["diverged"] = diverged
    return {"one_step": metrics.scores(y_s, one), "free_run": free}


def mse_r_scores(
    model: Any,
    u: np.ndarray,
    y: np.ndarray,
    *,
    simulate: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> dict[str, Any]:
    """One-step and free-run MSE / R (Eqs. 8.4, 8.3) of a fitted dynamic model on one record.

    Keys ``one_step_MSE, one_step_R, free_run_MSE, free_run_R, free_run_diverged``; scores
    use samples from ``max_lag_`` on. A diverged free run is flagged and its scores are None
    (never a silent NaN).
    """
    y_s, one, sim, diverged = scored_runs(model, u, y, simulate=simulate)
    return {
        "one_step_MSE": metrics.mse(y_s, one),
        "one_step_R": metrics.r(y_s, one),
        "free_run_MSE": None if diverged else metrics.mse(y_s, sim),
        "free_run_R": None if diverged else metrics.r(y_s, sim),
        "free_run_diverged": diverged,
    }


#: The scores a Table 8.11-8.12 sweep row keeps of each :func:`dynamic_scores` block.
TABLE_KEYS = ("R", "MSE", "MAPE")


def table_scores(model: Any, u: np.ndarray, y: np.ndarray) -> dict[str, Any]:
    """Flat ``{one_step|free_run}_{R|MSE|MAPE}`` and ``free_run_diverged`` (NaN if diverged)."""
    row: dict[str, Any] = {}
    for mode, sc in dynamic_scores(model, u, y).items():
        for key in TABLE_KEYS:
            row[f"{mode}_{key}"] = sc[key]
        if mode == "free_run":
            row["free_run_diverged"] = sc["diverged"]
    return row


def split_records(
    u_train: np.ndarray,
    y_train: np.ndarray,
    u_val: np.ndarray | None = None,
    y_val: np.ndarray | None = None,
) -> list[Record]:
    """``[("train", u, y)]``, plus ``("validation", u_val, y_val)`` when both are given."""
    records: list[Record] = [("train", u_train, y_train)]
    if u_val is not None and y_val is not None:
        records.append(("validation", u_val, y_val))
    return records


def score_rows(
    model: Any, records: Sequence[Record], *, scorer: Scorer = mse_r_scores
) -> dict[str, Any]:
    """``{split}_{key}`` for each (split, u, y) record and each key of ``scorer(model, u, y)``
    (by default ``{split}_{one_step|free_run}_{MSE|R}`` and ``{split}_free_run_diverged``)."""
    row: dict[str, Any] = {}
    for split, u, y in records:
        for key, value in scorer(model, u, y).items():
            row[f"{split}_{key}"] = value
    return row


def sweep_rows(
    make_model: Callable[[int, int, int], Any],
    train: tuple[np.ndarray, np.ndarray],
    validation: tuple[np.ndarray, np.ndarray] | None,
    *,
    orders: Iterable[tuple[int, int]],
    hidden: Sequence[int],
) -> list[dict[str, Any]]:
    """Fit ``make_model(na, nb, hidden)`` over a grid; one flat row of scores per model.

    Rows: ``na, nb, hidden, fit_seconds`` and :func:`table_scores` per split (Tables 8.11-8.12).
    """
    records = [("train", *train)]
    if validation is not None:
        records.append(("validation", *validation))
    rows = []
    for na, nb in orders:
        for h in hidden:
            t0 = time.perf_counter()
            model = make_model(int(na), int(nb), int(h)).fit(*train)
            row: dict[str, Any] = {"na": int(na), "nb": int(nb), "hidden": int(h),
                                   "fit_seconds": time.perf_counter() - t0}
            row.update(score_rows(model, records, scorer=table_scores))
            rows.append(row)
    return rows
