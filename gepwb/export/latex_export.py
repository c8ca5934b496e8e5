"""LaTeX form of a GEP formula (``formula.tex``), as the thesis prints Eqs. 8.1-8.2.

The expression is the plain (readable) SymPy form of each primitive put through
``sympy.latex``; the output map of linear scaling is shown as ``a + b (\\ldots)``. Protection
cannot be read off a plain formula, so LaTeX comment lines (``%``) state each protection the
formula uses, word for word from :data:`gepwb.engine.primitives.PRIMITIVES`. ``sqrt`` and
``pow`` act on ``|x|``, which the formula shows. Everything on the expression line is within
what matplotlib's mathtext renders (no ``cases`` environment, no ``\\text``).
"""

from __future__ import annotations

import sympy as sp

from gepwb.engine.karva import Formula
from gepwb.export.sympy_export import gene_exprs, link, primitives_used


def name_latex(name: str) -> str:
    """LaTeX of a column name: ``speed_rpm`` -> ``\\mathrm{speed}_{\\mathrm{rpm}}``.

    The first underscore starts the subscript (the unit, by the project's naming convention);
    later ones are printed as underscores. Single letters stay italic (math variables), and
    names without an underscore go through SymPy (``x0`` -> ``x_{0}``, ``alpha`` -> ``\\alpha``).
    """
    base, _, sub = name.partition("_")
    if not sub:
        return sp.latex(sp.Symbol(name))
    base_tex = (
        sp.latex(sp.Symbol(base))
        if len(base) == 1 or not base.isalpha()
        else (rf"\mathrm{{{base}}}")
    )
    sub_tex = sub.replace("_", r"\_")
    return rf"{base_tex}_{{\mathrm{{{sub_tex}}}}}"


def _round_floats(expr: sp.Expr, digits: int | None) -> sp.Expr:
    if digits is None:
        return expr
    floats = {f: sp.Float(float(f), digits) for f in expr.atoms(sp.Float)}
    return expr.xreplace(floats)


def _number(x: float, digits: int | None) -> str:
    return sp.latex(sp.Float(x, digits) if digits is not None else sp.Float(x))


def expression_latex(formula: Formula, *, digits: int | None = 6) -> str:
    """The right-hand side alone: ``intercept + slope (link of the genes)`` in LaTeX."""
    linked = _round_floats(link(formula, gene_exprs(formula, exact=False, real=True)), digits)
    names = {s: name_latex(s.name) for s in linked.free_symbols}
    body = sp.latex(linked, symbol_names=names).replace(r"\text{NaN}", r"\mathrm{NaN}")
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


def to_latex(formula: Formula, *, target: str | None = None, digits: int | None = 6) -> str:
    """``formula.tex``: a ``%`` legend (structure, protections, rounding) and one formula line.

    ``target`` names the left-hand side (``target = ...``); ``digits`` rounds the printed
    constants to that many significant digits (``None``: full precision). ``formula.txt`` and
    ``formula.json`` hold the exact constants.
    """
    n = len(formula.genes)
    joiner = " + " if formula.linker == "add" else " * "
    genes = joiner.join(f"gene_{i + 1}" for i in range(n))
    lines = [f"% GEP formula (gepwb): intercept + slope * ({genes})"]
    protected = [p for p in primitives_used(formula) if p.protected]
    if protected:
        lines.append("% protected functions (the formula below shows the plain form):")
        lines += [f"%   {p.name}: {p.protected}" for p in protected]
    if any(p.name in ("sqrt", "pow") for p in primitives_used(formula)):
        lines.append("%   sqrt and pow act on |x| (shown)")
    if digits is not None:
        lines.append(
            f"% constants rounded to {digits} significant digits "
            "(formula.txt and formula.json hold them exactly)"
        )
    rhs = expression_latex(formula, digits=digits)
    lines.append(f"{name_latex(target)} = {rhs}" if target else rhs)
    return "\n".join(lines) + "\n"


def latex_expression_line(text: str) -> str:
    """The formula line of a :func:`to_latex` text (the one line that is not a comment)."""
    body = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("%")]
    if len(body) != 1:
        raise ValueError("expected exactly one non-comment line in the LaTeX text")
    return body[0]
