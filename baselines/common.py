"""Helpers shared by the baselines: the one hyper-parameter check (:func:`check_int`).

Everything dynamic (lags, prediction modes, divergence, scoring, sweeps) lives once at floor 1,
in :mod:`gepwb.dynamic` and :class:`gepwb.dynamic_model.DynamicModel`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gepwb.errors import GepwbError


def check_int(
    name: str, value: Any, minimum: int = 1, *, error: type[GepwbError] = GepwbError
) -> int:
    """An integer hyper-parameter (bool excluded) at least ``minimum``, else a one-line ``error``.

    ``error`` is the exception class each model has always raised for it (GepwbError for the
    FFNN and Elman, DataError for the sigmoidnet and RBF, ModelError for the Hammerstein).
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise error(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)
