"""The generational GEP algorithm with elitism (Ferreira 2001, §3.2), on a DEAP toolbox.

The loop reads as the textbook does::

    create and evaluate a random population
    repeat for each generation:
        keep the best individual (cloned unchanged: elitism)
        select the other P - 1 by roulette or tournament
        apply the genetic operators, in Ferreira's order, to the selected copies
        evaluate the individuals the operators changed

The operators are registered on a ``deap.base.Toolbox``; the statistics, the logbook and the
hall of fame are DEAP's. Individuals live in numpy arrays (genes (P, G, L), constants
(P, G, C)) so that copying and evaluating a whole population costs a few array operations; the
hall of fame holds DEAP individuals (``numpy.ndarray`` subclasses, as DEAP supports).

Stopping: after ``generations`` rounds of breeding, or as soon as the best loss reaches
``target_loss``. A run can write a checkpoint every ``checkpoint_every`` generations and resume
from it with an identical result (the generator state is saved with the population).
"""

from __future__ import annotations

import hashlib
import os
import pickle
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from deap import base, creator, tools

from gepwb import metrics
from gepwb.engine import operators as ops
from gepwb.engine.evaluate import individual_outputs, population_outputs, resolve_backend
from gepwb.engine.fitness import KIND_CODES, FitnessSpec, score_population
from gepwb.engine.genome import GenomeSpec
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
    checkpoint: str | None = None
    checkpoint_every: int = 100

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be at least 2, got {self.population}")
        if self.generations < 0:
            raise ValueError("generations must be non-negative")
        if self.linker not in ("add", "mul"):
            raise ValueError(f"linker must be 'add' or 'mul', got {self.linker!r}")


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
    slope: float
    history: list[dict[str, float]]
    n_evaluations: int
    generations: int
    logbook: Any = None  # the same rows as ``history``, as a deap.tools.Logbook


#: Ferreira's order of application (2001, §3.3; 2006 for the Dc operators)
VARIATION_ORDER = (
    "mutate", "mutate_dc", "mutate_constants", "invert", "invert_dc", "transpose_is",
    "transpose_ris", "transpose_gene", "transpose_dc", "cross_one_point", "cross_two_point",
    "cross_gene",
)


def build_toolbox(spec: GenomeSpec, config: GEPConfig) -> base.Toolbox:
    """A DEAP toolbox with the operators bound to the genome and the rates."""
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
    tb.register("select", make_selector(config.selection, config.tournament_size))
    return tb


def _individual_class() -> type:
    if not hasattr(creator, "GepwbFitnessMax"):
        creator.create("GepwbFitnessMax", base.Fitness, weights=(1.0,))
    if not hasattr(creator, "GepwbChromosome"):
        creator.create("GepwbChromosome", np.ndarray, fitness=creator.GepwbFitnessMax)
    return creator.GepwbChromosome


def _fingerprint(spec: GenomeSpec, config: GEPConfig, data: Data, seed: Any) -> str:
    h = hashlib.sha256()
    # the budget and the checkpoint path may change between sessions: a run can be extended
    kept = {k: v for k, v in asdict(config).items() if k not in ("checkpoint", "generations",
                                                                 "checkpoint_every")}
    h.update(repr((spec, kept, seed)).encode())
    for a in (data.XT, data.y):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _save_checkpoint(path: str, state: dict[str, Any]) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(state, fh, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, p)


def _tracked(spec: GenomeSpec, config: GEPConfig, data: Data, g: np.ndarray, c: np.ndarray,
             a: float, b: float, loss: float) -> dict[str, float]:
    """RMSE and R (Eq. 8.3) of one individual on the training data, and on the test data
    when there is any (NaN columns otherwise, so every history has the same columns)."""
    out: dict[str, float] = {}
    parts = [("train", data.XT, data.y), ("test", data.XT_test, data.y_test)]
    for name, XT, y in parts:
        if XT is None or y is None:
            out[f"{name}_rmse"] = out[f"{name}_r"] = float("nan")
            continue
        with np.errstate(all="ignore"):
            pred = a + b * individual_outputs(spec, g, c, XT, config.linker, config.backend)
        if np.all(np.isfinite(pred)):
            out[f"{name}_rmse"] = float(np.sqrt(np.mean((pred - y) ** 2)))
            out[f"{name}_r"] = metrics.r(y, pred)
        else:
            out[f"{name}_rmse"], out[f"{name}_r"] = float("inf"), float("nan")
    return out


def run_gep(
    spec: GenomeSpec,
    config: GEPConfig,
    data: Data,
    seed: int | np.random.SeedSequence | None,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """One GEP run. Deterministic for a given ``seed``."""
    tb = build_toolbox(spec, config)
    Chromosome = _individual_class()
    P = config.population
    fingerprint = _fingerprint(spec, config, data, seed) if config.checkpoint else ""
    stream_size = ops.UniformStream.bound(spec, P - 1)

    compiled = resolve_backend(config.backend) == "numba"

    fz = config.fitness
    XT, y = np.ascontiguousarray(data.XT, dtype=float), np.ascontiguousarray(data.y, dtype=float)

    def evaluate(g: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, ...]:
        if compiled:  # the whole pipeline in one call (see kernel_numba)
            from gepwb.engine import kernel_numba

            return kernel_numba.evaluate_and_score(
                spec, g, c, XT, y, config.linker, KIND_CODES[fz.name], fz.linear_scaling,
                float(fz.selection_range), float(fz.precision))
        out = population_outputs(spec, g, c, XT, config.linker, config.backend)
        return score_population(fz, out, y)

    # DEAP statistics over the population's fitness array (one compile per generation)
    stats = tools.Statistics(key=np.asarray)
    stats.register("avg_fitness", lambda v: float(v[0].sum()) / v[0].size)
    stats.register("best_fitness", lambda v: float(v[0].max()))
    logbook = tools.Logbook()
    hof = tools.HallOfFame(1, similar=np.array_equal)

    ckpt = config.checkpoint
    if ckpt and os.path.exists(ckpt):
        with open(ckpt, "rb") as fh:
            state = pickle.load(fh)
        if state.get("fingerprint") != fingerprint:
            raise GepwbError(f"checkpoint {ckpt} belongs to another run (parameters, data or "
                             "seed differ)")
        rng = np.random.default_rng()
        rng.bit_generator.state = state["rng"]
        stream = ops.UniformStream(rng, 0)  # draws nothing: the saved block is restored
        stream.u, stream.pos = state["stream_u"], state["stream_pos"]
        genes, consts = state["genes"], state["consts"]
        fit, loss, ia, ib = state["fit"], state["loss"], state["a"], state["b"]
        gen, n_evals, history = state["gen"], state["n_evals"], list(state["history"])
        nevals_gen = state["nevals_gen"]
        for row in history:
            logbook.record(**row)
    else:
        rng = np.random.default_rng(seed)
        genes, consts = spec.random_population(rng, P)
        stream = ops.UniformStream(rng, 2 * stream_size)
        fit, loss, ia, ib = evaluate(genes, consts)
        gen, n_evals, history = 0, P, []
        nevals_gen = P

    last_key: bytes | None = None
    tracked: dict[str, float] = {}
    while True:
        best = int(np.argmax(fit))
        key = genes[best].tobytes() + consts[best].tobytes()
        if key != last_key:
            tracked = _tracked(spec, config, data, genes[best], consts[best], ia[best], ib[best],
                               float(loss[best]))
            last_key = key
        row = {"gen": gen, "nevals": nevals_gen, "train_loss": float(loss[best]),
               **stats.compile([fit]), **tracked}
        logbook.record(**row)
        history.append(row)
        if progress is not None:
            progress(gen)
        reached = config.target_loss is not None and loss[best] <= config.target_loss
        if gen >= config.generations or reached:
            break
        # ---- breed the next generation
        # slot 0: the best, cloned unchanged; slots 1..P-1: the selected, to be varied
        chosen = np.empty(P, dtype=np.int64)
        chosen[0] = best
        chosen[1:] = tb.select(fit, P - 1, rng)
        genes, consts = genes[chosen], consts[chosen]
        fit, loss, ia, ib = fit[chosen], loss[chosen], ia[chosen], ib[chosen]
        og, oc = genes[1:], consts[1:]  # views: the operators work in place
        changed = np.zeros(P - 1, dtype=bool)
        stream.ensure(stream_size, 2 * stream_size)
        for name in VARIATION_ORDER:
            getattr(tb, name)(og, oc, stream, changed)
        idx = np.flatnonzero(changed) + 1
        if idx.size:
            fit[idx], loss[idx], ia[idx], ib[idx] = evaluate(genes[idx], consts[idx])
        nevals_gen = int(idx.size)
        n_evals += nevals_gen
        gen += 1
        if ckpt and (gen % max(config.checkpoint_every, 1) == 0 or gen == config.generations):
            _save_checkpoint(ckpt, {
                "fingerprint": fingerprint, "rng": rng.bit_generator.state,
                "stream_u": stream.u.copy(), "stream_pos": stream.pos.copy(), "genes": genes,
                "consts": consts, "fit": fit, "loss": loss, "a": ia, "b": ib, "gen": gen,
                "n_evals": n_evals, "nevals_gen": nevals_gen, "history": history,
            })

    # elitism keeps the best ever in slot 0 (it wins ties), so the hall of fame needs only the
    # last generation's best
    best = int(np.argmax(fit))
    ind = Chromosome(genes[best].ravel())
    ind.consts = consts[best].copy()
    ind.scale = (float(ia[best]), float(ib[best]))
    ind.loss = float(loss[best])
    ind.fitness.values = (float(fit[best]),)
    hof.update([ind])
    champion = hof[0]
    return RunResult(
        genes=np.asarray(champion).reshape(spec.n_genes, spec.gene_length).astype(np.int64),
        consts=np.asarray(champion.consts),
        fitness=float(champion.fitness.values[0]),
        loss=float(champion.loss),
        intercept=champion.scale[0],
        slope=champion.scale[1],
        history=history,
        n_evaluations=int(n_evals),
        generations=int(gen),
        logbook=logbook,
    )
