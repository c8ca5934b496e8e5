"""``gepwb baseline ann|hammerstein|narx|ffnn|rbf|elman``: the thesis's comparators."""

from __future__ import annotations

import argparse

from gepwb.cli import baseline_ann, baseline_dynamic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("baseline", help="fit a baseline model (ANN, Hammerstein, NARX, ...)")
    inner = p.add_subparsers(dest="baseline", metavar="MODEL", required=True)
    baseline_ann.register(inner)
    baseline_dynamic.register(inner)
