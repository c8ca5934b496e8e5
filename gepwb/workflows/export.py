"""Floor 3: a run folder's formula rendered again in any export form (``gepwb export``).

The formula comes from ``DIR/formula.json`` (lossless, validated on load), so any form can be
rendered later, also ones the run did not write. The envelope's box comes from
``DIR/envelope.json``: as in the run's own files, each protection the box proves idle is
dropped (:mod:`gepwb.export.protections`) and the output says so; ``exact=True`` keeps every
protection (a formula valid outside the box too). LaTeX is made faithful on the run's training
rows as ``formula.tex`` is (the data file named in the manifest, when it is still there
unchanged, and the training targets of ``predictions.csv``), so ``gepwb export DIR --format
latex`` prints what the run wrote.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import open_regular, read_regular
from gepwb.errors import GepwbError
from gepwb.load import MAX_JSON_BYTES

FORMATS = ("latex", "python", "sympy", "c")
#: the deepest formula the SymPy-based formats (latex, sympy) render: SymPy's automatic
#: simplification walks the whole argument of each function it builds, so its time grows
#: with the square of the depth (measured: 400 nested levels 4.5 s, 2,000 levels over 120 s);
#: the python and c formats render any formula gepwb loads
SYMPY_MAX_DEPTH = 500


def formula_depth(formula: Any) -> int:
    """The nesting depth of a formula's deepest gene tree (walked without recursion)."""
    stack = [(tree, 1) for tree in formula.genes]
    deepest = 0
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        if node[0] == "f":
            stack.extend((child, depth + 1) for child in node[2])
    return deepest


def check_sympy_depth(formula: Any, fmt: str) -> None:
    """Refuse a formula deeper than :data:`SYMPY_MAX_DEPTH` for the latex and sympy formats,
    in one line naming the limit and the formats that render it."""
    if fmt not in ("latex", "sympy"):
        return
    depth = formula_depth(formula)
    if depth > SYMPY_MAX_DEPTH:
        raise GepwbError(f"the formula is nested {depth:,} levels deep, beyond the limit of "
                         f"{SYMPY_MAX_DEPTH} for --format {fmt} (SymPy's time grows with the "
                         "square of the depth); --format python or c renders it")


def model_box(model: Any) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The envelope box of a fitted GEPRegressor (``envelope_``), or None without one."""
    env = getattr(model, "envelope_", None)
    if env is None:
        return None
    return tuple(map(float, env.lower)), tuple(map(float, env.upper))


def protection_record(formula: Any, box: Any) -> dict[str, Any]:
    """``envelope.json``'s ``protections``, ``dropped_protections``, ``kept_protections`` and
    a one-line ``protections_note`` for the formula over ``box``."""
    from gepwb.export.protections import find_protections

    prot = find_protections(formula, box)
    return {**prot.record(), "protections_note": prot.note()}


def read_box(folder: Path, feature_names: list[str]) -> tuple[tuple[float, ...],
                                                              tuple[float, ...]] | None:
    """The box of ``folder/envelope.json`` (validated), or None when the run has none."""
    from gepwb.export.protections import box_from_record
    from gepwb.load import loads_bounded

    path = folder / "envelope.json"
    if not os.path.lexists(path):
        return None
    try:
        record = loads_bounded(read_regular(path, "envelope", limit=MAX_JSON_BYTES)
                               .decode("utf-8"), str(path))
    except (UnicodeDecodeError, GepwbError) as exc:
        raise GepwbError(f"{path} cannot be used ({exc}); remove it or pass --exact") from None
    return box_from_record(record, feature_names)


def _train_targets(folder: Path) -> np.ndarray | None:
    """``y_true`` of the training rows in ``predictions.csv`` (row order), or None."""
    path = folder / "predictions.csv"
    if not path.is_file():
        return None
    try:
        with open(open_regular(path, "predictions"), encoding="utf-8", newline="") as fh:
            rows = [(int(r["row"]), float(r["y_true"])) for r in csv.DictReader(fh)
                    if r.get("split") == "train"]
    except (KeyError, ValueError, TypeError, UnicodeDecodeError, OSError):
        return None
    rows.sort()
    return np.array([v for _, v in rows]) if rows else None


def render_with_note(folder: str | Path, fmt: str, name: str = "model",
                     exact: bool = False) -> tuple[str, str]:
    """``(text, note)``: the formula of run folder ``folder`` in format ``fmt`` and a line on
    the protections dropped over the run's envelope box (empty with ``exact``)."""
    from gepwb.export import to_c, to_latex, to_python, to_sympy_string
    from gepwb.export.protections import find_protections
    from gepwb.load import load_run, read_formula

    folder = Path(folder)
    if fmt not in FORMATS:
        raise GepwbError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
    if not folder.is_dir():
        raise GepwbError(f"run folder not found: {folder}")
    path = folder / "formula.json"
    if not os.path.lexists(path):
        raise GepwbError(f"no formula.json in {folder} (not a gepwb evolve run folder?)")
    formula = read_formula(path)
    check_sympy_depth(formula, fmt)
    box = None if exact else read_box(folder, list(formula.feature_names))
    note = "" if box is None else find_protections(formula, box).note() + \
        " (valid inside the envelope box only; --exact keeps every protection)"
    if fmt == "latex":
        run = load_run(folder)
        X = run.training_rows()
        y = _train_targets(folder) if X is not None else None
        y = y if y is not None and X is not None and y.size == X.shape[0] else None
        text = to_latex(formula, target=run.target, X=X, y=y, box=box)
    elif fmt == "python":
        text = to_python(formula, name=name, box=box)
    elif fmt == "c":
        text = to_c(formula, name=name, box=box)
    else:
        text = to_sympy_string(formula, box=box) + "\n"
    return text, note


def render(folder: str | Path, fmt: str, name: str = "model", exact: bool = False) -> str:
    """The formula of run folder ``folder`` in format ``fmt`` (one of :data:`FORMATS`)."""
    return render_with_note(folder, fmt, name, exact)[0]


def envelope_with_protections(envelope_json: Mapping[str, Any] | None, formula: Any,
                              box: Any) -> dict[str, Any] | None:
    """``envelope.json``'s record with the protection counts of the exported formula."""
    if envelope_json is None or box is None:
        return None if envelope_json is None else dict(envelope_json)
    try:
        return {**envelope_json, **protection_record(formula, box)}
    except (RecursionError, GepwbError):  # a formula too deep to walk: the fit is kept
        return dict(envelope_json)
