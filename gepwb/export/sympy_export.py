"""SymPy forms of a GEP formula, its ``formula.txt`` string and its lossless JSON.

The SymPy expression is built from each primitive's own SymPy form in
:data:`gepwb.engine.primitives.PRIMITIVES`, so it cannot drift from the evaluator:
``exact=True`` keeps the protected semantics as ``Piecewise`` (``a / b`` is 1 where
``|b| <= 1e-10``, ...), ``exact=False`` gives the plain, readable form used for LaTeX.
The output map of linear scaling, ``intercept + slope * link(genes)``, is part of the expression.

``formula.txt`` (design.md, run folder) is the exact expression printed with every constant in
its shortest round-trip form, so that ``sympy.parse_expr(text)`` (or ``sympify``) knowing only
the feature names, then ``lambdify(..., "numpy")``, gives the numbers of
:meth:`gepwb.engine.karva.Formula.evaluate` up to floating-point reassociation.

Subtrees without variables are folded to the evaluator's own IEEE value (``exp(exp(9))`` is
``oo``, ``div(a, nan)`` is 1). Limits: on rows where an intermediate value overflows to inf, or
where SymPy has collapsed ``x - x`` to 0 under a symbolic power (``0**t``), SymPy's
complex-number identities need not follow IEEE arithmetic, and sin/cos of huge arguments are
ill-conditioned; the Python and C exports follow the evaluator there too.

``formula.json`` holds the trees themselves (constants as JSON numbers, which round-trip
exactly), so a run folder can be re-exported in any format later (``gepwb export``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import sympy as sp
from sympy.logic.boolalg import ITE
from sympy.printing.str import StrPrinter

from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import PRIMITIVES, Primitive
from gepwb.errors import GepwbError
from gepwb.export.names import check_feature_names, code_names
from gepwb.export.protections import Box, check_box, find_protections
from gepwb.export.sympy_text import (  # noqa: F401 - re-exported (the older import path)
    SYMPY_TEXT_NAMES,
    check_sympy_text,
    parse_sympy_string,
)

JSON_FORMAT = "gepwb.formula"
JSON_VERSION = 1


# ----------------------------------------------------------------------------- tree helpers


def primitives_used(formula: Formula) -> list[Primitive]:
    """The primitives that occur in the formula's genes, in function-set order."""
    names: set[str] = set()

    def walk(t: Tree) -> None:
        if t[0] == "f":
            names.add(t[1])
            for child in t[2]:
                walk(child)

    for gene in formula.genes:
        walk(gene)
    return [p for name, p in PRIMITIVES.items() if name in names]


def feature_symbols(formula: Formula, box: Box | None = None) -> list[sp.Symbol]:
    """One real SymPy symbol per feature, named by the feature name.

    With the envelope ``box`` a feature whose interval has one sign is declared so
    (``positive``, ``nonnegative``, ...): inside the box SymPy may then drop ``|x|``
    (``sqrt|x| = sqrt(x)`` for a speed in [701, 5500]), an identity there."""
    if box is None:
        return [sp.Symbol(name, real=True) for name in formula.feature_names]
    lo, hi = check_box(box, formula.feature_names)
    return [sp.Symbol(name, **_sign(a, b)) for name, a, b in
            zip(formula.feature_names, lo, hi, strict=True)]


def _sign(lo: float, hi: float) -> dict[str, bool]:
    if lo > 0:
        return {"positive": True}
    if lo >= 0:
        return {"nonnegative": True}
    if hi < 0:
        return {"negative": True}
    if hi <= 0:
        return {"nonpositive": True}
    return {"real": True}


def has_variable(tree: Tree) -> bool:
    """True when the subtree reads a feature (else it is a constant the exports fold)."""
    if tree[0] == "x":
        return True
    return tree[0] == "f" and any(has_variable(c) for c in tree[2])


_has_variable = has_variable


def _sympy_number(value: float) -> sp.Expr:
    if math.isnan(value):
        return sp.nan
    if math.isinf(value):
        return sp.oo if value > 0 else -sp.oo
    return sp.Float(value)


def fold_constant(tree: Tree) -> float:
    """The value of a subtree without variables, by the evaluator itself (IEEE semantics)."""
    return float(Formula((tree,), "add", ("_",)).evaluate(np.zeros((1, 1)))[0])


def protected_function(prim: Primitive) -> type[sp.Function]:
    """The opaque SymPy function ``p<name>`` (``pdiv``, ``pln``, ...) that stands for a
    protected primitive in a readable form where its protection can matter; LaTeX prints
    ``\\operatorname{pdiv}``, :func:`gepwb.export.faithful.evaluate_expr` evaluates it by the
    record's numpy form."""
    return sp.Function(f"p{prim.name}")


def _gene_expr(tree: Tree, symbols: Sequence[sp.Symbol], exact: bool,
               idle: frozenset[tuple[int, ...]] = frozenset(), path: tuple[int, ...] = (),
               explicit: frozenset[tuple[int, ...]] = frozenset()) -> sp.Expr:
    """SymPy form of a tree; subtrees without variables are folded to the evaluator's number
    (so ``exp(exp(9))`` is ``oo`` as in numpy, and protection of constants is already applied
    in the plain form too). A node whose ``path`` is in ``idle`` (its protection proven idle
    over the envelope box) takes the plain form in the exact expression too; in the plain
    form, one in ``explicit`` is the opaque :func:`protected_function` of its primitive."""
    kind = tree[0]
    if kind == "x":
        return symbols[tree[1]]
    if kind == "c":
        return _sympy_number(float(tree[1]))
    if not _has_variable(tree):
        return _sympy_number(fold_constant(tree))
    prim = PRIMITIVES[tree[1]]
    args = [_gene_expr(child, symbols, exact, idle, (*path, k), explicit)
            for k, child in enumerate(tree[2])]
    # SymPy may collapse a subtree with variables to a number (x - x = 0, so |x - x|^-0.5 is
    # zoo); take the evaluator's IEEE value of it instead (here inf), as for constant subtrees
    args = [
        _collapsed_value(child, a, len(symbols)) if a.is_number and _has_variable(child) else a
        for child, a in zip(tree[2], args, strict=True)
    ]
    if any(a is sp.nan for a in args):
        return _sympy_number(_nan_argument_value(prim, args))
    if exact:
        return prim.sympy(*args) if path not in idle else prim.sympy_plain(*args)
    return protected_function(prim)(*args) if path in explicit else prim.sympy_plain(*args)


def _collapsed_value(tree: Tree, expr: sp.Expr, n_features: int) -> sp.Expr:
    probes = np.array([[0.37] * n_features, [-1.9] * n_features])
    values = Formula((tree,), "add", tuple(f"x{i}" for i in range(n_features))).evaluate(probes)
    if values[0] == values[1] or (math.isnan(values[0]) and math.isnan(values[1])):
        return _sympy_number(float(values[0]))
    return expr


def _nan_argument_value(prim: Primitive, args: Sequence[sp.Expr]) -> float:
    """The evaluator's value of ``prim`` with a NaN argument (SymPy cannot compare NaN with
    EPS): the protection's constant when the guarded argument is NaN (``div(a, nan) = 1``),
    else NaN. Found by evaluating the numpy form with two probe values for the other
    arguments, so no mapping of the protections is kept here."""
    results = []
    for probe in (0.37, -1.9):
        vals = [
            np.array([float(a)]) if a.is_number and a is not sp.nan else np.array([probe])
            for a in args
        ]
        vals = [np.array([np.nan]) if a is sp.nan else v for a, v in zip(args, vals, strict=True)]
        with np.errstate(all="ignore"):
            results.append(float(prim.numpy(*vals)[0]))
    same = results[0] == results[1] and math.isfinite(results[0])
    return results[0] if same else math.nan


#: formulas with more expressed nodes are not handed to SymPy (it would take hours); the
#: evaluator, formula.json, formula.py and formula.c handle any size
MAX_SYMPY_NODES = 2000


def tree_nodes(formula: Formula) -> int:
    """Expressed nodes of all genes (counted without recursion)."""
    n = 0
    stack = list(formula.genes)
    while stack:
        t = stack.pop()
        n += 1
        if t[0] == "f":
            stack.extend(t[2])
    return n


def check_sympy_size(formula: Formula) -> None:
    """Raise :class:`GepwbError` for a formula too large for the SymPy forms."""
    n = tree_nodes(formula)
    if n > MAX_SYMPY_NODES:
        raise GepwbError(f"the formula has {n} expressed nodes, more than the {MAX_SYMPY_NODES} "
                         "the SymPy and LaTeX forms handle (formula.json, formula.py and "
                         "formula.c hold it)")


def gene_exprs(formula: Formula, *, exact: bool = True, real: bool = False,
               box: Box | None = None, explicit: frozenset[tuple[int, ...]] = frozenset()
               ) -> list[sp.Expr]:
    """The SymPy expression of each gene (before linking and scaling).

    ``real=True`` declares the symbols real (the data are), which lets SymPy simplify ``Abs``
    (``|x|^2 = x^2``) in the readable form; with ``box`` too, their signs over the box
    (:func:`feature_symbols`). With the envelope ``box`` (``(lows, highs)`` per
    feature), the exact form drops each protection proven idle over the box
    (:mod:`gepwb.export.protections`): it is then exact inside the box only. Formulas beyond
    :data:`MAX_SYMPY_NODES` expressed nodes raise :class:`GepwbError`. In the plain form the
    nodes in ``explicit`` keep their protection as an opaque function (``pdiv(a, b)``).
    """
    check_sympy_size(formula)
    symbols = feature_symbols(formula, box if real else None) if real else \
        [sp.Symbol(n) for n in formula.feature_names]
    idle = find_protections(formula, box).idle if box is not None and exact else frozenset()
    return [_gene_expr(g, symbols, exact, idle, (i,), explicit)
            for i, g in enumerate(formula.genes)]


def link(formula: Formula, parts: Sequence[sp.Expr]) -> sp.Expr:
    """Join gene expressions with the formula's linking function (+ or *)."""
    if formula.linker == "add":
        return sp.Add(*parts)
    if formula.linker == "mul":
        return sp.Mul(*parts)
    raise GepwbError(f"unknown linking function {formula.linker!r}; expected 'add' or 'mul'")


def _scaled(formula: Formula, linked: sp.Expr) -> sp.Expr:
    slope, intercept = float(formula.slope), float(formula.intercept)
    out = linked if slope == 1.0 else sp.Float(slope) * linked
    out = out if intercept == 0.0 else sp.Float(intercept) + out
    return _lambdify_safe(out)


def _expand_ite(cond: sp.Basic, then: sp.Basic, other: sp.Basic) -> sp.Basic:
    return sp.Or(sp.And(cond, then), sp.And(sp.Not(cond), other))


def _lambdify_safe(expr: sp.Expr) -> sp.Expr:
    """Rewrite what SymPy's own evaluation of nested protection leaves that numpy cannot read.

    - SymPy pushes ``1/Piecewise`` into the branches, so the zero branch of a protected ``ln``
      under a protected division becomes ``1/0 = zoo`` in a branch that the conditions never
      select; ``zoo`` cannot be lambdified, ``nan`` can (and still means "not a number").
    - ``Abs(Piecewise(...)) > EPS`` evaluates to an ``ITE`` condition, which the numpy printer
      passes through ``simplify_logic``; that applies complex identities
      (``sqrt(Abs(b))/Abs(a) -> Abs(sqrt(b)/a)``) that are false in real numpy arithmetic
      (``sqrt(-1)`` is nan). Spelling ``ITE(c, t, f)`` as ``(c & t) | (~c & f)`` avoids it.
    """
    if expr.has(sp.zoo):
        expr = expr.xreplace({sp.zoo: sp.nan})
    if expr.has(ITE):
        expr = expr.replace(ITE, _expand_ite)
    return expr


def to_sympy(formula: Formula, exact: bool = True, *, box: Box | None = None) -> sp.Expr:
    """The whole formula, ``intercept + slope * link(genes)``, in Symbols named by the features.

    ``exact=True`` keeps protected division, inverse and logarithms as ``Piecewise`` (the
    numbers of :meth:`Formula.evaluate`); ``exact=False`` gives the plain readable form. With
    the envelope ``box``, the exact form drops the protections proven idle over it (exact inside
    the box). The symbols are plain ``sympy.Symbol(name)`` (no assumptions), so
    ``Symbol("a")`` finds them.
    """
    return _scaled(formula, link(formula, gene_exprs(formula, exact=exact, real=False,
                                                     box=box)))


# ----------------------------------------------------------------------------- formula.txt


class _RoundTripPrinter(StrPrinter):
    """``str`` printing with double-precision Floats in their shortest round-trip repr."""

    def _print_Float(self, expr: sp.Float) -> str:
        if expr._prec <= 53:
            value = float(expr)
            if math.isfinite(value):
                return repr(value)
        return super()._print_Float(expr)


def to_sympy_string(formula: Formula, *, box: Box | None = None) -> str:
    """The exact formula as a string that ``sympy.parse_expr`` / ``sympify`` can read.

    Only the feature names, SymPy's function names (``Piecewise``, ``Abs``, ``log``, ``exp``,
    ``sqrt``, ``sin``, ``cos``, ``tanh``) and numbers occur. Constants print in full (shortest
    round-trip) precision. SymPy simplifies the string with the symbols declared real (the data
    are), so it holds fewer ``re``/``im`` terms; it reads back with plain symbols.
    Feature names that clash with SymPy's own (``E``, ``I``, ``S``,
    ``N``, ``Q``, ``beta``, ...) need ``local_dict={name: Symbol(name)}`` when parsing.
    With the envelope ``box``, each protection proven idle over it is printed plain
    (``formula.txt`` of a run: exact inside the box, ``envelope.json``).
    """
    expr = _scaled(formula, link(formula, gene_exprs(formula, exact=True, real=True, box=box)))
    names = list(formula.feature_names)
    codes = code_names(names)
    if codes != names:  # columns like "Speed (rpm)" print as their code names (Speed_rpm)
        code = dict(zip(names, codes, strict=True))
        expr = expr.xreplace({s: sp.Symbol(code[s.name], **s.assumptions0)
                              for s in expr.free_symbols if s.name in code})
    return _RoundTripPrinter().doprint(expr)


# ----------------------------------------------------------------------------- formula.json


def _float_out(x: float) -> float | str:
    x = float(x)
    return x if math.isfinite(x) else repr(x)  # "inf", "-inf", "nan"


def _float_in(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise GepwbError(f"formula JSON: {where} is not a number: {v!r}")
    try:
        return float(v)
    except ValueError:
        raise GepwbError(f"formula JSON: {where} is not a number: {v!r}") from None


def _tree_out(t: Tree) -> list[Any]:
    if t[0] == "x":
        return ["x", int(t[1])]
    if t[0] == "c":
        return ["c", _float_out(t[1])]
    return ["f", str(t[1]), [_tree_out(c) for c in t[2]]]


def _tree_in(obj: Any, n_features: int) -> Tree:
    if not isinstance(obj, list) or not obj:
        raise GepwbError(f"formula JSON: bad tree node {obj!r}")
    kind = obj[0]
    if kind == "x" and len(obj) == 2:
        idx = obj[1]
        if isinstance(idx, bool) or not isinstance(idx, int) or not 0 <= idx < n_features:
            raise GepwbError(f"formula JSON: feature index {idx!r} outside 0..{n_features - 1}")
        return ("x", idx)
    if kind == "c" and len(obj) == 2:
        return ("c", _float_in(obj[1], "a constant"))
    if kind == "f" and len(obj) == 3 and isinstance(obj[2], list):
        name = obj[1]
        if name not in PRIMITIVES:
            raise GepwbError(f"formula JSON: unknown function {name!r}")
        if len(obj[2]) != PRIMITIVES[name].arity:
            raise GepwbError(
                f"formula JSON: {name} takes {PRIMITIVES[name].arity} argument(s), "
                f"got {len(obj[2])}"
            )
        return ("f", name, tuple(_tree_in(c, n_features) for c in obj[2]))
    raise GepwbError(f"formula JSON: bad tree node {obj!r}")


def formula_to_dict(formula: Formula) -> dict[str, Any]:
    """A JSON-able dict of the formula (trees, linker, feature names, output scaling)."""
    return {
        "format": JSON_FORMAT,
        "version": JSON_VERSION,
        "linker": formula.linker,
        "feature_names": list(formula.feature_names),
        "intercept": _float_out(formula.intercept),
        "slope": _float_out(formula.slope),
        "genes": [_tree_out(g) for g in formula.genes],
    }


def formula_from_dict(obj: Mapping[str, Any]) -> Formula:
    """Rebuild a :class:`Formula` from :func:`formula_to_dict`'s output (validated)."""
    if not isinstance(obj, Mapping) or obj.get("format") != JSON_FORMAT:
        raise GepwbError(f"not a gepwb formula JSON (expected format {JSON_FORMAT!r})")
    if obj.get("version") != JSON_VERSION:
        raise GepwbError(f"unsupported formula JSON version {obj.get('version')!r}")
    linker = obj.get("linker")
    if linker not in ("add", "mul"):
        raise GepwbError(f"formula JSON: linker must be 'add' or 'mul', got {linker!r}")
    names = obj.get("feature_names")
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise GepwbError("formula JSON: feature_names must be a list of strings")
    try:
        check_feature_names(names)
    except GepwbError as exc:
        raise GepwbError(f"formula JSON: {exc}") from None
    genes = obj.get("genes")
    if not isinstance(genes, list) or not genes:
        raise GepwbError("formula JSON: genes must be a non-empty list")
    return Formula(
        genes=tuple(_tree_in(g, len(names)) for g in genes),
        linker=linker,
        feature_names=tuple(names),
        intercept=_float_in(obj.get("intercept", 0.0), "intercept"),
        slope=_float_in(obj.get("slope", 1.0), "slope"),
    )


def formula_to_json(formula: Formula) -> str:
    """``formula.json`` text: lossless (constants, intercept and slope round-trip exactly)."""
    obj = formula_to_dict(formula)
    lines = [
        f" {json.dumps(k)}: {json.dumps(v, allow_nan=False)}"
        for k, v in obj.items()
        if k != "genes"
    ]
    genes = ",\n".join(f"  {json.dumps(g, allow_nan=False)}" for g in obj["genes"])
    lines.append(f' "genes": [\n{genes}\n ]')
    return "{\n" + ",\n".join(lines) + "\n}\n"


def formula_from_json(text: str | bytes | Mapping[str, Any]) -> Formula:
    """The :class:`Formula` of a :func:`formula_to_json` text (or its parsed dict)."""
    if isinstance(text, Mapping):
        return formula_from_dict(text)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GepwbError(f"formula JSON is not valid JSON: {exc}") from None
    return formula_from_dict(obj)
