"""Interval bounds of the built-in primitives: input intervals -> an interval holding every output.

Each function takes one ``(lo, hi)`` pair of floats per argument and returns the ``(lo, hi)``
of the primitive's protected form (the semantics of :mod:`gepwb.engine.primitives`) over every
input in the box. Bounds are widened outward by one ulp (``numpy.nextafter``), which covers the
rounding of the endpoint computations. ``(-inf, inf)`` means "no finite bound" (a divisor
interval that reaches |b| <= EPS, exp of a large number, |a|^b with a near 0 and b < 0). An
input interval holding NaN, or with lo > hi, gives ``(-inf, inf)`` too.

These are the building blocks of envelope certification: a formula's output bound over an
input box is these functions composed along its tree.
"""

from __future__ import annotations

import math

import numpy as np

Interval = tuple[float, float]
UNBOUNDED: Interval = (-math.inf, math.inf)
EPS = 1e-10  # the protection threshold (kept equal to primitives.EPS by a test)


def _out(lo: float, hi: float) -> Interval:
    """Round outward by one ulp; any NaN makes the interval unbounded."""
    if math.isnan(lo) or math.isnan(hi):
        return UNBOUNDED
    return float(np.nextafter(lo, -math.inf)), float(np.nextafter(hi, math.inf))


def _ok(*xs: Interval) -> bool:
    return all(not (math.isnan(a) or math.isnan(b)) and a <= b for a, b in xs)


def _abs(x: Interval) -> Interval:
    lo, hi = x
    if lo >= 0:
        return lo, hi
    if hi <= 0:
        return -hi, -lo
    return 0.0, max(-lo, hi)


def _corners(values: list[float]) -> Interval:
    if any(math.isnan(v) for v in values):
        return UNBOUNDED
    return _out(min(values), max(values))


def add(a: Interval, b: Interval) -> Interval:
    return _out(a[0] + b[0], a[1] + b[1]) if _ok(a, b) else UNBOUNDED


def sub(a: Interval, b: Interval) -> Interval:
    return _out(a[0] - b[1], a[1] - b[0]) if _ok(a, b) else UNBOUNDED


def mul(a: Interval, b: Interval) -> Interval:
    if not _ok(a, b):
        return UNBOUNDED
    return _corners([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])


def inv(x: Interval) -> Interval:
    """1 / x, and 1 where |x| <= EPS: unbounded as soon as x reaches that band."""
    if not _ok(x) or (x[0] <= EPS and x[1] >= -EPS):
        return UNBOUNDED
    return _corners([1.0 / x[0], 1.0 / x[1]])


def div(a: Interval, b: Interval) -> Interval:
    """a / b, and 1 where |b| <= EPS: unbounded when the divisor interval reaches the band."""
    if not _ok(a, b):
        return UNBOUNDED
    rb = inv(b)
    return UNBOUNDED if rb == UNBOUNDED else mul(a, rb)


def pow_(a: Interval, b: Interval) -> Interval:
    """|a|^b: b ln|a| is bilinear in (b, ln|a|), so the extremes lie at the corners."""
    if not _ok(a, b):
        return UNBOUNDED
    m, big = _abs(a)
    if m == 0.0 and b[0] < 0:
        return UNBOUNDED
    with np.errstate(all="ignore"):
        vals = [float(np.power(x, e)) for x in (m, big) for e in (b[0], b[1])]
    if m == 0.0 and b[0] <= 0.0 <= b[1]:
        vals.append(1.0)  # 0^0
    return _corners(vals)


def _monotone(f, x: Interval) -> Interval:
    if not _ok(x):
        return UNBOUNDED
    with np.errstate(all="ignore"):
        return _out(float(f(x[0])), float(f(x[1])))


def exp(x: Interval) -> Interval:
    return _monotone(np.exp, x)


def tanh(x: Interval) -> Interval:
    return _monotone(np.tanh, x)


def cube(x: Interval) -> Interval:
    return _monotone(lambda v: v * v * v, x)


def sqrt(x: Interval) -> Interval:
    return _monotone(np.sqrt, _abs(x)) if _ok(x) else UNBOUNDED


def sq(x: Interval) -> Interval:
    if not _ok(x):
        return UNBOUNDED
    m, big = _abs(x)
    return _out(m * m, big * big)


def _log(f, x: Interval) -> Interval:
    """f(|x|) where |x| > EPS, 0 elsewhere."""
    if not _ok(x):
        return UNBOUNDED
    m, big = _abs(x)
    if big <= EPS:
        return _out(0.0, 0.0)
    lo, hi = float(f(max(m, np.nextafter(EPS, math.inf)))), float(f(big))
    if m <= EPS:  # the protected value 0 is reached too
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    return _out(lo, hi)


def ln(x: Interval) -> Interval:
    return _log(np.log, x)


def log10(x: Interval) -> Interval:
    return _log(np.log10, x)


def _periodic(f, x: Interval, peak: float) -> Interval:
    """sin or cos: endpoints, plus +1 / -1 where a crest (``peak`` + 2 k pi) or a trough lies
    inside the interval."""
    if not _ok(x) or not (math.isfinite(x[0]) and math.isfinite(x[1])):
        return (-1.0, 1.0)
    lo, hi = x
    if hi - lo >= 2 * math.pi:
        return (-1.0, 1.0)
    vals = [float(f(lo)), float(f(hi))]
    two_pi = 2 * math.pi
    for target, value in ((peak, 1.0), (peak + math.pi, -1.0)):
        # widened by a few ulps of the argument: a crest just outside still counts
        k_lo = math.ceil((lo - target) / two_pi - 1e-12)
        k_hi = math.floor((hi - target) / two_pi + 1e-12)
        if k_lo <= k_hi:
            vals.append(value)
    lo_v, hi_v = _corners(vals)
    return max(lo_v, -1.0), min(hi_v, 1.0)


def sin(x: Interval) -> Interval:
    return _periodic(np.sin, x, math.pi / 2)


def cos(x: Interval) -> Interval:
    return _periodic(np.cos, x, 0.0)
