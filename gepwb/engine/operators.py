"""GEP's genetic operators, as defined by Ferreira (2001; 2006 for the Dc domain).

Every operator works in place on a batch of offspring, ``genes`` of shape (P, G, L) and
``consts`` of shape (P, G, C), marks the individuals it changed in ``changed`` (only those are
evaluated again) and keeps every gene legal: heads hold any symbol, tails only terminals, Dc
only constant indices.

Rates: ``point_mutation`` and ``dc_mutation`` are per position and ``constant_mutation`` per
constant; the others are the probability that an individual (or, for recombination, a pair of
consecutive individuals) undergoes the operator once.

Randomness comes from a :class:`UniformStream`, a block of uniform numbers drawn from the run's
``numpy.random.Generator`` once per generation and consumed in order. The kernels are compiled by
numba when it is installed (:mod:`gepwb.engine.jit`) and run as plain Python otherwise; both
consume the stream identically, so results never depend on numba's presence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gepwb.engine.genome import GenomeSpec
from gepwb.engine.jit import jit


class UniformStream:
    """Uniform numbers in [0, 1) handed out in order (``u`` the block, ``pos`` the cursor).

    ``ensure(n)`` draws a fresh block from the generator when fewer than ``n`` numbers are
    left, so the generator is called once every many generations, always at the same points.
    """

    def __init__(self, rng: np.random.Generator, size: int) -> None:
        self.rng = rng
        self.u = rng.random(size) if size else np.zeros(0)
        self.pos = np.zeros(1, dtype=np.int64)

    def ensure(self, n: int, block: int | None = None) -> None:
        if self.u.size - int(self.pos[0]) < n:
            self.u = self.rng.random(max(n, block or n))
            self.pos[0] = 0

    @staticmethod
    def bound(spec: GenomeSpec, n: int) -> int:
        """Enough numbers for one pass of every operator over ``n`` individuals."""
        per_gene = 2 * (spec.gene_length + spec.n_constants)
        return n * (spec.n_genes * per_gene + 48) + 16


@jit
def _u(u: np.ndarray, pos: np.ndarray) -> float:
    k = pos[0]
    pos[0] = k + 1
    return u[k % u.size]


@jit
def _int(u: np.ndarray, pos: np.ndarray, n: int) -> int:
    """Uniform integer in [0, n)."""
    return min(int(_u(u, pos) * n), n - 1)


@jit
def _two(u: np.ndarray, pos: np.ndarray, lo: int, hi: int) -> tuple[int, int]:
    """Two different integers in [lo, hi), sorted; needs hi - lo >= 2."""
    a = lo + _int(u, pos, hi - lo)
    b = lo + _int(u, pos, hi - lo - 1)
    if b >= a:
        b += 1
    return (a, b) if a < b else (b, a)


# ----------------------------------------------------------------------------- mutation
# Per-position mutation is a Bernoulli(rate) trial at every position. Instead of one uniform
# number per position, the gap to the next hit is drawn from its geometric law
# (floor(ln U / ln(1 - rate))): the same distribution, with one number per hit.


@jit
def _gap(u: np.ndarray, pos: np.ndarray, rate: float) -> int:
    """Positions skipped before the next hit of a Bernoulli(rate) sequence."""
    if rate >= 1.0:
        return 0
    x = 1.0 - _u(u, pos)  # in (0, 1]
    g = math.log(x) / math.log1p(-rate)
    return int(g) if g < 4.0e18 else 4_000_000_000_000_000_000


@jit
def _point_mutation(genes, changed, u, pos, rate, head, coding, n_func, n_sym):
    P, G = genes.shape[0], genes.shape[1]
    total = P * G * coding
    k = _gap(u, pos, rate)
    while k < total:
        i, rest = k // (G * coding), k % (G * coding)
        g, p = rest // coding, rest % coding
        if p < head:
            genes[i, g, p] = _int(u, pos, n_sym)
        else:
            genes[i, g, p] = n_func + _int(u, pos, n_sym - n_func)
        changed[i] = True
        k += 1 + _gap(u, pos, rate)


@jit
def _dc_mutation(genes, changed, u, pos, rate, coding, dc, n_const):
    P, G = genes.shape[0], genes.shape[1]
    total = P * G * dc
    k = _gap(u, pos, rate)
    while k < total:
        i, rest = k // (G * dc), k % (G * dc)
        g, p = rest // dc, rest % dc
        genes[i, g, coding + p] = _int(u, pos, n_const)
        changed[i] = True
        k += 1 + _gap(u, pos, rate)


@jit
def _constant_mutation(consts, changed, u, pos, rate, lo, hi):
    P, G, C = consts.shape
    total = P * G * C
    k = _gap(u, pos, rate)
    while k < total:
        i, rest = k // (G * C), k % (G * C)
        consts[i, rest // C, rest % C] = lo + (hi - lo) * _u(u, pos)
        changed[i] = True
        k += 1 + _gap(u, pos, rate)


# ----------------------------------------------------------------------------- inversion


@jit
def _inversion(genes, changed, u, pos, rate, start, length):
    """Reverse a random stretch of positions [start, start + length) of one random gene."""
    P, G = genes.shape[0], genes.shape[1]
    for i in range(P):
        if _u(u, pos) < rate:
            g = _int(u, pos, G)
            a, b = _two(u, pos, 0, length)
            a += start
            b += start
            while a < b:
                t = genes[i, g, a]
                genes[i, g, a] = genes[i, g, b]
                genes[i, g, b] = t
                a += 1
                b -= 1
            changed[i] = True


# ----------------------------------------------------------------------------- transposition


@jit
def _insert(gene, start, end, at, element, k):
    """Insert element[:k] at ``at`` of the region [start, end); the region keeps its length
    (its last symbols drop out)."""
    k = min(k, end - at)
    for p in range(end - 1, at + k - 1, -1):
        gene[p] = gene[p - k]
    for j in range(k):
        gene[at + j] = element[j]


@jit
def _is_transposition(genes, changed, u, pos, rate, lengths, head, coding):
    P, G = genes.shape[0], genes.shape[1]
    element = np.empty(lengths.max(), dtype=genes.dtype)
    for i in range(P):
        if _u(u, pos) < rate:
            length = lengths[_int(u, pos, lengths.size)]
            src = _int(u, pos, G)
            s = _int(u, pos, coding)
            k = min(length, coding - s)
            for j in range(k):
                element[j] = genes[i, src, s + j]
            dst = _int(u, pos, G)
            at = 1 + _int(u, pos, head - 1)
            _insert(genes[i, dst], 0, head, at, element, k)
            changed[i] = True


@jit
def _ris_transposition(genes, changed, u, pos, rate, lengths, head, coding, n_func):
    P, G = genes.shape[0], genes.shape[1]
    element = np.empty(lengths.max(), dtype=genes.dtype)
    for i in range(P):
        if _u(u, pos) < rate:
            g = _int(u, pos, G)
            start = _int(u, pos, head)
            length = lengths[_int(u, pos, lengths.size)]
            s = -1
            for p in range(start, head):
                if genes[i, g, p] < n_func:
                    s = p
                    break
            if s < 0:
                continue
            k = min(length, coding - s)
            for j in range(k):
                element[j] = genes[i, g, s + j]
            _insert(genes[i, g], 0, head, 0, element, k)
            changed[i] = True


@jit
def _dc_transposition(genes, changed, u, pos, rate, lengths, coding, dc):
    P, G = genes.shape[0], genes.shape[1]
    element = np.empty(lengths.max(), dtype=genes.dtype)
    for i in range(P):
        if _u(u, pos) < rate:
            g = _int(u, pos, G)
            length = lengths[_int(u, pos, lengths.size)]
            s = _int(u, pos, dc)
            k = min(length, dc - s)
            for j in range(k):
                element[j] = genes[i, g, coding + s + j]
            at = _int(u, pos, dc)
            _insert(genes[i, g], coding, coding + dc, coding + at, element, k)
            changed[i] = True


@jit
def _gene_transposition(genes, consts, changed, u, pos, rate):
    """A gene (with its constants) moves to the front; the genes before it shift back."""
    P, G = genes.shape[0], genes.shape[1]
    for i in range(P):
        if _u(u, pos) < rate:
            g = 1 + _int(u, pos, G - 1)
            moving = genes[i, g].copy()
            moving_c = consts[i, g].copy()
            for h in range(g, 0, -1):
                genes[i, h] = genes[i, h - 1]
                consts[i, h] = consts[i, h - 1]
            genes[i, 0] = moving
            consts[i, 0] = moving_c
            changed[i] = True


# ----------------------------------------------------------------------------- recombination


@jit
def _swap(genes, consts, i, j, lo, hi, gene_length):
    """Swap flat positions [lo, hi) between chromosomes i and j, and the constant arrays of
    the genes lying wholly inside that stretch."""
    for p in range(lo, hi):
        g, q = p // gene_length, p % gene_length
        t = genes[i, g, q]
        genes[i, g, q] = genes[j, g, q]
        genes[j, g, q] = t
    g_lo = (lo + gene_length - 1) // gene_length
    g_hi = hi // gene_length
    for g in range(g_lo, g_hi):
        for k in range(consts.shape[2]):
            t = consts[i, g, k]
            consts[i, g, k] = consts[j, g, k]
            consts[j, g, k] = t


@jit
def _recombination(genes, consts, changed, u, pos, rate, kind, gene_length):
    """Pairs (2k, 2k+1) recombine with probability ``rate``. kind 1: one-point, 2: two-point,
    3: gene recombination (one whole gene exchanged at the same position)."""
    P, G = genes.shape[0], genes.shape[1]
    total = G * gene_length
    for i in range(0, P - 1, 2):
        if _u(u, pos) < rate:
            if kind == 1:
                point = 1 + _int(u, pos, total - 1)
                _swap(genes, consts, i, i + 1, point, total, gene_length)
            elif kind == 2:
                lo, hi = _two(u, pos, 1, total)
                _swap(genes, consts, i, i + 1, lo, hi, gene_length)
            else:
                g = _int(u, pos, G)
                _swap(genes, consts, i, i + 1, g * gene_length, (g + 1) * gene_length,
                      gene_length)
            changed[i] = True
            changed[i + 1] = True


# ----------------------------------------------------------------------------- public API
# Each takes (spec, genes, consts, stream, changed, rate[, lengths]) and works in place.


def point_mutation(spec: GenomeSpec, genes, consts, stream: UniformStream, changed,
                   rate: float) -> None:
    """Each head/tail position mutates with probability ``rate``: a head position to any
    symbol, a tail position to a terminal (Ferreira 2001, §3.3.1)."""
    if rate > 0:
        _point_mutation(genes, changed, stream.u, stream.pos, rate, spec.head,
                        spec.coding_length, spec.n_functions, spec.n_symbols)


def dc_mutation(spec, genes, consts, stream, changed, rate: float) -> None:
    """Each Dc position mutates with probability ``rate`` to another constant index."""
    if rate > 0 and spec.dc:
        _dc_mutation(genes, changed, stream.u, stream.pos, rate, spec.coding_length, spec.dc,
                     spec.n_constants)


def constant_mutation(spec, genes, consts, stream, changed, rate: float) -> None:
    """Each random numerical constant is replaced by a new random value with probability
    ``rate`` (Ferreira 2006, mutation of the arrays of RNCs)."""
    if rate > 0 and spec.uses_constants:
        lo, hi = spec.constant_range
        _constant_mutation(consts, changed, stream.u, stream.pos, rate, float(lo), float(hi))


def inversion(spec, genes, consts, stream, changed, rate: float) -> None:
    """Reverse a random stretch of the head of one random gene (Ferreira 2006)."""
    if rate > 0 and spec.head >= 2:
        _inversion(genes, changed, stream.u, stream.pos, rate, 0, spec.head)


def dc_inversion(spec, genes, consts, stream, changed, rate: float) -> None:
    """Reverse a random stretch of the Dc domain of one random gene (Ferreira 2006)."""
    if rate > 0 and spec.dc >= 2:
        _inversion(genes, changed, stream.u, stream.pos, rate, spec.coding_length, spec.dc)


def is_transposition(spec, genes, consts, stream, changed, rate: float,
                     lengths: Sequence[int] = (1, 2, 3)) -> None:
    """IS transposition: a short stretch copied from the coding part of any gene is inserted
    in the head of a random gene, anywhere but the root; the head's end drops out to keep its
    length (Ferreira 2001, §3.3.2)."""
    if rate > 0 and spec.head >= 2:
        _is_transposition(genes, changed, stream.u, stream.pos, rate,
                          np.asarray(lengths, dtype=np.int64), spec.head, spec.coding_length)


def ris_transposition(spec, genes, consts, stream, changed, rate: float,
                      lengths: Sequence[int] = (1, 2, 3)) -> None:
    """RIS transposition: from a random head position, the first function downstream starts
    a stretch that is inserted at the root of the same gene (Ferreira 2001, §3.3.2)."""
    if rate > 0:
        _ris_transposition(genes, changed, stream.u, stream.pos, rate,
                           np.asarray(lengths, dtype=np.int64), spec.head, spec.coding_length,
                           spec.n_functions)


def dc_transposition(spec, genes, consts, stream, changed, rate: float,
                     lengths: Sequence[int] = (1, 2, 3)) -> None:
    """Dc-specific IS transposition within one gene's Dc, which keeps its length."""
    if rate > 0 and spec.dc >= 2:
        _dc_transposition(genes, changed, stream.u, stream.pos, rate,
                          np.asarray(lengths, dtype=np.int64), spec.coding_length, spec.dc)


def gene_transposition(spec, genes, consts, stream, changed, rate: float) -> None:
    """A whole gene (with its constants) moves to the start of the chromosome and is deleted
    at its origin (Ferreira 2001, §3.3.2)."""
    if rate > 0 and spec.n_genes >= 2:
        _gene_transposition(genes, consts, changed, stream.u, stream.pos, rate)


def one_point_recombination(spec, genes, consts, stream, changed, rate: float) -> None:
    """Two parents exchange everything after one random point (Ferreira 2001, §3.3.3)."""
    if rate > 0:
        _recombination(genes, consts, changed, stream.u, stream.pos, rate, 1, spec.gene_length)


def two_point_recombination(spec, genes, consts, stream, changed, rate: float) -> None:
    """Two parents exchange the stretch between two random points (Ferreira 2001, §3.3.3)."""
    if rate > 0 and spec.n_genes * spec.gene_length >= 3:
        _recombination(genes, consts, changed, stream.u, stream.pos, rate, 2, spec.gene_length)


def gene_recombination(spec, genes, consts, stream, changed, rate: float) -> None:
    """Two parents exchange one entire gene at the same position (Ferreira 2001, §3.3.3)."""
    if rate > 0:
        _recombination(genes, consts, changed, stream.u, stream.pos, rate, 3, spec.gene_length)
