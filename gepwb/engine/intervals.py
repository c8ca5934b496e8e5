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

from gepwb import portable as pm
from gepwb.engine.jit import HAVE_NUMBA
from gepwb.portable import cos_s as _pcos
from gepwb.portable import exp_s as _pexp
from gepwb.portable import log10_s as _plog10
from gepwb.portable import log_s as _plog
from gepwb.portable import power_s as _ppow
from gepwb.portable import sin_s as _psin
from gepwb.portable import tanh_s as _ptanh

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
    vals = [pm.power(x, e) for x in (m, big) for e in (b[0], b[1])]
    zero_zero = (m == 0.0) & (b[0] <= 0.0) & (b[1] >= 0.0)
    vals.append(np.where(zero_zero, 1.0, vals[0]))  # 0^0 = 1
    return _corners(vals, good)


def _monotone(f, x):
    return _out(f(x[0]), f(x[1]), _ok(x))


@_vectorised
def exp(x):
    return _monotone(pm.exp, x)


@_vectorised
def tanh(x):
    return _monotone(pm.tanh, x)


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
    return _log(pm.log, x)


@_vectorised
def log10(x):
    return _log(pm.log10, x)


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
    return _periodic(pm.sin, x, math.pi / 2)


@_vectorised
def cos(x):
    return _periodic(pm.cos, x, 0.0)


# ----------------------------------------------------------------------------- compiled forms
# The same bounds for one (lo, hi) pair of floats per argument, written for numba (plain
# Python without it): the envelope gate bounds a whole population in one compiled call
# (:func:`gepwb.engine.kernel_numba.interval_evaluator`). Each vectorised function above
# carries its form as ``.scalar``; on add, sub, mul, div, inv, sq, cube and sqrt both give the
# same bits, and on the others too: both call :mod:`gepwb.portable`'s one implementation of
# exp, log, pow, sin, cos and tanh (a test checks every function against its vectorised form).

if HAVE_NUMBA:
    from numba import njit

    _compiled = njit(cache=True, error_model="numpy")
else:
    def _compiled(fn):
        return fn


@_compiled
def _s_out(lo, hi, good):
    if not good or lo != lo or hi != hi:
        return -_INF, _INF
    return np.nextafter(lo, -_INF), np.nextafter(hi, _INF)


@_compiled
def _s_ok(x):
    return not (x[0] != x[0] or x[1] != x[1]) and x[0] <= x[1]


@_compiled
def _s_abs(x):
    lo, hi = x
    m = 0.0 if (lo < 0 and hi > 0) else min(abs(lo), abs(hi))
    return m, max(abs(lo), abs(hi))


@_compiled
def _s_corners(v0, v1, v2, v3, good):
    if v0 != v0 or v1 != v1 or v2 != v2 or v3 != v3:
        return -_INF, _INF
    return _s_out(min(min(v0, v1), min(v2, v3)), max(max(v0, v1), max(v2, v3)), good)


@_compiled
def _s_mul(a, b, good):
    return _s_corners(a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1], good)


@_compiled
def _s_inv(x):
    good = _s_ok(x) and not (x[0] <= EPS and x[1] >= -EPS)
    r0, r1 = 1.0 / x[0], 1.0 / x[1]
    return _s_corners(r0, r1, r0, r1, good), good


@_compiled
def add_s(a, b):
    return _s_out(a[0] + b[0], a[1] + b[1], _s_ok(a) and _s_ok(b))


@_compiled
def sub_s(a, b):
    return _s_out(a[0] - b[1], a[1] - b[0], _s_ok(a) and _s_ok(b))


@_compiled
def mul_s(a, b):
    return _s_mul(a, b, _s_ok(a) and _s_ok(b))


@_compiled
def inv_s(x):
    return _s_inv(x)[0]


@_compiled
def div_s(a, b):
    rb, good = _s_inv(b)
    return _s_mul(a, rb, good and _s_ok(a))


@_compiled
def pow_s(a, b):
    m, big = _s_abs(a)
    good = _s_ok(a) and _s_ok(b) and not (m == 0.0 and b[0] < 0)
    v0, v1 = _ppow(m, b[0]), _ppow(m, b[1])
    v2, v3 = _ppow(big, b[0]), _ppow(big, b[1])
    v4 = 1.0 if (m == 0.0 and b[0] <= 0.0 and b[1] >= 0.0) else v0  # 0^0 = 1
    if v0 != v0 or v1 != v1 or v2 != v2 or v3 != v3 or v4 != v4:
        return -_INF, _INF
    return _s_out(min(min(min(v0, v1), min(v2, v3)), v4),
                  max(max(max(v0, v1), max(v2, v3)), v4), good)


@_compiled
def exp_s(x):
    return _s_out(_pexp(x[0]), _pexp(x[1]), _s_ok(x))


@_compiled
def tanh_s(x):
    return _s_out(_ptanh(x[0]), _ptanh(x[1]), _s_ok(x))


@_compiled
def cube_s(x):
    return _s_out(x[0] * x[0] * x[0], x[1] * x[1] * x[1], _s_ok(x))


@_compiled
def sqrt_s(x):
    m, big = _s_abs(x)
    return _s_out(np.sqrt(m), np.sqrt(big), _s_ok(x))


@_compiled
def sq_s(x):
    m, big = _s_abs(x)
    return _s_out(m * m, big * big, _s_ok(x))


@_compiled
def _s_log(x, base10):
    m, big = _s_abs(x)
    if not (_s_ok(x) and m > EPS):
        return -_INF, _INF
    if base10:
        return _s_out(_plog10(m), _plog10(big), True)
    return _s_out(_plog(m), _plog(big), True)


@_compiled
def ln_s(x):
    return _s_log(x, False)


@_compiled
def log10_s(x):
    return _s_log(x, True)


@_compiled
def _s_periodic(x, f_lo, f_hi, peak):
    """sin or cos from its values at the ends (see :func:`_periodic`)."""
    lo, hi = x
    if not (_s_ok(x) and np.isfinite(lo) and np.isfinite(hi)):
        return -_INF, _INF
    two_pi = 2 * math.pi
    crest = trough = f_lo
    if np.ceil((lo - peak) / two_pi - 1e-12) <= np.floor((hi - peak) / two_pi + 1e-12):
        crest = 1.0
    t = peak + math.pi
    if np.ceil((lo - t) / two_pi - 1e-12) <= np.floor((hi - t) / two_pi + 1e-12):
        trough = -1.0
    clo, chi = _s_corners(f_lo, f_hi, crest, trough, True)
    if hi - lo >= two_pi:
        return -1.0, 1.0
    return max(clo, -1.0), min(chi, 1.0)


@_compiled
def sin_s(x):
    return _s_periodic(x, _psin(x[0]), _psin(x[1]), math.pi / 2)


@_compiled
def cos_s(x):
    return _s_periodic(x, _pcos(x[0]), _pcos(x[1]), 0.0)


for _v, _s in ((add, add_s), (sub, sub_s), (mul, mul_s), (div, div_s), (inv, inv_s),
               (pow_, pow_s), (exp, exp_s), (tanh, tanh_s), (cube, cube_s), (sqrt, sqrt_s),
               (sq, sq_s), (ln, ln_s), (log10, log10_s), (sin, sin_s), (cos, cos_s)):
    _v.scalar = _s
