"""``gepwb simulate slider-crank|mvem``: the Chapter 3 and Chapter 6 simulators."""

from __future__ import annotations

import argparse

from gepwb.cli import simulate_mvem, simulate_slider_crank


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run the slider-crank or mean-value engine simulators")
    inner = p.add_subparsers(dest="model", metavar="MODEL", required=True)
    simulate_slider_crank.register(inner)
    simulate_mvem.register(inner)
