"""Equations of the report: SymPy expressions as MathML (SymPy's presentation printer) and LaTeX.

:func:`equation` shows ``lhs = expr`` with floats rounded for reading; :func:`ann_equation`
writes a fitted :class:`baselines.ann.SteadyANN` in the layout of thesis §8.2.1.3
(``y = s logsig(W) + y0``, ``W = sum_j w_j logsig(U_j) + b``, ``U_j = ...``) from
:func:`baselines.ann_export.raw_coefficients`. A GEP formula's size is
:func:`gepwb.engine.pareto.formula_complexity` (pareto.csv's complexity).
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp
from sympy.printing.mathml import mathml

from gepwb.report.doc import Equation


def rounded(expr: sp.Expr, digits: int | None = 4) -> sp.Expr:
    """``expr`` with every float rounded to ``digits`` significant digits (display only);
    ``None`` leaves it as it is (an unevaluated expression stays unevaluated)."""
    if digits is None:
        return expr
    return expr.xreplace({f: sp.Float(f, digits) for f in expr.atoms(sp.Float)})


def expr_mathml(expr: sp.Basic) -> str:
    """Presentation MathML of a SymPy expression, products with a centred dot."""
    return mathml(expr, printer="presentation", mul_symbol="dot")


def expr_latex(expr: sp.Basic) -> str:
    """LaTeX of a SymPy expression, products with a centred dot (the exports' formula.tex is
    :func:`gepwb.export.latex_export.to_latex`, from a fitted formula)."""
    return sp.latex(expr, mul_symbol="dot")


def _lhs_mathml(name: str) -> str:
    return expr_mathml(sp.Symbol(name))


def line(lhs: str, expr: sp.Basic) -> tuple[str, str]:
    """(LaTeX, MathML) of ``lhs = expr``."""
    return (f"{expr_latex(sp.Symbol(lhs))} = {expr_latex(expr)}",
            f"<mrow>{_lhs_mathml(lhs)}<mo>=</mo>{expr_mathml(expr)}</mrow>")


#: characters of SymPy's plain text of an expression that one displayed line holds
LINE_WIDTH = 90


def _chunks(expr: sp.Basic, width: int = LINE_WIDTH) -> list[list[sp.Basic]]:
    """The terms of a long sum in printing order, a line's worth at a time (one chunk when the
    expression is not a sum or fits on one line)."""
    if not isinstance(expr, sp.Add) or len(str(expr)) <= width + 20:
        return [[expr]]
    chunks: list[list[sp.Basic]] = [[]]
    used = 0
    for term in expr.as_ordered_terms():
        w = len(str(term)) + 3
        if chunks[-1] and used + w > width:
            chunks.append([])
            used = 0
        chunks[-1].append(term)
        used += w
    return chunks


def equation(label: str, lhs: str, expr: sp.Basic, *, digits: int = 4,
             note: str = "") -> Equation:
    """One displayed equation ``lhs = expr`` (floats rounded to ``digits``); a sum too long for
    one line continues on the next lines (``+ ...``), as the thesis prints its long formulas."""
    chunks = _chunks(rounded(sp.sympify(expr), digits))
    tex, mm = line(lhs, sp.Add(*chunks[0]))
    texs, mms = [tex], [mm]
    for chunk in chunks[1:]:
        part = sp.Add(*chunk)
        first = part.as_ordered_terms()[0] if isinstance(part, sp.Add) else part
        plus = "" if first.could_extract_minus_sign() else "+"  # a minus is printed anyway
        texs.append(rf"\quad {plus} {expr_latex(part)}".replace("  ", " "))
        mms.append(f'<mrow><mspace width="2em"/>{"<mo>+</mo>" if plus else ""}'
                   f"{expr_mathml(part)}</mrow>")
    return Equation(label=label, latex=texs, mathml=mms, note=note)


def lines_equation(label: str, pairs: Sequence[tuple[str, sp.Basic]], *,
                   digits: int | None = 4,
                   note: str = "") -> Equation:
    """Several lines ``lhs_i = expr_i`` shown one under another."""
    tex, mm = zip(*(line(lhs, rounded(e, digits)) for lhs, e in pairs),
                  strict=True)
    return Equation(label=label, latex=list(tex), mathml=list(mm), note=note)


#: logsig(x) = 1 / (1 + e^-x), kept as a named function so the §8.2.1.3 layout stays readable
LOGSIG = sp.Function("logsig")


def _w_lines(w2, b2: float, digits: int, per_line: int = 5) -> tuple[list[str], list[str]]:
    """W = sum_j w_j logsig(U_j) + b in the order j = 1..h, a few terms a line."""
    terms = [(float(w), f"U_{{{j + 1}}}", f"<msub><mi>U</mi><mn>{j + 1}</mn></msub>")
             for j, w in enumerate(w2)]
    texs, mms = [], []
    for start in range(0, len(terms), per_line):
        tex, mm = ("W = ", "<mi>W</mi><mo>=</mo>") if start == 0 else (r"\quad ",
                                                                       '<mspace width="2em"/>')
        for k, (w, u_tex, u_mm) in enumerate(terms[start:start + per_line]):
            sign = "-" if w < 0 else ("" if start == 0 and k == 0 else "+")
            mag = sp.Float(abs(w), digits)
            tex += rf"{sign} {expr_latex(mag)} \cdot \operatorname{{logsig}}({u_tex}) "
            mm += (f"<mo>{sign}</mo>" if sign else "") + (
                f"{expr_mathml(mag)}<mo>&#xB7;</mo><mi>logsig</mi><mo>(</mo>{u_mm}<mo>)</mo>")
        if start + per_line >= len(terms):
            sign = "-" if b2 < 0 else "+"
            tex += f"{sign} {expr_latex(sp.Float(abs(b2), digits))}"
            mm += f"<mo>{sign}</mo>{expr_mathml(sp.Float(abs(b2), digits))}"
        texs.append(tex.strip())
        mms.append(f"<mrow>{mm}</mrow>")
    return texs, mms


def ann_equation(model, feature_names: Sequence[str], target: str, label: str, *,
                 digits: int = 4, note: str = "") -> Equation:
    """The §8.2.1.3 closed form of a fitted SteadyANN on raw inputs (scalings folded in)."""
    from baselines.ann_export import raw_coefficients

    A, c, w2, b2, ys, y0 = raw_coefficients(model)
    xs = [sp.Symbol(n) for n in feature_names]
    W = sp.Symbol("W")
    head = sp.Float(ys) * LOGSIG(W)
    if y0 != 0:
        head = head + sp.Float(y0)
    pairs: list[tuple[str, sp.Basic]] = [(f"U_{j + 1}", sp.Add(
        *[sp.Float(A[j, k]) * xs[k] for k in range(len(xs))], sp.Float(c[j])))
        for j in range(A.shape[0])]
    first = lines_equation(label, [(target, head)], digits=digits)
    rest = lines_equation(label, pairs, digits=digits, note=note)
    w_tex, w_mm = _w_lines(w2, b2, digits)
    return Equation(label, first.latex + w_tex + rest.latex, first.mathml + w_mm + rest.mathml,
                    note=note)
