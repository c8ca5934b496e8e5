"""Floor 3: a run folder's formula rendered again in any export form (``gepwb export``).

The formula comes from ``DIR/formula.json`` (lossless, validated on load), so any form can be
rendered later, also ones the run did not write. LaTeX is made faithful on the run's training
rows as ``formula.tex`` is (:meth:`gepwb.load.RunModel.latex`: the data file named in the
manifest, when it is still there unchanged), so ``gepwb export DIR --format latex`` prints what
the run wrote.
"""

from __future__ import annotations

from pathlib import Path

from gepwb.errors import GepwbError

FORMATS = ("latex", "python", "sympy", "c")


def render(folder: str | Path, fmt: str, name: str = "model") -> str:
    """The formula of run folder ``folder`` in format ``fmt`` (one of :data:`FORMATS`)."""
    from gepwb.export import formula_from_json, to_c, to_python, to_sympy_string
    from gepwb.load import load_run

    folder = Path(folder)
    if fmt not in FORMATS:
        raise GepwbError(f"unknown format {fmt!r}; choose from {', '.join(FORMATS)}")
    if not folder.is_dir():
        raise GepwbError(f"run folder not found: {folder}")
    path = folder / "formula.json"
    if not path.is_file():
        raise GepwbError(f"no formula.json in {folder} (not a gepwb evolve run folder?)")
    if fmt == "latex":
        return load_run(folder).latex()
    formula = formula_from_json(path.read_text())
    if fmt == "python":
        return to_python(formula, name=name)
    if fmt == "c":
        return to_c(formula, name=name)
    return to_sympy_string(formula) + "\n"
