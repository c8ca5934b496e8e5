"""Every GEP operator keeps every gene legal, and does what Ferreira (2001) defines."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gepwb.engine import operators as ops
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.jit import HAVE_NUMBA

FUNCTION_SETS = ["+,-,*,/", "+,*,sqrt", "sin,cos,exp", "+,-,*,/,pow,exp,ln,log10,sqrt,sq,cube,inv"]

ALL_OPS = [
    (ops.point_mutation, False), (ops.dc_mutation, False), (ops.constant_mutation, False),
    (ops.inversion, False), (ops.dc_inversion, False), (ops.is_transposition, True),
    (ops.ris_transposition, True), (ops.gene_transposition, False),
    (ops.dc_transposition, True), (ops.one_point_recombination, False),
    (ops.two_point_recombination, False), (ops.gene_recombination, False),
]


@st.composite
def population(draw):
    spec = GenomeSpec.build(
        head=draw(st.integers(1, 12)),
        n_genes=draw(st.integers(1, 4)),
        feature_names=[f"x{i}" for i in range(draw(st.integers(1, 4)))],
        functions=draw(st.sampled_from(FUNCTION_SETS)),
        n_constants=draw(st.sampled_from([0, 1, 5, 10])),
    )
    seed = draw(st.integers(0, 2**32 - 1))
    size = draw(st.integers(2, 12))
    rng = np.random.default_rng(seed)
    genes, consts = spec.random_population(rng, size)
    return spec, genes, consts, rng


def apply(op, with_lengths, spec, genes, consts, rng, rate):
    stream = ops.UniformStream(rng, ops.UniformStream.bound(spec, genes.shape[0]))
    changed = np.zeros(genes.shape[0], dtype=bool)
    if with_lengths:
        op(spec, genes, consts, stream, changed, rate, lengths=(1, 2, 3))
    else:
        op(spec, genes, consts, stream, changed, rate)
    assert stream.pos[0] <= stream.u.size, "the uniform stream ran out"
    return changed


@settings(max_examples=60, deadline=None)
@given(population(), st.sampled_from([0.05, 0.5, 1.0]))
def test_every_operator_keeps_genes_legal(pop, rate):
    spec, genes, consts, rng = pop
    assert spec.is_legal(genes)
    for op, with_lengths in ALL_OPS:
        before = genes.copy(), consts.copy()
        changed = apply(op, with_lengths, spec, genes, consts, rng, rate)
        assert spec.is_legal(genes), op.__name__
        # individuals not marked as changed are untouched
        same = np.all(genes == before[0], axis=(1, 2)) & np.all(consts == before[1], axis=(1, 2))
        assert np.all(same | changed), op.__name__


def _spec(**kw):
    base = dict(head=6, n_genes=3, feature_names=["a", "b"], functions="+,-,*,/", n_constants=5)
    base.update(kw)
    return GenomeSpec.build(**base)


def test_zero_rate_changes_nothing():
    spec = _spec()
    rng = np.random.default_rng(3)
    genes, consts = spec.random_population(rng, 10)
    g0, c0 = genes.copy(), consts.copy()
    for op, lengths in ALL_OPS:
        assert not apply(op, lengths, spec, genes, consts, rng, 0.0).any()
    assert np.array_equal(genes, g0) and np.array_equal(consts, c0)


def test_is_transposition_never_touches_root_and_keeps_tail():
    spec = _spec()
    rng = np.random.default_rng(5)
    genes, consts = spec.random_population(rng, 40)
    g0 = genes.copy()
    apply(ops.is_transposition, True, spec, genes, consts, rng, 1.0)
    assert np.array_equal(genes[:, :, 0], g0[:, :, 0])
    assert np.array_equal(genes[:, :, spec.head :], g0[:, :, spec.head :])


def test_ris_transposition_puts_a_function_at_the_root():
    spec = _spec()
    rng = np.random.default_rng(6)
    genes, consts = spec.random_population(rng, 40)
    g0 = genes.copy()
    changed = apply(ops.ris_transposition, True, spec, genes, consts, rng, 1.0)
    assert changed.sum() > 20
    h = spec.head
    for i, k in zip(*np.nonzero(np.any(genes != g0, axis=2)), strict=True):
        assert changed[i]
        new, old = genes[i, k], g0[i, k]
        # the new head is an RIS element (a stretch of the old coding region that starts with
        # a function in the head) followed by the old head, cut to the head's length
        assert new[0] < spec.n_functions
        assert any(old[s] < spec.n_functions and np.array_equal(
            new[:h], np.r_[old[s : s + n], old[:h]][:h]) for s in range(h) for n in (1, 2, 3))
        assert np.array_equal(new[h:], old[h:])
    # exactly one gene per changed individual
    assert np.all(np.any(genes != g0, axis=2).sum(axis=1) <= 1)


def test_gene_transposition_permutes_genes_with_their_constants():
    spec = _spec(n_genes=4)
    rng = np.random.default_rng(7)
    genes, consts = spec.random_population(rng, 20)
    g0, c0 = genes.copy(), consts.copy()
    changed = apply(ops.gene_transposition, False, spec, genes, consts, rng, 1.0)
    assert changed.all()
    moved = set()
    for i in range(20):
        # Ferreira's gene transposition: gene g goes to the front, genes 0..g-1 shift back
        order = [g for g in range(1, 4) if np.array_equal(genes[i, 0], g0[i, g])
                 and np.array_equal(consts[i, 0], c0[i, g])]
        assert order, i
        g = order[0]
        rest = [k for k in range(4) if k != g]
        assert np.array_equal(genes[i], g0[i, [g, *rest]])
        assert np.array_equal(consts[i], c0[i, [g, *rest]])
        moved.add(g)
    assert moved == {1, 2, 3}


def test_recombination_conserves_symbols_position_by_position():
    spec = _spec()
    rng = np.random.default_rng(8)
    for op in (ops.one_point_recombination, ops.two_point_recombination,
               ops.gene_recombination):
        genes, consts = spec.random_population(rng, 20)
        g0 = genes.copy()
        changed = apply(op, False, spec, genes, consts, rng, 1.0)
        assert changed.all()
        for i in range(0, 20, 2):
            pair0 = np.sort(g0[i : i + 2], axis=0)
            pair1 = np.sort(genes[i : i + 2], axis=0)
            assert np.array_equal(pair0, pair1), op.__name__
        assert not np.array_equal(genes, g0)


def test_gene_recombination_swaps_whole_genes():
    spec = _spec()
    rng = np.random.default_rng(9)
    genes, consts = spec.random_population(rng, 2)
    g0, c0 = genes.copy(), consts.copy()
    apply(ops.gene_recombination, False, spec, genes, consts, rng, 1.0)
    diff = [k for k in range(spec.n_genes) if not np.array_equal(genes[0, k], g0[0, k])
            or not np.array_equal(consts[0, k], c0[0, k])]
    assert len(diff) <= 1
    for k in diff:
        assert np.array_equal(genes[0, k], g0[1, k]) and np.array_equal(consts[0, k], c0[1, k])


def test_inversion_reverses_a_head_stretch():
    spec = _spec(n_genes=1)
    rng = np.random.default_rng(10)
    genes, consts = spec.random_population(rng, 30)
    g0 = genes.copy()
    apply(ops.inversion, False, spec, genes, consts, rng, 1.0)
    h = spec.head
    for i in range(30):
        # the whole gene is the old one with one stretch [a, b] of the head reversed
        assert any(np.array_equal(genes[i, 0], np.r_[g0[i, 0, :a], g0[i, 0, a : b + 1][::-1],
                                                       g0[i, 0, b + 1 :]])
                   for a in range(h) for b in range(a + 1, h))
    assert np.mean(np.any(genes != g0, axis=(1, 2))) > 0.5  # most heads hold no palindrome


def test_point_mutation_rate_is_per_position():
    spec = _spec(head=10, n_genes=4)
    rng = np.random.default_rng(11)
    genes, consts = spec.random_population(rng, 500)
    g0 = genes.copy()
    apply(ops.point_mutation, False, spec, genes, consts, rng, 0.044)
    coding = slice(0, spec.coding_length)
    frac = np.mean(genes[:, :, coding] != g0[:, :, coding])
    # a mutated position keeps its symbol with probability 1/alphabet: 7 symbols in the head
    # (10 positions), 3 terminals in the tail (11 positions), so the expected changed fraction
    # is 0.044 (10 (1 - 1/7) + 11 (1 - 1/3)) / 21 = 0.0333; 42,000 positions: sd 0.0009
    want = 0.044 * (10 * (1 - 1 / 7) + 11 * (1 - 1 / 3)) / 21
    assert abs(frac - want) < 0.004


@pytest.mark.skipif(not HAVE_NUMBA, reason="without numba both sides are the same Python code")
def test_compiled_and_plain_python_operators_agree():
    spec = _spec()
    for op, lengths in ALL_OPS:
        rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
        ga, ca = spec.random_population(rng_a, 12)
        gb, cb = spec.random_population(rng_b, 12)
        apply(op, lengths, spec, ga, ca, rng_a, 0.7)
        kernels = [getattr(ops, n) for n in dir(ops) if n.startswith("_")
                   and hasattr(getattr(ops, n), "py_func")]
        saved = {k: k for k in kernels}
        import gepwb.engine.operators as mod

        originals = {n: getattr(mod, n) for n in dir(mod) if hasattr(getattr(mod, n), "py_func")}
        try:
            for n, f in originals.items():
                setattr(mod, n, f.py_func)
            apply(op, lengths, spec, gb, cb, rng_b, 0.7)
        finally:
            for n, f in originals.items():
                setattr(mod, n, f)
        assert saved
        assert np.array_equal(ga, gb) and np.array_equal(ca, cb), op.__name__


def test_mutation_hits_every_position_with_the_same_probability():
    # the geometric-gap sampler must be equivalent to a Bernoulli trial per position
    spec = _spec(head=8, n_genes=2, n_constants=4)
    rng = np.random.default_rng(12)
    genes, consts = spec.random_population(rng, 3000)
    g0, c0 = genes.copy(), consts.copy()
    apply(ops.point_mutation, False, spec, genes, consts, rng, 0.1)
    apply(ops.constant_mutation, False, spec, genes, consts, rng, 0.2)
    alphabet_head, alphabet_tail = spec.n_symbols, spec.n_symbols - spec.n_functions
    frac = np.mean(genes[:, :, : spec.coding_length] != g0[:, :, : spec.coding_length], axis=0)
    want = np.r_[np.full(spec.head, 0.1 * (1 - 1 / alphabet_head)),
                 np.full(spec.tail, 0.1 * (1 - 1 / alphabet_tail))]
    assert np.all(np.abs(frac - want) < 0.02)  # 3000 trials: 4 standard deviations ~ 0.02
    cfrac = np.mean(consts != c0, axis=0)
    assert np.all(np.abs(cfrac - 0.2) < 0.03)
