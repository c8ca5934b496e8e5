"""``GEPRegressor``: Gene Expression Programming with a scikit-learn surface.

    >>> from gepwb import GEPRegressor
    >>> model = GEPRegressor(generations=300, random_state=0)
    >>> model.fit(X, y, feature_names=["sa", "tp", "n"])
    >>> model.predict(X), model.sympy(), model.latex(), model.to_python(), model.to_c()

``__init__`` stores the parameters (defaults: the thesis's Table 8.4 operator rates, a 3-gene
chromosome with head 8 and additive linking, 10 random numerical constants per gene);
``fit`` validates the data, runs ``n_runs`` independent evolutions on ``n_jobs`` joblib
workers and keeps the best. Learned attributes end in ``_``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gepwb import metrics
from gepwb.data import DataError
from gepwb.engine.algorithm import Data, GEPConfig, OperatorRates
from gepwb.engine.fitness import FitnessSpec
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import Formula, decode
from gepwb.engine.parallel import best_run, run_many
from gepwb.engine.primitives import DEFAULT_FUNCTIONS
from gepwb.params import ParamsMixin


def _check_xy(X: Any, y: Any | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        Xa = np.asarray(X, dtype=float)
    except (TypeError, ValueError):
        raise DataError("X must be numeric") from None
    if Xa.ndim == 1:
        Xa = Xa[:, None]
    if Xa.ndim != 2 or Xa.shape[0] == 0:
        raise DataError(f"X must be a non-empty 2-D array, got shape {Xa.shape}")
    if not np.all(np.isfinite(Xa)):
        raise DataError("X holds NaN or inf")
    if y is None:
        return Xa, None
    try:
        ya = np.asarray(y, dtype=float).ravel()
    except (TypeError, ValueError):
        raise DataError("y must be numeric") from None
    if ya.size != Xa.shape[0]:
        raise DataError(f"X has {Xa.shape[0]} rows but y has {ya.size} values")
    if not np.all(np.isfinite(ya)):
        raise DataError("y holds NaN or inf")
    return Xa, ya


class GEPRegressor(ParamsMixin):
    """Symbolic regression by multigenic GEP with random numerical constants.

    Parameters mirror the thesis's Table 8.4: ``population`` (chromosomes), ``generations``,
    ``head``, ``genes``, ``linker`` ("add" or "mul"), ``functions`` (names or aliases from
    :mod:`gepwb.engine.primitives`), ``n_constants`` per gene (0 switches RNCs off) drawn
    uniformly from ``constant_range``, and the operator rates. ``fitness`` is one of rmse, mse,
    mae, r2 (1 - R^2) or selection-range (Ferreira's, with ``selection_range`` and
    ``precision``); ``linear_scaling`` fits intercept and slope of each candidate by least
    squares. ``target_fitness`` stops a run once the best loss reaches it. ``backend`` is the
    joblib backend for ``n_jobs`` > 1; ``eval_backend`` picks the evaluator ("auto", "numba",
    "numpy"). ``checkpoint`` is a file to save to every ``checkpoint_every`` generations and
    resume from. ``progress`` draws a tqdm bar on stderr (or is a callable taking the
    generation / finished-run count).
    """

    def __init__(
        self,
        *,
        population: int = 50,
        generations: int = 200,
        head: int = 8,
        genes: int = 3,
        linker: str = "add",
        functions: Sequence[str] | str = DEFAULT_FUNCTIONS,
        n_constants: int = 10,
        constant_range: tuple[float, float] = (-10.0, 10.0),
        mutation: float = 0.044,
        inversion: float = 0.1,
        is_transposition: float = 0.1,
        ris_transposition: float = 0.1,
        gene_transposition: float = 0.1,
        one_point: float = 0.3,
        two_point: float = 0.3,
        gene_recombination: float = 0.1,
        dc_mutation: float = 0.044,
        dc_inversion: float = 0.1,
        dc_transposition: float = 0.1,
        constant_mutation: float = 0.01,
        transposon_lengths: Sequence[int] = (1, 2, 3),
        selection: str | Callable = "tournament",
        tournament_size: int = 3,
        fitness: str = "rmse",
        selection_range: float = 100.0,
        precision: float = 0.01,
        linear_scaling: bool = True,
        target_fitness: float | None = None,
        n_runs: int = 1,
        n_jobs: int = 1,
        backend: str | None = None,
        eval_backend: str = "auto",
        random_state: int | None = None,
        checkpoint: str | None = None,
        checkpoint_every: int = 100,
        progress: bool | Callable[[int], None] = False,
    ) -> None:
        self.population = population
        self.generations = generations
        self.head = head
        self.genes = genes
        self.linker = linker
        self.functions = functions
        self.n_constants = n_constants
        self.constant_range = constant_range
        self.mutation = mutation
        self.inversion = inversion
        self.is_transposition = is_transposition
        self.ris_transposition = ris_transposition
        self.gene_transposition = gene_transposition
        self.one_point = one_point
        self.two_point = two_point
        self.gene_recombination = gene_recombination
        self.dc_mutation = dc_mutation
        self.dc_inversion = dc_inversion
        self.dc_transposition = dc_transposition
        self.constant_mutation = constant_mutation
        self.transposon_lengths = transposon_lengths
        self.selection = selection
        self.tournament_size = tournament_size
        self.fitness = fitness
        self.selection_range = selection_range
        self.precision = precision
        self.linear_scaling = linear_scaling
        self.target_fitness = target_fitness
        self.n_runs = n_runs
        self.n_jobs = n_jobs
        self.backend = backend
        self.eval_backend = eval_backend
        self.random_state = random_state
        self.checkpoint = checkpoint
        self.checkpoint_every = checkpoint_every
        self.progress = progress

    # ------------------------------------------------------------------ configuration
    def _config(self, n_cases: int) -> GEPConfig:
        rates = OperatorRates(
            mutation=self.mutation, inversion=self.inversion,
            is_transposition=self.is_transposition, ris_transposition=self.ris_transposition,
            gene_transposition=self.gene_transposition, one_point=self.one_point,
            two_point=self.two_point, gene_recombination=self.gene_recombination,
            dc_mutation=self.dc_mutation, dc_inversion=self.dc_inversion,
            dc_transposition=self.dc_transposition, constant_mutation=self.constant_mutation,
            transposon_lengths=tuple(int(t) for t in self.transposon_lengths),
        )
        fit = FitnessSpec(self.fitness, self.linear_scaling, self.selection_range,
                          self.precision)
        return GEPConfig(
            population=self.population, generations=self.generations, linker=self.linker,
            rates=rates, selection=self.selection, tournament_size=self.tournament_size,
            fitness=fit, target_loss=self._target_loss(fit, n_cases), backend=self.eval_backend,
            checkpoint=self.checkpoint, checkpoint_every=self.checkpoint_every,
        )

    def _target_loss(self, fit: FitnessSpec, n_cases: int) -> float | None:
        """``target_fitness`` is in the fitness's own terms: a loss to reach for the error
        measures, a score to reach (at most M n) for selection-range."""
        if self.target_fitness is None:
            return None
        if fit.name == "selection-range":
            return fit.max_fitness(n_cases) - float(self.target_fitness)
        return float(self.target_fitness)

    def _spec(self, feature_names: Sequence[str]) -> GenomeSpec:
        return GenomeSpec.build(
            head=self.head, n_genes=self.genes, feature_names=feature_names,
            functions=self.functions, n_constants=self.n_constants,
            constant_range=tuple(self.constant_range),
        )

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        X: Any,
        y: Any,
        feature_names: Sequence[str] | None = None,
        X_test: Any | None = None,
        y_test: Any | None = None,
    ) -> GEPRegressor:
        """Evolve a formula for ``y`` from the columns of ``X`` (test data only tracked)."""
        Xa, ya = _check_xy(X, y)
        assert ya is not None
        if ya.size < 2:
            raise DataError(f"too few rows to fit: {ya.size}")
        if np.ptp(ya) == 0:
            raise DataError("the target is constant: there is nothing to model")
        names = list(feature_names) if feature_names is not None else [
            f"x{i}" for i in range(Xa.shape[1])]
        if len(names) != Xa.shape[1]:
            raise DataError(f"{len(names)} feature names for {Xa.shape[1]} columns")
        XT_test = y_t = None
        if X_test is not None and y_test is not None:
            Xt, y_t = _check_xy(X_test, y_test)
            if Xt.shape[1] != Xa.shape[1]:
                raise DataError("X_test has a different number of columns from X")
            XT_test = np.ascontiguousarray(Xt.T)
        spec = self._spec(names)
        config = self._config(ya.size)
        data = Data(np.ascontiguousarray(Xa.T), ya, XT_test, y_t)
        bar, callback = self._progress_callback()
        try:
            results = run_many(spec, config, data, self.random_state, self.n_runs,
                               self.n_jobs, self.backend, callback)
        finally:
            if bar is not None:
                bar.close()
        k = best_run(results)
        best = results[k]
        self.spec_ = spec
        self.feature_names_in_ = np.array(names, dtype=object)
        self.n_features_in_ = len(names)
        self.best_ = decode(spec, best.genes, best.consts, self.linker, best.intercept,
                            best.slope)
        self.best_genes_ = best.genes
        self.best_constants_ = best.consts
        self.best_loss_ = best.loss
        self.best_fitness_ = best.fitness
        self.best_run_ = k
        self.history_ = best.history
        self.logbook_ = best.logbook
        self.runs_ = [{"run": i, "loss": r.loss, "fitness": r.fitness,
                       "generations": r.generations, "n_evaluations": r.n_evaluations}
                      for i, r in enumerate(results)]
        self.n_evaluations_ = int(sum(r.n_evaluations for r in results))
        self.n_generations_ = best.generations
        return self

    def _progress_callback(self):
        if callable(self.progress):
            return None, self.progress
        if not self.progress:
            return None, None
        from tqdm import tqdm

        total = self.generations if self.n_runs == 1 else self.n_runs
        unit = "gen" if self.n_runs == 1 else "run"
        bar = tqdm(total=total, unit=unit, desc="gepwb evolve", leave=False)
        state = {"n": 0}

        def cb(k: int) -> None:
            step = k - state["n"]
            if step > 0:
                bar.update(step)
                state["n"] = k

        return bar, cb

    # ------------------------------------------------------------------ using the model
    def _check_fitted(self) -> Formula:
        if not hasattr(self, "best_"):
            raise RuntimeError("this GEPRegressor is not fitted yet; call fit first")
        return self.best_

    def predict(self, X: Any) -> np.ndarray:
        formula = self._check_fitted()
        Xa, _ = _check_xy(X)
        if Xa.shape[1] != self.n_features_in_:
            raise DataError(f"X has {Xa.shape[1]} columns, the model was fitted on "
                            f"{self.n_features_in_}")
        return formula.evaluate(Xa)

    def score(self, X: Any, y: Any) -> float:
        """R^2 of the predictions (scikit-learn's regressor score)."""
        return metrics.r2(np.asarray(y, dtype=float), self.predict(X))

    def sympy(self, exact: bool = True):
        from gepwb.export import to_sympy

        return to_sympy(self._check_fitted(), exact=exact)

    def latex(self) -> str:
        from gepwb.export import to_latex

        return to_latex(self._check_fitted())

    def to_python(self, name: str = "model") -> str:
        from gepwb.export import to_python

        return to_python(self._check_fitted(), name=name)

    def to_c(self, name: str = "model") -> str:
        from gepwb.export import to_c

        return to_c(self._check_fitted(), name=name)
