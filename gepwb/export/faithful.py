"""A printed (rounded) formula that still gives the formula's numbers: ``formula.tex``.

Rounding every constant to 6 significant digits is harmless unless constants cancel: with
``intercept + slope (... + c)`` and ``intercept ~ -slope c``, the relative rounding error of
``c`` and ``intercept`` is multiplied by their size (the issue's ``-3.07647e8 + 0.854971 (... +
3.59834e8)`` is off by hundreds on a target spanning 28). So, given the training rows:

1. the plain formula is first simplified: the output map distributed over the genes and the
   numbers folded (SymPy's own arithmetic on the exact doubles), and also fully expanded when
   that stays small; each form is kept only if it agrees with the formula's own values;
2. constants are rounded (decimal rounding to ``d`` significant digits, as printed), and
   ``d`` is raised from the requested digits until the rounded form agrees with the formula's
   own values (:meth:`Formula.evaluate`, protections included) within ``tol`` times the
   target's (or the formula's) range on those rows;
3. if no plain form agrees (a protection triggers on the rows: ``a / b`` is 1 at ``b = 0``,
   which the plain ``a / b``, or SymPy's cancelling of ``(x y) / y``, does not give), steps 1-2
   are repeated with the protections that can trigger kept as opaque functions ``pdiv(a, b)``,
   ``pln(x)``, ... (in the envelope box, only those the box does not prove idle).

The rounded forms are evaluated by :func:`evaluate_expr`, a small numpy walker of SymPy trees
(no code is generated or executed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import sympy as sp
from sympy.core.function import AppliedUndef

from gepwb.engine.karva import Formula
from gepwb.engine.primitives import PRIMITIVES
from gepwb.export.protections import Box
from gepwb.export.sympy_export import gene_exprs, link

MAX_NODES = 4000  # larger formulas are printed as they are (simplifying them costs too much)


@dataclass(frozen=True)
class FaithfulForm:
    """The printed form chosen by :func:`faithful_expression`."""

    expr: sp.Expr  # the rounded expression that is printed
    latex: str
    digits: int
    error: float  # largest |printed - unrounded| on the rows
    allowed: float  # tol times the range
    simplified: bool
    protected: tuple[str, ...] = ()  # opaque protected functions printed (``pdiv``, ...)


def _n_nodes(expr: sp.Basic, limit: int) -> int:
    n = 0
    for _ in sp.preorder_traversal(expr):
        n += 1
        if n > limit:
            break
    return n


def round_decimal(x: float, d: int) -> sp.Float:
    """``x`` rounded to ``d`` significant decimal digits, as a Float that prints them."""
    if not math.isfinite(x) or x == 0.0:
        return sp.Float(x)
    return sp.Float(f"{x:.{d - 1}e}", d)


def round_floats(expr: sp.Expr, d: int) -> sp.Expr:
    """Every Float of ``expr`` rounded to ``d`` significant digits (:func:`round_decimal`)."""
    return expr.xreplace({f: round_decimal(float(f), d) for f in expr.atoms(sp.Float)})


_UNARY = {sp.exp: np.exp, sp.sin: np.sin, sp.cos: np.cos, sp.tanh: np.tanh, sp.Abs: np.abs}


def evaluate_expr(expr: sp.Expr, columns: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    """Values of a plain SymPy formula on ``n`` rows (``columns``: symbol name -> values).

    Knows Add, Mul, Pow, numbers, symbols, exp, log, sin, cos, tanh and Abs (the plain forms of
    every primitive); anything else raises ``ValueError``.
    """

    def ev(e: sp.Basic) -> np.ndarray:
        if e.is_Symbol:
            return np.asarray(columns[e.name], dtype=float)
        if e.is_Number or e in (sp.nan, sp.oo, -sp.oo, sp.zoo):
            v = complex(e) if e is sp.zoo else float(e)
            return np.full(n, np.nan if isinstance(v, complex) else v)
        args = [ev(a) for a in e.args]
        if isinstance(e, sp.Add):
            return np.sum(args, axis=0)
        if isinstance(e, sp.Mul):
            return np.prod(args, axis=0)
        if isinstance(e, sp.Pow):
            return np.power(args[0], args[1])
        if isinstance(e, AppliedUndef) and e.func.__name__[1:] in PRIMITIVES:
            return PRIMITIVES[e.func.__name__[1:]].numpy(*args)  # pdiv(a, b): protected
        if isinstance(e, sp.log):
            out = np.log(args[0])
            return out / np.log(args[1]) if len(args) == 2 else out
        for fn, np_fn in _UNARY.items():
            if isinstance(e, fn):
                return np_fn(args[0])
        raise ValueError(f"cannot evaluate {type(e).__name__}")

    with np.errstate(all="ignore"):
        return np.broadcast_to(ev(expr), (n,)).astype(float)


def _difference(a: np.ndarray, b: np.ndarray) -> float:
    both_nan = np.isnan(a) & np.isnan(b)
    same_inf = np.isinf(a) & (a == b)
    with np.errstate(invalid="ignore"):
        d = np.abs(a - b)
    d[both_nan | same_inf] = 0.0
    d[np.isnan(d)] = np.inf
    return float(np.max(d)) if d.size else 0.0


def _structured_rounded(formula: Formula, linked: sp.Expr, d: int) -> sp.Expr:
    """The printed structure ``intercept + slope (linked)`` with rounded numbers (unevaluated)."""
    body = round_floats(linked, d)
    slope, intercept = float(formula.slope), float(formula.intercept)
    out = body if slope == 1.0 else sp.Mul(round_decimal(slope, d), body, evaluate=False)
    return out if intercept == 0.0 else sp.Add(round_decimal(intercept, d), out, evaluate=False)


def faithful_expression(
    formula: Formula,
    X: np.ndarray,
    *,
    y: np.ndarray | None = None,
    digits: int | None = 6,
    tol: float = 1e-6,
    box: Box | None = None,
) -> FaithfulForm | None:
    """The simplified, rounded form of the formula with the fewest digits (at least
    ``digits``) that agrees with the formula itself (the evaluator's numbers, protections
    included) within ``tol`` times the range of ``y`` (else of the formula) on the rows ``X``;
    None when it cannot be evaluated (a formula too large, nested too deeply).

    The plain form is tried first. Where a protection triggers on the rows (``a / b`` is 1 at
    ``b = 0``), the plain form, and SymPy's simplification across the protected node
    (``(x y) / y = x``), would print other numbers than the formula's: the protections that
    can trigger (all, or with ``box`` those the box does not prove idle) are then kept as
    opaque functions (``pdiv(a, b)``, :func:`gepwb.export.sympy_export.protected_function`)
    and the search repeated; the closer form is returned. With the envelope ``box`` the
    features carry their signs over it (:func:`gepwb.export.sympy_export.feature_symbols`),
    so ``|x|`` of a feature that is positive in the box is printed ``x``."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] != len(formula.feature_names):
        return None
    n = X.shape[0]
    cols = {name: X[:, j] for j, name in enumerate(formula.feature_names)}
    try:
        reference = formula.evaluate(X)
        ref = np.asarray(y, dtype=float) if y is not None else reference
        finite = ref[np.isfinite(ref)]
        span = float(np.ptp(finite)) if finite.size else 0.0
        allowed = tol * (span or float(np.max(np.abs(finite), initial=0.0)) or 1.0)
        first = _search(formula, frozenset(), box, cols, n, reference, allowed, digits)
        if first is None or first.error <= allowed:
            return first
        from gepwb.export.protections import find_protections

        kept = frozenset(p for p, _, idle in find_protections(formula, box).sites if not idle)
        second = _search(formula, kept, box, cols, n, reference, allowed, digits) if kept \
            else None
    except (RecursionError, ValueError, TypeError, OverflowError):
        return None
    return second if second is not None and second.error < first.error else first


def _search(formula: Formula, explicit: frozenset[tuple[int, ...]], box: Box | None,
            cols: Mapping[str, np.ndarray], n: int, reference: np.ndarray, allowed: float,
            digits: int | None) -> FaithfulForm | None:
    """The fewest digits at which a simplified (or the structured) rounded form, with the
    nodes ``explicit`` kept protected, is within ``allowed`` of ``reference``; else the
    closest form found."""
    from gepwb.export.latex_export import _latex, expression_latex

    linked = link(formula, gene_exprs(formula, exact=False, real=True, box=box,
                                      explicit=explicit))
    if _n_nodes(linked, MAX_NODES) > MAX_NODES:
        return None
    shown = tuple(sorted({f.func.__name__ for f in linked.atoms(AppliedUndef)}))
    folded = sp.Float(float(formula.intercept)) + sp.Float(float(formula.slope)) * linked
    candidates: list[tuple[sp.Expr | None, bool]] = []
    expanded = sp.expand(folded, mul=True, multinomial=False, power_exp=False,
                         power_base=False, log=False)
    for form in (expanded, folded):
        if (_n_nodes(form, 2 * MAX_NODES) <= 2 * MAX_NODES
                and all(form is not c for c, _ in candidates)
                and _difference(evaluate_expr(form, cols, n), reference) <= allowed):
            candidates.append((form, True))
    candidates.append((None, False))  # the printed structure, intercept + slope (...)
    best = None
    for d in range(digits or 17, 18):
        for form, simplified in candidates:
            printed = round_floats(form, d) if simplified else \
                _structured_rounded(formula, linked, d)
            err = _difference(evaluate_expr(printed, cols, n), reference)
            if best is None or err < best[2]:
                best = (printed, simplified, err, d)
            if err <= allowed:
                break
        if best[2] <= allowed:
            break
    printed, simplified, err, d = best
    tex = _latex(printed) if simplified else \
        expression_latex(formula, digits=d, box=box, explicit=explicit)
    return FaithfulForm(printed, tex, d, err, allowed, simplified, shown)
