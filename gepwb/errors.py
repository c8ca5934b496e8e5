"""Exceptions that the CLI turns into one-line messages and exit code 2."""

from __future__ import annotations

from collections.abc import Collection


class GepwbError(Exception):
    """Base class: a problem the user can fix (bad input, bad parameter, unstable model)."""


class ModelError(GepwbError):
    """A model that cannot be used as asked: unstable, diverging, unidentifiable."""


class RunFolderError(GepwbError):
    """A file of a run folder that cannot be used as it is: not a regular file, beyond a size
    limit (bytes, nodes, nesting depth, digits of a number) or holding a number that is not
    finite. Raised by ``gepwb.load_run``, ``gepwb predict`` and ``gepwb export``."""


class NotFittedError(ModelError, AttributeError):
    """An estimator used before ``fit`` (scikit-learn's ``NotFittedError``, under our base class).

    It subclasses :class:`ModelError` (so the CLI reports it in one line, and older ``except
    ModelError`` code still catches it) and ``AttributeError`` (as scikit-learn's does).
    """


def check_is_fitted(estimator: object, attributes: tuple[str, ...] | str) -> None:
    """Raise :class:`NotFittedError` unless ``estimator`` has every learned attribute named.

    Learned attributes end in ``_`` (scikit-learn's convention); ``attributes`` names the ones
    that ``fit`` sets, e.g. ``("best_",)``.
    """
    names = (attributes,) if isinstance(attributes, str) else tuple(attributes)
    if not all(getattr(estimator, name, None) is not None for name in names):
        raise NotFittedError(
            f"this {type(estimator).__name__} is not fitted yet; call fit first")


def check_choice(name: str, value: object, choices: Collection[str], *,
                 error: type[Exception] = GepwbError, also: str = "") -> None:
    """Raise ``error("NAME must be one of A, B[ ALSO], got VALUE")`` unless ``value`` is one of
    ``choices`` (the one wording of every such check)."""
    if value not in choices:
        extra = f" {also}" if also else ""
        raise error(f"{name} must be one of {', '.join(choices)}{extra}, got {value!r}")
