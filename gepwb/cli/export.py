"""``gepwb export DIR --format latex|python|sympy|c``: print a run's formula in that form.

The formula is read from ``DIR/formula.json`` (written by ``gepwb evolve``; lossless), so any
format can be rendered again later, also ones a run did not write. The target name for the
LaTeX left-hand side comes from ``DIR/manifest.json`` when present.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gepwb.errors import GepwbError

FORMATS = ("latex", "python", "sympy", "c")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="print a run folder's formula as LaTeX, Python, SymPy or C",
        description="Render DIR/formula.json in the chosen format on stdout.",
    )
    p.add_argument("dir", metavar="DIR", help="run folder of gepwb evolve")
    p.add_argument("--format", choices=FORMATS, required=True)
    p.add_argument("--name", default="model", help="function name (python and c formats)")
    p.set_defaults(func=run)


def _target(folder: Path) -> str | None:
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return None
    try:
        target = json.loads(manifest.read_text()).get("target")
    except (json.JSONDecodeError, AttributeError):
        return None
    return target if isinstance(target, str) else None


def render(folder: str | Path, fmt: str, name: str = "model") -> str:
    """The formula of run folder ``folder`` in format ``fmt`` (one of :data:`FORMATS`)."""
    from gepwb.export import formula_from_json, to_c, to_latex, to_python, to_sympy_string

    folder = Path(folder)
    if not folder.is_dir():
        raise GepwbError(f"run folder not found: {folder}")
    path = folder / "formula.json"
    if not path.is_file():
        raise GepwbError(f"no formula.json in {folder} (not a gepwb evolve run folder?)")
    formula = formula_from_json(path.read_text())
    if fmt == "latex":
        return to_latex(formula, target=_target(folder))
    if fmt == "python":
        return to_python(formula, name=name)
    if fmt == "c":
        return to_c(formula, name=name)
    if fmt == "sympy":
        return to_sympy_string(formula) + "\n"
    raise GepwbError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")


def run(args: argparse.Namespace) -> int:
    print(render(args.dir, args.format, args.name), end="")
    return 0
