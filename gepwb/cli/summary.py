"""The short summary every command ends with, as aligned lines or as one JSON object.

A summary is an ordered mapping (the JSON object of ``--json``) plus the lines shown to a
person. :func:`emit` prints one or the other on stdout; :func:`score_text` formats a block of
scores the same way for every command (steady-state, dynamic, baselines, GEP), so a baseline
command can call them too.

:func:`readable_formula` is the formula as a person reads it, the form of ``formula.tex``:
plain, numbers folded, each constant rounded to the fewest significant digits (at least 6)
whose predictions stay within 1e-6 of the target's range on the training rows.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.engine.pareto import formula_complexity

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
    """Print the summary: ``payload`` as one JSON object, or ``title`` and ``key: text`` lines."""
    if as_json:
        print(json.dumps(_clean(payload), allow_nan=False))
        return
    print(title)
    for key, text in lines:
        print(f"  {key}: {text}")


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


def dynamic_lines(metrics: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, str]]:
    """``train one_step: R .. RMSE ..`` lines of a dynamic run's ``metrics.json`` (one-step and
    free run always on separate lines, never mixed up)."""
    return [(f"{split} {mode}", score_text(block.get(mode)))
            for split, block in metrics.items() for mode in ("one_step", "free_run")]


def dynamic_payload(metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """``{split: {"one_step": scores, "free_run": scores}}`` for a JSON summary."""
    return {split: {mode: pick(block.get(mode)) for mode in ("one_step", "free_run")}
            for split, block in metrics.items()}


def seconds_text(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.2f} s"
    minutes, s = divmod(seconds, 60.0)
    return f"{int(minutes)} min {s:.0f} s"


# ----------------------------------------------------------------------------- the formula


def readable_formula(formula: Any, X: np.ndarray | None = None, y: np.ndarray | None = None,
                     *, digits: int = 6, tol: float = 1e-6, exact_file: Any = None,
                     box: Any = None) -> tuple[str, int, int | None]:
    """``(text, size, digits)``: the formula as ``formula.tex`` prints it, in plain text.

    With the training rows ``X`` (and ``y``) the form is the one of
    :func:`gepwb.export.faithful.faithful_expression`: numbers folded, constants rounded to the
    fewest digits (at least ``digits``) that keep the predictions within ``tol`` times the
    target's range. Without rows, or for a formula too large to simplify, the exact formula
    (``formula.txt``, read from ``exact_file`` when given: rendering a large formula again
    would cost as long as its export) is given and ``digits`` is None. ``size`` counts the
    expressed nodes.
    """
    from gepwb.export import to_sympy_string
    from gepwb.export.faithful import faithful_expression

    size = formula_complexity(formula)
    form = None if X is None else faithful_expression(formula, X, y=y, digits=digits, tol=tol,
                                                      box=box)
    if form is None:
        if exact_file is not None and Path(exact_file).is_file():
            return Path(exact_file).read_text().strip(), size, None
        return to_sympy_string(formula), size, None
    return _text(form.expr), size, form.digits


def protections(formula: Any, box: Any = None) -> list[str]:
    """The protected primitives the formula uses, each with its one-line rule (the summary's
    formula is the plain form, as formula.tex's; formula.txt is exact). With the envelope
    ``box``: only those that can trigger in it, and how many the box proves idle."""
    from gepwb.export.protections import find_protections
    from gepwb.export.sympy_export import primitives_used

    used = [p for p in primitives_used(formula) if p.protected]
    if box is None:
        return [f"{p.name}: {p.protected}" for p in used]
    prot = find_protections(formula, box)
    kept = set(prot.kept())
    rules = [f"{p.name}: {p.protected} (can trigger in the box)" for p in used
             if p.name in kept or p.guarded_arg is None]
    return rules + ([f"{prot.n_idle} of {prot.n_total} proven idle over the box and dropped"]
                    if prot.n_total else [])


def _text(expr: Any) -> str:
    """SymPy's ``str`` form; a rounded Float prints the digits it was rounded to."""
    return str(expr)


def formula_line(text: str, folder: str | None = None) -> str:
    """The formula, or a pointer to ``formula.txt`` when it is too long to read in a line."""
    if len(text) <= MAX_FORMULA_CHARS:
        return text
    where = f" (see {folder}/formula.txt)" if folder else ""
    return f"{text[:MAX_FORMULA_CHARS - 60]} ... [{len(text)} characters{where}]"


def shape_lines(results: Sequence[Any]) -> list[tuple[str, str]]:
    """One summary line per shape constraint (``GEPRegressor.shape_``): its verdict, how it
    was reached and the bounds of the constrained quantity."""
    lines = []
    for r in results:  # an unbounded side (a pole on the box's face, say) as -inf / inf
        lo, hi = (num(v, 4) if not (isinstance(v, float) and math.isinf(v))
                  else ("inf" if v > 0 else "-inf") for v in r.bounds)
        how = ("by interval bounds over the box" if r.verdict == "certified"
               else f"on {r.points:,} points ({r.method})" if r.points else f"by {r.method}")
        what = "value" if r.constraint.startswith(("positive", "bounds")) else "derivative"
        lines.append(("shape", f"{r.constraint} {r.verdict} {how}; {what} in [{lo}, {hi}]"))
    return lines
