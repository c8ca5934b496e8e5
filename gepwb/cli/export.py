"""``gepwb export DIR --format latex|python|sympy|c``: print a run's formula in that form.

Only the formula reaches stdout, so it can be redirected into a file; the work is
:func:`gepwb.workflows.export.render` (from ``DIR/formula.json``, lossless).
"""

from __future__ import annotations

import argparse

from gepwb.cli.options import Formatter
from gepwb.workflows.export import FORMATS, render


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="print a run folder's formula as LaTeX, Python, SymPy or C",
        description="Render DIR/formula.json in the chosen format on stdout (nothing else).",
        formatter_class=Formatter,
    )
    p.add_argument("dir", metavar="DIR", help="run folder of gepwb evolve")
    p.add_argument("--format", choices=FORMATS, required=True,
                   help="latex (as formula.tex), python (numpy-only), sympy (exact string) or c")
    p.add_argument("--name", default="model", help="function name (python and c formats)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print(render(args.dir, args.format, args.name), end="")
    return 0
