"""Accuracy against size: complexity, a non-dominated archive, NSGA-II and the final choice.

- **Complexity** of a chromosome is the number of nodes of its expressed expression: the nodes
  of every gene's expression tree (its ORF, Ferreira 2001 §3) plus the ``G - 1`` linking
  nodes. The output map of linear scaling (``a + b * f``, Keijzer 2003) is applied to every
  candidate alike and is not counted. With the weighted linker (:mod:`gepwb.engine.multigene`)
  each gene's weight and its product are nodes of the formula and are counted.
- **Archive**: the models that are non-dominated in (complexity, loss), both minimised, updated
  once per generation with the population (:func:`update_archive`). A loss that is NaN or inf is
  never non-dominated. One model is kept per distinct (complexity, loss) point: the first seen.
- **NSGA-II** (Deb et al. 2002) selection over (loss, complexity): :func:`select_nsga2` hands
  lightweight individuals to DEAP's ``tools.selNSGA2``, so its semantics are DEAP's.
- **Final choice**, on validation data carved from the training set (never the test set):
  :func:`knee_choice` (the default, "knee": where a node's gain on the fitted rows stops paying
  the price a node costs on the carve-out, within the carve-out's own sampling spread) or
  :func:`choose_model` ("accurate": the simplest archived model within a stated relative
  tolerance of the best loss).
- ``pareto.csv`` (:func:`write_pareto_csv`): ``complexity,train_loss,validation_loss,formula,
  chosen``, floats in their shortest round-trip ``repr``, ``chosen`` = 1 on one row.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import atomic_write_text, format_float
from gepwb.engine.evaluate import expressed_lengths
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import Formula, Tree

PARETO_COLUMNS = ("complexity", "train_loss", "validation_loss", "formula", "chosen")

#: default relative tolerance of :func:`choose_model` (validation loss within 2 % of the best)
DEFAULT_TOLERANCE = 0.02
#: bootstrap resamples of the carve-out rows behind the knee's tolerance (:func:`knee_choice`)
KNEE_RESAMPLES = 400
#: seed of those resamples (fixed: the choice depends on the rows, not on the run's seed)
KNEE_SEED = 0
#: the knee's tolerance in bootstrap standard deviations of its expected error
#: (:func:`knee_choice`); 0: the minimum itself, within rounding
KNEE_SPREAD = 0.0
#: smallest validation carve-out (and smallest training remainder) worth having
MIN_VALIDATION_ROWS = 8


# ----------------------------------------------------------------------------- complexity


def tree_size(tree: Tree) -> int:
    """Number of nodes of one expression tree (``("f", name, children)``, ``("x", i)``, ...)."""
    if tree[0] != "f":
        return 1
    return 1 + sum(tree_size(child) for child in tree[2])


def formula_complexity(formula: Formula) -> int:
    """Nodes of the expressed expression: gene trees plus the ``G - 1`` linking nodes."""
    return sum(tree_size(g) for g in formula.genes) + len(formula.genes) - 1


def population_complexity(orf_lengths: np.ndarray) -> np.ndarray:
    """Complexity of every chromosome from its genes' ORF lengths, shape (P, G) -> (P,).

    A gene's ORF length is its number of tree nodes (:func:`gepwb.engine.evaluate.
    expressed_lengths` computes it for a whole population at once).
    """
    lengths = np.asarray(orf_lengths, dtype=np.int64)
    if lengths.ndim != 2:
        raise ValueError(f"ORF lengths must be (population, genes), got shape {lengths.shape}")
    return lengths.sum(axis=1) + lengths.shape[1] - 1


def chromosome_complexity(spec: GenomeSpec, genes: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Complexity of chromosomes (P, G, L) as their decoded formulas count it: by
    :func:`population_complexity`, or for the weighted linker (``b`` their (P, G) weights) by
    :func:`gepwb.engine.multigene.complexity`."""
    orf = expressed_lengths(spec, genes[..., : spec.coding_length])
    if np.ndim(b) == 2:
        from gepwb.engine.multigene import complexity

        return complexity(orf, b)
    return population_complexity(orf)


# ----------------------------------------------------------------------------- dominance


def non_dominated_mask(complexity: np.ndarray, loss: np.ndarray) -> np.ndarray:
    """True for the points that no other point dominates, both objectives minimised.

    ``q`` dominates ``p`` when it is no worse in both objectives and better in one. Points with
    a NaN or infinite loss (or complexity) are never non-dominated and dominate nothing. Equal
    points do not dominate each other, so duplicates of a non-dominated point are all True
    (as in DEAP's ``sortNondominated``).
    """
    c = np.asarray(complexity, dtype=float).ravel()
    f = np.asarray(loss, dtype=float).ravel()
    if c.shape != f.shape:
        raise ValueError(f"complexity and loss differ in length: {c.size} vs {f.size}")
    ok = np.isfinite(c) & np.isfinite(f)
    mask = np.zeros(c.size, dtype=bool)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return mask
    order = idx[np.lexsort((f[idx], c[idx]))]  # by complexity, then loss
    cs, fs = c[order], f[order]
    new_group = np.concatenate(([True], cs[1:] != cs[:-1]))
    group = np.cumsum(new_group) - 1
    group_min = fs[new_group]  # sorted by loss inside a group: the first is the minimum
    # best loss over all strictly simpler groups
    prior = np.concatenate(([np.inf], np.minimum.accumulate(group_min)[:-1]))
    keep = (fs == group_min[group]) & (fs < prior[group])
    mask[order[keep]] = True
    return mask


@dataclass(frozen=True)
class Archive:
    """Non-dominated models in (complexity, loss), sorted by complexity (loss then falls)."""

    complexity: np.ndarray
    loss: np.ndarray
    items: tuple[Any, ...]

    def __len__(self) -> int:
        return len(self.items)


def empty_archive() -> Archive:
    return Archive(np.zeros(0, dtype=np.int64), np.zeros(0), ())


def update_archive(
    archive: Archive, complexity: np.ndarray, loss: np.ndarray, items: Sequence[Any]
) -> Archive:
    """The archive of ``archive`` plus a generation's candidates (a new archive; pure).

    ``items`` are whatever identifies a model (e.g. a copy of its genes and constants). Of
    several candidates at the same (complexity, loss), the one already archived, or else the
    first in ``items``, is kept.
    """
    c_new = np.asarray(complexity, dtype=np.int64).ravel()
    f_new = np.asarray(loss, dtype=float).ravel()
    if not (c_new.size == f_new.size == len(items)):
        raise ValueError("complexity, loss and items must have the same length")
    c = np.concatenate([archive.complexity, c_new])
    f = np.concatenate([archive.loss, f_new])
    pool = tuple(archive.items) + tuple(items)
    mask = non_dominated_mask(c, f)
    # one per distinct point, the earliest; then sort by complexity
    seen: set[tuple[int, float]] = set()
    keep: list[int] = []
    for i in np.flatnonzero(mask):
        key = (int(c[i]), float(f[i]))
        if key not in seen:
            seen.add(key)
            keep.append(int(i))
    keep.sort(key=lambda i: (c[i], f[i]))
    return Archive(c[keep], f[keep], tuple(pool[i] for i in keep))


class ParetoRecorder:
    """A per-generation callback (``callback(state)`` of the GEP loop) that keeps the archive
    of non-dominated (complexity, training loss) individuals seen in any generation; items are
    ``(genes, consts, intercept, slope)`` copies. Call it once on the initial population too.

    ``valid(genes, consts, a, b) -> bool mask``, when given, admits only the individuals it
    accepts (e.g. those that do not blow up inside the envelope): the archive is then the
    non-dominated set of *valid* models, so a blow-up that is more accurate cannot crowd a
    valid model out of it. It is asked only about individuals that would enter the archive,
    and each distinct chromosome once (its verdict is remembered).
    """

    def __init__(self, spec: GenomeSpec,
                 valid: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                                 np.ndarray] | None = None) -> None:
        self.spec = spec
        self.archive = empty_archive()
        self.valid = valid
        self._verdicts: dict[bytes, bool] = {}
        self.n_checked = 0

    def __call__(self, state: Any) -> None:
        pop = state.pop
        comp = chromosome_complexity(self.spec, pop.genes, pop.b)
        mask = non_dominated_mask(comp, pop.loss)  # only these can enter the archive
        idx = np.flatnonzero(mask & entering_mask(self.archive, comp, pop.loss))
        if self.valid is not None and idx.size:
            idx = idx[self._admitted(pop, idx)]
        items = [(pop.genes[i].copy(), pop.consts[i].copy(), float(pop.a[i]),
                  pop.b[i].copy() if pop.b.ndim > 1 else float(pop.b[i])) for i in idx]
        self.archive = update_archive(self.archive, comp[idx], pop.loss[idx], items)

    def _admitted(self, pop: Any, idx: np.ndarray) -> np.ndarray:
        """``valid``'s verdict on the individuals ``idx`` (remembered per chromosome)."""
        keys = [pop.genes[i].tobytes() + pop.consts[i].tobytes()
                + np.append(pop.a[i], pop.b[i]).tobytes() for i in idx]
        todo = [j for j, k in enumerate(keys) if k not in self._verdicts]
        if todo:
            sub = idx[todo]
            ok = np.asarray(self.valid(pop.genes[sub], pop.consts[sub], pop.a[sub],
                                       pop.b[sub]), dtype=bool)
            self.n_checked += len(todo)
            for j, v in zip(todo, ok, strict=True):
                self._verdicts[keys[j]] = bool(v)
        return np.array([self._verdicts[k] for k in keys], dtype=bool)


def entering_mask(archive: Archive, complexity: np.ndarray, loss: np.ndarray) -> np.ndarray:
    """True for the points that no archived point weakly dominates (so they would enter)."""
    c = np.asarray(complexity, dtype=float).ravel()
    f = np.asarray(loss, dtype=float).ravel()
    if len(archive) == 0:
        return np.isfinite(c) & np.isfinite(f)
    covered = (archive.complexity[None, :] <= c[:, None]) & (archive.loss[None, :] <= f[:, None])
    return ~covered.any(axis=1) & np.isfinite(c) & np.isfinite(f)


# ----------------------------------------------------------------------------- NSGA-II


def _deap_individuals(loss: np.ndarray, complexity: np.ndarray) -> list[Any]:
    from deap import base

    class _Fit(base.Fitness):
        weights = (-1.0, -1.0)

    class _Ind:
        __slots__ = ("fitness", "index")

        def __init__(self, i: int, values: tuple[float, float]) -> None:
            self.index = i
            self.fitness = _Fit(values)

    pairs = zip(loss, complexity, strict=True)
    return [_Ind(i, (float(a), float(b))) for i, (a, b) in enumerate(pairs)]


def select_nsga2(loss: np.ndarray, complexity: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` individuals that NSGA-II keeps, minimising (loss, complexity).

    Delegates to DEAP's ``tools.selNSGA2`` (fronts by non-dominated sorting, then crowding
    distance in the last front). An individual with a NaN or infinite loss gets the largest float
    in both objectives, so every finite individual dominates it.
    """
    from deap import tools

    f = np.asarray(loss, dtype=float).ravel()
    c = np.asarray(complexity, dtype=float).ravel()
    if f.shape != c.shape:
        raise ValueError("loss and complexity differ in length")
    if not 0 <= k <= f.size:
        raise ValueError(f"cannot select {k} of {f.size} individuals")
    bad = ~(np.isfinite(f) & np.isfinite(c))
    f = np.where(bad, np.finfo(float).max, f)
    c = np.where(bad, np.finfo(float).max, c)
    chosen = tools.selNSGA2(_deap_individuals(f, c), k)
    return np.array([ind.index for ind in chosen], dtype=np.int64)


# ----------------------------------------------------------------------------- final choice


def choose_model(
    complexity: np.ndarray,
    validation_loss: np.ndarray,
    tolerance: float = DEFAULT_TOLERANCE,
    absolute: float = 0.0,
) -> int:
    """Index of the simplest model whose validation loss is within tolerance of the best.

    A model qualifies when ``val <= best * (1 + tolerance) + absolute`` (``best`` the smallest
    finite validation loss); of those, the least complex wins, ties going to the lower loss, then
    to the earlier index. Raises ``ValueError`` when no validation loss is finite.
    """
    c = np.asarray(complexity, dtype=float).ravel()
    v = np.asarray(validation_loss, dtype=float).ravel()
    if c.shape != v.shape:
        raise ValueError("complexity and validation loss differ in length")
    if tolerance < 0 or absolute < 0:
        raise ValueError("tolerances must be non-negative")
    finite = np.isfinite(v)
    if not finite.any():
        raise ValueError("no model has a finite validation loss")
    best = v[finite].min()
    ok = np.flatnonzero(finite & (v <= best * (1.0 + tolerance) + absolute))
    order = np.lexsort((ok, v[ok], c[ok]))
    return int(ok[order[0]])


def resample_indices(n_rows: int, resamples: int = KNEE_RESAMPLES,
                     seed: int = KNEE_SEED) -> np.ndarray:
    """Bootstrap row indices, shape (resamples, n_rows), drawn with replacement by
    ``default_rng(seed)`` (the same draws on any machine)."""
    return np.random.default_rng(seed).integers(0, n_rows, size=(resamples, n_rows))


def optimism_rate(complexity: np.ndarray, fit_mse: np.ndarray, validation_mse: np.ndarray
                  ) -> float:
    """The carve-out's price of a node: the least-squares slope through the origin of
    ``validation_mse - fit_mse`` (what a model loses on rows evolution never saw, against the
    rows it was fitted on) on ``complexity`` over the models with finite losses, at least 0."""
    c = np.asarray(complexity, dtype=float).ravel()
    gap = np.asarray(validation_mse, dtype=float).ravel() - np.asarray(fit_mse, float).ravel()
    ok = np.isfinite(gap) & np.isfinite(c)
    den = float(np.sum(c[ok] * c[ok]))
    return max(float(np.sum(gap[ok] * c[ok])) / den, 0.0) if den > 0 else 0.0


def knee_choice(complexity: np.ndarray, fit_mse: np.ndarray, validation_mse: np.ndarray,
                resampled_mse: np.ndarray, absolute: float = 0.0,
                spread: float = KNEE_SPREAD) -> int:
    """Index of the knee: the model where more size stops buying accuracy on the carve-out.

    ``fit_mse[i]`` is model i's mean squared error on the rows evolution fitted,
    ``validation_mse[i]`` on the carve-out, ``resampled_mse[r, i]`` on the r-th bootstrap
    resample of the carve-out (:func:`resample_indices`). The rule:

    1. the *price of a node* ``lam`` (:func:`optimism_rate`): how much carve-out error each
       node adds over the fitted rows' error, measured on the whole archive at once;
    2. each model's *expected unseen error* ``fit_mse + lam * complexity`` (Mallows' Cp with
       the penalty taken from the carve-out instead of from a known noise variance). Its
       minimum is where a node's drop of fitted error stops paying its price: in PySR's terms,
       where the drop of log-loss per added node (``-d log(mse) / d nodes``) falls below
       ``lam / mse``, a threshold the data set. On a noisy record ``lam`` grows with the noise
       (a larger model fits it on the fitted rows and pays on the carve-out), so the choice
       stops at the noise; on a noise-free one ``lam`` is about 0 and the most exact model is
       kept, the simplest of those within ``absolute`` (rounding) of it;
    3. the *tolerance* is ``absolute`` plus ``spread`` times the sampling spread of that
       minimum (the standard deviation of its expected error over the carve-out's resamples,
       ``lam`` measured again on each); the choice is the simplest model within it. The
       default ``spread`` is 0 (:data:`KNEE_SPREAD`): measured on the bench-like rig record
       (torque and BSFC, split seeds 0-4), one spread cost torque 0.002 of median test R and
       bought little size (docs/decisions, "The knee").

    Raises ``ValueError`` when no model has finite errors.
    """
    if absolute < 0 or spread < 0:
        raise ValueError("tolerances must be non-negative")
    c, est, best, sd = _knee(complexity, fit_mse, validation_mse, resampled_mse)
    ok = np.flatnonzero(np.isfinite(est) & (est <= est[best] + spread * sd + absolute))
    return int(ok[np.lexsort((ok, est[ok], c[ok]))[0]])


def _knee(complexity: np.ndarray, fit_mse: np.ndarray, validation_mse: np.ndarray,
          resampled_mse: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, float]:
    """(complexity, expected unseen error, index of its minimum, that minimum's bootstrap
    standard deviation) of :func:`knee_choice`."""
    c = np.asarray(complexity, dtype=float).ravel()
    fit = np.asarray(fit_mse, dtype=float).ravel()
    val = np.asarray(validation_mse, dtype=float).ravel()
    boot = np.asarray(resampled_mse, dtype=float)
    if not (c.shape == fit.shape == val.shape) or boot.ndim != 2 or boot.shape[1] != c.size:
        raise ValueError("complexity, errors and resampled errors differ in shape")
    est = fit + optimism_rate(c, fit, val) * c
    finite = np.isfinite(est)
    if not finite.any():
        raise ValueError("no model has finite errors")
    best = int(np.flatnonzero(finite)[np.argmin(est[finite])])
    lams = np.array([optimism_rate(c, fit, row) for row in boot])
    sd = float(np.std(lams)) * c[best] if lams.size > 1 else 0.0
    return c, est, best, sd


def knee_figures(complexity: np.ndarray, fit_mse: np.ndarray, validation_mse: np.ndarray,
                 resampled_mse: np.ndarray, spread: float = KNEE_SPREAD) -> dict[str, float]:
    """The knee's figures for a summary: the price of a node (``price``, MSE per node), the
    lowest expected unseen error (``expected``) and the tolerance (``tolerance``, MSE)."""
    c, est, best, sd = _knee(complexity, fit_mse, validation_mse, resampled_mse)
    return {"price": optimism_rate(c, fit_mse, validation_mse), "expected": float(est[best]),
            "tolerance": spread * sd}


def carve_validation(
    n_rows: int, fraction: float = 0.2, seed: int = 0, min_rows: int = MIN_VALIDATION_ROWS,
    min_train: int = MIN_VALIDATION_ROWS,
) -> tuple[np.ndarray, np.ndarray, str]:
    """Training and validation row indices carved from the *training* rows, and a note.

    The carve-out is ``round(fraction * n_rows)`` rows drawn by ``default_rng(seed)``
    (:func:`gepwb.data.split_indices`). When it would hold fewer than ``min_rows`` rows, or
    leave fewer than ``min_train`` for training, there is no carve-out: every row trains, the
    validation set is empty and the note says why.
    """
    from gepwb.data import split_indices

    if not 0.0 < fraction < 1.0:
        raise ValueError(f"validation fraction must be in (0, 1), got {fraction}")
    n_val = int(round(fraction * n_rows))
    if n_val < min_rows or n_rows - n_val < min_train:
        note = (f"no validation carve-out: {n_rows} training rows give {n_val} validation rows "
                f"(need {min_rows}, leaving {min_train} to train); the final model is the "
                f"archived one of lowest training loss")
        return np.arange(n_rows), np.zeros(0, dtype=np.int64), note
    train, val = split_indices(n_rows, test_size=n_val, seed=seed, min_train=min_train)
    return train, val, ""


def final_choice(
    complexity: np.ndarray, train_loss: np.ndarray, validation_loss: np.ndarray | None,
    tolerance: float = DEFAULT_TOLERANCE, absolute: float = 0.0,
) -> int:
    """The archived model to keep: :func:`choose_model` on validation loss when there is one,
    else the lowest training loss (ties to the simpler model). Losses within ``absolute`` of
    the best count as equal in both cases (see :func:`rounding_loss`)."""
    if validation_loss is not None and np.isfinite(np.asarray(validation_loss, float)).any():
        return choose_model(complexity, validation_loss, tolerance, absolute)
    return choose_model(complexity, train_loss, tolerance=0.0, absolute=absolute)


#: errors below this share of the target's standard deviation are rounding, not accuracy
ROUNDING = 1e-6


def rounding_loss(fitness: Any, y: np.ndarray, share: float = ROUNDING) -> float:
    """The loss (in the run's measure) of a model off by ``share`` standard deviations of
    ``y`` on every row: the final choice's absolute tolerance, so that on noise-free data a
    model exact to 1e-9 does not lose to a larger one exact to 1e-12 (measured: 88 nodes for
    ``m v^2 / 2`` without it)."""
    from gepwb.engine.fitness import losses

    y = np.asarray(y, dtype=float)
    off = y + share * float(np.std(y))
    return float(losses(fitness, off[None, :], y)[0])


def write_pareto_csv(
    path: str | os.PathLike[str],
    complexity: Sequence[int],
    train_loss: Sequence[float],
    validation_loss: Sequence[float],
    formulas: Sequence[str],
    chosen: int,
) -> Path:
    """Atomically write ``pareto.csv``; ``chosen`` is the row index of the final model.

    Formulas are quoted as CSV needs (SymPy strings hold commas); floats are written in their
    shortest round-trip form, so ``float(cell)`` gives back the same number (NaN as ``nan``).
    """
    return atomic_write_text(path, pareto_csv_text(complexity, train_loss, validation_loss,
                                                   formulas, chosen))


def pareto_csv_text(
    complexity: Sequence[int],
    train_loss: Sequence[float],
    validation_loss: Sequence[float],
    formulas: Sequence[str],
    chosen: int,
) -> str:
    """The text of ``pareto.csv`` (see :func:`write_pareto_csv`)."""
    n = len(formulas)
    if not (len(complexity) == len(train_loss) == len(validation_loss) == n):
        raise ValueError("pareto columns must have the same length")
    if not 0 <= chosen < n:
        raise ValueError(f"chosen row {chosen} is outside the {n} rows")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(PARETO_COLUMNS)
    for i in range(n):
        writer.writerow([int(complexity[i]), format_float(train_loss[i]),
                         format_float(validation_loss[i]), formulas[i], int(i == chosen)])
    return buf.getvalue()


def read_pareto_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a ``pareto.csv`` as dicts with typed values."""
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != PARETO_COLUMNS:
            raise ValueError(f"{path}: not a pareto.csv header: {reader.fieldnames}")
        return [{"complexity": int(r["complexity"]), "train_loss": float(r["train_loss"]),
                 "validation_loss": float(r["validation_loss"]), "formula": r["formula"],
                 "chosen": int(r["chosen"])} for r in reader]


class NSGA2Selector:
    """``select(fit, k, rng)`` for the GEP loop over (loss, complexity): the population is
    ranked by NSGA-II's order (:func:`select_nsga2` of all P: fronts, then crowding distance),
    and each of the ``k`` parents wins a tournament of ``tournament_size`` on that rank (the
    crowded-comparison tournament of Deb et al. 2002). ``state`` (the run's RunState) is set by
    the loop's owner before the first call; the draws come from ``rng`` alone."""

    def __init__(self, spec: GenomeSpec, tournament_size: int = 2) -> None:
        self.spec, self.tournament_size, self.state = spec, max(int(tournament_size), 1), None

    def __call__(self, fit: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        if self.state is None:
            raise RuntimeError("NSGA2Selector.state must be set before selection")
        pop = self.state.pop
        comp = chromosome_complexity(self.spec, pop.genes, pop.b)
        order = select_nsga2(pop.loss, comp, fit.size)
        rank = np.empty(fit.size, dtype=np.int64)
        rank[order] = np.arange(fit.size)
        draws = rng.integers(0, fit.size, size=(k, self.tournament_size))
        return draws[np.arange(k), np.argmin(rank[draws], axis=1)]
