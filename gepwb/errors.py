"""Exceptions that the CLI turns into one-line messages and exit code 2."""

from __future__ import annotations


class GepwbError(Exception):
    """Base class: a problem the user can fix (bad input, bad parameter, unstable model)."""


class ModelError(GepwbError):
    """A model that cannot be used as asked: unstable, diverging, unidentifiable."""
