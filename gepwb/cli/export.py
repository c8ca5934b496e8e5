"""``gepwb export DIR --format latex|python|sympy|c``: print a run's formula in that form.

Only the formula reaches stdout, so it can be redirected into a file; the work is
:func:`gepwb.workflows.export.render` (from ``DIR/formula.json``, lossless). Over the run's
envelope box (``DIR/envelope.json``) the protections proven idle are dropped, as in the run's
own files; a line on stderr says how many (``--exact`` keeps them all).
"""

from __future__ import annotations

import argparse
import sys

from gepwb.cli.options import Formatter
from gepwb.workflows.export import FORMATS, render_with_note


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="print a run folder's formula as LaTeX, Python, SymPy or C",
        description="Render DIR/formula.json in the chosen format on stdout (nothing else). "
                    "Protections (a / b is 1 where |b| <= 1e-10, ...) that interval arithmetic "
                    "proves idle over the run's envelope box (envelope.json) are dropped, so the "
                    "formula is valid inside the box only; stderr says how many.",
        formatter_class=Formatter,
    )
    p.add_argument("dir", metavar="DIR", help="run folder of gepwb evolve")
    p.add_argument("--format", choices=FORMATS, required=True,
                   help="latex (as formula.tex), python (numpy-only), sympy (exact string) or c")
    p.add_argument("--name", default="model", help="function name (python and c formats)")
    p.add_argument("--exact", action="store_true",
                   help="keep every protection: the formula of the evaluator everywhere, also "
                        "outside the envelope box")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    text, note = render_with_note(args.dir, args.format, args.name, exact=args.exact)
    print(text, end="")
    if note:
        print(f"gepwb export: {note}", file=sys.stderr)
    return 0
