"""Floor 1: the one protocol of dynamic models, and how they are scored and swept.

Every dynamic model (the baselines and GEP-NARX) is a :class:`DynamicModel`:

- ``fit(u, y)`` returns self; learned attributes end in ``_`` (``lags_``, ``max_lag_``,
  ``bound_``, ...); ``u`` is 1-D or (samples, inputs);
- ``predict(u, y, steps_ahead=1)``: one-step-ahead from the measured outputs; ``steps_ahead=k``
  the k-step-ahead prediction y(t | t-k); ``steps_ahead=None`` the free run (as SysIdentPy);
- ``simulate(u, y_init)``: the free run from ``y_init[:max_lag_]``, NaN from the sample where it
  diverged (``strict=True`` raises the :class:`~gepwb.errors.ModelError` naming that sample);
- ``sweep(u, y, u_val=None, y_val=None, *, grid=None, **params)`` (a classmethod): one fitted
  model per entry of ``grid`` (parameter overrides; the thesis's table by default), one flat row
  of scores each; ``select_orders(u, y, grid=None, **params)`` picks the entry that simulates a
  hold-out tail of the training record best;
- one name for the hidden size, ``hidden``; ``focus`` ("simulation" or "prediction") for what
  training minimises where a model offers both;
- :class:`~gepwb.errors.NotFittedError` before ``fit``; predicting never changes the model.

A subclass implements ``fit`` and ``_f(phi)`` (regressor rows -> y(t), vectorised); a model
with a state across samples (Elman) overrides ``_stepper``, ``_one_step`` and ``_k_step``.
The prediction modes themselves are :mod:`gepwb.dynamic`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from gepwb import dynamic
from gepwb.data import DataError
from gepwb.dynamic import Lags
from gepwb.errors import GepwbError, ModelError, check_choice, check_is_fitted
from gepwb.metrics import mae, mape, mse, r, rmse
from gepwb.params import ParamsMixin

SCORE_NAMES = ("R", "MSE", "MAE", "MAPE", "RMSE")
#: Share of the training record held out (its tail) when orders are selected.
HOLDOUT = 0.25
#: The scores a sweep row keeps of each block (Tables 8.7-8.12 report these).
SWEEP_SCORES = ("R", "MSE", "MAPE")
FOCUSES = ("simulation", "prediction")


def check_focus(focus: str) -> str:
    check_choice("focus", focus, FOCUSES)
    return focus


class DynamicModel(ParamsMixin):
    """Base of every dynamic model: the prediction modes over a regressor map ``_f``."""

    #: a learned attribute that ``fit`` always sets (the not-fitted check looks for it).
    _fitted_attribute: str = "lags_"
    lags_: Lags
    max_lag_: int
    bound_: float

    def fit(self, u: Any, y: Any) -> DynamicModel:  # pragma: no cover - abstract
        raise NotImplementedError

    def _f(self, phi: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """y(t) for each row of a regressor matrix (columns as ``lags_.names()``)."""
        raise NotImplementedError

    # -- hooks ---------------------------------------------------------------------------------
    def _input_map(self, U: np.ndarray) -> np.ndarray:
        """The signals the regressors are built from (a Hammerstein's static nonlinearity)."""
        return U

    def _stepper(self) -> dynamic.Stepper:
        """One free-run step from one regressor row (stateless by default)."""
        return lambda row: float(self._f(row[None, :])[0])

    def _one_step(self, U: np.ndarray, y: np.ndarray) -> np.ndarray:
        return dynamic.one_step(self._f, self._input_map(U), y, self.lags_)

    def _k_step(self, U: np.ndarray, y: np.ndarray, k: int) -> np.ndarray:
        return dynamic.k_step(self._f, self._input_map(U), y, self.lags_, k)

    def _check_fitted(self) -> None:
        check_is_fitted(self, self._fitted_attribute)

    # -- the protocol ------------------------------------------------------------------------------
    def predict(self, u: Any, y: Any, steps_ahead: int | None = 1) -> np.ndarray:
        """One-step (1), k-step (k) or free-run (None) prediction over a measured record.

        The first ``max_lag_`` entries are the measured y; the free run starts from them.
        """
        self._check_fitted()
        U, y = dynamic.check_record(u, y, self.lags_)
        if steps_ahead is None:
            return self.simulate(U, y)
        if isinstance(steps_ahead, bool) or not isinstance(steps_ahead, (int, np.integer)) \
                or steps_ahead < 1:
            raise GepwbError(f"steps_ahead must be None or an integer >= 1, got {steps_ahead!r}")
        if steps_ahead == 1:
            return self._one_step(U, y)
        return self._k_step(U, y, int(steps_ahead))

    def simulate(self, u: Any, y_init: Any, *, strict: bool = False) -> np.ndarray:
        """Free-run simulation from ``y_init[:max_lag_]``; NaN from the sample it diverged on,
        or with ``strict`` a ModelError naming that sample."""
        self._check_fitted()
        U, y0 = dynamic.check_simulation_input(u, y_init, self.lags_)
        ys, at = dynamic.free_run(self._stepper(), self._input_map(U), y0, self.lags_,
                                  bound=self.bound_)
        if strict and at is not None:
            raise dynamic.divergence_error(type(self).__name__, at, self.bound_)
        return ys

    def _fit_lags(self, u: Any, y: Any, *, error: type[GepwbError] = DataError
                  ) -> tuple[Lags, np.ndarray, np.ndarray]:
        """The orders (for as many inputs as ``u`` has) and the validated record."""
        U = dynamic.as_inputs(u)
        lags = Lags(self.na, self.nb, self.nk, U.shape[1])  # type: ignore[attr-defined]
        U, y = dynamic.check_record(U, y, lags)
        return lags, U, y

    def _set_record_state(self, lags: Lags, y: np.ndarray) -> None:
        """The learned attributes every model sets at the end of ``fit``."""
        self.lags_ = lags
        self.max_lag_ = lags.max_lag
        self.bound_ = dynamic.divergence_bound(y)

    # -- sweeps ----------------------------------------------------------------------------------
    @classmethod
    def default_grid(cls) -> list[dict[str, Any]]:
        """The thesis's sweep for this model (parameter overrides, one model each)."""
        return [{}]

    def sweep_extras(self) -> dict[str, Any]:
        """Model-specific columns of a sweep row (e.g. a Hammerstein's stability)."""
        return {}

    @classmethod
    def sweep(cls, u: Any, y: Any, u_val: Any = None, y_val: Any = None, *,
              grid: Iterable[Mapping[str, Any]] | None = None, **params: Any
              ) -> list[dict[str, Any]]:
        """Fit ``cls(**params, **overrides)`` for each entry of ``grid`` (default
        :meth:`default_grid`); one row each: the overrides, ``status``, ``fit_seconds``,
        :meth:`sweep_extras` and ``{split}_{one_step|free_run}_{R|MSE|MAPE}`` with
        ``{split}_free_run_diverged``. A model that cannot be fitted gives a row with
        ``status`` "not_fitted" and its ``message``."""
        records = [("train", u, y)] + ([("validation", u_val, y_val)]
                                       if u_val is not None and y_val is not None else [])
        rows = []
        for overrides in (cls.default_grid() if grid is None else grid):
            row: dict[str, Any] = dict(overrides)
            model = cls(**{**params, **overrides})
            t0 = time.perf_counter()
            try:
                model.fit(u, y)
            except ModelError as exc:
                rows.append({**row, "status": "not_fitted", "message": str(exc)})
                continue
            row.update({"status": "ok", "fit_seconds": time.perf_counter() - t0,
                        **model.sweep_extras()})
            for split, uu, yy in records:
                scores = evaluate(model, uu, yy, split)["scores"]
                for mode, block in scores.items():
                    for key in SWEEP_SCORES:
                        row[f"{split}_{mode}_{key}"] = block[key]
                row[f"{split}_free_run_diverged"] = scores["free_run"]["diverged"]
            rows.append(row)
        return rows


    @classmethod
    def select_orders(cls, u: Any, y: Any, *, grid: Iterable[Mapping[str, Any]] | None = None,
                      holdout: float = HOLDOUT, **params: Any
                      ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The grid entry (default :meth:`default_grid`) whose model, fitted on the training
        record less its last ``holdout`` share, has the lowest free-run MSE on that tail.

        Uses the training record only (a validation record stays for scoring). Returns the
        chosen overrides and the :meth:`sweep` rows, whose ``validation_*`` scores are the
        tail's. A diverged or unfittable candidate never wins.
        """
        U = dynamic.as_inputs(u)
        y = np.asarray(y, dtype=float).ravel()
        if not 0.0 < float(holdout) < 1.0:
            raise GepwbError(f"holdout must be in (0, 1), got {holdout!r}")
        cut = int(round(y.size * (1.0 - float(holdout))))
        grid = list(cls.default_grid() if grid is None else grid)
        rows = cls.sweep(U[:cut], y[:cut], U[cut:], y[cut:], grid=grid, **params)
        scored = [(row["validation_free_run_MSE"], i) for i, row in enumerate(rows)
                  if row["status"] == "ok" and not row["validation_free_run_diverged"]
                  and row["validation_free_run_MSE"] is not None]
        if not scored:
            raise ModelError(f"no {cls.__name__} order in the grid simulates the hold-out "
                             f"tail of the training record without diverging")
        return dict(grid[min(scored)[1]]), rows


# -- scoring ---------------------------------------------------------------------------------------
def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def score_block(y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, float | None]:
    """R (Eq. 8.3), MSE (Eq. 8.4), MAE (plain), MAPE (by the measurement), RMSE; a non-finite
    score becomes None."""
    funcs = {"R": r, "MSE": mse, "MAE": mae, "MAPE": mape, "RMSE": rmse}
    with np.errstate(all="ignore"):
        return {k: _finite_or_none(funcs[k](y_true, y_pred)) for k in SCORE_NAMES}


def free_run_block(y_true: np.ndarray, y_sim: np.ndarray, start: int) -> dict[str, Any]:
    """Scores of a free run from ``start``; a run with non-finite values is flagged diverged
    (``diverged_at`` the first such sample) with None scores, never NaN numbers."""
    bad = np.flatnonzero(~np.isfinite(y_sim[start:]))
    if bad.size:
        return {"diverged": True, "diverged_at": int(start + bad[0]),
                **{k: None for k in SCORE_NAMES}}
    return {"diverged": False, **score_block(y_true[start:], y_sim[start:])}


def evaluate(model: DynamicModel, u: Any, y: Any, split: str = "record") -> dict[str, Any]:
    """One-step and free-run outputs and scores of a fitted model on one record, from sample
    ``max_lag_`` on (the thesis's Tables 8.7-8.13 report both, never mixed up)."""
    m = int(model.max_lag_)
    U = dynamic.as_inputs(u)
    y = np.asarray(y, dtype=float).ravel()
    if y.size <= m + 1:
        raise DataError(f"{split} record of {y.size} samples is too short for max lag {m}")
    y1 = np.asarray(model.predict(U, y), dtype=float)
    ys = np.asarray(model.simulate(U, y[:m]), dtype=float)
    if y1.shape != y.shape or ys.shape != y.shape:
        raise ModelError(f"{type(model).__name__} returned predictions of the wrong length")
    return {"one_step": y1, "free_run": ys,
            "scores": {"one_step": score_block(y[m:], y1[m:]),
                       "free_run": free_run_block(y, ys, m)}}
