"""The GEP genome: Karva genes with head, tail and an optional Dc domain (Ferreira 2001, 2006).

A gene has a head of length ``h`` (functions and terminals), a tail of length
``t = h (n_max - 1) + 1`` (terminals only), where ``n_max`` is the largest arity in the function
set, and, when random numerical constants are on, a Dc domain of length ``t`` whose symbols index
the gene's own array of ``n_constants`` constants. Whatever the head holds, the tail is long
enough to close the expression tree, so every gene is a legal program.

Symbols are small integers: ``0 .. F-1`` the chosen functions, ``F .. F+n_features-1`` the input
terminals (named columns; lagged signals such as ``y(t-1)`` are simply more columns), and
``F + n_features`` the constant placeholder ``?`` (only with constants). A population is held as
arrays: ``genes`` of shape (P, G, h + t + dc) and ``consts`` of shape (P, G, n_constants).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from gepwb.engine.primitives import Primitive, resolve_functions


@dataclass(frozen=True)
class GenomeSpec:
    """Shape and alphabet of a multigenic chromosome."""

    head: int
    n_genes: int
    n_features: int
    functions: tuple[Primitive, ...]
    n_constants: int = 0
    constant_range: tuple[float, float] = (-10.0, 10.0)
    feature_names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.head < 1:
            raise ValueError(f"head length must be at least 1, got {self.head}")
        if self.n_genes < 1:
            raise ValueError(f"number of genes must be at least 1, got {self.n_genes}")
        if self.n_features < 1:
            raise ValueError("at least one input feature is needed")
        if self.n_constants < 0:
            raise ValueError("number of constants must be non-negative")
        lo, hi = self.constant_range
        if not lo < hi:
            raise ValueError(f"constant range must have low < high, got {self.constant_range}")
        if not self.feature_names:
            object.__setattr__(
                self, "feature_names", tuple(f"x{i}" for i in range(self.n_features))
            )
        if len(self.feature_names) != self.n_features:
            raise ValueError("feature_names must have n_features entries")

    @classmethod
    def build(
        cls,
        *,
        head: int,
        n_genes: int,
        feature_names: Sequence[str],
        functions: Sequence[str] | str,
        n_constants: int = 0,
        constant_range: tuple[float, float] = (-10.0, 10.0),
    ) -> GenomeSpec:
        return cls(
            head=head,
            n_genes=n_genes,
            n_features=len(feature_names),
            functions=resolve_functions(functions),
            n_constants=n_constants,
            constant_range=tuple(constant_range),  # type: ignore[arg-type]
            feature_names=tuple(feature_names),
        )

    # --------------------------------------------------------------- derived sizes
    @cached_property
    def n_functions(self) -> int:
        return len(self.functions)

    @cached_property
    def max_arity(self) -> int:
        return max(f.arity for f in self.functions)

    @cached_property
    def tail(self) -> int:
        return self.head * (self.max_arity - 1) + 1

    @cached_property
    def uses_constants(self) -> bool:
        return self.n_constants > 0

    @cached_property
    def dc(self) -> int:
        """Length of the Dc domain (0 without constants)."""
        return self.tail if self.uses_constants else 0

    @cached_property
    def coding_length(self) -> int:
        """Head plus tail: the part that is read in Karva order."""
        return self.head + self.tail

    @cached_property
    def gene_length(self) -> int:
        return self.head + self.tail + self.dc

    @cached_property
    def n_terminals(self) -> int:
        return self.n_features + (1 if self.uses_constants else 0)

    @cached_property
    def n_symbols(self) -> int:
        return self.n_functions + self.n_terminals

    @cached_property
    def const_symbol(self) -> int:
        """The ``?`` placeholder's symbol, or -1 without constants."""
        return self.n_functions + self.n_features if self.uses_constants else -1

    def arity_table(self) -> np.ndarray:
        """Arity of every symbol (terminals have arity 0). Do not modify the result."""
        return self._arity

    @cached_property
    def _arity(self) -> np.ndarray:
        table = np.zeros(self.n_symbols, dtype=np.int64)
        table[: self.n_functions] = [f.arity for f in self.functions]
        table.setflags(write=False)
        return table

    def symbol_name(self, s: int) -> str:
        if s < self.n_functions:
            return self.functions[s].name
        if s < self.n_functions + self.n_features:
            return self.feature_names[s - self.n_functions]
        return "?"

    # --------------------------------------------------------------- random genomes
    def random_head(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Head symbols drawn uniformly from the whole alphabet (Ferreira 2001, §3.2)."""
        return rng.integers(0, self.n_symbols, size=shape)

    def random_tail(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return rng.integers(self.n_functions, self.n_symbols, size=shape)

    def random_dc(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return rng.integers(0, max(self.n_constants, 1), size=shape)

    def random_constants(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        lo, hi = self.constant_range
        return rng.uniform(lo, hi, size=shape)

    def random_population(
        self, rng: np.random.Generator, size: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """``size`` random chromosomes: (genes, consts)."""
        genes = np.empty((size, self.n_genes, self.gene_length), dtype=np.int64)
        h, ht = self.head, self.head + self.tail
        genes[:, :, :h] = self.random_head(rng, (size, self.n_genes, h))
        genes[:, :, h:ht] = self.random_tail(rng, (size, self.n_genes, self.tail))
        if self.dc:
            genes[:, :, ht:] = self.random_dc(rng, (size, self.n_genes, self.dc))
        consts = (
            self.random_constants(rng, (size, self.n_genes, self.n_constants))
            if self.uses_constants
            else np.zeros((size, self.n_genes, 0))
        )
        return genes, consts

    # --------------------------------------------------------------- legality
    def is_legal(self, genes: np.ndarray) -> bool:
        """True when every gene's head holds any symbol, its tail only terminals and its Dc
        only constant indices (the invariant every operator must keep)."""
        g = np.asarray(genes)
        h, ht = self.head, self.head + self.tail
        if g.shape[-1] != self.gene_length:
            return False
        head_ok = np.all((g[..., :h] >= 0) & (g[..., :h] < self.n_symbols))
        tail_ok = np.all((g[..., h:ht] >= self.n_functions) & (g[..., h:ht] < self.n_symbols))
        dc_ok = True
        if self.dc:
            dc_ok = bool(np.all((g[..., ht:] >= 0) & (g[..., ht:] < self.n_constants)))
        return bool(head_ok and tail_ok and dc_ok)
