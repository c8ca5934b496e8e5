"""Selection: the built-in roulette and tournament have the laws of DEAP's ``selRoulette`` and
``selTournament``, and a DEAP selection function given as ``selection=`` is really the one used.

The distribution tests draw many selections on one fixed fitness array, with the built-in
selector and with DEAP's own function, and compare both (chi-square test of homogeneity) and
each with the law computed by hand (chi-square goodness of fit):

- roulette: P(i) = f_i / sum f (Goldberg's fitness-proportional selection, with replacement);
- tournament of size s with replacement, distinct fitness values ranked r = 0 (worst) .. n - 1:
  the winner has rank r when every entrant has rank <= r and not all have rank <= r - 1, so
  P(r) = ((r + 1)^s - r^s) / n^s.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from deap import base, creator, tools
from scipy import stats

from gepwb import GEPRegressor
from gepwb.engine.selection import make_selector

FITNESS = np.array([0.5, 4.0, 1.0, 0.0, 2.5, 8.0, 1.5])
N_DRAWS = 30_000
P_MIN = 1e-3  # fixed seeds: deterministic; a law that is wrong gives p-values far below this


def deap_population(fitness: np.ndarray) -> list:
    if not hasattr(creator, "SelTestFitness"):
        creator.create("SelTestFitness", base.Fitness, weights=(1.0,))
        creator.create("SelTestIndividual", list, fitness=creator.SelTestFitness)
    inds = []
    for i, f in enumerate(fitness):
        ind = creator.SelTestIndividual([i])
        ind.fitness.values = (float(f),)
        inds.append(ind)
    return inds


def deap_counts(select, fitness: np.ndarray, seed: int, **kw) -> np.ndarray:
    random.seed(seed)
    chosen = select(deap_population(fitness), N_DRAWS, **kw)
    return np.bincount([ind[0] for ind in chosen], minlength=fitness.size)


def builtin_counts(name: str, fitness: np.ndarray, seed: int, **kw) -> np.ndarray:
    select = make_selector(name, **kw)
    rng = np.random.default_rng(seed)
    picks = np.concatenate([select(fitness, 1000, rng) for _ in range(N_DRAWS // 1000)])
    assert picks.min() >= 0 and picks.max() < fitness.size
    return np.bincount(picks, minlength=fitness.size)


def goodness_of_fit(counts: np.ndarray, probs: np.ndarray) -> float:
    keep = probs > 0
    assert counts[~keep].sum() == 0, "an individual of probability 0 was selected"
    return stats.chisquare(counts[keep], probs[keep] * counts.sum()).pvalue


def homogeneity(a: np.ndarray, b: np.ndarray) -> float:
    keep = (a + b) > 0
    return stats.chi2_contingency(np.vstack([a[keep], b[keep]])).pvalue


def test_roulette_has_the_law_of_deap_selroulette():
    probs = FITNESS / FITNESS.sum()
    ours = builtin_counts("roulette", FITNESS, seed=1)
    theirs = deap_counts(tools.selRoulette, FITNESS, seed=1)
    assert goodness_of_fit(ours, probs) > P_MIN
    assert goodness_of_fit(theirs, probs) > P_MIN
    assert homogeneity(ours, theirs) > P_MIN
    # power check: the uniform law (a roulette that ignores fitness) is rejected
    assert goodness_of_fit(ours, np.full(FITNESS.size, 1 / FITNESS.size)) < 1e-12


@pytest.mark.parametrize("size", [2, 3, 5])
def test_tournament_has_the_law_of_deap_seltournament(size):
    n = FITNESS.size
    rank = np.argsort(np.argsort(FITNESS))  # 0 = worst
    probs = ((rank + 1.0) ** size - rank.astype(float) ** size) / n**size
    ours = builtin_counts("tournament", FITNESS, seed=2, tournament_size=size)
    theirs = deap_counts(tools.selTournament, FITNESS, seed=2, tournsize=size)
    assert goodness_of_fit(ours, probs) > P_MIN
    assert goodness_of_fit(theirs, probs) > P_MIN
    assert homogeneity(ours, theirs) > P_MIN
    # the laws for the neighbouring tournament sizes are rejected
    for other in (size - 1, size + 1):
        if other >= 1:
            wrong = ((rank + 1.0) ** other - rank.astype(float) ** other) / n**other
            assert goodness_of_fit(ours, wrong) < 1e-6


def test_roulette_with_all_zero_fitness_is_uniform():
    zeros = np.zeros(5)
    counts = builtin_counts("roulette", zeros, seed=3)
    assert goodness_of_fit(counts, np.full(5, 0.2)) > P_MIN


# ----------------------------------------------------------------------------- through GEPRegressor


def small_problem():
    rng = np.random.default_rng(0)
    X = rng.uniform(1.0, 3.0, (30, 2))
    return X, X[:, 0] * X[:, 1] + X[:, 0]


def fit(selection, **kw):
    X, y = small_problem()
    params = dict(population=12, generations=6, head=4, genes=2, n_constants=2,
                  functions="+,-,*,/", random_state=5, selection=selection, n_runs=1,
                  compact_runs=0)  # one run: the selection is counted per generation
    params.update(kw)
    return GEPRegressor(**params).fit(X, y, feature_names=["a", "b"])


def test_a_deap_selection_function_given_by_the_user_is_called_every_generation():
    calls: list[tuple[int, int, list[float]]] = []

    def counting_roulette(individuals, k):
        calls.append((len(individuals), k, [ind.fitness.values[0] for ind in individuals]))
        return tools.selRoulette(individuals, k)

    model = fit(counting_roulette)
    assert len(calls) == 6  # once per generation
    for n, k, values in calls:
        assert n == 12
        assert k in (11, 12)  # the elite may be cloned outside selection
        assert all(np.isfinite(values)) and min(values) >= 0
    assert any(len(set(values)) > 1 for _, _, values in calls)
    assert np.isfinite(model.score(*small_problem()))


def test_the_user_selection_function_decides_the_outcome():
    # tools.selBest is deterministic: the same run twice agrees, and it differs from the
    # built-in roulette and tournament runs of the same seed (if selBest were ignored and a
    # built-in used in its place, one of them would coincide)
    X, _ = small_problem()
    best_a = fit(tools.selBest, generations=15)
    best_b = fit(tools.selBest, generations=15)
    assert str(best_a.sympy()) == str(best_b.sympy())
    assert np.array_equal(best_a.predict(X), best_b.predict(X))
    for name in ("roulette", "tournament"):
        other = fit(name, generations=15)
        assert not np.array_equal(other.predict(X), best_a.predict(X)), name


def test_selbest_without_variation_keeps_exactly_the_best():
    # all operator rates 0: the next generation is exactly the selected copies (plus the
    # cloned elite when selection picks P - 1), so with selBest generation 1 holds the k best
    # of generation 0 and (P - k) copies of the best; a roulette keeps a different multiset
    zero = dict(mutation=0.0, inversion=0.0, is_transposition=0.0, ris_transposition=0.0,
                gene_transposition=0.0, one_point=0.0, two_point=0.0, gene_recombination=0.0,
                dc_mutation=0.0, dc_inversion=0.0, dc_transposition=0.0,
                constant_mutation=0.0, generations=2)
    seen: list[tuple[int, list[float]]] = []

    def spy(select):
        def inner(individuals, k):
            seen.append((k, [ind.fitness.values[0] for ind in individuals]))
            return select(individuals, k)
        return inner

    def expected_after_selbest(k, values):
        return sorted(sorted(values)[-k:] + [max(values)] * (len(values) - k))

    fit(spy(tools.selBest), **zero)
    (k, gen0), (_, gen1) = seen[0], seen[1]
    assert sorted(gen1) == expected_after_selbest(k, gen0)
    seen.clear()
    fit(spy(tools.selRoulette), **zero)
    (k, gen0), (_, gen1) = seen[0], seen[1]
    assert sorted(gen1) != expected_after_selbest(k, gen0)
