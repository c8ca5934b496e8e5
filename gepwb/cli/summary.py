"""The short summary every command ends with, as aligned lines or as one JSON object.

A summary is an ordered mapping (the JSON object of ``--json``) plus the lines shown to a
person. :func:`emit` prints one or the other on stdout; :func:`score_text` formats a block of
scores the same way for every command (steady-state, dynamic, baselines, GEP).

:func:`readable_formula` is the formula as a person reads it: SymPy's plain form with each
constant rounded to the fewest significant digits (at least 4) whose predictions stay within
1e-5 of the formula's own range on the data, so that the printed formula is faithful.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

#: above this many characters the summary names the file instead of printing the formula
MAX_FORMULA_CHARS = 600


def _clean(obj: Any) -> Any:
    """JSON-safe: numpy scalars to Python numbers, NaN/inf to None, tuples to lists."""
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def emit(title: str, lines: Sequence[tuple[str, str]], payload: Mapping[str, Any],
         as_json: bool) -> None:
    """Print the summary: ``payload`` as one JSON object, or ``title`` and aligned lines."""
    if as_json:
        print(json.dumps(_clean(payload), allow_nan=False))
        return
    print(title)
    width = max((len(k) for k, _ in lines), default=0)
    for key, text in lines:
        print(f"  {key.ljust(width)}  {text}")


def num(x: float | None, digits: int = 5) -> str:
    """``x`` to ``digits`` significant digits; ``n/a`` for None or non-finite."""
    if x is None or not math.isfinite(float(x)):
        return "n/a"
    return f"{float(x):.{digits}g}"


def score_text(scores: Mapping[str, Any] | None, n: int | None = None) -> str:
    """``R 0.99123  RMSE 1.2345  (63 rows)`` from a scores block of :mod:`gepwb.metrics`."""
    if not scores:
        return "n/a"
    if scores.get("diverged"):
        return f"diverged at sample {scores.get('diverged_at')}"
    text = f"R {num(scores.get('R'))}  RMSE {num(scores.get('RMSE'))}"
    return text + (f"  ({n} rows)" if n is not None else "")


def pick(scores: Mapping[str, Any] | None, keys: Sequence[str] = ("R", "RMSE", "MSE", "MAE",
                                                                   "MAPE")) -> dict[str, Any]:
    """The named scores of a block (all of them when present), for the JSON summary."""
    if not scores:
        return {}
    out = {k: scores[k] for k in keys if k in scores}
    if "diverged" in scores:
        out["diverged"] = scores["diverged"]
    return out


def seconds_text(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.2f} s"
    minutes, s = divmod(seconds, 60.0)
    return f"{int(minutes)} min {s:.0f} s"


# ----------------------------------------------------------------------------- the formula


def _round_floats(expr: Any, digits: int) -> Any:
    import sympy as sp

    return expr.xreplace({f: sp.Float(f"{float(f):.{digits}g}", 15) for f in expr.atoms(sp.Float)})


def readable_formula(formula: Any, X: np.ndarray | None = None, *, min_digits: int = 4,
                     rtol: float = 1e-5) -> tuple[str, int, int]:
    """``(text, size, digits)``: the plain SymPy form with constants rounded faithfully.

    ``size`` counts the nodes of the plain expression tree; ``digits`` is the number of
    significant digits kept. Without data rows ``X`` the constants keep ``min_digits`` + 2.
    """
    import sympy as sp

    from gepwb.export import to_sympy

    expr = to_sympy(formula, exact=False)
    size = sum(1 for _ in sp.preorder_traversal(expr))
    names = list(formula.feature_names)
    symbols = [sp.Symbol(n) for n in names]
    if X is None or not expr.atoms(sp.Float):
        digits = min_digits + 2
        return _text(_round_floats(expr, digits)), size, digits
    cols = [np.asarray(X[:, i], dtype=float) for i in range(X.shape[1])]

    def values(e: Any) -> np.ndarray:
        fn = sp.lambdify(symbols, e, "numpy")
        with np.errstate(all="ignore"):
            return np.broadcast_to(np.asarray(fn(*cols), dtype=float), (X.shape[0],))

    try:
        ref = values(expr)
    except Exception:  # noqa: BLE001 - a form numpy cannot evaluate: keep full digits
        return _text(expr), size, 17
    finite = np.isfinite(ref)
    scale = float(np.ptp(ref[finite])) if finite.any() else 0.0
    scale = scale or float(np.max(np.abs(ref[finite]), initial=1.0)) or 1.0
    for digits in range(min_digits, 17):
        rounded = _round_floats(expr, digits)
        got = values(rounded)
        same = np.isfinite(got) == finite
        if same.all() and np.all(np.abs(got[finite] - ref[finite]) <= rtol * scale):
            return _text(rounded), size, digits
    return _text(expr), size, 17


def _text(expr: Any) -> str:
    import sympy as sp

    class Short(sp.printing.str.StrPrinter):
        def _print_Float(self, e: Any) -> str:
            return f"{float(e):.15g}"

    return Short().doprint(expr)


def formula_line(text: str, folder: str | None = None) -> str:
    """The formula, or a pointer to ``formula.txt`` when it is too long to read in a line."""
    if len(text) <= MAX_FORMULA_CHARS:
        return text
    where = f" (see {folder}/formula.txt)" if folder else ""
    return f"{text[:MAX_FORMULA_CHARS - 60]} ... [{len(text)} characters{where}]"
