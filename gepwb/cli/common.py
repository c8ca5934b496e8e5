"""Argument helpers shared by sub-commands."""

from __future__ import annotations

import argparse

from gepwb.errors import GepwbError


def csv_list(text: str) -> list[str]:
    """``"a,b, c"`` -> ``["a", "b", "c"]``."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return items


def add_split_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--test-frac", type=float, default=None, help="fraction of rows held out")
    g.add_argument("--test-size", type=int, default=None, help="number of rows held out")


def positive_int(text: str) -> int:
    v = int(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return v


def require(cond: bool, message: str) -> None:
    if not cond:
        raise GepwbError(message)
