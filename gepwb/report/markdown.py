"""The report as GitHub Markdown: pipe tables, $$ LaTeX $$ equations, figures as SVG files
``figure_<name>.svg`` beside it (GitHub does not show inline SVG or data URIs)."""

from __future__ import annotations

from gepwb.report.doc import (
    Bullets,
    Document,
    Equation,
    Figure,
    Heading,
    Para,
    Table,
    cell_text,
)


def _esc(text: str) -> str:
    return text.replace("|", "\\|")


def _table(t: Table) -> list[str]:
    lines = [f"**{t.caption}**", "", "| " + " | ".join(_esc(c) for c in t.columns) + " |",
             "|" + "|".join(":---" if t.text_column(i) else "---:"
                            for i in range(len(t.columns))) + "|"]
    lines += ["| " + " | ".join(_esc(cell_text(c, t.digits)) for c in row) + " |"
              for row in t.rows]
    if t.source:
        lines += ["", f"<sub>Made by: {t.source}</sub>"]
    return lines + [""]


def render(doc: Document, prefix: str = "figure_") -> str:
    """The whole report as Markdown text; figures are referenced as ``<prefix><name>.svg``."""
    out: list[str] = []
    n_fig = 0
    for b in doc.blocks:
        if isinstance(b, Heading):
            out += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Para):
            out += [b.text, ""]
        elif isinstance(b, Bullets):
            out += [f"- {i}" for i in b.items] + [""]
        elif isinstance(b, Table):
            out += _table(b)
        elif isinstance(b, Equation):
            out += [f"**{b.label}**", ""]
            for tex in b.latex:
                out += ["$$", tex, "$$", ""]
            if b.note:
                out += [b.note, ""]
        elif isinstance(b, Figure):
            n_fig += 1
            out += [f"![Figure {n_fig}]({prefix}{b.name}.svg)", "",
                    f"*Figure {n_fig}.* {b.caption}", ""]
        else:  # pragma: no cover - programming error
            raise TypeError(f"unknown block {type(b).__name__}")
    return "\n".join(out)
