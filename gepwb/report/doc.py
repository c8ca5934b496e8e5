"""A small document model for the replication report, rendered to HTML and to Markdown.

The report is built once as a list of blocks and written twice (:mod:`gepwb.report.html`,
:mod:`gepwb.report.markdown`), so the two files cannot disagree. Text uses two inline marks
only: ``code`` in backticks and **bold** in double stars.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Heading:
    level: int
    text: str

    @property
    def anchor(self) -> str:
        return re.sub(r"[^a-z0-9]+", "-", self.text.lower()).strip("-")


@dataclass
class Para:
    text: str


@dataclass
class Bullets:
    items: list[str]


@dataclass
class Table:
    """A table: ``columns``, ``rows`` of raw cells (floats are formatted when rendered),
    a ``caption`` and the ``source`` (command and seed) that made it."""

    caption: str
    columns: list[str]
    rows: list[list[Any]]
    source: str = ""
    digits: int = 5
    key: str = ""

    def text_column(self, i: int) -> bool:
        """Whether column ``i`` holds text only (left-aligned, its header too); the first
        column always does. Numbers are right-aligned."""
        cells = [row[i] for row in self.rows if i < len(row) and row[i] is not None]
        return i == 0 or bool(cells) and all(isinstance(c, str) for c in cells)

    def as_json(self) -> dict[str, Any]:
        return {"caption": self.caption, "source": self.source, "digits": self.digits,
                "columns": self.columns,
                "rows": [[_json_cell(c) for c in row] for row in self.rows]}


@dataclass
class Equation:
    """One displayed equation (or several aligned lines): LaTeX for Markdown, MathML for HTML."""

    label: str
    latex: list[str]
    mathml: list[str]
    note: str = ""


@dataclass
class Figure:
    """An SVG figure: inline in HTML, a file ``figure_<name>.svg`` beside the Markdown."""

    name: str
    caption: str
    svg: str


@dataclass
class Document:
    title: str
    blocks: list[Any] = field(default_factory=list)

    def add(self, *blocks: Any) -> Document:
        self.blocks.extend(blocks)
        return self

    def figures(self) -> list[Figure]:
        return [b for b in self.blocks if isinstance(b, Figure)]

    def tables(self) -> list[Table]:
        return [b for b in self.blocks if isinstance(b, Table)]


def _json_cell(c: Any) -> Any:
    if isinstance(c, (np.floating, float)):
        return float(c) if math.isfinite(float(c)) else None
    if isinstance(c, np.integer):
        return int(c)
    if isinstance(c, np.bool_):
        return bool(c)
    return c


def cell_text(c: Any, digits: int = 5) -> str:
    """A table cell as text: floats to ``digits`` significant digits, None as a dash."""
    if c is None:
        return "–"
    if isinstance(c, (bool, np.bool_)):
        return "yes" if c else "no"
    if isinstance(c, (float, np.floating)):
        x = float(c)
        if not math.isfinite(x):
            return "diverged" if math.isnan(x) else ("∞" if x > 0 else "−∞")
        if x != 0 and (abs(x) >= 10 ** (digits + 1) or abs(x) < 1e-4):
            mant, exp = f"{x:.{digits - 1}e}".split("e")
            return f"{mant}×10^{int(exp)}"
        return f"{x:.{digits}g}"
    return str(c)
