"""What the GEP operators draw, tested against their laws with chi-square tests (scipy.stats).

Ferreira (2001), 3.3: a point mutation in the head may put any symbol there (function or
terminal), in the tail only a terminal; every position mutates with the same probability; the
points of recombination, the inverted stretch and the transposed gene are chosen uniformly.
Seeds are fixed, so the tests are deterministic; a wrong law gives p-values many orders of
magnitude below the threshold (some tests also check that they reject a nearby wrong law).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from scipy import stats

from gepwb.engine import operators as ops
from gepwb.engine.genome import GenomeSpec

P_MIN = 1e-3


def spec_(**kw) -> GenomeSpec:
    base = dict(head=5, n_genes=2, feature_names=["a", "b"], functions="+,-,*,/",
                n_constants=0)
    base.update(kw)
    return GenomeSpec.build(**base)


def apply(op, spec, genes, consts, rate, seed, **kw):
    rng = np.random.default_rng(seed)
    stream = ops.UniformStream(rng, ops.UniformStream.bound(spec, genes.shape[0]))
    changed = np.zeros(genes.shape[0], dtype=bool)
    op(spec, genes, consts, stream, changed, rate, **kw)
    assert stream.pos[0] <= stream.u.size
    return changed


def uniform_p(counts: np.ndarray) -> float:
    return stats.chisquare(counts).pvalue


def test_point_mutation_head_draws_every_symbol_and_tail_only_terminals():
    spec = spec_(n_constants=3)  # alphabet: 4 functions, a, b, ?
    n = 6000
    genes, consts = spec.random_population(np.random.default_rng(0), n)
    apply(ops.point_mutation, spec, genes, consts, 1.0, seed=1)  # every position mutates
    head = genes[:, :, : spec.head].ravel()
    tail = genes[:, :, spec.head : spec.coding_length].ravel()
    head_counts = np.bincount(head, minlength=spec.n_symbols)
    assert head_counts.size == spec.n_symbols
    assert uniform_p(head_counts) > P_MIN
    # functions take 4/7 of the head, terminals 3/7: a head that drew only terminals (or only
    # functions) would have zeros here
    assert head_counts[: spec.n_functions].sum() > 0.5 * head.size
    tail_counts = np.bincount(tail, minlength=spec.n_symbols)
    assert tail_counts[: spec.n_functions].sum() == 0
    assert uniform_p(tail_counts[spec.n_functions :]) > P_MIN
    # the Dc domain is not point mutation's business
    dc_before = spec.random_population(np.random.default_rng(0), n)[0][:, :, spec.coding_length:]
    assert np.array_equal(genes[:, :, spec.coding_length :], dc_before)


def test_dc_mutation_draws_constant_indices_uniformly():
    spec = spec_(n_constants=4)
    genes, consts = spec.random_population(np.random.default_rng(2), 4000)
    coding = genes[:, :, : spec.coding_length].copy()
    apply(ops.dc_mutation, spec, genes, consts, 1.0, seed=3)
    counts = np.bincount(genes[:, :, spec.coding_length :].ravel(), minlength=4)
    assert counts.size == 4 and uniform_p(counts) > P_MIN
    assert np.array_equal(genes[:, :, : spec.coding_length], coding)


def test_constant_mutation_draws_uniformly_in_the_range():
    spec = spec_(n_constants=5, constant_range=(-2.0, 6.0))
    genes, consts = spec.random_population(np.random.default_rng(4), 2000)
    apply(ops.constant_mutation, spec, genes, consts, 1.0, seed=5)
    values = consts.ravel()
    assert values.min() >= -2.0 and values.max() < 6.0
    assert stats.kstest(values, stats.uniform(loc=-2.0, scale=8.0).cdf).pvalue > P_MIN


def test_every_position_mutates_with_the_same_probability():
    # a mutated position keeps its symbol with probability 1 / (size of its alphabet), so
    # the chance that position p changes is rate (1 - 1 / A_p), A = 6 in the head, 2 in the tail
    spec = spec_()
    rate, n = 0.2, 5000
    genes, consts = spec.random_population(np.random.default_rng(6), n)
    before = genes.copy()
    apply(ops.point_mutation, spec, genes, consts, rate, seed=7)
    changed = (genes != before).sum(axis=0).ravel()  # per (gene, position)
    alphabet = np.r_[np.full(spec.head, spec.n_symbols),
                     np.full(spec.tail, spec.n_terminals)]
    p = np.tile(rate * (1 - 1 / alphabet), spec.n_genes)

    def p_value(p_model):
        z2 = (changed - n * p_model) ** 2 / (n * p_model * (1 - p_model))
        return stats.chi2.sf(z2.sum(), df=p_model.size)

    assert p_value(p) > P_MIN
    assert p_value(p * 1.1) < 1e-6  # a rate 10 % off is rejected


def test_gene_transposition_moves_a_uniformly_chosen_gene_and_keeps_the_others_in_order():
    spec = spec_(n_genes=4)
    n = 6000
    genes = np.empty((n, 4, spec.gene_length), dtype=np.int64)
    for g in range(4):  # gene g is all terminal a except its root, function g
        genes[:, g, :] = 4
        genes[:, g, 0] = g
    consts = np.zeros((n, 4, 0))
    apply(ops.gene_transposition, spec, genes, consts, 1.0, seed=8)
    order = genes[:, :, 0]
    moved = order[:, 0]
    counts = np.bincount(moved, minlength=4)
    assert counts[0] == 0  # the first gene has nowhere to move
    assert uniform_p(counts[1:]) > P_MIN
    for g in (1, 2, 3):
        rows = order[moved == g]
        rest = [k for k in range(4) if k != g]
        assert np.all(rows[:, 1:] == rest)  # the genes before it shifted back, in order


def test_one_point_recombination_point_is_uniform():
    spec = spec_()
    n = 8000
    total = spec.n_genes * spec.gene_length
    genes = np.empty((n, spec.n_genes, spec.gene_length), dtype=np.int64)
    genes[0::2] = 4  # parents differ at every position: all a, all b
    genes[1::2] = 5
    consts = np.zeros((n, spec.n_genes, 0))
    apply(ops.one_point_recombination, spec, genes, consts, 1.0, seed=9)
    child = genes[0::2].reshape(n // 2, total)
    point = np.argmax(child == 5, axis=1)
    # downstream of the point the child is all parent 1
    assert np.all(child == np.where(np.arange(total) >= point[:, None], 5, 4))
    counts = np.bincount(point, minlength=total)
    assert counts[0] == 0  # exchanging everything would just swap the parents
    assert uniform_p(counts[1:]) > P_MIN
    assert np.array_equal(genes[1::2].reshape(n // 2, total), np.where(child == 5, 4, 5))


def test_two_point_recombination_points_are_a_uniform_pair():
    spec = spec_(head=3, n_genes=2)  # flat length 2 x 7 = 14: 78 pairs of points in [1, 14)
    n = 2 * 78 * 60
    total = spec.n_genes * spec.gene_length
    genes = np.empty((n, spec.n_genes, spec.gene_length), dtype=np.int64)
    genes[0::2] = 4
    genes[1::2] = 5
    consts = np.zeros((n, spec.n_genes, 0))
    apply(ops.two_point_recombination, spec, genes, consts, 1.0, seed=10)
    child = genes[0::2].reshape(n // 2, total)
    swapped = child == 5
    lo = np.argmax(swapped, axis=1)
    hi = total - np.argmax(swapped[:, ::-1], axis=1)  # one past the last swapped position
    assert np.all(swapped.any(axis=1))
    idx = np.arange(total)
    assert np.all(swapped == ((idx >= lo[:, None]) & (idx < hi[:, None])))  # one stretch
    pairs = {pq: k for k, pq in enumerate(combinations(range(1, total + 1), 2))}
    # hi == total means "to the end": the stretch [lo, total) of a second point at total is
    # never drawn (both points lie in [1, total)), so those cells must stay empty
    counts = np.bincount([pairs[(a, b)] for a, b in zip(lo, hi, strict=True)],
                         minlength=len(pairs))
    drawn = np.array([b < total for a, b in pairs])
    assert counts[~drawn].sum() == 0
    assert uniform_p(counts[drawn]) > P_MIN


def test_inversion_stretch_is_a_uniform_pair_of_head_positions():
    spec = spec_(n_genes=1)
    n = 10 * 400
    genes = np.empty((n, 1, spec.gene_length), dtype=np.int64)
    genes[:, 0, : spec.head] = [0, 1, 2, 3, 4]  # all different: the stretch can be read back
    genes[:, 0, spec.head :] = 5
    before = genes.copy()
    apply(ops.inversion, spec, genes, np.zeros((n, 1, 0)), 1.0, seed=11)
    diff = genes[:, 0] != before[:, 0]
    assert not diff[:, spec.head :].any()
    lo = np.argmax(diff, axis=1)
    hi = spec.gene_length - 1 - np.argmax(diff[:, ::-1], axis=1)
    # reversing [a, b] changes all of it but its middle symbol (odd length)
    for i in range(0, n, 97):
        a, b = lo[i], hi[i]
        assert np.array_equal(genes[i, 0, a : b + 1], before[i, 0, a : b + 1][::-1])
    pairs = {pq: k for k, pq in enumerate(combinations(range(spec.head), 2))}
    counts = np.bincount([pairs[(a, b)] for a, b in zip(lo, hi, strict=True)],
                         minlength=len(pairs))
    assert uniform_p(counts) > P_MIN


def test_is_transposition_site_is_never_the_root_and_uniform_over_the_rest():
    # a one-symbol IS element of terminal b inserted in a head of functions: the first b in
    # the head is the site
    spec = spec_(n_genes=1)
    n = 8000
    genes = np.empty((n, 1, spec.gene_length), dtype=np.int64)
    genes[:, 0, : spec.head] = 0
    genes[:, 0, spec.head :] = 5
    # the element starts anywhere in the 11 coding symbols; only tail starts give a b
    apply(ops.is_transposition, spec, genes, np.zeros((n, 1, 0)), 1.0, seed=12, lengths=(1,))
    head = genes[:, 0, : spec.head]
    has_b = (head == 5).any(axis=1)
    site = np.argmax(head == 5, axis=1)[has_b]
    assert (head == 5).sum(axis=1).max() <= 1
    counts = np.bincount(site, minlength=spec.head)
    assert counts[0] == 0
    assert uniform_p(counts[1:]) > P_MIN
    # P(element from the tail) = 6 / 11
    assert stats.binomtest(int(has_b.sum()), n, 6 / 11).pvalue > P_MIN
