"""Floor 2: the code of a NARX difference equation (GEP-NARX's run folder).

:func:`difference_equation_tex` writes ``formula.tex`` as y(t) = f(y(t-1), ..., u(t-nk), ...)
(thesis Eq. 8.17); :func:`simulate_source` and :func:`simulate_c_source` add the free run
(the parallel model, §5.7) to formula.py and formula.c beside the one-step ``model`` that
:func:`gepwb.export.to_python` and :func:`gepwb.export.to_c` render. Each reads a fitted
:class:`gepwb.engine.narx.GEPNARX` (its ``lags_``, ``formula_``, ``bound_``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import sympy as sp

from gepwb.export import to_sympy
from gepwb.export.latex_export import name_latex
from gepwb.export.names import code_names


def signal_names(model: Any) -> tuple[list[str], list[list[int]]]:
    """The model's own input names in its regressors (``u``, or ``u1``, ``u2``, ...) and
    their delays."""
    lags = model.lags_
    names = ["u"] if lags.n_inputs == 1 else [f"u{i + 1}" for i in range(lags.n_inputs)]
    return names, lags.input_lags



def difference_equation_tex(model: Any, inputs: list[str], output: str) -> str:
    """``formula.tex`` of a NARX run: y(t) = f(y(t-1), ..., u(t-nk), ...) in LaTeX."""
    t = sp.Symbol("t")
    lags, formula = model.lags_, model.formula_
    expr = to_sympy(formula, exact=False)
    ours, delays = signal_names(model)
    sub: dict[str, Any] = {f"y_lag{i}": sp.Function(name_latex(output))(t - i)
                           for i in range(1, lags.na + 1)}
    for code, real, ks in zip(ours, inputs, delays, strict=True):
        sub.update({(f"{code}_lag{k}" if k else code): sp.Function(name_latex(real))(t - k)
                    for k in ks})
    expr = expr.subs({s: sub[s.name] for s in expr.free_symbols if s.name in sub})
    expr = expr.xreplace({n: sp.Float(n, 6) for n in expr.atoms(sp.Float)})
    regs = ", ".join(model.feature_names_in_)
    return (f"% GEP-NARX difference equation (thesis Eq. 8.17); regressors {regs}; constants "
            f"to 6 digits (formula.json holds them exactly)\n"
            f"{name_latex(output)}(t) = {sp.latex(expr)}\n")


def simulate_source(model: Any, inputs: Sequence[str]) -> str:
    """Python source of ``simulate(*, y_init, <one keyword per input column>)`` for
    formula.py: the free run of the one-step ``model``, NaN from the sample where it leaves
    the finite numbers or the bound."""
    lags = model.lags_
    ours, delays = signal_names(model)
    kw = code_names(list(inputs))
    kwargs = [f"y_lag{i}=y[t - {i}]" for i in range(1, lags.na + 1)]
    for code, arg, ks in zip(ours, kw, delays, strict=True):
        kwargs += [f"{code}_lag{k}={arg}[t - {k}]" if k else f"{code}={arg}[t]" for k in ks]
    named = ", ".join(f"{c} is {a}" for c, a in zip(signal_names(model)[0], kw, strict=True))
    ours = kw
    args = ", ".join(ours)
    lines = [
        "", "", f"MAX_LAG = {lags.max_lag}", f"BOUND = {float(model.bound_)!r}",
        f"INPUTS = {tuple(ours)!r}", f"# in the regressors' names, {named}", "", "",
        f"def simulate(*, y_init, {args}):",
        '    """Free run (parallel model): y(t) from its own past outputs, started from the first',
        "    MAX_LAG values of y_init; as long as the inputs; NaN from the sample where it",
        '    diverges (non-finite or |y| > BOUND)."""',
    ]
    lines += [f"    {c} = np.asarray({c}, dtype=float).ravel()" for c in ours]
    lines += [
        "    y0 = np.asarray(y_init, dtype=float).ravel()",
        "    if y0.size < MAX_LAG:",
        '        raise ValueError(f"simulate needs {MAX_LAG} initial outputs")',
        *([f"    if len({{{', '.join(f'{c}.size' for c in ours)}}}) != 1:",
           '        raise ValueError("the inputs must have the same length")']
          if len(ours) > 1 else []),
        f"    y = np.full({ours[0]}.size, np.nan)",
        "    y[:MAX_LAG] = y0[:MAX_LAG]",
        "    for t in range(MAX_LAG, y.size):",
        f"        v = float(model({', '.join(kwargs)}))",
        "        if not np.isfinite(v) or abs(v) > BOUND:",
        "            break",
        "        y[t] = v",
        "    return y",
    ]
    return "\n".join(lines) + "\n"


def simulate_c_source(model: Any, inputs: Sequence[str]) -> str:
    """C99 ``simulate`` for formula.c: the free run of ``model`` over n samples in place, one
    input array per input column (named after it)."""
    lags = model.lags_
    _, delays = signal_names(model)
    ours = code_names(list(inputs))
    args = [f"y[t - {i}]" for i in range(1, lags.na + 1)]
    for code, ks in zip(ours, delays, strict=True):
        args += [f"{code}[t - {k}]" for k in ks]
    params = ", ".join(f"const double *{c}" for c in ours)
    return "\n".join([
        "", f"#define GEPWB_MAX_LAG {lags.max_lag}",
        f"#define GEPWB_BOUND {float(model.bound_)!r}", "",
        "/* Free run: y[0..GEPWB_MAX_LAG-1] hold the initial outputs; fills the rest of y from",
        "   the inputs; returns n, or the sample where it diverged (from there y is NAN). */",
        f"int simulate(int n, double *y, {params})", "{",
        "    for (int t = GEPWB_MAX_LAG; t < n; ++t) {",
        f"        const double v = model({', '.join(args)});",
        "        if (!isfinite(v) || fabs(v) > GEPWB_BOUND) {",
        "            for (int s = t; s < n; ++s) y[s] = NAN;",
        "            return t;", "        }", "        y[t] = v;", "    }", "    return n;", "}",
        ""])
