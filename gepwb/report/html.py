"""The report as one self-contained HTML file: inline CSS, inline SVG figures, MathML
equations; no script, no stylesheet or image loaded from anywhere."""

from __future__ import annotations

import html
import re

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

CSS = """
body { font-family: "DejaVu Sans", Arial, sans-serif; max-width: 1180px; margin: 0 auto;
       padding: 1em 2em 4em; color: #111; line-height: 1.45; background: #fff; }
h1 { border-bottom: 3px solid #224; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #889; margin-top: 2em; }
h3 { margin-top: 1.6em; }
table { border-collapse: collapse; margin: .6em 0 .2em; font-size: 0.88em; }
th, td { border: 1px solid #bbc; padding: 2px 7px; text-align: right; }
th { background: #e8ebf3; }
td.t, th.t { text-align: left; }
td:first-child, th:first-child { text-align: left; }
caption { caption-side: top; text-align: left; font-weight: bold; padding: .3em 0; }
p.source { font-size: .8em; color: #445; margin-top: 0; }
code { background: #f2f2f6; padding: 0 3px; font-size: .92em; }
div.eq { margin: .5em 0 .9em; overflow-x: auto; }
div.eq p.label { font-weight: bold; margin: .2em 0; }
math[display="block"] { margin: .25em 0 .25em 1.5em; font-size: 1.08em; }
figure { margin: 1em 0 1.5em; }
figure svg { max-width: 100%; height: auto; }
figcaption { font-size: .9em; color: #223; }
nav ul { columns: 2; }
"""


def inline(text: str) -> str:
    """Escape ``text`` and apply the two inline marks (``code``, **bold**) and 10^n powers."""
    parts = html.escape(text, quote=False).split("`")
    if len(parts) % 2 == 0:  # an unpaired backtick is shown as it is
        parts[-2:] = [parts[-2] + "`" + parts[-1]]
    for i in range(0, len(parts), 2):  # outside code spans only: a formula's ** stays as is
        parts[i] = re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", parts[i])
        parts[i] = re.sub(r"×10\^(-?\d+)", r"×10<sup>\1</sup>", parts[i])
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


NUMERIC = re.compile(r"[-+0-9.,×^e–−\s]*")


def _td(c, digits: int, text_column: bool) -> str:
    text = cell_text(c, digits)
    left = text_column or isinstance(c, str) and not NUMERIC.fullmatch(text)
    return f'<td class="t">{inline(text)}</td>' if left else f"<td>{inline(text)}</td>"


def _table(t: Table) -> str:
    texts = [t.text_column(i) for i in range(len(t.columns))]
    head = "".join(f'<th class="t">{inline(c)}</th>' if left else f"<th>{inline(c)}</th>"
                   for c, left in zip(t.columns, texts, strict=True))
    body = "\n".join("<tr>" + "".join(_td(c, t.digits, texts[i]) for i, c in enumerate(row))
                     + "</tr>" for row in t.rows)
    src = f'<p class="source">Made by: {inline(t.source)}</p>' if t.source else ""
    return (f"<table><caption>{inline(t.caption)}</caption>\n<thead><tr>{head}</tr></thead>\n"
            f"<tbody>\n{body}\n</tbody></table>\n{src}")


def _equation(e: Equation) -> str:
    maths = "\n".join(
        f'<math xmlns="http://www.w3.org/1998/Math/MathML" display="block">{m}</math>'
        for m in e.mathml)
    note = f"<p>{inline(e.note)}</p>" if e.note else ""
    return f'<div class="eq"><p class="label">{inline(e.label)}</p>\n{maths}\n{note}</div>'


def _figure(f: Figure, number: int) -> str:
    return (f'<figure id="fig-{html.escape(f.name)}">\n{f.svg}\n'
            f"<figcaption><b>Figure {number}.</b> {inline(f.caption)}</figcaption></figure>")


def render(doc: Document) -> str:
    """The whole page as a string."""
    parts: list[str] = []
    toc = [b for b in doc.blocks if isinstance(b, Heading) and b.level == 2]
    n_fig = 0
    for b in doc.blocks:
        if isinstance(b, Heading):
            parts.append(f'<h{b.level} id="{b.anchor}">{inline(b.text)}</h{b.level}>')
            if b.level == 1 and toc:
                items = "".join(f'<li><a href="#{h.anchor}">{inline(h.text)}</a></li>'
                                for h in toc)
                parts.append(f"<nav><ul>{items}</ul></nav>")
        elif isinstance(b, Para):
            parts.append(f"<p>{inline(b.text)}</p>")
        elif isinstance(b, Bullets):
            parts.append("<ul>" + "".join(f"<li>{inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            parts.append(_table(b))
        elif isinstance(b, Equation):
            parts.append(_equation(b))
        elif isinstance(b, Figure):
            n_fig += 1
            parts.append(_figure(b, n_fig))
        else:  # pragma: no cover - programming error
            raise TypeError(f"unknown block {type(b).__name__}")
    body = "\n".join(parts)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
            f"<title>{html.escape(doc.title)}</title>\n<style>{CSS}</style></head>\n"
            f"<body>\n{body}\n</body></html>\n")
