"""The generational GEP algorithm with elitism (Ferreira 2001, §3.2), on a DEAP toolbox.

:func:`gep_loop` reads as DEAP's ``algorithms.eaSimple`` does, one visible step per line::

    for each generation:
        keep the best individual, cloned unchanged (elitism), and select the other P - 1
        vary the selected copies with the genetic operators, in Ferreira's order
        evaluate the individuals the operators changed
        update the hall of fame, record the generation in the Logbook

The selection, every operator and the evaluation are registered on a ``deap.base.Toolbox``
(:func:`build_toolbox`) and the loop calls them through it; the statistics, the Logbook and
the hall of fame are DEAP's, updated every generation, and the Logbook is the run's one
history. Individuals live in arrays (:mod:`gepwb.engine.population` says why: speed), so the
toolbox's functions take and return arrays rather than lists of DEAP individuals.

Around the loop, separate pieces: :func:`start` (a random population, or one resumed from a
checkpoint), the per-generation callbacks (test-set tracking as extra Logbook columns, the
checkpointer of :mod:`gepwb.engine.checkpoint`, progress reports) and :func:`package` (the
champion as a :class:`RunResult`).

Stopping: after ``generations`` rounds of breeding, or as soon as the best loss reaches
``target_loss``. With a checkpoint path, a checkpoint is written every ``checkpoint_every``
generations and at the end; a run resumed or extended from it in a new process ends exactly as
the uninterrupted run (the generator state and the uniform block are saved with the population).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from deap import base, tools

from gepwb import metrics
from gepwb.engine import checkpoint as ckpt
from gepwb.engine import operators as ops
from gepwb.engine.evaluate import population_outputs, resolve_backend
from gepwb.engine.fitness import FitnessSpec, score_population
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.multigene import WEIGHTED, scaled_outputs
from gepwb.engine.multigene import evaluator as weighted_evaluator
from gepwb.engine.population import Population, RunState
from gepwb.engine.selection import make_selector
from gepwb.errors import GepwbError


@dataclass(frozen=True)
class OperatorRates:
    """Operator rates; the defaults are the thesis's Table 8.4 (and Ferreira's for the rest)."""

    mutation: float = 0.044
    inversion: float = 0.1
    is_transposition: float = 0.1
    ris_transposition: float = 0.1
    gene_transposition: float = 0.1
    one_point: float = 0.3
    two_point: float = 0.3
    gene_recombination: float = 0.1
    dc_mutation: float = 0.044
    dc_inversion: float = 0.1
    dc_transposition: float = 0.1
    constant_mutation: float = 0.01
    transposon_lengths: tuple[int, ...] = (1, 2, 3)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if name == "transposon_lengths":
                if not value or min(value) < 1:
                    raise ValueError("transposon lengths must be positive integers")
            elif not 0.0 <= value <= 1.0:
                raise ValueError(f"rate {name} must be in [0, 1], got {value}")


#: linking functions: Ferreira's sum and product, and the least-squares weighted sum
#: (:mod:`gepwb.engine.multigene`)
LINKERS = ("add", "mul", WEIGHTED)


@dataclass(frozen=True)
class GEPConfig:
    population: int = 50
    generations: int = 200
    linker: str = "add"
    rates: OperatorRates = field(default_factory=OperatorRates)
    selection: str | Callable = "tournament"
    tournament_size: int = 3
    fitness: FitnessSpec = field(default_factory=FitnessSpec)
    target_loss: float | None = None
    backend: str = "auto"
    #: threads one run evaluates its rows on (0: automatic, evaluate.row_threads); never
    #: changes the result
    threads: int = 0
    checkpoint: str | None = None
    checkpoint_every: int = 100
    #: GEP+ (envelope gate, constant optimisation, archive; gepwb.engine.guards): None runs
    #: the bare loop, as Ferreira's benchmark does
    guards: Any = None

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be at least 2, got {self.population}")
        if self.generations < 0:
            raise ValueError("generations must be non-negative")
        if self.linker not in LINKERS:
            raise ValueError(f"linker must be one of {', '.join(LINKERS)}, got {self.linker!r}")
        if self.threads < 0:
            raise ValueError(f"threads must be 0 (automatic) or positive, got {self.threads}")
        if self.linker == WEIGHTED and not self.fitness.linear_scaling:
            raise ValueError("linker 'weighted' fits an intercept and a weight per gene by least "
                             "squares, so it has no unscaled form: turn linear scaling off with "
                             "linker 'add' or 'mul'")


@dataclass
class Data:
    """Training data (and optional test data) as (features, rows) arrays."""

    XT: np.ndarray
    y: np.ndarray
    XT_test: np.ndarray | None = None
    y_test: np.ndarray | None = None


@dataclass
class RunResult:
    genes: np.ndarray
    consts: np.ndarray
    fitness: float
    loss: float
    intercept: float
    slope: float | np.ndarray  # (G,) weights for the weighted linker
    history: list[dict[str, float]]  # the Logbook's rows
    n_evaluations: int
    generations: int
    logbook: Any = None  # the deap.tools.Logbook itself
    archive: Any = None  # pareto.Archive of (genes, consts, a, b) with guards, else None


#: Ferreira's order of application (2001, §3.3; 2006 for the Dc operators)
VARIATION_ORDER = (
    "mutate", "mutate_dc", "mutate_constants", "invert", "invert_dc", "transpose_is",
    "transpose_ris", "transpose_gene", "transpose_dc", "cross_one_point", "cross_two_point",
    "cross_gene",
)

#: on_generation(run_index, generation, best_loss): a progress hook, results never depend on it
GenerationHook = Callable[[int, int, float], None]


def make_evaluator(spec: GenomeSpec, config: GEPConfig, data: Data) -> Callable[..., tuple]:
    """evaluate(genes, consts) -> (fitness, loss, intercept, slope) on the training data."""
    fz = config.fitness
    XT = np.ascontiguousarray(data.XT, dtype=float)
    y = np.ascontiguousarray(data.y, dtype=float)
    if config.linker == WEIGHTED:
        return weighted_evaluator(spec, fz, XT, y, resolve_backend(config.backend, spec),
                                  config.threads)
    if resolve_backend(config.backend, spec, fz.name) == "numba":
        from gepwb.engine import kernel_numba

        return kernel_numba.evaluator(spec, fz, XT, y, config.linker, config.threads)

    def evaluate_numpy(genes: np.ndarray, consts: np.ndarray) -> tuple:
        return score_population(fz, population_outputs(spec, genes, consts, XT, config.linker,
                                                       "numpy"), y)

    return evaluate_numpy


def build_toolbox(spec: GenomeSpec, config: GEPConfig, data: Data | None = None) -> base.Toolbox:
    """A DEAP toolbox: ``select``, each operator of :data:`VARIATION_ORDER`, ``vary`` (all of
    them in order on the offspring but the elite) and, with data, ``evaluate``."""
    r = config.rates
    tb = base.Toolbox()
    tl = tuple(r.transposon_lengths)
    tb.register("mutate", ops.point_mutation, spec, rate=r.mutation)
    tb.register("mutate_dc", ops.dc_mutation, spec, rate=r.dc_mutation)
    tb.register("mutate_constants", ops.constant_mutation, spec, rate=r.constant_mutation)
    tb.register("invert", ops.inversion, spec, rate=r.inversion)
    tb.register("invert_dc", ops.dc_inversion, spec, rate=r.dc_inversion)
    tb.register("transpose_is", ops.is_transposition, spec, rate=r.is_transposition, lengths=tl)
    tb.register("transpose_ris", ops.ris_transposition, spec, rate=r.ris_transposition,
                lengths=tl)
    tb.register("transpose_gene", ops.gene_transposition, spec, rate=r.gene_transposition)
    tb.register("transpose_dc", ops.dc_transposition, spec, rate=r.dc_transposition, lengths=tl)
    tb.register("cross_one_point", ops.one_point_recombination, spec, rate=r.one_point)
    tb.register("cross_two_point", ops.two_point_recombination, spec, rate=r.two_point)
    tb.register("cross_gene", ops.gene_recombination, spec, rate=r.gene_recombination)
    if config.selection == "nsga2":  # needs the population: run_gep sets tb.select.state
        from gepwb.engine.pareto import NSGA2Selector

        tb.select = NSGA2Selector(spec, config.tournament_size)
    else:
        tb.register("select", make_selector(config.selection, config.tournament_size))
    bound = ops.UniformStream.bound(spec, config.population - 1)

    def vary(offspring: Population, stream: ops.UniformStream) -> np.ndarray:
        """Apply every operator to offspring 1..P-1 in place; True where one changed."""
        og, oc = offspring.genes[1:], offspring.consts[1:]  # views: slot 0 is the elite
        changed = np.zeros(offspring.genes.shape[0], dtype=bool)
        marks = changed[1:]
        stream.ensure(bound, 2 * bound)
        for name in VARIATION_ORDER:
            getattr(tb, name)(og, oc, stream, marks)
        return changed

    tb.register("vary", vary)
    if data is not None:
        tb.register("evaluate", make_evaluator(spec, config, data))
    return tb


def gep_loop(state: RunState, toolbox: base.Toolbox, ngen: int, halloffame: tools.HallOfFame,
             logbook: tools.Logbook, record: Callable[..., dict],
             callbacks: list[Callable[[RunState], None]],
             reached: Callable[[RunState], bool] | None = None) -> RunState:
    """Breed ``state`` until generation ``ngen`` or ``reached(state)``; eaSimple's steps."""
    state.done = state.gen >= ngen or (reached is not None and reached(state))
    P = state.pop.genes.shape[0]
    while not state.done:
        pop = state.pop
        chosen = np.empty(P, dtype=np.int64)  # slot 0: the elite, cloned unchanged
        chosen[0], chosen[1:] = state.extra["best"], toolbox.select(pop.fit, P - 1, state.rng)
        offspring = pop.take(chosen)
        changed = toolbox.vary(offspring, state.stream)
        idx = np.flatnonzero(changed)
        if idx.size:
            offspring.assign(idx, toolbox.evaluate(offspring.genes[idx], offspring.consts[idx]))
        state.pop, state.gen, state.n_evals = offspring, state.gen + 1, state.n_evals + idx.size
        elite = update_hall_of_fame(halloffame, state)
        logbook.record(**record(state, elite, int(idx.size)))
        state.done = state.gen >= ngen or (reached is not None and reached(state))
        for callback in callbacks:
            callback(state)
    return state


def same_individual(a: Any, b: Any) -> bool:
    """The hall of fame's ``similar``: the same genes *and* the same constants and scores.
    (Genes alone would keep out the elite whose constants Levenberg-Marquardt improved: same
    genes, better fitness, so a run resumed from a checkpoint, whose hall of fame starts
    empty, ended with another champion than the run that was never interrupted.)"""
    return bool(np.array_equal(a, b) and np.array_equal(a.scores, b.scores))


def update_hall_of_fame(halloffame: tools.HallOfFame, state: RunState) -> int:
    """Offer the generation's best to the hall of fame; returns its index. (Elitism keeps
    the best ever in slot 0, so the best of a generation is the only candidate; its DEAP
    individual is built again only when it changes.)"""
    pop = state.pop
    best = state.extra["best"] = int(pop.fit.argmax())  # the first on ties: the elite
    key = pop.genes[best].tobytes() + pop.consts[best].tobytes()
    if state.extra.get("elite_key") != key:
        state.extra["elite_key"], state.extra["elite"] = key, state.pop.individual(best)
    halloffame.update([state.extra["elite"]])
    return best


def tracker(spec: GenomeSpec, config: GEPConfig, data: Data) -> Callable[..., dict]:
    """Extra Logbook columns: RMSE and R (Eq. 8.3) of the best individual on the training
    data and on the test data (NaN without test data, so every history has the same
    columns). Computed again only when the best individual changes."""
    memo: dict[str, Any] = {"key": None, "row": {}}

    def track(state: RunState, best: int) -> dict[str, float]:
        key = state.extra["elite_key"]  # the best's, set by update_hall_of_fame
        if key == memo["key"]:
            return memo["row"]
        pop, out = state.pop, {}
        for name, XT, y in (("train", data.XT, data.y), ("test", data.XT_test, data.y_test)):
            if XT is None or y is None:
                out[f"{name}_rmse"] = out[f"{name}_r"] = float("nan")
                continue
            with np.errstate(all="ignore"):
                pred = scaled_outputs(spec, pop.genes[best:best + 1], pop.consts[best:best + 1],
                                      XT, config.linker, pop.a[best:best + 1],
                                      pop.b[best:best + 1], config.backend)[0]
            if np.all(np.isfinite(pred)):
                out[f"{name}_rmse"] = float(np.sqrt(np.mean((pred - y) ** 2)))
                out[f"{name}_r"] = metrics.r(y, pred)
            else:
                out[f"{name}_rmse"], out[f"{name}_r"] = float("inf"), float("nan")
        memo["key"], memo["row"] = key, out
        return out

    return track


def recorder(track: Callable[..., dict]) -> Callable[..., dict]:
    """The Logbook row of a generation: DEAP statistics over the fitness array plus tracking."""
    stats = tools.Statistics(key=np.asarray)
    stats.register("avg_fitness", lambda v: float(v[0].sum()) / v[0].size)
    stats.register("best_fitness", lambda v: float(v[0].max()))

    def record(state: RunState, best: int, nevals: int) -> dict:
        return {"gen": state.gen, "nevals": nevals, "train_loss": float(state.pop.loss[best]),
                **stats.compile([state.pop.fit]), **track(state, best)}

    return record


def checkpointer(path: str, every: int, fp: str, logbook: tools.Logbook,
                 recorder: Any = None) -> Callable[[RunState], None]:
    """Save every ``every`` generations and when the run is done (with the archive of the
    GEP+ ``recorder``, when there is one)."""
    def save(state: RunState) -> None:
        if state.done or (state.gen > 0 and state.gen % max(every, 1) == 0):
            ckpt.save(path, state, fp, [dict(r) for r in logbook],
                      None if recorder is None else recorder.archive)

    return save


def start(spec: GenomeSpec, config: GEPConfig, toolbox: base.Toolbox, seed: Any,
          fp: str) -> tuple[RunState, list[dict] | None]:
    """A fresh evaluated population, or the state of the run's checkpoint (with its rows)."""
    bound = ops.UniformStream.bound(spec, config.population - 1)
    if config.checkpoint and os.path.exists(config.checkpoint):
        state, rows = ckpt.load(config.checkpoint, fp, spec, config.population,
                                lambda rng: ops.UniformStream(rng, 0))
        if state.gen > config.generations:
            raise GepwbError(f"checkpoint {config.checkpoint} is at generation {state.gen}, "
                             f"past the {config.generations} asked for")
        return state, rows
    rng = np.random.default_rng(seed)
    genes, consts = spec.random_population(rng, config.population)
    stream = ops.UniformStream(rng, 2 * bound)
    pop = Population.scored(genes, consts, toolbox.evaluate(genes, consts))
    return RunState(pop, rng, stream, gen=0, n_evals=config.population), None


def package(spec: GenomeSpec, state: RunState, halloffame: tools.HallOfFame,
            logbook: tools.Logbook, archive: Any = None) -> RunResult:
    """The champion (the hall of fame's first) and the run's figures."""
    champ = halloffame[0]
    a, loss = float(champ.scores[0]), float(champ.scores[1])
    n_c = spec.n_genes * spec.n_constants
    b = champ.scores[2:champ.scores.size - n_c]
    return RunResult(
        genes=np.asarray(champ).reshape(spec.n_genes, spec.gene_length).astype(np.int64),
        consts=champ.scores[champ.scores.size - n_c:].reshape(spec.n_genes, spec.n_constants),
        fitness=float(champ.fitness.values[0]), loss=loss, intercept=a,
        slope=float(b[0]) if b.size == 1 else b.copy(),
        history=[dict(r) for r in logbook], n_evaluations=int(state.n_evals),
        generations=int(state.gen), logbook=logbook, archive=archive)


def run_gep(
    spec: GenomeSpec,
    config: GEPConfig,
    data: Data,
    seed: int | np.random.SeedSequence | None,
    progress: Callable[[int], None] | None = None,
    on_generation: GenerationHook | None = None,
    run_index: int = 0,
    callbacks: Sequence[Callable[[RunState], None]] = (),
    evaluator: Callable[[Callable[..., tuple]], Callable[..., tuple]] | None = None,
    evaluator_from: int = 0,
) -> RunResult:
    """One GEP run, deterministic for a given ``seed``. ``progress(gen)``,
    ``on_generation(run_index, gen, best_loss)`` and each of ``callbacks(state)`` (e.g. an
    archive of the population) are called after every generation, generation 0 included;
    they must not change the state if the run is to stay reproducible. ``evaluator(evaluate)``,
    if given, returns the evaluation the run uses instead of the one-step ``evaluate`` (e.g.
    GEP-NARX's free-run fitness, :mod:`gepwb.engine.narx_kernel`) from generation
    ``evaluator_from`` on: there the population is scored again and the hall of fame restarts
    (a one-step warm start before)."""
    toolbox = build_toolbox(spec, config, data)
    swap = evaluator(toolbox.evaluate) if evaluator is not None else None
    if swap is not None and evaluator_from <= 0:
        toolbox.register("evaluate", swap)
    guarded: list[Callable[[RunState], None]] = []
    if config.guards is not None:
        from gepwb.engine.guards import install

        guarded = install(toolbox, spec, config, data)
    fp = ckpt.fingerprint(spec, config, data.XT, data.y, seed) if config.checkpoint else ""
    state, rows = start(spec, config, toolbox, seed, fp)
    recorder_ = getattr(toolbox, "pareto", None)
    saved = state.extra.pop("archive", None)
    if recorder_ is not None and saved is not None:
        recorder_.archive = saved
    if hasattr(toolbox.select, "state"):
        toolbox.select.state = state
    logbook, hof = tools.Logbook(), tools.HallOfFame(1, similar=same_individual)
    record = recorder(tracker(spec, config, data))
    target = config.target_loss

    def reached(s: RunState) -> bool:
        return bool(s.pop.loss[s.extra["best"]] <= target)

    best = update_hall_of_fame(hof, state)
    for row in rows if rows is not None else [record(state, best, len(state.pop))]:
        logbook.record(**row)
    callbacks = guarded + list(callbacks)
    if swap is not None and evaluator_from > 0:
        swapped = [state.gen >= evaluator_from]  # resumed after the switch
        if swapped[0]:
            toolbox.register("evaluate", swap)

        def switch(s: RunState) -> None:
            if s.gen == evaluator_from and not swapped[0]:
                swapped[0] = True
                toolbox.register("evaluate", swap)
                s.pop = Population.scored(s.pop.genes, s.pop.consts,
                                          swap(s.pop.genes, s.pop.consts))
                s.n_evals += len(s.pop)
                hof.clear()
                s.extra.pop("elite_key", None)  # same genes, new fitness: rebuild the elite
                update_hall_of_fame(hof, s)

        callbacks.insert(len(guarded), switch)
    if config.checkpoint:
        callbacks.append(checkpointer(config.checkpoint, config.checkpoint_every, fp, logbook,
                                      recorder_))
    if progress is not None:
        callbacks.append(lambda s: progress(s.gen))
    if on_generation is not None:
        # the Logbook row's loss (constant optimisation may improve the best after the row)
        callbacks.append(lambda s: on_generation(run_index, s.gen,
                                                       float(logbook[-1]["train_loss"])))
    stop = reached if target is not None else None
    if rows is None:
        state.done = state.gen >= config.generations or (stop is not None and stop(state))
        for callback in callbacks:
            callback(state)
    state = gep_loop(state, toolbox, config.generations, hof, logbook, record, callbacks, stop)
    # the callbacks of the last generation (constant optimisation) may have improved its best
    # after the hall of fame saw it; a run resumed from this final state offers that improved
    # best at its start, so the uninterrupted run must offer it too
    update_hall_of_fame(hof, state)
    return package(spec, state, hof, logbook, None if recorder_ is None else recorder_.archive)
