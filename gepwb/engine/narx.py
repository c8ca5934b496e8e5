"""GEP in NARX form: evolve y(t) = f(y(t-1..na), u(t-nk..t-nk-nb+1)) as a closed formula.

The lagged signals are ordinary named terminals (``y_lag1``, ``u_lag1``, ... from
:func:`gepwb.dynamic.lag_name`; thesis Eq. 8.17), so the engine is the steady-state
:class:`~gepwb.engine.regressor.GEPRegressor`: ``GEPNARX`` holds one, built from every engine
parameter it is given (``GEPNARX(na=2, generations=3000, linker="mul", fitness="mae")``), and
fits it on the regressor table of :func:`gepwb.dynamic.regressors`. The formula is fitted
one-step-ahead (series-parallel, on measured past outputs); the prediction modes (one-step,
k-step, free run with divergence detection) are :class:`gepwb.dynamic_model.DynamicModel`'s.

Learned: ``formula_`` (the champion :class:`~gepwb.engine.karva.Formula`), ``best_loss_``,
``runs_`` and ``n_evaluations_`` of the evolution; the fitted engine itself is not kept, so a
fitted GEPNARX pickles whatever the engine holds.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from gepwb.data import DataError
from gepwb.dynamic import Lags, regressors
from gepwb.dynamic_model import DynamicModel
from gepwb.engine.regressor import GEPRegressor
from gepwb.errors import GepwbError

#: Engine defaults of GEP-NARX where they differ from GEPRegressor's.
NARX_ENGINE_DEFAULTS: dict[str, Any] = {
    "generations": 1000, "functions": "+,-,*,/,sq,tanh", "n_runs": 2, "random_state": 0,
}
LAG_PARAMS = ("na", "nb", "nk")


class GEPNARX(DynamicModel):
    """A NARX model whose nonlinearity is an evolved GEP formula.

    ``na``, ``nb``, ``nk`` are the orders; every other keyword is a
    :class:`~gepwb.engine.regressor.GEPRegressor` parameter (defaults: GEPRegressor's, except
    :data:`NARX_ENGINE_DEFAULTS`). ``get_params`` lists them all; ``set_params`` reaches them.
    """

    _fitted_attribute = "formula_"

    def __init__(self, *, na: int = 2, nb: int = 2, nk: int = 1, **engine: Any) -> None:
        self.na = na
        self.nb = nb
        self.nk = nk
        try:
            self.regressor = GEPRegressor(**{**NARX_ENGINE_DEFAULTS, **engine})
        except TypeError:
            unknown = sorted(set(engine) - set(GEPRegressor._param_names()))
            raise GepwbError(f"GEPNARX has no parameter {', '.join(unknown)}") from None

    # -- parameters: the orders plus every engine parameter -----------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {**{k: getattr(self, k) for k in LAG_PARAMS}, **self.regressor.get_params()}

    def set_params(self, **params: Any) -> GEPNARX:
        engine = {k: v for k, v in params.items() if k not in LAG_PARAMS}
        try:
            self.regressor.set_params(**engine)
        except ValueError as exc:
            raise GepwbError(str(exc).replace("GEPRegressor", "GEPNARX")) from None
        for k in LAG_PARAMS:
            if k in params:
                setattr(self, k, params[k])
        return self

    def __repr__(self) -> str:
        shown = [f"{k}={v!r}" for k, v in self.get_params().items()
                 if k in LAG_PARAMS or k in NARX_ENGINE_DEFAULTS]
        return f"GEPNARX({', '.join(shown)})"

    def regressor_names(self, n_inputs: int = 1) -> list[str]:
        """The terminals' names: ``y_lag1 ..``, then ``u_lag<k>`` (``u1_lag<k>``, ``u2_lag<k>``
        .. for several inputs)."""
        return Lags(self.na, self.nb, self.nk, n_inputs).names()

    # -- fitting and use ------------------------------------------------------------------------
    def fit(self, u: Any, y: Any) -> GEPNARX:
        """Evolve the one-step map on the regressor table of (u, y)."""
        lags, U, y = self._fit_lags(u, y)
        names = self.regressor_names(lags.n_inputs)
        phi, target = regressors(U, y, lags)
        if np.ptp(target) == 0:
            raise DataError("the output is constant: there is nothing to model")
        engine = GEPRegressor(**self.regressor.get_params())
        engine.fit(phi, target, feature_names=names)
        self._set_record_state(lags, y)
        self.feature_names_in_ = names
        self.formula_ = engine.best_
        self.best_loss_ = float(engine.best_loss_)
        self.runs_ = list(engine.runs_)
        self.n_evaluations_ = int(engine.n_evaluations_)
        return self

    def _f(self, phi: np.ndarray) -> np.ndarray:
        return self.formula_.evaluate(np.atleast_2d(phi))

    # -- the formula ------------------------------------------------------------------------------
    def parameters_dict(self) -> dict[str, Any]:
        from gepwb.export import formula_to_json, to_sympy_string

        self._check_fitted()
        return {"na": self.lags_.na, "nb": self.lags_.nb, "nk": self.lags_.nk,
                "regressors": list(self.feature_names_in_),
                "formula": to_sympy_string(self.formula_),
                "formula_json": json.loads(formula_to_json(self.formula_))}

    def sympy(self, exact: bool = True):
        from gepwb.export import to_sympy

        self._check_fitted()
        return to_sympy(self.formula_, exact=exact)

    def latex(self) -> str:
        from gepwb.export import to_latex

        self._check_fitted()
        return to_latex(self.formula_)
