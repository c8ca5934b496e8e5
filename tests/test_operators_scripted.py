"""Every GEP operator on hand-built chromosomes and a scripted stream of uniform numbers.

Each test fixes the uniform numbers the operator consumes, works out by hand what Ferreira
(2001; 2006 for the Dc domain and the random numerical constants) says the operator must do
with the positions those numbers pick, and compares the whole population, symbol by symbol.

How the operators turn uniform numbers into choices (the contract of
:mod:`gepwb.engine.operators`, written here so the derivations can be followed):

- ``int(u, n)`` = floor(u * n): a uniform integer in [0, n);
- ``two(lo, hi)``: a = lo + floor(u1 (hi - lo)), b = lo + floor(u2 (hi - lo - 1)), b += 1 when
  b >= a, then sorted: two different integers in [lo, hi);
- "individual i undergoes the operator" is ``u < rate`` (one number per individual, or per
  pair (2k, 2k+1) for recombination);
- per-position operators (point, Dc and constant mutation) visit the positions in flat order
  (individual, gene, position) and jump from hit to hit by a geometric gap
  floor(ln(1 - u) / ln(1 - rate)); at rate 1 there is no gap draw: every position is hit and
  consumes exactly one number, for its new value.

The alphabet of the specs below (functions +, -, *, / of arity 2; terminals a, b; ``?`` the
constant placeholder when constants are on):  + = 0, - = 1, * = 2, / = 3, a = 4, b = 5, ? = 6.
Head h = 5, so the tail is t = h (n_max - 1) + 1 = 6 and the coding region 11 symbols; with
constants the Dc domain has t = 6 positions more.
"""

from __future__ import annotations

import numpy as np
import pytest

from gepwb.engine import operators as ops
from gepwb.engine.genome import GenomeSpec

SYM = {"+": 0, "-": 1, "*": 2, "/": 3, "a": 4, "b": 5, "?": 6}


def spec_(n_genes: int = 2, n_constants: int = 0) -> GenomeSpec:
    return GenomeSpec.build(head=5, n_genes=n_genes, feature_names=["a", "b"],
                            functions="+,-,*,/", n_constants=n_constants,
                            constant_range=(-10.0, 10.0))


def gene(text: str) -> list[int]:
    """'+*-ab.babaab.012012' -> symbols (head.tail[.dc]; Dc digits are constant indices)."""
    parts = text.split(".")
    out = [SYM[c] for c in parts[0] + parts[1]]
    if len(parts) == 3:
        out += [int(c) for c in parts[2]]
    return out


def pop(*chromosomes: list[str]) -> np.ndarray:
    return np.array([[gene(g) for g in chrom] for chrom in chromosomes], dtype=np.int64)


def scripted(values: list[float]) -> ops.UniformStream:
    """A UniformStream that hands out exactly ``values``, in order."""
    stream = ops.UniformStream(np.random.default_rng(0), 0)
    stream.u = np.asarray(values, dtype=float)
    stream.pos = np.zeros(1, dtype=np.int64)
    return stream


def gap_u(k: int, rate: float) -> float:
    """The uniform number whose geometric gap skips exactly ``k`` positions: the middle of
    [1 - (1 - rate)^k, 1 - (1 - rate)^(k + 1))."""
    return 1.0 - (1.0 - rate) ** (k + 0.5)


def run(op, spec, genes, consts, values, rate, **kw):
    stream = scripted(values)
    changed = np.zeros(genes.shape[0], dtype=bool)
    op(spec, genes, consts, stream, changed, rate, **kw)
    # the operator consumed exactly the scripted numbers: no more (the stream would wrap
    # around) and no fewer
    assert int(stream.pos[0]) == len(values)
    assert spec.is_legal(genes)
    return changed


def no_consts(genes: np.ndarray) -> np.ndarray:
    return np.zeros((genes.shape[0], genes.shape[1], 0))


# ----------------------------------------------------------------------------- mutation


def test_point_mutation_at_rate_one_rewrites_every_position_from_its_alphabet():
    spec = spec_(n_genes=1)
    genes = pop(["+*-ab.babaab"])
    # rate 1: every position is hit, one number each. Head positions draw from all six
    # symbols (Ferreira 2001, 3.3.1: "in the head, any symbol can change into another, function
    # or terminal"): floor(6 u).  Tail positions draw only terminals: 4 + floor(2 u).
    values = [0.05,   # head 0: floor(0.3) = 0 -> +
              0.95,   # head 1: floor(5.7) = 5 -> b   (a function becomes a terminal)
              0.40,   # head 2: floor(2.4) = 2 -> *
              0.55,   # head 3: floor(3.3) = 3 -> /   (a terminal becomes a function)
              0.70,   # head 4: floor(4.2) = 4 -> a
              0.10, 0.90, 0.49, 0.51, 0.00, 0.99]  # tail: a b a b a b
    changed = run(ops.point_mutation, spec, genes, no_consts(genes), values, 1.0)
    assert genes.tolist() == pop(["+b*/a.ababab"]).tolist()
    assert changed.tolist() == [True]


def test_point_mutation_jumps_by_geometric_gaps_across_genes_and_individuals():
    spec = spec_(n_genes=2)
    genes = pop(["+*-ab.babaab", "/a+b*.aabbab"], ["-----.aaaaaa", "*****.bbbbbb"])
    before = genes.copy()
    rate = 0.5
    # flat positions: individual i, gene g, position p is k = 22 i + 11 g + p
    values = [gap_u(2, rate), 0.30,   # k = 2: ind 0 gene 0 head 2; floor(6 * 0.3) = 1 -> -
              gap_u(5, rate), 0.60,   # k = 2 + 1 + 5 = 8: gene 0 tail (p 8): 4 + 1 -> b
              gap_u(6, rate), 0.99,   # k = 15: ind 0 gene 1 p 4 (head): floor(5.94) = 5 -> b
              gap_u(10, rate), 0.01,  # k = 26: ind 1 gene 0 p 4 (head): 0 -> +
              gap_u(30, rate)]        # k = 57 >= 44 positions: done
    changed = run(ops.point_mutation, spec, genes, no_consts(genes), values, rate)
    want = before.copy()
    want[0, 0, 2] = SYM["-"]
    want[0, 0, 8] = SYM["b"]
    want[0, 1, 4] = SYM["b"]
    want[1, 0, 4] = SYM["+"]
    assert genes.tolist() == want.tolist()
    assert changed.tolist() == [True, True]


def test_dc_mutation_draws_constant_indices_and_leaves_head_and_tail():
    spec = spec_(n_genes=1, n_constants=3)
    genes = pop(["+?-a?.?a?bab.000000"])
    consts = np.array([[[1.0, 2.0, 3.0]]])
    # rate 1: the six Dc positions each get floor(3 u), a constant index
    values = [0.0, 0.34, 0.67, 0.99, 0.5, 0.2]
    changed = run(ops.dc_mutation, spec, genes, consts, values, 1.0)
    assert genes.tolist() == pop(["+?-a?.?a?bab.012210"]).tolist()
    assert consts.tolist() == [[[1.0, 2.0, 3.0]]]
    assert changed.tolist() == [True]


def test_constant_mutation_redraws_constants_uniformly_in_the_range():
    spec = spec_(n_genes=2, n_constants=2)
    genes = pop(["+?-a?.?a?bab.010101", "?????.??????.111111"])
    consts = np.array([[[1.0, 2.0], [3.0, 4.0]]])
    rate = 0.5
    # flat constant index k = 2 g + c; the new value is lo + (hi - lo) u = -10 + 20 u
    values = [gap_u(1, rate), 0.75,   # k = 1: gene 0 constant 1 -> -10 + 15 = 5
              gap_u(1, rate), 0.10,   # k = 3: gene 1 constant 1 -> -10 + 2 = -8
              gap_u(30, rate)]
    g0 = genes.copy()
    changed = run(ops.constant_mutation, spec, genes, consts, values, rate)
    assert consts == pytest.approx(np.array([[[1.0, 5.0], [3.0, -8.0]]]))
    assert np.array_equal(genes, g0)
    assert changed.tolist() == [True]


# ----------------------------------------------------------------------------- inversion


def test_inversion_reverses_the_chosen_head_stretch():
    spec = spec_(n_genes=2)
    p0, p1 = ["+*-ab.babaab", "/a+b*.aabbab"], ["-+*/a.aaaaaa", "*****.bbbbbb"]
    genes = pop(p0, p1)
    # Ferreira (2006): inversion picks a gene, a start and an end in its head, and reverses
    # the stretch between them; the tail is never touched.
    values = [0.9,         # individual 0: 0.9 >= rate 0.5, no inversion
              0.2,         # individual 1: inverts
              0.3,         # gene floor(2 * 0.3) = 0: "-+*/a"
              0.5, 0.1]    # two(0, 5): a = floor(2.5) = 2, b = floor(0.4) = 0 -> [0, 2]
    changed = run(ops.inversion, spec, genes, no_consts(genes), values, 0.5)
    # "-+*" reversed: "*+-/a"
    assert genes.tolist() == pop(p0, ["*+-/a.aaaaaa", p1[1]]).tolist()
    assert changed.tolist() == [False, True]
    genes = pop(p0, p1)
    values = [0.0,          # individual 0 inverts
              0.7,          # gene 1: "/a+b*"
              0.25, 0.80,   # a = floor(1.25) = 1, b = floor(3.2) = 3 >= a -> 4: stretch [1, 4]
              0.99]         # individual 1: no
    changed = run(ops.inversion, spec, genes, no_consts(genes), values, 0.5)
    # "/a+b*" with positions 1..4 reversed: "/" + reverse("a+b*") = "/*b+a"
    assert genes.tolist() == pop([p0[0], "/*b+a.aabbab"], p1).tolist()
    assert changed.tolist() == [True, False]


def test_dc_inversion_reverses_a_stretch_of_the_dc_domain_only():
    spec = spec_(n_genes=1, n_constants=3)
    consts = np.array([[[1.0, 2.0, 3.0]]])
    genes = pop(["+?-a?.?a?bab.001122"])
    values = [0.0,         # undergoes
              0.0,         # gene 0
              0.0, 0.99]   # two(0, 6): a = 0, b = floor(4.95) = 4 >= 0 -> 5: the whole Dc
    run(ops.dc_inversion, spec, genes, consts, values, 1.0)
    assert genes.tolist() == pop(["+?-a?.?a?bab.221100"]).tolist()
    genes = pop(["+?-a?.?a?bab.001122"])
    values = [0.0, 0.0, 0.2, 0.7]  # a = floor(1.2) = 1, b = floor(3.5) = 3 >= 1 -> 4: [1, 4]
    run(ops.dc_inversion, spec, genes, consts, values, 1.0)
    # 0 [0 1 1 2] 2 -> 0 2 1 1 0 2; head and tail untouched, constants untouched
    assert genes.tolist() == pop(["+?-a?.?a?bab.021102"]).tolist()
    assert consts.tolist() == [[[1.0, 2.0, 3.0]]]


# ----------------------------------------------------------------------------- transposition


def test_is_transposition_copies_a_stretch_into_the_head_after_the_root():
    spec = spec_(n_genes=2)
    genes = pop(["+*-ab.babaab", "/a+b*.aabbab"])
    # Ferreira (2001), 3.3.2: an IS element (any stretch of the genome) is copied into the head
    # of a gene at any position but the root; the head keeps its length, so as many symbols
    # as were inserted drop out at the head's end. The tail is never touched.
    values = [0.0,            # undergoes
              0.9,            # length = lengths[floor(2.7)] = lengths[2] = 3
              0.2,            # source gene floor(0.4) = 0
              2.5 / 11,       # start floor(2.5) = 2 of the 11 coding symbols: "-ab"
              0.7,            # target gene floor(1.4) = 1
              0.3]            # target site 1 + floor(4 * 0.3) = 2
    changed = run(ops.is_transposition, spec, genes, no_consts(genes), values, 1.0,
                  lengths=(1, 2, 3))
    # gene 1 head "/a+b*": "/a" + "-ab" + "+b*" -> first 5: "/a-ab"
    assert genes.tolist() == pop(["+*-ab.babaab", "/a-ab.aabbab"]).tolist()
    assert changed.tolist() == [True]


def test_is_transposition_truncates_at_the_head_end_and_may_copy_from_the_tail():
    spec = spec_(n_genes=1)
    genes = pop(["+*-ab.babaab"])
    values = [0.0, 0.5,       # length lengths[1] = 2
              0.0,            # source gene 0
              6.5 / 11,       # start 6: the tail's second and third symbols, "ab"
              0.0,            # target gene 0
              0.99]           # site 1 + floor(3.96) = 4: only one symbol fits before the end
    run(ops.is_transposition, spec, genes, no_consts(genes), values, 1.0, lengths=(1, 2))
    # "+*-a" + "a" (the element's "b" falls past the head's end) -> "+*-aa"
    assert genes.tolist() == pop(["+*-aa.babaab"]).tolist()
    values = [0.0, 0.5, 0.0, 7.5 / 11, 0.0, 0.0]  # element "ba" (positions 7, 8) at site 1
    run(ops.is_transposition, spec, genes, no_consts(genes), values, 1.0, lengths=(1, 2))
    # "+" + "ba" + "*-" (the head's last two, "aa", drop out) -> "+ba*-"
    assert genes.tolist() == pop(["+ba*-.babaab"]).tolist()


def test_ris_transposition_inserts_at_the_root_from_the_first_function_downstream():
    spec = spec_(n_genes=2)
    genes = pop(["+*-ab.babaab", "/a+b*.aabbab"])
    # Ferreira (2001), 3.3.2: RIS scans the head downstream of a random point for a function;
    # the stretch starting there becomes the gene's new root (inserted at position 0), and
    # the head's end drops out to keep its length.
    values = [0.0,     # undergoes
              0.6,     # gene floor(1.2) = 1: "/a+b*"
              0.3,     # start floor(1.5) = 1: "a" is a terminal, the first function
                       # downstream is "+" at position 2
              0.5]     # length lengths[1] = 2: element "+b"
    changed = run(ops.ris_transposition, spec, genes, no_consts(genes), values, 1.0,
                  lengths=(1, 2, 3))
    # "+b" + "/a+b*" -> first 5: "+b/a+"
    assert genes.tolist() == pop(["+*-ab.babaab", "+b/a+.aabbab"]).tolist()
    assert changed.tolist() == [True]


def test_ris_transposition_element_may_run_into_the_tail():
    spec = spec_(n_genes=1)
    genes = pop(["ab*ab.babaab"])
    values = [0.0, 0.0,
              0.5,     # start floor(2.5) = 2: "*"
              0.9]     # length 3: "*ab"
    run(ops.ris_transposition, spec, genes, no_consts(genes), values, 1.0, lengths=(1, 2, 3))
    # "*ab" + "ab*ab" -> "*abab"
    assert genes.tolist() == pop(["*abab.babaab"]).tolist()
    genes = pop(["abab*.babaab"])
    values = [0.0, 0.0, 0.99, 0.9]  # start 4: "*", element "*" + tail "ba"
    run(ops.ris_transposition, spec, genes, no_consts(genes), values, 1.0, lengths=(1, 2, 3))
    assert genes.tolist() == pop(["*baab.babaab"]).tolist()


def test_ris_transposition_without_a_function_downstream_does_nothing():
    spec = spec_(n_genes=1)
    genes = pop(["+abab.babaab"])
    values = [0.0, 0.0, 0.3, 0.5]  # start 1: only terminals from there to the head's end
    changed = run(ops.ris_transposition, spec, genes, no_consts(genes), values, 1.0,
                  lengths=(1, 2, 3))
    assert genes.tolist() == pop(["+abab.babaab"]).tolist()
    assert changed.tolist() == [False]


def test_gene_transposition_moves_a_gene_to_the_front_and_shifts_the_others():
    spec = spec_(n_genes=3, n_constants=2)
    A, B, C = "+?-a?.?a?bab.010101", "/a+b*.aabbab.111111", "*??ab.??????.000000"
    genes = pop([A, B, C])
    consts = np.array([[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]])
    # Ferreira (2001), 3.3.2: the transposon is an entire gene, moved to the beginning of the
    # chromosome and deleted at its place of origin, so genes A B C with C transposed become
    # C A B (not C B A, a swap). The gene's constants travel with it (Ferreira 2006).
    values = [0.0,     # undergoes
              0.9]     # gene 1 + floor(2 * 0.9) = 2 (never gene 0, already at the front)
    changed = run(ops.gene_transposition, spec, genes, consts, values, 1.0)
    assert genes.tolist() == pop([C, A, B]).tolist()
    assert consts.tolist() == [[[5.0, 6.0], [1.0, 2.0], [3.0, 4.0]]]
    assert changed.tolist() == [True]


def test_dc_transposition_moves_a_stretch_within_the_dc_domain():
    spec = spec_(n_genes=2, n_constants=3)
    genes = pop(["+?-a?.?a?bab.012012", "/a+b*.aabbab.000111"])
    consts = np.zeros((1, 2, 3))
    # Ferreira (2006): Dc-specific transposition, an IS element of the Dc copied to a site
    # of the same Dc, which keeps its length (the Dc's last symbols drop out).
    values = [0.0,
              0.6,        # gene 1: Dc 0 0 0 1 1 1
              0.9,        # length lengths[2] = 3
              3.5 / 6,    # start 3: element "111"
              1.5 / 6]    # site 1
    run(ops.dc_transposition, spec, genes, consts, values, 1.0, lengths=(1, 2, 3))
    # 0 + 111 + 00111 -> first 6: 0 1 1 1 0 0
    assert genes.tolist() == pop(["+?-a?.?a?bab.012012", "/a+b*.aabbab.011100"]).tolist()


# ----------------------------------------------------------------------------- recombination


def test_one_point_recombination_exchanges_everything_after_the_point():
    spec = spec_(n_genes=2, n_constants=2)
    p0 = ["+?-a?.?a?bab.010101", "/a+b*.aabbab.111111"]
    p1 = ["*****.bbbbbb.000000", "-----.aaaaaa.101010"]
    genes = pop(p0, p1)
    consts = np.array([[[1.0, 2.0], [3.0, 4.0]], [[5.0, 6.0], [7.0, 8.0]]])
    # Ferreira (2001), 3.3.3: the parents are cut at the same point and exchange the
    # material downstream of it. Flat length 2 x 17 = 34; point = 1 + floor(33 u).
    values = [0.0,          # the pair (0, 1) recombines
              8.5 / 33]     # point 1 + 8 = 9: inside gene 0's tail (positions 9, 10 of the
                            # tail and gene 0's Dc, then all of gene 1)
    changed = run(ops.one_point_recombination, spec, genes, consts, values, 1.0)
    c0 = "+?-a?.?a?b" + "bb.000000"
    c1 = "*****.bbbb" + "ab.010101"
    assert genes.tolist() == pop([c0, p1[1]], [c1, p0[1]]).tolist()
    # gene 1 lies wholly downstream: its constants go with it; gene 0 keeps its own
    assert consts.tolist() == [[[1.0, 2.0], [7.0, 8.0]], [[5.0, 6.0], [3.0, 4.0]]]
    assert changed.tolist() == [True, True]


def test_two_point_recombination_exchanges_the_stretch_between_the_points():
    spec = spec_(n_genes=2)
    p0 = ["+*-ab.babaab", "/a+b*.aabbab"]
    p1 = ["-----.aaaaaa", "*****.bbbbbb"]
    third = ["//+//.abbbba", "+-*/a.bbbbbb"]
    genes = pop(p0, p1, third)
    # flat length 22; two(1, 22): a = 1 + floor(21 u1), b = 1 + floor(20 u2), b += 1 if b >= a
    values = [0.0,          # pair (0, 1); individual 2 has no partner and is left alone
              13.5 / 21,    # a = 1 + 13 = 14 (gene 1, position 3)
              3.5 / 20]     # b = 1 + 3 = 4 < 14: points 4 and 14, exchange [4, 14)
    changed = run(ops.two_point_recombination, spec, genes, no_consts(genes), values, 1.0)
    # positions 4..10 of gene 0 and 0..2 of gene 1 are exchanged
    want0 = ["+*-a" + "-.aaaaaa", "***" + "b*.aabbab"]
    want1 = ["----" + "b.babaab", "/a+" + "**.bbbbbb"]
    assert genes.tolist() == pop(want0, want1, third).tolist()
    assert changed.tolist() == [True, True, False]


def test_gene_recombination_exchanges_one_whole_gene_with_its_constants():
    spec = spec_(n_genes=3, n_constants=1)
    p0 = ["+?-a?.?a?bab.000000", "/a+b*.aabbab.000000", "*??ab.??????.000000"]
    p1 = ["-----.aaaaaa.000000", "*****.bbbbbb.000000", "+-*/?.?b?b?b.000000"]
    genes = pop(p0, p1, p1, p0)
    consts = np.array([[[1.0], [2.0], [3.0]], [[4.0], [5.0], [6.0]],
                       [[4.0], [5.0], [6.0]], [[1.0], [2.0], [3.0]]])
    # Ferreira (2001), 3.3.3: two chromosomes exchange one entire gene, at the same place
    values = [0.0, 0.5,     # pair (0, 1): gene floor(1.5) = 1
              0.4,          # pair (2, 3): 0.4 >= rate 0.3, nothing
              ]
    changed = run(ops.gene_recombination, spec, genes, consts, values, 0.3)
    assert genes.tolist() == pop([p0[0], p1[1], p0[2]], [p1[0], p0[1], p1[2]], p1, p0).tolist()
    assert consts[:, :, 0].tolist() == [[1.0, 5.0, 3.0], [4.0, 2.0, 6.0],
                                        [4.0, 5.0, 6.0], [1.0, 2.0, 3.0]]
    assert changed.tolist() == [True, True, False, False]
