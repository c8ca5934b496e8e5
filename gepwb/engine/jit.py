"""Optional numba compilation with a pure-Python fallback of the very same code.

``jit`` compiles a function with ``numba.njit(cache=True)`` when numba is installed and leaves
it as plain Python otherwise. Either way the function computes the same thing from the same
inputs, so results do not depend on whether numba is present; the plain version stays
reachable as ``f.py_func`` for tests. Set ``GEPWB_DISABLE_NUMBA=1`` to force the fallback.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

try:
    if os.environ.get("GEPWB_DISABLE_NUMBA"):
        raise ImportError("disabled by GEPWB_DISABLE_NUMBA")
    from numba import njit as _njit

    HAVE_NUMBA = True
except ImportError:
    _njit = None
    HAVE_NUMBA = False


def jit(func: F) -> F:
    if _njit is None:
        func.py_func = func  # type: ignore[attr-defined]
        return func
    return _njit(cache=True)(func)  # type: ignore[return-value]
