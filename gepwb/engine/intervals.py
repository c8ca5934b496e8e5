"""Interval bounds of the built-in primitives: input intervals -> an interval holding every output.

Each function takes one ``(lo, hi)`` pair per argument and returns the ``(lo, hi)`` of the
primitive's protected form (the semantics of :mod:`gepwb.engine.primitives`) over every input in
the box. The pairs may be floats or numpy arrays of the same shape (a whole population's nodes
at once: the envelope gate of evolution calls them so); with floats in, floats come out.
Bounds are widened outward by one ulp (``numpy.nextafter``), which covers the rounding of the
endpoint computations.

``(-inf, inf)`` means "no finite bound or undefined": a divisor interval that reaches
``|b| <= EPS``, a logarithm whose argument reaches ``|x| <= EPS`` (the formula is undefined
there; the evaluator's protected 0 only hides the pole), ``exp`` of a large number, ``|a|^b`` with
``a`` reaching 0 and ``b < 0``, ``sin``/``cos`` of a non-finite interval. An input interval
holding NaN, or with lo > hi, gives ``(-inf, inf)`` too.

These are the building blocks of envelope certification (:mod:`gepwb.engine.envelope`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import wraps

import numpy as np

Interval = tuple[float, float]
UNBOUNDED: Interval = (-math.inf, math.inf)
EPS = 1e-10  # the protection threshold (kept equal to primitives.EPS by a test)
_INF = math.inf


def _vectorised(fn: Callable) -> Callable:
    """Arrays in (floats converted), NaN-safe; floats out when every input was a float."""

    @wraps(fn)
    def run(*args):
        arrs = [(np.asarray(a[0], dtype=float), np.asarray(a[1], dtype=float)) for a in args]
        shape = arrs[0][0].shape
        if shape and all(x.shape == shape and x.flags.c_contiguous for a in arrs for x in a):
            with np.errstate(all="ignore"):  # the population's fast path: no copies
                return fn(*arrs)
        scalar = all(a[0].ndim == 0 and a[1].ndim == 0 for a in arrs)
        shape = np.broadcast_shapes(*(x.shape for a in arrs for x in a))
        # contiguous copies: numpy's SIMD loops then serve every call alike (a strided or
        # broadcast view takes another loop, whose last bit may differ for pow, sin, ...)
        arrs = [(np.broadcast_to(a[0], shape).copy(), np.broadcast_to(a[1], shape).copy())
                for a in arrs]
        with np.errstate(all="ignore"):
            lo, hi = fn(*arrs)
        if scalar:
            return float(lo), float(hi)
        return lo, hi

    run.vectorised = True  # the envelope module calls it on arrays directly
    return run


def _ok(*xs) -> np.ndarray:
    """True where every interval is a proper one (no NaN, lo <= hi)."""
    good = np.ones(np.shape(xs[0][0]), dtype=bool)
    for lo, hi in xs:
        good &= ~(np.isnan(lo) | np.isnan(hi)) & (lo <= hi)
    return good


def _out(lo, hi, good=True) -> tuple[np.ndarray, np.ndarray]:
    """Round outward by one ulp; NaN, or ``good`` False, makes the interval unbounded."""
    bad = ~np.asarray(good, dtype=bool) | np.isnan(lo) | np.isnan(hi)
    return (np.where(bad, -_INF, np.nextafter(lo, -_INF)),
            np.where(bad, _INF, np.nextafter(hi, _INF)))


def _abs(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The interval of |x|."""
    straddle = (lo < 0) & (hi > 0)
    m = np.where(straddle, 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return m, np.maximum(np.abs(lo), np.abs(hi))


def _corners(vals: list[np.ndarray], good=True) -> tuple[np.ndarray, np.ndarray]:
    stack = np.stack(vals)
    nan = np.isnan(stack).any(axis=0)
    return _out(stack.min(axis=0), stack.max(axis=0), np.asarray(good) & ~nan)


@_vectorised
def add(a, b):
    return _out(a[0] + b[0], a[1] + b[1], _ok(a, b))


@_vectorised
def sub(a, b):
    return _out(a[0] - b[1], a[1] - b[0], _ok(a, b))


def _mul(a, b, good):
    return _corners([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]], good)


@_vectorised
def mul(a, b):
    return _mul(a, b, _ok(a, b))


def _inv(x):
    good = _ok(x) & ~((x[0] <= EPS) & (x[1] >= -EPS))
    return _corners([1.0 / x[0], 1.0 / x[1]], good), good


@_vectorised
def inv(x):
    """1 / x, and 1 where |x| <= EPS: unbounded as soon as x reaches that band."""
    return _inv(x)[0]


@_vectorised
def div(a, b):
    """a / b, and 1 where |b| <= EPS: unbounded when the divisor interval reaches the band."""
    rb, good = _inv(b)
    return _mul(a, rb, good & _ok(a))


@_vectorised
def pow_(a, b):
    """|a|^b: b ln|a| is bilinear in (b, ln|a|), so the extremes lie at the corners."""
    m, big = _abs(*a)
    good = _ok(a, b) & ~((m == 0.0) & (b[0] < 0))
    vals = [np.power(x, e) for x in (m, big) for e in (b[0], b[1])]
    zero_zero = (m == 0.0) & (b[0] <= 0.0) & (b[1] >= 0.0)
    vals.append(np.where(zero_zero, 1.0, vals[0]))  # 0^0 = 1
    return _corners(vals, good)


def _monotone(f, x):
    return _out(f(x[0]), f(x[1]), _ok(x))


@_vectorised
def exp(x):
    return _monotone(np.exp, x)


@_vectorised
def tanh(x):
    return _monotone(np.tanh, x)


@_vectorised
def cube(x):
    return _monotone(lambda v: v * v * v, x)


@_vectorised
def sqrt(x):
    return _out(*(np.sqrt(v) for v in _abs(*x)), _ok(x))


@_vectorised
def sq(x):
    m, big = _abs(*x)
    return _out(m * m, big * big, _ok(x))


def _log(f, x):
    """f(|x|): unbounded (undefined) where the argument interval reaches |x| <= EPS."""
    m, big = _abs(*x)
    return _out(f(m), f(big), _ok(x) & (m > EPS))


@_vectorised
def ln(x):
    return _log(np.log, x)


@_vectorised
def log10(x):
    return _log(np.log10, x)


def _periodic(f, x, peak: float):
    """sin or cos: endpoints, plus +1 / -1 where a crest (``peak`` + 2 k pi) or a trough lies
    inside the interval; (-1, 1) for an interval 2 pi wide or more; unbounded for a non-finite
    one (sin(inf) is NaN)."""
    lo, hi = x
    good = _ok(x) & np.isfinite(lo) & np.isfinite(hi)
    vals = [f(lo), f(hi)]
    two_pi = 2 * math.pi
    for target, value in ((peak, 1.0), (peak + math.pi, -1.0)):
        # widened by a few ulps of the argument: a crest just outside still counts
        k_lo = np.ceil((lo - target) / two_pi - 1e-12)
        k_hi = np.floor((hi - target) / two_pi + 1e-12)
        vals.append(np.where(k_lo <= k_hi, value, vals[0]))
    clo, chi = _corners(vals, good)
    wide = good & (hi - lo >= two_pi)
    clo = np.where(good, np.maximum(np.where(wide, -1.0, clo), -1.0), -_INF)
    chi = np.where(good, np.minimum(np.where(wide, 1.0, chi), 1.0), _INF)
    return clo, chi


@_vectorised
def sin(x):
    return _periodic(np.sin, x, math.pi / 2)


@_vectorised
def cos(x):
    return _periodic(np.cos, x, 0.0)
