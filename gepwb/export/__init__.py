"""Exporters of GEP formulas: SymPy, LaTeX, numpy-only Python, C99 and lossless JSON.

Every exporter reads the primitives' own records (:mod:`gepwb.engine.primitives`), so the
protected semantics of the evaluator survive each export (design.md: no mapping of its own).
"""

from __future__ import annotations

from gepwb.export.c_export import to_c
from gepwb.export.latex_export import to_latex
from gepwb.export.python_export import load_python_model, to_python
from gepwb.export.sympy_export import (
    formula_from_json,
    formula_to_json,
    parse_sympy_string,
    to_sympy,
    to_sympy_string,
)

__all__ = [
    "formula_from_json",
    "formula_to_json",
    "load_python_model",
    "parse_sympy_string",
    "to_c",
    "to_latex",
    "to_python",
    "to_sympy",
    "to_sympy_string",
]
