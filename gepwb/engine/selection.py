"""Selection for GEP: vectorised roulette and tournament, or any DEAP ``tools.sel*``.

The built-in selections have the semantics of DEAP's ``tools.selRoulette`` (fitness
proportional, with replacement) and ``tools.selTournament`` (best of ``tournsize`` drawn with
replacement), computed over the fitness array in a few numpy calls: DEAP's versions loop in
Python over individuals, which measured 0.36 ms per call on 30 individuals here, most of the
per-generation budget of the Ferreira benchmark. A DEAP selection function can still be used as
it is: :func:`deap_selector` wraps it, building DEAP individuals that carry their population index.

All selections see only finite, non-negative fitness values (see :mod:`gepwb.engine.fitness`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Selector = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]


def roulette(fitness: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """``k`` indices drawn with probability proportional to fitness (uniform if all zero)."""
    cum = np.cumsum(fitness)
    total = cum[-1]
    if not total > 0:
        return rng.integers(0, fitness.size, k)
    picks = cum.searchsorted(rng.random(k) * total, side="right")
    return np.minimum(picks, fitness.size - 1, out=picks)


def tournament(
    fitness: np.ndarray, k: int, rng: np.random.Generator, tournsize: int = 3
) -> np.ndarray:
    """``k`` winners of tournaments of ``tournsize`` entrants drawn with replacement; ties go
    to the entrant drawn first."""
    entrants = rng.integers(0, fitness.size, (k, tournsize))
    winner = np.argmax(fitness[entrants], axis=1)
    return entrants[np.arange(k), winner]


def deap_selector(select: Callable, **kwargs) -> Selector:
    """Adapt a DEAP selection (``select(individuals, k, **kwargs)``) to index selection.

    DEAP's selections draw from Python's ``random`` module, so the adapter seeds a private
    ``random.Random`` from ``rng`` (and swaps it in while selecting) to stay reproducible.
    """
    import random

    from deap import base, creator

    if not hasattr(creator, "GepwbFitnessMax"):
        creator.create("GepwbFitnessMax", base.Fitness, weights=(1.0,))
    if not hasattr(creator, "GepwbIndex"):
        creator.create("GepwbIndex", int, fitness=creator.GepwbFitnessMax)

    def selector(fitness: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        inds = []
        for i, f in enumerate(fitness):
            ind = creator.GepwbIndex(i)
            ind.fitness.values = (float(f),)
            inds.append(ind)
        state = random.getstate()
        random.seed(int(rng.integers(0, 2**63 - 1)))
        try:
            chosen = select(inds, k, **kwargs)
        finally:
            random.setstate(state)
        return np.fromiter((int(c) for c in chosen), dtype=np.int64, count=k)

    return selector


def make_selector(name: str | Callable, tournament_size: int = 3) -> Selector:
    """"roulette", "tournament", or a DEAP selection function."""
    if callable(name):
        return deap_selector(name)
    if name == "roulette":
        return roulette
    if name == "tournament":
        if tournament_size < 1:
            raise ValueError("tournament size must be at least 1")
        return lambda f, k, rng: tournament(f, k, rng, tournament_size)
    raise ValueError(f"unknown selection {name!r}; choose roulette or tournament")
