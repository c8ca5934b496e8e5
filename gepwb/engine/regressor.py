"""``GEPRegressor``: Gene Expression Programming with a scikit-learn surface.

    >>> from gepwb import GEPRegressor
    >>> model = GEPRegressor(generations=300, random_state=0)
    >>> model.fit(X, y, feature_names=["sa", "tp", "n"])
    >>> model.predict(X), model.sympy(), model.latex(), model.to_python(), model.to_c()

``__init__`` stores the parameters (defaults: the thesis's Table 8.4 operator rates, a 4-gene
chromosome with head 8 and additive linking, 10 random numerical constants per gene, and the
measured budget and function set of :data:`DEFAULTS`);
``fit`` validates the data, runs ``n_runs`` independent evolutions on ``n_jobs`` joblib
workers and keeps the best. Learned attributes end in ``_``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from gepwb import metrics
from gepwb.data import DataError
from gepwb.engine.algorithm import Data, GenerationHook, GEPConfig, OperatorRates
from gepwb.engine.envelope import target_band
from gepwb.engine.fitness import FitnessSpec
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.guards import GuardConfig
from gepwb.engine.karva import Formula, decode
from gepwb.engine.parallel import best_run, run_many
from gepwb.engine.pareto import carve_validation, rounding_loss
from gepwb.errors import check_is_fitted
from gepwb.params import ParamsMixin

# the defaults of the parameters that map to a config dataclass are that dataclass's own
_CONFIG, _RATES, _FITNESS = GEPConfig(), OperatorRates(), FitnessSpec()
_GENOME = {f.name: f.default for f in fields(GenomeSpec)}
_GUARDS = GuardConfig()

#: The defaults that ``GEPRegressor`` (and so ``gepwb evolve``, ``gepwb bench map`` and
#: ``gepwb bench srbench``) uses where the thesis's Table 8.4 leaves a choice, chosen by
#: measurement on real engine maps (README, "How the defaults were chosen"): 2 runs of 2000
#: generations of 50 chromosomes (about 270,000 evaluations with constant optimisation), 12
#: short genes (head 3) linked by least-squares weights (multigene regression,
#: :mod:`gepwb.engine.multigene`), and a function set with square, square root, exponential
#: and logarithm.
DEFAULTS: dict[str, Any] = {
    "generations": 2000, "n_runs": 2, "head": 3, "genes": 12, "linker": "weighted",
    "functions": ("add", "sub", "mul", "div", "sqrt", "sq", "exp", "ln"),
    "compact_runs": 2, "compact_genes": 4, "compact_head": 4,
}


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


def selection_record(rule: str, cands: list) -> dict[str, Any]:
    """``selection_``: the rule that chose, and for "knee" its figures (the price of a node,
    the lowest expected unseen error and the tolerance, all in MSE:
    :func:`gepwb.engine.pareto.knee_figures`)."""
    from gepwb.engine.guards import knee_arrays
    from gepwb.engine.pareto import knee_figures

    out: dict[str, Any] = {"rule": rule}
    if rule == "knee" and cands:
        try:
            out.update(knee_figures(*knee_arrays(cands)))
        except ValueError:  # no model with finite errors
            pass
    return out


class GEPRegressor(ParamsMixin):
    """Symbolic regression by multigenic GEP with random numerical constants.

    Parameters mirror the thesis's Table 8.4: ``population`` (chromosomes), ``generations``,
    ``head``, ``genes``, ``linker`` ("add", "mul", or "weighted": ``a + w_1 g_1 + ... +
    w_G g_G`` with the weights fitted by least squares, :mod:`gepwb.engine.multigene`),
    ``functions`` (names or aliases from :mod:`gepwb.engine.primitives`), ``n_constants`` per
    gene (0 switches RNCs off) drawn uniformly from ``constant_range``, and the operator rates.
    ``fitness`` is one of rmse, mse, mae, r2 (1 - R^2) or selection-range (Ferreira's, with
    ``selection_range`` and ``precision``); ``linear_scaling`` fits intercept and slope of each
    candidate by least squares.
    ``target_fitness`` stops a run once the best loss reaches it. ``backend`` is the joblib backend
    for ``n_jobs`` > 1; ``eval_backend`` picks the evaluator ("auto", "numba", "numpy"); ``threads``
    the threads one run evaluates its rows on (0: automatic, more than one only on large data; the
    result never depends on it). ``checkpoint`` is a file to save to every ``checkpoint_every``
    generations and resume from. ``progress`` draws a tqdm bar on stderr (or is a callable taking
    the generation / finished-run count); ``on_generation(run_index, generation, best_loss)`` is
    called after each generation (see :func:`gepwb.engine.parallel.run_many`). Neither changes the
    result. A fitted model pickles (``pickle``, ``joblib.dump``); primitives are stored by name, so
    one registered by the user must be registered again before loading.

    GEP+ (:mod:`gepwb.engine.guards`): ``envelope`` ("final": the final model is checked over
    the box of the training inputs, or ``bounds``, by interval arithmetic and else a dense
    sample, and a formula that blows up there never wins; "gate": evolution also gives no
    fitness to an individual whose interval bound is unbounded or outside the target band;
    "off"); ``constant_optimisation`` (Levenberg-Marquardt on the constants of the
    ``optimise_best`` best every ``optimise_every`` generations, ``optimise_iterations`` each);
    ``selection="nsga2"`` (over loss and complexity); ``select_final`` ("validation", also
    called "accurate", the default: the simplest archived model within ``tolerance`` of the
    best loss on every training row, a carve-out of ``validation_fraction`` of them included;
    "knee": on the same carve-out, the model where more size stops buying accuracy, the least
    fitted MSE plus the carve-out's measured price of a node times the size,
    :func:`gepwb.engine.pareto.knee_choice`, compact; "best": the lowest training loss, no
    carve-out). Fitted: ``pareto_`` (the non-dominated models in complexity and training loss,
    ``chosen`` on the final one, ``most_accurate`` on the one of lowest validation loss),
    ``selection_`` (the rule and the knee's figures), ``envelope_`` (its verdict), ``notes_``.

    Shape constraints (:mod:`gepwb.engine.shape`): ``shape`` a list such as
    ``["increasing:torque_nm", "convex:speed_rpm", "positive", "bounds:0,50"]``; evolution
    gives no fitness to a formula that a probe of the box finds breaking one, the archive and
    the final choice admit only formulas that keep every one (interval certificate of the
    derivative with box bisection, else a dense sample); fitted ``shape_`` holds one
    :class:`~gepwb.engine.shape.ShapeResult` per constraint. When no archived formula keeps
    them, the model is the constant that does, and a note says so.

    Compact runs: ``compact_runs`` more runs on chromosomes of ``compact_genes`` genes of head
    ``compact_head`` (everything else as the main runs). Their archives join the others', so
    the front (``pareto_``, pareto.csv) reaches down to short formulas that the main runs' long
    chromosomes never search for; the final choice takes from the whole front by the same rule
    (README, "How the defaults were chosen"). 0 switches them off.
    ``best_spec_`` is the genome of the run the final model comes from.
    """

    def __init__(
        self,
        *,
        population: int = _CONFIG.population,
        generations: int = DEFAULTS["generations"],
        head: int = DEFAULTS["head"],
        genes: int = DEFAULTS["genes"],
        linker: str = DEFAULTS["linker"],
        functions: Sequence[str] | str = DEFAULTS["functions"],
        n_constants: int = 10,
        constant_range: tuple[float, float] = _GENOME["constant_range"],
        mutation: float = _RATES.mutation,
        inversion: float = _RATES.inversion,
        is_transposition: float = _RATES.is_transposition,
        ris_transposition: float = _RATES.ris_transposition,
        gene_transposition: float = _RATES.gene_transposition,
        one_point: float = _RATES.one_point,
        two_point: float = _RATES.two_point,
        gene_recombination: float = _RATES.gene_recombination,
        dc_mutation: float = _RATES.dc_mutation,
        dc_inversion: float = _RATES.dc_inversion,
        dc_transposition: float = _RATES.dc_transposition,
        constant_mutation: float = _RATES.constant_mutation,
        transposon_lengths: Sequence[int] = _RATES.transposon_lengths,
        selection: str | Callable = _CONFIG.selection,
        tournament_size: int = _CONFIG.tournament_size,
        fitness: str = _FITNESS.name,
        selection_range: float = _FITNESS.selection_range,
        precision: float = _FITNESS.precision,
        linear_scaling: bool = _FITNESS.linear_scaling,
        target_fitness: float | None = None,
        n_runs: int = DEFAULTS["n_runs"],
        compact_runs: int = DEFAULTS["compact_runs"],
        compact_genes: int = DEFAULTS["compact_genes"],
        compact_head: int = DEFAULTS["compact_head"],
        n_jobs: int = 1,
        backend: str | None = None,
        eval_backend: str = _CONFIG.backend,
        threads: int = _CONFIG.threads,
        random_state: int | None = None,
        checkpoint: str | None = _CONFIG.checkpoint,
        checkpoint_every: int = _CONFIG.checkpoint_every,
        progress: bool | Callable[[int], None] = False,
        on_generation: GenerationHook | None = None,
        envelope: str | bool = _GUARDS.envelope,
        bounds: Any = _GUARDS.bounds,
        constant_optimisation: bool = _GUARDS.constant_optimisation,
        optimise_best: int = _GUARDS.optimise_best,
        optimise_every: int = _GUARDS.optimise_every,
        optimise_iterations: int = _GUARDS.optimise_iterations,
        select_final: str = _GUARDS.select_final,
        validation_fraction: float = _GUARDS.validation_fraction,
        tolerance: float = _GUARDS.tolerance,
        shape: Sequence[str] | str | None = None,
    ) -> None:
        params = locals()
        for name in self._param_names():  # scikit-learn: store the parameters as given
            setattr(self, name, params[name])

    # ------------------------------------------------------------------ configuration
    def _config(self, n_cases: int, guards: GuardConfig | None = None) -> GEPConfig:
        """The config dataclasses from the parameters of the same names (``fitness`` is
        FitnessSpec's ``name``, ``eval_backend`` GEPConfig's ``backend``); ``guards`` (from
        :meth:`_guards`; None: the bare loop) is passed through."""
        rates = OperatorRates(**{f.name: getattr(self, f.name) for f in fields(OperatorRates)
                                 if f.name != "transposon_lengths"},
                              transposon_lengths=tuple(int(t) for t in self.transposon_lengths))
        fit = FitnessSpec(self.fitness, **{f.name: getattr(self, f.name)
                                           for f in fields(FitnessSpec) if f.name != "name"})
        same = {f.name: getattr(self, f.name) for f in fields(GEPConfig)
                if f.name not in ("rates", "fitness", "target_loss", "backend", "guards")}
        return GEPConfig(**same, rates=rates, fitness=fit, backend=self.eval_backend,
                         target_loss=self._target_loss(fit, n_cases), guards=guards)

    def _guards(self, box: tuple[np.ndarray, np.ndarray],
                band: tuple[float, float] | None = None,
                names: Sequence[str] | None = None) -> GuardConfig:
        """GuardConfig from the parameters of the same names, with the envelope ``box`` and
        the target ``band`` (of every training row, so that evolution, the archive and the
        final check judge a formula against the same band); ``shape`` parsed for the features
        ``names``."""
        from gepwb.engine.shape import parse_shapes

        vals = {f.name: getattr(self, f.name) for f in fields(GuardConfig)
                if f.name not in ("band", "shape")}
        if getattr(self, "shape", None):
            vals["shape"] = parse_shapes(self.shape, names or [])
        vals["bounds"] = (tuple(map(float, box[0])), tuple(map(float, box[1])))
        if band is not None:
            vals["band"] = (float(band[0]), float(band[1]))
        return GuardConfig(**vals)

    def _box(self, Xa: np.ndarray, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """The envelope: ``bounds`` (``"name=lo:hi,..."``, a mapping name -> (lo, hi), or
        ((lo, ...), (hi, ...))), else the training inputs' bounding box."""
        from gepwb.engine.envelope import box_from_data, parse_bounds

        b = self.bounds
        try:
            if b is None:
                return box_from_data(Xa)
            if isinstance(b, str):
                return parse_bounds(b, names)
            if isinstance(b, dict):
                return parse_bounds(",".join(f"{k}={v[0]}:{v[1]}" for k, v in b.items()), names)
            lo, hi = (np.asarray(v, dtype=float) for v in b)
        except (ValueError, TypeError) as exc:
            raise DataError(f"bad bounds: {exc}") from None
        if lo.shape != (len(names),) or hi.shape != lo.shape or not np.all(lo <= hi):
            raise DataError(f"bounds need one (low <= high) pair per feature ({len(names)})")
        return lo, hi

    def _target_loss(self, fit: FitnessSpec, n_cases: int) -> float | None:
        """``target_fitness`` is in the fitness's own terms: a loss to reach for the error
        measures, a score to reach (at most M n) for selection-range."""
        if self.target_fitness is None:
            return None
        if fit.name == "selection-range":
            return fit.max_fitness(n_cases) - float(self.target_fitness)
        return float(self.target_fitness)

    def _spec(self, feature_names: Sequence[str], head: int | None = None,
              genes: int | None = None) -> GenomeSpec:
        return GenomeSpec.build(
            head=self.head if head is None else head,
            n_genes=self.genes if genes is None else genes, feature_names=feature_names,
            functions=self.functions, n_constants=self.n_constants,
            constant_range=tuple(self.constant_range),
        )

    def _compact_specs(self, feature_names: Sequence[str]) -> list[GenomeSpec]:
        """One genome spec per compact run (none when ``compact_runs`` is 0)."""
        n = self.compact_runs
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise DataError(f"compact_runs must be a count >= 0, got {n!r}")
        if n == 0:
            return []
        return [self._spec(feature_names, self.compact_head, self.compact_genes)] * int(n)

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
        compact = self._compact_specs(names)
        box = self._box(Xa, names)
        try:
            config = self._config(ya.size, self._guards(box, target_band(ya), names))
        except ValueError as exc:
            raise DataError(str(exc)) from None
        train, val, note = np.arange(ya.size), np.zeros(0, dtype=np.int64), ""
        if config.guards.select_final != "best":  # carved from the training rows
            seed = 0 if self.random_state is None else int(self.random_state)
            train, val, note = carve_validation(ya.size, config.guards.validation_fraction,
                                                seed=seed)
        self.notes_ = [note] if note else []
        data = Data(np.ascontiguousarray(Xa[train].T), ya[train], XT_test, y_t)
        bar, callback, hook = self._progress_callback()
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            results = run_many(spec, config, data, self.random_state, self.n_runs,
                               self.n_jobs, self.backend, callback, hook, compact)
        finally:
            if bar is not None:
                bar.close()
        t1, c1 = time.perf_counter(), time.process_time()
        self.spec_ = spec
        self.feature_names_in_ = np.array(names, dtype=object)
        self.n_features_in_ = len(names)
        specs = [spec] * self.n_runs + compact
        self._choose(specs, config, results, Xa, ya, val, box)
        # seconds of this process (workers of n_jobs > 1 not counted): measured, never used
        self.timings_ = {"evolve_wall": t1 - t0, "evolve_cpu": c1 - c0,
                         "choose_wall": time.perf_counter() - t1,
                         "choose_cpu": time.process_time() - c1}
        self.runs_ = [{"run": i, "loss": r.loss, "fitness": r.fitness,
                       "generations": r.generations, "n_evaluations": r.n_evaluations,
                       "compact": i >= self.n_runs}
                      for i, r in enumerate(results)]
        self.n_evaluations_ = int(sum(r.n_evaluations for r in results))
        self.n_generations_ = results[self.best_run_].generations
        return self

    def _choose(self, specs: list[GenomeSpec], config: GEPConfig, results: list,
                Xa: np.ndarray, ya: np.ndarray, val: np.ndarray,
                box: tuple[np.ndarray, np.ndarray]) -> None:
        """The final model from the runs' merged archive (gepwb.engine.guards.final_model):
        ``best_``, ``pareto_`` (non-dominated in complexity and training loss, ``chosen`` on
        the final one), ``envelope_`` (its envelope verdict) and the run's figures."""
        from gepwb.engine.fitness import selection_fitness
        from gepwb.engine.guards import (
            final_model,
            merged_archive,
            most_accurate,
            validation_losses,
        )

        guards = config.guards
        cands = merged_archive(specs, self.linker, [r.archive for r in results])
        use_val = val.size > 0
        if use_val:
            fit_rows = np.setdiff1d(np.arange(ya.size), val)
            validation_losses(cands, config.fitness, Xa[val], ya[val], Xa, ya, Xa[fit_rows],
                              ya[fit_rows], resample=guards.select_final == "knee")
        shapes: dict[int, list] = {}
        keeps = self._shape_check(guards, box, shapes) if guards.shape else None
        self.shape_ = []
        j = -1
        if cands:
            j, self.envelope_, notes = final_model(
                cands, box[0], box[1], guards.band, guards.tolerance, use_val,
                guards.envelope != "off", rounding_loss(config.fitness, ya), keeps,
                guards.select_final, rounding_loss(FitnessSpec("mse"), ya))
            self.notes_ = self.notes_ + notes
        if guards.shape:
            from gepwb.engine.shape import data_notes

            self.notes_ = self.notes_ + data_notes(guards.shape, Xa, ya, self.spec_.feature_names)
        if j >= 0:
            chosen = cands[j]
            self.shape_ = shapes.get(id(chosen.formula), [])
            k, self.best_, self.best_loss_ = chosen.run, chosen.formula, chosen.train_loss
            self.best_genes_, self.best_constants_ = chosen.genes, chosen.consts
            self.best_spec_ = chosen.spec
        elif guards.shape:  # no archived model keeps the constraints: a constant does
            k = best_run(results)
            self._constant_model(specs[k], results[k], config, Xa, ya, box, bool(cands))
        else:  # every individual of every run was gated out: keep the hall of fame's
            k = best_run(results)
            best = results[k]
            self.best_ = decode(specs[k], best.genes, best.consts, self.linker,
                                best.intercept, best.slope)
            self.best_genes_, self.best_constants_ = best.genes, best.consts
            self.best_spec_ = specs[k]
            self.best_loss_, j = best.loss, -1
            from gepwb.engine.envelope import check_envelope

            self.envelope_ = check_envelope(self.best_, box[0], box[1], guards.band)
            self.notes_ = self.notes_ + ["no archived model: every one was gated out"]
        n_train = ya.size - val.size
        self.best_fitness_ = float(selection_fitness(config.fitness, np.array([self.best_loss_]),
                                                     n_train)[0])
        m = most_accurate(cands, use_val)
        self.pareto_ = [{"complexity": c.complexity, "train_loss": c.train_loss,
                         "validation_loss": c.validation_loss, "formula": c.formula,
                         "run": c.run, "chosen": i == j, "most_accurate": i == m}
                        for i, c in enumerate(cands)]
        self.selection_ = selection_record(guards.select_final if use_val else "best", cands)
        self.best_run_ = k
        self.history_ = results[k].history
        self.logbook_ = results[k].logbook

    def _shape_check(self, guards: GuardConfig, box: tuple[np.ndarray, np.ndarray],
                     found: dict[int, list]) -> Callable[[Formula], bool]:
        """True for a formula that keeps every shape constraint over ``box``; its verdicts
        are kept in ``found`` under the formula's id."""
        from gepwb.engine.shape import check_shapes

        y_range = (guards.band[1] - guards.band[0]) / 3.0

        def keeps(formula: Formula) -> bool:
            found[id(formula)] = check_shapes(formula, guards.shape, box[0], box[1], y_range)
            return all(r.ok for r in found[id(formula)])

        return keeps

    def _constant_model(self, spec: GenomeSpec, best: Any, config: GEPConfig, Xa: np.ndarray,
                        ya: np.ndarray, box: tuple[np.ndarray, np.ndarray],
                        had_candidates: bool) -> None:
        """The fallback when no archived formula keeps the shape constraints: the constant
        that keeps them (:func:`gepwb.engine.shape.constant_formula`), with a note."""
        from gepwb.engine.envelope import check_envelope
        from gepwb.engine.fitness import losses
        from gepwb.engine.shape import check_shapes, constant_formula

        guards = config.guards
        self.best_ = constant_formula(ya, guards.shape, spec.feature_names)
        self.best_genes_, self.best_constants_, self.best_spec_ = best.genes, best.consts, spec
        self.best_loss_ = float(losses(config.fitness, self.best_.evaluate(Xa)[None, :], ya)[0])
        self.envelope_ = check_envelope(self.best_, box[0], box[1], guards.band)
        self.shape_ = check_shapes(self.best_, guards.shape, box[0], box[1],
                                   (guards.band[1] - guards.band[0]) / 3.0)
        which = "archived model" if had_candidates else "model (every one was gated out)"
        self.notes_ = self.notes_ + [
            f"no {which} keeps the shape constraints "
            f"({', '.join(c.text for c in guards.shape)}): the model is the constant "
            f"{self.best_.genes[0][1]:.6g}, which keeps them"]

    def _progress_callback(self) -> tuple[Any, Callable | None, GenerationHook | None]:
        """(tqdm bar, progress callable, on_generation hook) for ``fit``: the bar counts
        runs x generations; the user's ``on_generation`` is called as well."""
        user = self.on_generation
        if callable(self.progress):
            return None, self.progress, user
        if not self.progress:
            return None, None, user
        from tqdm import tqdm

        runs = self.n_runs + int(self.compact_runs)
        bar = tqdm(total=runs * self.generations, unit="gen", desc="gepwb evolve",
                   leave=False)
        done = [0] * runs

        def hook(run: int, gen: int, loss: float) -> None:
            if gen > done[run]:
                bar.update(gen - done[run])
                done[run] = gen
            if user is not None:
                user(run, gen, loss)

        return bar, None, hook

    # ------------------------------------------------------------------ using the model
    def _check_fitted(self) -> Formula:
        check_is_fitted(self, "best_")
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

    def _export_box(self, envelope: bool) -> Any:
        """The fitted envelope's box for the exports' ``box=`` (None unless asked)."""
        env = getattr(self, "envelope_", None) if envelope else None
        return None if env is None else (env.lower, env.upper)

    def sympy(self, exact: bool = True, envelope: bool = False):
        """The SymPy expression; ``envelope=True`` drops the protections the fitted envelope
        proves idle (exact inside the box only, gepwb.export.protections)."""
        from gepwb.export import to_sympy

        return to_sympy(self._check_fitted(), exact=exact, box=self._export_box(envelope))

    def latex(self, envelope: bool = False) -> str:
        from gepwb.export import to_latex

        return to_latex(self._check_fitted(), box=self._export_box(envelope))

    def to_python(self, name: str = "model", envelope: bool = False) -> str:
        from gepwb.export import to_python

        return to_python(self._check_fitted(), name=name, box=self._export_box(envelope))

    def to_c(self, name: str = "model", envelope: bool = False) -> str:
        from gepwb.export import to_c

        return to_c(self._check_fitted(), name=name, box=self._export_box(envelope))

    def to_torch(self):
        """The formula as a float64, differentiable ``torch.nn.Module`` (export.torch_export)."""
        from gepwb.export.torch_export import to_torch

        return to_torch(self._check_fitted())
