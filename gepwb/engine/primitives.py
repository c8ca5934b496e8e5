"""The function set of the GEP engine: one record per primitive.

Each :class:`Primitive` holds, in one place, everything that must agree for a formula to mean the
same thing everywhere: the vectorised numpy form used by the evaluator, its protected semantics,
the exact SymPy form, the plain (readable) SymPy form for LaTeX, and the numpy-source and C
templates used by the code exporters. No export keeps a mapping of its own (the drift that
design.md warns about in geppy).

The set is Table 8.4's (+, -, *, /, power, exp, ln, log, sqrt, x^2, x^3, 1/x), plus sin and cos
(used in the thesis's Eqs. 8.1-8.2) and tanh.

Protected semantics (``EPS`` = 1e-10):

- ``div(a, b)`` = a / b where |b| > EPS, else 1;  ``inv(x)`` = 1 / x where |x| > EPS, else 1;
- ``ln(x)`` = ln|x| where |x| > EPS, else 0;  ``log10(x)`` likewise;
- ``sqrt(x)`` = sqrt(|x|);  ``pow(a, b)`` = |a|^b.

Everything else is plain. Values that still overflow (exp of a large number, |a|^b with a = 0 and
b < 0) become inf and are penalised by the evaluator: NaN and inf never reach selection.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import sympy as sp

EPS = 1e-10

# integer codes for the evaluator kernels (stable: they are saved in checkpoints)
OP_CODES = {
    "add": 0, "sub": 1, "mul": 2, "div": 3, "pow": 4, "exp": 5, "ln": 6, "log10": 7,
    "sqrt": 8, "sq": 9, "cube": 10, "inv": 11, "sin": 12, "cos": 13, "tanh": 14,
}


def _div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.where(np.abs(b) > EPS, a / np.where(np.abs(b) > EPS, b, 1.0), 1.0)


def _inv(x: np.ndarray) -> np.ndarray:
    return np.where(np.abs(x) > EPS, 1.0 / np.where(np.abs(x) > EPS, x, 1.0), 1.0)


def _ln(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    return np.where(ax > EPS, np.log(np.where(ax > EPS, ax, 1.0)), 0.0)


def _log10(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    return np.where(ax > EPS, np.log10(np.where(ax > EPS, ax, 1.0)), 0.0)


def _pow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.power(np.abs(a), b)


def _real_number(x: sp.Expr) -> bool:
    """True for a concrete, finite real number: the protection can then be decided now."""
    return bool(x.is_number and x.is_finite and x.is_real)


def _sp_div(a: sp.Expr, b: sp.Expr) -> sp.Expr:
    if _real_number(b):
        return a / b if abs(float(b)) > EPS else sp.Integer(1)
    return sp.Piecewise((a / b, sp.Abs(b) > EPS), (sp.Integer(1), True))


def _sp_inv(x: sp.Expr) -> sp.Expr:
    if _real_number(x):
        return 1 / x if abs(float(x)) > EPS else sp.Integer(1)
    return sp.Piecewise((1 / x, sp.Abs(x) > EPS), (sp.Integer(1), True))


def _sp_ln(x: sp.Expr) -> sp.Expr:
    if _real_number(x):
        return sp.log(sp.Abs(x)) if abs(float(x)) > EPS else sp.Integer(0)
    return sp.Piecewise((sp.log(sp.Abs(x)), sp.Abs(x) > EPS), (sp.Integer(0), True))


def _sp_log10(x: sp.Expr) -> sp.Expr:
    if _real_number(x):
        return sp.log(sp.Abs(x), 10) if abs(float(x)) > EPS else sp.Integer(0)
    return sp.Piecewise((sp.log(sp.Abs(x), 10), sp.Abs(x) > EPS), (sp.Integer(0), True))


@dataclass(frozen=True)
class Primitive:
    """One function of the function set.

    ``numpy``: vectorised protected evaluator; ``sympy``: the exact SymPy form (protection as
    ``Piecewise``); ``sympy_plain``: the readable form (protection dropped) used for LaTeX, whose
    legend states the protection; ``py``/``c``: source templates with ``{0}``, ``{1}`` for the
    arguments (protected ones call the helpers of :mod:`gepwb.export`); ``protected``: the
    one-line statement of the protection, or "" when the function is plain.
    """

    name: str
    arity: int
    numpy: Callable[..., np.ndarray]
    sympy: Callable[..., sp.Expr]
    sympy_plain: Callable[..., sp.Expr]
    py: str
    c: str
    protected: str = ""

    @property
    def code(self) -> int:
        return OP_CODES[self.name]


PRIMITIVES: dict[str, Primitive] = {
    p.name: p
    for p in (
        Primitive("add", 2, np.add, lambda a, b: a + b, lambda a, b: a + b,
                  "({0} + {1})", "({0} + {1})"),
        Primitive("sub", 2, np.subtract, lambda a, b: a - b, lambda a, b: a - b,
                  "({0} - {1})", "({0} - {1})"),
        Primitive("mul", 2, np.multiply, lambda a, b: a * b, lambda a, b: a * b,
                  "({0} * {1})", "({0} * {1})"),
        Primitive("div", 2, _div, _sp_div, lambda a, b: a / b,
                  "_pdiv({0}, {1})", "gepwb_pdiv({0}, {1})",
                  "a / b is 1 where |b| <= 1e-10"),
        Primitive("pow", 2, _pow, lambda a, b: sp.Abs(a) ** b, lambda a, b: sp.Abs(a) ** b,
                  "np.power(np.abs({0}), {1})", "pow(fabs({0}), {1})"),
        Primitive("exp", 1, np.exp, sp.exp, sp.exp, "np.exp({0})", "exp({0})"),
        Primitive("ln", 1, _ln, _sp_ln, lambda x: sp.log(sp.Abs(x)),
                  "_pln({0})", "gepwb_pln({0})", "ln|x| is 0 where |x| <= 1e-10"),
        Primitive("log10", 1, _log10, _sp_log10, lambda x: sp.log(sp.Abs(x), 10),
                  "_plog10({0})", "gepwb_plog10({0})", "log10|x| is 0 where |x| <= 1e-10"),
        Primitive("sqrt", 1, lambda x: np.sqrt(np.abs(x)), lambda x: sp.sqrt(sp.Abs(x)),
                  lambda x: sp.sqrt(sp.Abs(x)), "np.sqrt(np.abs({0}))", "sqrt(fabs({0}))"),
        Primitive("sq", 1, np.square, lambda x: x**2, lambda x: x**2,
                  "np.square({0})", "(({0}) * ({0}))"),
        Primitive("cube", 1, lambda x: x * x * x, lambda x: x**3, lambda x: x**3,
                  "(({0}) * ({0}) * ({0}))", "(({0}) * ({0}) * ({0}))"),
        Primitive("inv", 1, _inv, _sp_inv, lambda x: 1 / x,
                  "_pinv({0})", "gepwb_pinv({0})", "1 / x is 1 where |x| <= 1e-10"),
        Primitive("sin", 1, np.sin, sp.sin, sp.sin, "np.sin({0})", "sin({0})"),
        Primitive("cos", 1, np.cos, sp.cos, sp.cos, "np.cos({0})", "cos({0})"),
        Primitive("tanh", 1, np.tanh, sp.tanh, sp.tanh, "np.tanh({0})", "tanh({0})"),
    )
}

#: aliases accepted from users (``--functions +,-,*,/,sqrt``)
ALIASES = {
    "+": "add", "-": "sub", "*": "mul", "/": "div", "^": "pow", "**": "pow", "power": "pow",
    "log": "ln", "x2": "sq", "x^2": "sq", "square": "sq", "x3": "cube", "x^3": "cube",
    "1/x": "inv", "reciprocal": "inv",
}

#: Table 8.4's function set plus sin, cos (Eqs. 8.1-8.2) and tanh
ALL_FUNCTIONS = tuple(PRIMITIVES)
DEFAULT_FUNCTIONS = ("add", "sub", "mul", "div")


def resolve_functions(names: Sequence[str] | str) -> tuple[Primitive, ...]:
    """Look up a user's function list (names or aliases; a comma-separated string is fine)."""
    if isinstance(names, str):
        names = [n for n in names.split(",") if n.strip()]
    out: list[Primitive] = []
    for raw in names:
        key = ALIASES.get(raw.strip(), raw.strip())
        if key not in PRIMITIVES:
            raise ValueError(
                f"unknown function {raw!r}; choose from {', '.join(PRIMITIVES)} "
                f"or the aliases {', '.join(ALIASES)}"
            )
        if PRIMITIVES[key] not in out:
            out.append(PRIMITIVES[key])
    if not out:
        raise ValueError("the function set is empty")
    return tuple(out)
