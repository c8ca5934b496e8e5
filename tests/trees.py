"""Hand-built Karva expression trees for the export tests: the node tuples that
:func:`gepwb.engine.karva.decode_gene` produces (a feature, a constant, a function applied)."""

from __future__ import annotations


def X_(i: int) -> tuple:
    """Feature ``i`` (0-based column of X)."""
    return ("x", i)


def C_(v: float) -> tuple:
    """A numerical constant."""
    return ("c", float(v))


def F_(name: str, *args: tuple) -> tuple:
    """Primitive ``name`` applied to the subtrees ``args``."""
    return ("f", name, tuple(args))
