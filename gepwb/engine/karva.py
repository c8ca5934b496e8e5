"""Karva decoding: from a linear gene to its expression tree (Ferreira 2001, §3).

The gene is read breadth first: the root is symbol 0, its children are the next symbols, and so
on, each level taking as many symbols as the arities of the level above demand. The k-th ``?``
met in that order takes the constant ``consts[dc[k]]`` (Ferreira 2006, GEP-RNC).

The tree is a tiny immutable structure that the exporters walk:

- ``("f", name, (child, ...))`` a function of :data:`gepwb.engine.primitives.PRIMITIVES`;
- ``("x", index)`` input feature ``index``;
- ``("c", value)`` a numerical constant.

A :class:`Formula` is a whole chromosome: its gene trees, the linking function and, when linear
scaling is on, the output map ``intercept + slope * linked``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from gepwb.engine.genome import GenomeSpec

Tree = tuple[Any, ...]


def expressed_length(symbols: np.ndarray, arity: np.ndarray) -> int:
    """Number of leading symbols of a gene that its expression tree uses (its ORF)."""
    need, i = 1, 0
    while i < need:
        need += int(arity[symbols[i]])
        i += 1
    return need


def decode_gene(spec: GenomeSpec, gene: np.ndarray, consts: np.ndarray) -> Tree:
    """The expression tree of one gene (symbols + Dc) with its constant array."""
    arity = spec.arity_table()
    coding = gene[: spec.coding_length]
    n = expressed_length(coding, arity)
    dc = gene[spec.coding_length :]
    first_child = np.concatenate(([1], 1 + np.cumsum(arity[coding[:n]])))[:n]
    const_rank = 0
    leaf_const: dict[int, float] = {}
    for pos in range(n):
        if int(coding[pos]) == spec.const_symbol:
            leaf_const[pos] = float(consts[int(dc[const_rank])])
            const_rank += 1

    def build(pos: int) -> Tree:
        s = int(coding[pos])
        if s < spec.n_functions:
            prim = spec.functions[s]
            c0 = int(first_child[pos])
            return ("f", prim.name, tuple(build(c0 + k) for k in range(prim.arity)))
        if s == spec.const_symbol:
            return ("c", leaf_const[pos])
        return ("x", s - spec.n_functions)

    return build(0)


@dataclass(frozen=True)
class Formula:
    """A decoded chromosome: ``intercept + slope * link(gene_1, ..., gene_G)``."""

    genes: tuple[Tree, ...]
    linker: str  # "add" or "mul"
    feature_names: tuple[str, ...]
    intercept: float = 0.0
    slope: float = 1.0

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        """Evaluate with the primitives' numpy forms (the reference semantics)."""
        from gepwb.engine.primitives import PRIMITIVES

        X = np.atleast_2d(np.asarray(X, dtype=float))

        def ev(t: Tree) -> np.ndarray:
            if t[0] == "x":
                return X[:, t[1]]
            if t[0] == "c":
                return np.full(X.shape[0], t[1])
            return PRIMITIVES[t[1]].numpy(*(ev(c) for c in t[2]))

        with np.errstate(all="ignore"):
            linked = ev(self.genes[0]) + 0.0 * X[:, 0]  # own array, broadcast to the rows
            for g in self.genes[1:]:  # left to right, as the evaluators link
                linked = linked + ev(g) if self.linker == "add" else linked * ev(g)
            return self.intercept + self.slope * linked


def decode(
    spec: GenomeSpec,
    genes: np.ndarray,
    consts: np.ndarray,
    linker: str,
    intercept: float = 0.0,
    slope: Any = 1.0,
) -> Formula:
    """The :class:`Formula` of one chromosome (genes of shape (G, L), consts (G, C)).

    For the weighted linker (:mod:`gepwb.engine.multigene`) ``slope`` is the G gene weights;
    they are folded into the trees (``w_g * gene_g``, genes of weight 0 left out) and the
    formula links them by ``add``, so every export reads it as any other sum."""
    trees = tuple(decode_gene(spec, genes[g], consts[g]) for g in range(spec.n_genes))
    if linker == "weighted":
        from gepwb.engine.multigene import fold

        folded, a = fold(trees, float(intercept), slope)
        return Formula(folded, "add", spec.feature_names, a, 1.0)
    return Formula(trees, linker, spec.feature_names, float(intercept), float(slope))
