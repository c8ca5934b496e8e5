"""GEP in NARX form: evolve y(t) = f(y(t-1..na), u(t-nk..t-nk-nb+1)) as a closed formula.

The lagged signals are ordinary named terminals (``y_lag1``, ``u_lag1``, ...; thesis Eq. 8.17),
so the engine is the steady-state one. The formula is fitted one-step-ahead (series-parallel,
on measured past outputs) and can then be used two ways, always scored apart:

- ``predict(u, y)``: one-step-ahead prediction from the measured past outputs;
- ``simulate(u, y_init)``: free-run simulation feeding back its own outputs from the first
  ``max_lag_`` measured samples; NaN from the sample where it diverges (non-finite, or beyond
  1000 times the training record's scale), never a silent number.

It follows the dynamic-model contract of the baselines, so the same workflows score it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gepwb.data import DataError
from gepwb.engine.regressor import GEPRegressor
from gepwb.params import ParamsMixin


class GEPNARX(ParamsMixin):
    """A NARX model whose nonlinearity is an evolved GEP formula."""

    def __init__(self, *, na: int = 2, nb: int = 2, nk: int = 1, generations: int = 1000,
                 population: int = 50, head: int = 8, genes: int = 3,
                 functions: Sequence[str] | str = "+,-,*,/,sq,tanh", n_constants: int = 10,
                 n_runs: int = 2, n_jobs: int = 1, random_state: int = 0) -> None:
        self.na = na
        self.nb = nb
        self.nk = nk
        self.generations = generations
        self.population = population
        self.head = head
        self.genes = genes
        self.functions = functions
        self.n_constants = n_constants
        self.n_runs = n_runs
        self.n_jobs = n_jobs
        self.random_state = random_state

    # ------------------------------------------------------------------ regressors
    @property
    def _max_lag(self) -> int:
        return max(int(self.na), int(self.nk) + int(self.nb) - 1 if self.nb else 0, 1)

    def regressor_names(self) -> list[str]:
        return ([f"y_lag{i}" for i in range(1, self.na + 1)]
                + [f"u_lag{self.nk + j}" if self.nk + j else "u" for j in range(self.nb)])

    def _regressors(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        t = np.arange(self._max_lag, u.size)
        cols = [y[t - i] for i in range(1, self.na + 1)]
        cols += [u[t - self.nk - j] for j in range(self.nb)]
        return np.column_stack(cols)

    def _check(self, u: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
        u = np.asarray(u, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        if u.shape != y.shape:
            raise DataError(f"input has {u.size} samples but output has {y.size}")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
            raise DataError("the record holds NaN or inf")
        if min(self.na, self.nb, self.nk) < 0 or self.na + self.nb == 0:
            raise DataError("lag orders must be non-negative and na + nb at least 1")
        if u.size <= self._max_lag + 2:
            raise DataError(f"record of {u.size} samples is too short for the lags")
        return u, y

    # ------------------------------------------------------------------ fitting and use
    def fit(self, u: Any, y: Any) -> GEPNARX:
        u, y = self._check(u, y)
        self.regressor_ = GEPRegressor(
            generations=self.generations, population=self.population, head=self.head,
            genes=self.genes, functions=self.functions, n_constants=self.n_constants,
            n_runs=self.n_runs, n_jobs=self.n_jobs, random_state=self.random_state,
        ).fit(self._regressors(u, y), y[self._max_lag:], feature_names=self.regressor_names())
        self.max_lag_ = self._max_lag
        self.bound_ = 1e3 * max(float(np.max(np.abs(y))), float(np.ptp(y)), 1.0)
        self.formula_ = self.regressor_.best_
        return self

    def predict(self, u: Any, y: Any) -> np.ndarray:
        """One-step-ahead prediction (the first ``max_lag_`` samples are the measured ones)."""
        u, y = self._check(u, y)
        out = y.copy()
        out[self.max_lag_:] = self.formula_.evaluate(self._regressors(u, y))
        return out

    def simulate(self, u: Any, y_init: Any) -> np.ndarray:
        """Free-run simulation from the first ``max_lag_`` values of ``y_init``."""
        u = np.asarray(u, dtype=float).ravel()
        y_init = np.asarray(y_init, dtype=float).ravel()
        m = self.max_lag_
        if y_init.size < m:
            raise DataError(f"free run needs {m} initial outputs, got {y_init.size}")
        ys = np.full(u.size, np.nan)
        ys[:m] = y_init[:m]
        row = np.empty((1, self.na + self.nb))
        for t in range(m, u.size):
            for i in range(self.na):
                row[0, i] = ys[t - 1 - i]
            for j in range(self.nb):
                row[0, self.na + j] = u[t - self.nk - j]
            v = float(self.formula_.evaluate(row)[0])
            if not np.isfinite(v) or abs(v) > self.bound_:
                break
            ys[t] = v
        return ys

    def parameters_dict(self) -> dict[str, Any]:
        import json

        from gepwb.export import formula_to_json, to_sympy_string

        return {"na": self.na, "nb": self.nb, "nk": self.nk,
                "regressors": self.regressor_names(),
                "formula": to_sympy_string(self.formula_),
                "formula_json": json.loads(formula_to_json(self.formula_))}

    def sympy(self):
        return self.regressor_.sympy()

    def latex(self) -> str:
        return self.regressor_.latex()
