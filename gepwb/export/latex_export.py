"""LaTeX form of a GEP formula (``formula.tex``), as the thesis prints Eqs. 8.1-8.2.

The expression is the plain (readable) SymPy form of each primitive put through
``sympy.latex``; the output map of linear scaling is shown as ``a + b (\\ldots)``. Protection
cannot be read off a plain formula, so LaTeX comment lines (``%``) state each protection the
formula uses, word for word from :data:`gepwb.engine.primitives.PRIMITIVES`. ``sqrt`` and
``pow`` act on ``|x|``, which the formula shows. Column names print whole
(:func:`gepwb.export.names.latex_name`: ``\\mathrm{spark\\_advance\\_deg}``), products of
them with ``\\cdot``. Everything on the expression line is within what matplotlib's mathtext
renders (no ``cases`` environment, no ``\\text``).

With the envelope box (``envelope.json``) the legend says which protections the box proves
idle (:mod:`gepwb.export.protections`) and the features' signs over the box are known (``|x|``
of a positive speed is ``x``). With the training rows the printed form is checked against the
formula's own values (:mod:`gepwb.export.faithful`); where a protection triggers on them, the
protections that can trigger are printed as ``\\operatorname{pdiv}(a, b)`` and the like.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from gepwb.engine.karva import Formula
from gepwb.export.faithful import FaithfulForm, faithful_expression, round_decimal, round_floats
from gepwb.export.names import latex_name
from gepwb.export.protections import Box, Protections, find_protections
from gepwb.export.sympy_export import check_sympy_size, gene_exprs, link, primitives_used

#: with an envelope box whose protections are all idle, ``2**BOX_LOG2`` Sobol' points of the
#: box (plus corners and centre) join the training rows in the faithfulness check
BOX_LOG2 = 10


def name_latex(name: str) -> str:
    """LaTeX of a column name (:func:`gepwb.export.names.latex_name`, escaped)."""
    return latex_name(name)


def _round_floats(expr: sp.Expr, digits: int | None) -> sp.Expr:
    return expr if digits is None else round_floats(expr, digits)


def _number(x: float, digits: int | None) -> str:
    return sp.latex(round_decimal(x, digits) if digits is not None else sp.Float(x))


def expression_latex(formula: Formula, *, digits: int | None = 6,
                     box: Box | None = None,
                     explicit: frozenset[tuple[int, ...]] = frozenset()) -> str:
    """The right-hand side alone: ``intercept + slope (link of the genes)`` in LaTeX (with
    ``box``: the features' signs over it known, so ``|speed|`` is ``speed`` there; the nodes
    ``explicit`` printed as their protected functions, ``\\operatorname{pdiv}``)."""
    linked = _round_floats(link(formula, gene_exprs(formula, exact=False, real=True, box=box,
                                                    explicit=explicit)), digits)
    body = _latex(linked)
    slope, intercept = float(formula.slope), float(formula.intercept)
    if slope == 1.0 and intercept == 0.0:
        return body
    if slope == 1.0:
        scaled = body
    else:
        scaled = rf"{_number(abs(slope), digits)} \left({body}\right)"
        if slope < 0 and intercept == 0.0:
            return "-" + scaled
    if intercept == 0.0:
        return scaled
    sign = "-" if slope < 0 else "+"
    return f"{_number(intercept, digits)} {sign} {scaled}"


def _latex(expr: sp.Expr) -> str:
    """``sp.latex`` with the column names printed whole; products are written with ``\\cdot``
    when a name is a word (``2 \\cdot \\mathrm{speed\\_rpm} \\cdot \\mathrm{torque\\_nm}``)."""
    names = {s: name_latex(s.name) for s in expr.free_symbols}
    words = any(tex.startswith(r"\mathrm") for tex in names.values())
    return sp.latex(expr, symbol_names=names, mul_symbol="dot" if words else None).replace(
        r"\text{NaN}", r"\mathrm{NaN}")


def to_latex(
    formula: Formula,
    *,
    target: str | None = None,
    digits: int | None = 6,
    X: np.ndarray | None = None,
    y: np.ndarray | None = None,
    tol: float = 1e-6,
    box: Box | None = None,
) -> str:
    """``formula.tex``: a ``%`` legend (structure, protections, rounding) and one formula line.

    ``target`` names the left-hand side (``target = ...``); ``digits`` rounds the printed
    constants to that many significant digits (``None``: full precision). ``formula.txt`` and
    ``formula.json`` hold the exact constants.

    With ``X`` (the training rows, columns in feature order) the printed formula is made
    faithful: the output map is first distributed and numbers folded (so constants that cancel,
    like ``-3.07647e8 + 0.85 (... + 3.59834e8)``, are combined before rounding), and digits are
    added until the printed expression agrees with the unrounded one within ``tol`` times the
    range of ``y`` (else of the formula) on ``X`` (:func:`faithful_expression`).

    With the envelope ``box`` (``(lows, highs)`` per feature) the legend says which protections
    the box proves idle (the plain form printed is then the exact formula inside the box) and
    which can still trigger there.
    """
    if box is not None:
        check_sympy_size(formula)  # before walking a huge formula's intervals for nothing
    prot = find_protections(formula, box) if box is not None else None
    faithful, where = _faithful_form(formula, X, y, digits=digits, tol=tol, box=box, prot=prot)
    lines = [_structure_line(formula, simplified=faithful is not None and faithful.simplified)]
    lines += _protection_legend(formula, prot, faithful, box)
    used_digits = faithful.digits if faithful is not None else digits
    if used_digits is not None:
        lines.append(
            f"% constants rounded to {used_digits} significant digits "
            "(formula.txt and formula.json hold them exactly)"
        )
    if faithful is not None:
        ok = "within" if faithful.error <= faithful.allowed else "NOT within"
        lines.append(f"% printed form {ok} {tol:g} of the range ({faithful.allowed:.3g}) of "
                     f"the formula's own values on {where} (largest difference "
                     f"{faithful.error:.3g})")
        rhs = faithful.latex
    else:
        rhs = expression_latex(formula, digits=digits, box=box)
    lines.append(f"{name_latex(target)} = {rhs}" if target else rhs)
    return "\n".join(lines) + "\n"


def _structure_line(formula: Formula, *, simplified: bool) -> str:
    """The legend's first line: ``intercept + slope * (gene_1 + gene_2)``."""
    joiner = " + " if formula.linker == "add" else " * "
    genes = joiner.join(f"gene_{i + 1}" for i in range(len(formula.genes)))
    if simplified:
        return (f"% GEP formula (gepwb): intercept + slope * ({genes}), expanded and its "
                "numbers combined")
    return f"% GEP formula (gepwb): intercept + slope * ({genes})"


def _faithful_form(formula: Formula, X: np.ndarray | None, y: np.ndarray | None, *,
                   digits: int | None, tol: float, box: Box | None,
                   prot: Protections | None) -> tuple[FaithfulForm | None, str]:
    """The faithful printed form on the training rows (``None`` without ``X``) and the words
    for where it was checked; where no protection can trigger in the box, the box's Sobol'
    points join the rows, since the printed form must then hold over all of it."""
    where = "the training rows"
    if X is not None and prot is not None and not prot.kept():
        from gepwb.engine.envelope import box_samples

        extra = box_samples(np.asarray(prot.box[0]), np.asarray(prot.box[1]), 0, BOX_LOG2)
        X = np.vstack([np.asarray(X, dtype=float), extra])
        where = f"the training rows and {extra.shape[0]} points of the box"
    faithful = None if X is None else faithful_expression(formula, X, y=y, digits=digits,
                                                          tol=tol, box=box)
    return faithful, where


def _protection_legend(formula: Formula, prot: Protections | None,
                       faithful: FaithfulForm | None, box: Box | None) -> list[str]:
    """The legend's lines on the box, the protections that can trigger and ``|x|``."""
    lines = []
    protected = [p for p in primitives_used(formula) if p.protected]
    if prot is not None:
        lines.append(f"% valid inside the box {prot.box_text()} (envelope.json)")
        kept = set(prot.kept())
        if prot.n_total:
            lines.append(f"% {prot.note()}" + ("" if kept else ": none is needed inside the "
                                                "box"))
        protected = [p for p in protected if p.name in kept or p.guarded_arg is None]
    shown = set(faithful.protected) if faithful is not None else set()
    if protected:
        what = "can trigger inside the box" if prot is not None else "protected functions"
        how = "shown as p<name>(...) where the plain form would change the numbers, else plain" \
            if shown else "the formula below shows the plain form"
        lines.append(f"% {what} ({how}):")
        lines += [f"%   {'p' + p.name if 'p' + p.name in shown else p.name}: {p.protected}"
                  for p in protected]
    if any(p.name in ("sqrt", "pow") for p in primitives_used(formula)):
        lines.append("%   sqrt and pow act on |x| (shown" + (", and left out where the box "
                     "fixes the sign)" if box is not None else ")"))
    return lines


def latex_expression_line(text: str) -> str:
    """The formula line of a :func:`to_latex` text (the one line that is not a comment)."""
    body = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("%")]
    if len(body) != 1:
        raise ValueError("expected exactly one non-comment line in the LaTeX text")
    return body[0]
