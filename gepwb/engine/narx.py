"""GEP in NARX form: evolve y(t) = f(y(t-1..na), u_i(t-nk_i..t-nk_i-nb_i+1), ...) as a formula.

The lagged signals are ordinary named terminals (``y_lag1``, ``u_lag1``, ... from
:func:`gepwb.dynamic.lag_name`; thesis Eq. 8.17), so the engine is the steady-state
:class:`~gepwb.engine.regressor.GEPRegressor`: ``GEPNARX`` holds one, built from every engine
parameter it is given (``GEPNARX(na=2, generations=3000, linker="mul", fitness="mae")``), and
fits it on the regressor table of :func:`gepwb.dynamic.regressors`. The prediction modes
(one-step, k-step, free run with divergence detection) are
:class:`gepwb.dynamic_model.DynamicModel`'s.

``focus`` is what the fit minimises on the training record:

- ``"prediction"``: the thesis's one-step (series-parallel) fit, the engine's fitness only;
- ``"simulation"`` (default): the free-run error. After a one-step warm start (the first
  ``warm_start`` share of the generations, on the engine's vectorised one-step fitness; one
  share per run, cycled: :data:`WARM_START` = 0, 0.5, 1 by default), the evolution's fitness
  is each chromosome's free run over the training record (:mod:`gepwb.engine.narx_kernel`,
  compiled; a diverging chromosome gets no fitness). Every
  ``rescore_every`` generations the ``archive_size`` best distinct chromosomes of each run are
  archived (:mod:`gepwb.engine.narx_fitness`); at the end the archived formulas are screened
  by their 20-step-ahead (multiple-shooting) error, the best 24 are simulated on the training
  record, a diverging one is dropped, and the ``refine`` best are refined by least squares on
  the free-run error (constants, intercept, slope; Jacobian columns simulated in one batch).
  The lowest free-run error wins;
- ``"k-step"``: the same with multiple shooting: the evolution scores windows of ``k``
  samples, each started from measured outputs, and the final choice the ``k``-step-ahead
  error y(t | t-k).

``method="multigene"`` (``--method multigene``) builds the formula differently: the genes the
steady multigene engine evolves on the one-step table and a polynomial library are candidate
regressors, selected by forward orthogonal least squares and by the simulation error, chosen on a
carve-out of the training record and refined on the free-run error
(:mod:`gepwb.engine.narx_multigene`); ``pareto_`` holds its accuracy/size archive and
``stability_`` its contraction certificate. It fits for simulation only.

``warm_start=1`` evolves on the one-step fitness throughout (the simulation error then only
chooses among the archived formulas and refines their constants: the previous behaviour).

Learned: ``formula_`` (the champion :class:`~gepwb.engine.karva.Formula`), ``best_loss_``,
``runs_`` and ``n_evaluations_`` of the evolution; the fitted engine itself is not kept, so a
fitted GEPNARX pickles whatever the engine holds.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from gepwb import dynamic
from gepwb.data import DataError
from gepwb.dynamic import Lags, regressors
from gepwb.dynamic_model import DynamicModel
from gepwb.engine import narx_fitness as nf
from gepwb.engine.regressor import GEPRegressor
from gepwb.errors import GepwbError, ModelError, check_choice

#: Engine defaults of GEP-NARX where they differ from GEPRegressor's.
NARX_ENGINE_DEFAULTS: dict[str, Any] = {
    "generations": 1000, "functions": "+,-,*,/,sq,tanh", "n_runs": 3, "random_state": 0,
    "genes": 3, "head": 8, "linker": "add", "compact_runs": 0,
}
LAG_PARAMS = ("na", "nb", "nk")
#: GEP-NARX's own parameters besides the orders (the simulation-focused selection)
FOCUS_PARAMS = ("focus", "k", "rescore_every", "archive_size", "refine", "warm_start",
                "method")
#: how the formula is built: "evolve" (one formula evolved, chosen and refined on the focus
#: error) or "multigene" (evolved genes and a polynomial library as candidate regressors,
#: selected by forward orthogonal least squares and refined on the free-run error:
#: :mod:`gepwb.engine.narx_multigene`)
METHODS = ("evolve", "multigene")
#: engine values of the multigene method where the user left NARX_ENGINE_DEFAULTS' own: many
#: short genes (candidate regressors) linked by least-squares weights, fewer generations
MULTIGENE_ENGINE: dict[str, Any] = {"linker": "weighted", "genes": 6, "head": 4,
                                    "generations": 200, "n_runs": 2}
OWN_PARAMS = LAG_PARAMS + FOCUS_PARAMS
#: one-step warm start of each run (cycled over the runs), as a share of the generations: run 1
#: driven by the focus error from the start, run 2 after half the generations, run 3 one-step
#: throughout. Chosen by measurement (README, GEP-NARX figures): the first alone is best on the heat
#: exchanger and worst on the rig, the last the reverse; the lowest training free-run error wins
WARM_START = (0.0, 0.5, 1.0)
#: archived formulas simulated in full (the best by the SCREEN_K-step error, vectorised)
SCREEN, SCREEN_K = 24, 20


def multigene_engine_values(params: dict[str, Any]) -> dict[str, Any]:
    """Engine parameters of the multigene method: ``params`` with :data:`MULTIGENE_ENGINE`'s
    value wherever ``params`` holds NARX_ENGINE_DEFAULTS' own (or GEPRegressor's, for a key
    GEP-NARX does not set)."""
    out = dict(params)
    for key, value in MULTIGENE_ENGINE.items():
        if key not in NARX_ENGINE_DEFAULTS or out.get(key) == NARX_ENGINE_DEFAULTS[key]:
            out[key] = value
    return out


class GEPNARX(DynamicModel):
    """A NARX model whose nonlinearity is an evolved GEP formula.

    ``na``, ``nb``, ``nk`` are the orders; every other keyword is a
    :class:`~gepwb.engine.regressor.GEPRegressor` parameter (defaults: GEPRegressor's, except
    :data:`NARX_ENGINE_DEFAULTS`). ``get_params`` lists them all; ``set_params`` reaches them.
    """

    _fitted_attribute = "formula_"

    def __init__(self, *, na: int = 2, nb: int = 2, nk: int = 1, focus: str = "simulation",
                 k: int = 10, rescore_every: int = 50, archive_size: int = 5, refine: int = 3,
                 warm_start: float | tuple[float, ...] = WARM_START, method: str = "evolve",
                 **engine: Any) -> None:
        self.na = na
        self.nb = nb
        self.nk = nk
        self.focus = focus
        self.k = k
        self.rescore_every = rescore_every
        self.archive_size = archive_size
        self.refine = refine
        self.warm_start = warm_start
        self.method = method
        try:
            self.regressor = GEPRegressor(**{**NARX_ENGINE_DEFAULTS, **engine})
        except TypeError:
            unknown = sorted(set(engine) - set(GEPRegressor._param_names()))
            raise GepwbError(f"GEPNARX has no parameter {', '.join(unknown)}") from None

    # -- parameters: the orders plus every engine parameter -----------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {**{k: getattr(self, k) for k in OWN_PARAMS}, **self.regressor.get_params()}

    def set_params(self, **params: Any) -> GEPNARX:
        engine = {k: v for k, v in params.items() if k not in OWN_PARAMS}
        try:
            self.regressor.set_params(**engine)
        except ValueError as exc:
            raise GepwbError(str(exc).replace("GEPRegressor", "GEPNARX")) from None
        for k in OWN_PARAMS:
            if k in params:
                setattr(self, k, params[k])
        return self

    def __repr__(self) -> str:
        shown = [f"{k}={v!r}" for k, v in self.get_params().items()
                 if k in OWN_PARAMS or k in NARX_ENGINE_DEFAULTS]
        return f"GEPNARX({', '.join(shown)})"

    @classmethod
    def select_orders(cls, u: Any, y: Any, *, grid: Any = None, holdout: float = 0.25,
                      **params: Any) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """Orders (na, nb, nk) from ``grid`` (default :data:`narx_fitness.ORDER_GRID`, filtered
        to the orders given in ``params``) by the free-run error on the last ``holdout`` of the
        training record of a degree-2 polynomial NARX surrogate fitted on the rest
        (:func:`gepwb.engine.narx_fitness.select_orders`): one least-squares fit per entry
        instead of one evolution. With several inputs the grid's entries give every input the
        same nb and nk; then each input's own nb and nk not given are chosen in turn
        (:func:`gepwb.engine.narx_fitness.select_per_input`). The training record only; a
        diverging entry never wins."""
        if not 0.0 < float(holdout) < 1.0:
            raise GepwbError(f"holdout must be in (0, 1), got {holdout!r}")
        given = {k: params[k] for k in LAG_PARAMS if params.get(k) is not None}
        if grid is None:
            from gepwb.engine.narx_multigene import ORDER_GRID as MG_GRID

            grid = MG_GRID if params.get("method") == "multigene" else nf.ORDER_GRID
        entries = [{**dict(g), **given} for g in grid]
        entries = [dict(t) for t in dict.fromkeys(tuple(sorted(g.items())) for g in entries)]
        if params.get("method") == "multigene":
            from gepwb.engine.narx_multigene import select_orders as mg_select

            chosen, rows = mg_select(u, y, float(holdout), tuple(entries))
            if not np.isfinite(min(r["tail_free_run_MSE"] for r in rows)):
                raise ModelError("no order in the grid simulates the hold-out tail of the "
                                 "training record without diverging (sparse polynomial "
                                 "surrogates)")
            return chosen, rows
        chosen, rows = nf.select_orders(u, y, float(holdout), tuple(entries))
        free = [k for k in ("nb", "nk") if k not in given]
        if free and dynamic.as_inputs(u).shape[1] > 1 and grid is nf.ORDER_GRID:
            chosen, more = nf.select_per_input(u, y, float(holdout), chosen, free)
            rows += more
        if not np.isfinite(min(r["tail_free_run_MSE"] for r in rows)):
            raise ModelError("no order in the grid simulates the hold-out tail of the "
                             "training record without diverging")
        return chosen, rows

    def regressor_names(self, n_inputs: int = 1) -> list[str]:
        """The terminals' names: ``y_lag1 ..``, then ``u_lag<k>`` (``u1_lag<k>``, ``u2_lag<k>``
        .. for several inputs)."""
        return Lags(self.na, self.nb, self.nk, n_inputs).names()

    # -- fitting and use ------------------------------------------------------------------------
    def fit(self, u: Any, y: Any) -> GEPNARX:
        """Evolve the map on the regressor table of (u, y); select it by ``focus``."""
        check_choice("focus", self.focus, nf.FOCUS_CHOICES)
        check_choice("method", self.method, METHODS)
        if self.method == "multigene":
            return self._fit_multigene(u, y)
        for name in ("k", "rescore_every", "archive_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise GepwbError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.refine, bool) or not isinstance(self.refine, (int, np.integer)) \
                or self.refine < 0:
            raise GepwbError(f"refine must be an integer >= 0, got {self.refine!r}")
        warms = self._warm_starts()
        lags, U, y = self._fit_lags(u, y)
        names = self.regressor_names(lags.n_inputs)
        phi, target = regressors(U, y, lags)
        if np.ptp(target) == 0:
            raise DataError("the output is constant: there is nothing to model")
        engine = GEPRegressor(**self.regressor.get_params())
        if engine.linker == "weighted" and self.focus != "prediction":
            raise GepwbError("linker 'weighted' fits one-step predictions only: GEP-NARX's "
                             f"{self.focus} fitness links the genes by add or mul")
        self._set_record_state(lags, y)
        self.feature_names_in_ = names
        if self.focus == "prediction":
            engine.fit(phi, target, feature_names=names)
            self.formula_ = engine.best_
            self.best_loss_ = float(engine.best_loss_)
            self.runs_ = list(engine.runs_)
            self.n_evaluations_ = int(engine.n_evaluations_)
            self.training_error_ = nf.formula_error(self.formula_, "prediction", U, y, lags,
                                                    self.bound_)
            return self
        evaluator_for = None
        switches = [None if w >= 1.0 else int(round(w * int(engine.generations)))
                    for w in warms]
        if any(s is not None for s in switches):
            window = 0 if self.focus == "simulation" else int(self.k)
            bound = self.bound_

            def evaluator_for(spec: Any, config: Any) -> Any:
                from gepwb.engine.evaluate import resolve_backend
                from gepwb.engine.narx_kernel import simulation_evaluator

                backend = resolve_backend(config.backend, spec, config.fitness.name)
                return simulation_evaluator(spec, config.fitness, config.linker, backend, U, y,
                                            lags, bound, window)
        archive, runs = nf.evolve_archive(engine, phi, target, names, int(self.rescore_every),
                                       int(self.archive_size), evaluator_for, switches)
        if self.focus == "simulation" and len(archive) > SCREEN:
            # multiple-shooting prescreen (all rows at once), then the full free run
            pre = sorted((nf.formula_error(f, "k-step", U, y, lags, self.bound_, SCREEN_K), i)
                         for i, f in enumerate(archive))
            archive = [archive[i] for e, i in pre[:SCREEN] if np.isfinite(e)] or archive[:1]
        scored = sorted((nf.formula_error(f, self.focus, U, y, lags, self.bound_, self.k), i)
                        for i, f in enumerate(archive))
        finite = [(e, i) for e, i in scored if np.isfinite(e)]
        if not finite:
            raise ModelError(f"every evolved GEP-NARX formula diverges in "
                             f"{'free run' if self.focus == 'simulation' else 'k-step'} "
                             f"on the training record")
        best_err, best = finite[0][0], archive[finite[0][1]]
        for _, i in finite[: int(self.refine)]:
            f, e = nf.optimise_constants(archive[i], self.focus, U, y, lags, self.bound_,
                                         k=int(self.k))
            if e < best_err:
                best_err, best = e, f
        self.formula_ = best
        self.training_error_ = float(best_err)
        self.best_loss_ = float(best_err)
        self.runs_ = runs
        self.n_evaluations_ = int(sum(r["n_evaluations"] for r in runs))
        self.n_archived_ = len(archive)
        return self

    def _multigene_engine(self) -> GEPRegressor:
        """The steady engine that evolves the candidate genes: the user's parameters, with
        :data:`MULTIGENE_ENGINE` where they are NARX_ENGINE_DEFAULTS' own."""
        return GEPRegressor(**multigene_engine_values(self.regressor.get_params()))

    def _fit_multigene(self, u: Any, y: Any) -> GEPNARX:
        """The multigene method (:mod:`gepwb.engine.narx_multigene`)."""
        from gepwb.engine import narx_multigene as mg

        if self.focus != "simulation":
            raise GepwbError(f"method 'multigene' fits for simulation (focus 'simulation'); "
                             f"focus {self.focus!r} needs method 'evolve'")
        lags, U, y = self._fit_lags(u, y)
        names = self.regressor_names(lags.n_inputs)
        if np.ptp(y) == 0:
            raise DataError("the output is constant: there is nothing to model")
        engine = self._multigene_engine()
        cut = int(round(y.size * (1.0 - mg.CARVE)))
        phi, target = regressors(U[:cut], y[:cut], lags)
        genes, runs = ([], []) if int(engine.generations) == 0 else mg.evolved_genes(
            engine, phi, target, names, int(self.rescore_every), int(self.archive_size))
        fit = mg.fit_terms(U, y, lags, genes, carve=mg.CARVE)
        self._set_record_state(lags, y)
        self.feature_names_in_ = names
        self.formula_ = fit.model.formula(fit.theta, names)
        self.training_error_ = float(fit.training_error)
        self.best_loss_ = float(fit.training_error)
        self.runs_ = runs
        self.n_evaluations_ = int(sum(r["n_evaluations"] for r in runs))
        self.n_archived_ = len(genes)
        self.pareto_ = mg.archive_rows(fit, names)
        full, _ = regressors(U, y, lags)
        self.stability_ = {**mg.stability(self.formula_, lags, full, names),
                           "training_free_run_diverged": False,
                           "training_free_run_nmse": float(fit.chosen.whole)}
        return self

    def _warm_starts(self) -> tuple[float, ...]:
        """``warm_start`` as one fraction per run (cycled), each checked to lie in [0, 1]."""
        w = self.warm_start
        vals = list(w) if isinstance(w, (list, tuple)) else [w]
        if not vals or any(isinstance(v, bool) or not isinstance(
                v, (int, float, np.integer, np.floating)) or not 0.0 <= float(v) <= 1.0
                for v in vals):
            raise GepwbError(f"warm_start must be a fraction in [0, 1] or one per run, got "
                             f"{w!r}")
        return tuple(float(v) for v in vals)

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
