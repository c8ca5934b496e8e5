"""Placeholder: the owning helper replaces this module with the real sub-command."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Nothing registered yet."""
