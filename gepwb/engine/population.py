"""A GEP population as arrays, and the state of a run.

DEAP keeps a population as a list of individuals, each a list with a ``fitness`` attribute.
Here the chromosomes of a whole population are one integer array ``genes`` (P, G, L) and one
float array ``consts`` (P, G, C), with the scores alongside (selection fitness, loss, and the
linear-scaling intercept and slope; for the weighted linker, :mod:`gepwb.engine.multigene`,
``b`` holds each individual's G gene weights). Copying the population after selection is then
one fancy index (:meth:`Population.take`) and evaluating it one call, instead of P Python
objects; this is where gepwb's speed comes from (a generation of Ferreira's benchmark costs
tens of microseconds). DEAP individuals are built only for the hall of fame (:meth:`individual`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from deap import base, creator


def _copy_individual(ind: Any, memo: dict) -> Any:
    """The hall of fame's copy of an individual: its arrays and fitness, without the generic
    ``copy.deepcopy`` walk (DEAP copies each individual it keeps)."""
    new = np.ndarray.copy(ind)
    new.scores = ind.scores.copy()
    new.fitness = type(ind.fitness)()
    new.fitness.wvalues = ind.fitness.wvalues
    return new


@dataclass(slots=True)
class Population:
    """Chromosomes and their scores, individual i in row i of every array."""

    genes: np.ndarray
    consts: np.ndarray
    fit: np.ndarray
    loss: np.ndarray
    a: np.ndarray
    b: np.ndarray

    @classmethod
    def scored(cls, genes: np.ndarray, consts: np.ndarray, scores: tuple) -> Population:
        return cls(genes, consts, *scores)

    def __len__(self) -> int:
        return int(self.genes.shape[0])

    def take(self, idx: np.ndarray) -> Population:
        """A new population of copies of the individuals ``idx`` (repeats allowed)."""
        return Population(self.genes[idx], self.consts[idx], self.fit[idx], self.loss[idx],
                          self.a[idx], self.b[idx])

    def assign(self, idx: np.ndarray, scores: tuple) -> None:
        """Store (fitness, loss, intercept, slope) of the individuals ``idx``."""
        if idx.size:
            self.fit[idx], self.loss[idx], self.a[idx], self.b[idx] = scores

    def best(self) -> int:
        """Index of the fittest individual (the first one on ties: the elite, in slot 0)."""
        return int(self.fit.argmax())

    def key(self, i: int) -> bytes:
        """Bytes that identify individual i's chromosome."""
        return self.genes[i].tobytes() + self.consts[i].tobytes()

    def individual(self, i: int) -> Any:
        """Individual i as a DEAP individual (an ``ndarray`` subclass with a fitness)."""
        if not hasattr(creator, "GepwbFitnessMax"):
            creator.create("GepwbFitnessMax", base.Fitness, weights=(1.0,))
        if not hasattr(creator, "GepwbChromosome"):
            creator.create("GepwbChromosome", np.ndarray, fitness=creator.GepwbFitnessMax,
                           __deepcopy__=_copy_individual)
        ind = creator.GepwbChromosome(self.genes[i].ravel())  # DEAP copies the iterable
        # one array for the rest (intercept, loss, slope or the weighted linker's G weights,
        # constants): cheap for DEAP to copy
        ind.scores = np.concatenate(([self.a[i], self.loss[i]], np.atleast_1d(self.b[i]),
                                     self.consts[i].ravel()))
        ind.fitness.values = (float(self.fit[i]),)
        return ind


@dataclass
class RunState:
    """Everything a run needs to go on: what a checkpoint saves."""

    pop: Population
    rng: np.random.Generator
    stream: Any  # operators.UniformStream
    gen: int = 0
    n_evals: int = 0
    done: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
