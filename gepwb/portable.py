"""Floor 1: arithmetic whose bits do not depend on the processor.

Every fit must give the same bits on every x86-64 CPU (README, "Same seed, same result"). Three
things on a fitting path break that, and this module replaces each:

- **Transcendental functions.** numpy picks its ``exp``/``log``/``power``/``sin``/``cos``/
  ``tanh`` loops per CPU at run time (AVX-512 and AVX2 kernels, Intel's SVML on AVX-512), and
  glibc's ``libm``, which numba and scipy's ufuncs call, picks FMA variants where the CPU has
  them: each rounds differently in the last bit, and one flipped bit in a fitness can send an
  evolution elsewhere. :func:`exp`, :func:`log`, :func:`log10`, :func:`power`, :func:`sin`,
  :func:`cos`, :func:`tanh` and :func:`expit` are one implementation each, written with
  ``+ - * /``, comparisons, ``floor``, ``frexp`` and ``ldexp`` only (operations IEEE 754
  rounds exactly, the same on every CPU), after FDLIBM (Sun Microsystems, 1993: ``e_exp.c``,
  ``e_log.c``, ``k_sin.c``, ``k_cos.c``) and Cephes (Moshier, ``tanh.c``). Errors: ``exp``,
  ``log`` below 1 ulp; ``log10``, ``sin``, ``cos`` (for ``|x| < 2**20 pi/2``), ``tanh`` a few
  ulp; ``power(a, b) = exp(b log a)`` grows by ``|b ln a|`` ulp. Beyond ``2**20 pi/2``,
  ``sin``/``cos`` first reduce x modulo 2 pi as rounded to a double (an exact ``fmod``): a
  value in [-1, 1] that moves with x as the true one does, but not sin of the exact x (whose
  digits such an argument no longer carries).
  Each comes twice with the same operations in the same order: a scalar form (``*_s``),
  compiled by numba where numba is present (LLVM contracts no ``a * b + c`` into an FMA without
  ``fastmath``), and a numpy form on arrays; a test holds them equal to the bit.
- **Small linear solves.** LAPACK's ``potrf``/``gesv`` in OpenBLAS use per-CPU kernels (FMA
  or not, other blockings). :func:`cholesky_solve` (a damped normal-equation solve, for
  Levenberg-Marquardt, Eq. 5.31) and :func:`gram_solve_rank` (the multigene weights, with an
  explicit rank rule) are sequential loops.
- **Matrix products.** ``A @ B`` is OpenBLAS's ``dgemm``, per-CPU too. :func:`matmul` is
  ``numpy.einsum`` without its BLAS path (``optimize=False``), numpy's own loop compiled for the
  baseline instruction set, so the same code runs on every CPU.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:
    if os.environ.get("GEPWB_DISABLE_NUMBA"):
        raise ImportError("disabled by GEPWB_DISABLE_NUMBA")
    from numba import njit as _njit
except ImportError:
    _njit = None


def _compiled(func):
    """``numba.njit`` (cached) when numba is present, else the function itself; either way
    ``.py_func`` is the plain Python version (the same bits: a test holds them equal)."""
    if _njit is None:
        func.py_func = func
        return func
    return _njit(cache=True, error_model="numpy")(func)


_INF = math.inf
_NAN = math.nan

# ------------------------------------------------------------------ exp (FDLIBM e_exp.c)
_LN2_HI = 6.93147180369123816490e-01  # ln 2, its leading 32 bits: k * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10  # ln 2 - _LN2_HI
_INV_LN2 = 1.44269504088896338700e00
_E1 = 1.66666666666666019037e-01
_E2 = -2.77777777770155933842e-03
_E3 = 6.61375632143793436117e-05
_E4 = -1.65339022054652515390e-06
_E5 = 4.13813679705723846039e-08
_EXP_OVER = 7.09782712893383973096e02  # exp(x) overflows above this
_EXP_UNDER = -7.45133219101941108420e02  # and is 0 below this


def _py(func):
    """The plain Python form of a compiled function (the function itself without numba): the
    array forms call it on arrays, so scalar and array forms run the same lines."""
    return getattr(func, "py_func", func)


@_compiled
def _exp_reduced(x):
    """e**x = y 2**k for x in range: x = k ln2 + r, |r| <= ln2 / 2, a rational form of e**r.
    Floats or arrays (only + - * / and floor)."""
    k = np.floor(x * _INV_LN2 + 0.5)
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_E1 + t * (_E2 + t * (_E3 + t * (_E4 + t * _E5))))
    return 1.0 - ((lo - (r * c) / (2.0 - c)) - hi), k


@_compiled
def exp_s(x: float) -> float:
    """e**x (scalar)."""
    if x != x:
        return x
    if x > _EXP_OVER:
        return _INF
    if x < _EXP_UNDER:
        return 0.0
    y, k = _exp_reduced(x)
    return math.ldexp(y, int(k))


def exp(x):
    """e**x on arrays: :func:`exp_s`'s operations, elementwise."""
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        mid = (x <= _EXP_OVER) & (x >= _EXP_UNDER)
        y, k = _py(_exp_reduced)(np.where(mid, x, 0.0))
        out = np.ldexp(y, k.astype(np.int64))
        out = np.where(mid, out, np.where(x > _EXP_OVER, _INF, 0.0))
        return np.where(np.isnan(x), x, out)[()]


# ------------------------------------------------------------------ log (FDLIBM e_log.c)
_L1 = 6.666666666666735130e-01
_L2 = 3.999999999940941908e-01
_L3 = 2.857142874366239149e-01
_L4 = 2.222219843214978396e-01
_L5 = 1.818357216161805012e-01
_L6 = 1.531383769920937332e-01
_L7 = 1.479819860511658591e-01
_SQRT_HALF = 0.70710678118654757
_INV_LN10 = 0.43429448190325182


@_compiled
def _log_reduced(m, k):
    """ln(2**k m) for sqrt(1/2) <= m < sqrt(2): FDLIBM's series of ln(1 + f) in s = f / (2 + f).
    Floats or arrays."""
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_L2 + w * (_L4 + w * _L6))
    t2 = z * (_L1 + w * (_L3 + w * (_L5 + w * _L7)))
    hfsq = 0.5 * f * f
    return k * _LN2_HI - ((hfsq - (s * (hfsq + (t2 + t1)) + k * _LN2_LO)) - f)


@_compiled
def log_s(x: float) -> float:
    """ln x (scalar): x = 2**k m, sqrt(1/2) <= m < sqrt(2)."""
    if x != x or x < 0.0:
        return _NAN
    if x == 0.0:
        return -_INF
    if x == _INF:
        return x
    m, e = math.frexp(x)
    if m < _SQRT_HALF:
        m = m * 2.0
        e = e - 1
    return _log_reduced(m, float(e))


def log(x):
    """ln x on arrays: :func:`log_s`'s operations, elementwise."""
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        mid = (x > 0.0) & (x < _INF)
        m, e = np.frexp(np.where(mid, x, 1.0))
        low = m < _SQRT_HALF
        out = _py(_log_reduced)(np.where(low, m * 2.0, m), (e - low).astype(float))
        edge = np.where(x == 0.0, -_INF, np.where(x == _INF, _INF, _NAN))
        return np.where(mid, out, edge)[()]


@_compiled
def log10_s(x: float) -> float:
    """log10 x (scalar): ln x / ln 10."""
    return log_s(x) * _INV_LN10


def log10(x):
    """log10 x on arrays."""
    return (log(x) * _INV_LN10)[()]


# ------------------------------------------------------------------ power
@_compiled
def power_s(a: float, b: float) -> float:
    """a**b (scalar) for a >= 0 (the engine's pow takes |a|): exp(b ln a), with numpy's
    results at 0, 1 and the infinities."""
    if b == 0.0 or a == 1.0:
        return 1.0
    if a != a or b != b:
        return _NAN
    if a == 0.0:
        return 0.0 if b > 0.0 else _INF
    if a == _INF:
        return _INF if b > 0.0 else 0.0
    if b == _INF or b == -_INF:
        return _INF if (a > 1.0) == (b > 0.0) else 0.0
    return exp_s(b * log_s(a))


def power(a, b):
    """a**b on arrays, for a >= 0: :func:`power_s`'s rules, elementwise."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    with np.errstate(all="ignore"):
        out = exp(b * log(a))
        binf = np.isinf(b)
        out = np.where(binf, np.where((a > 1.0) == (b > 0.0), _INF, 0.0), out)
        out = np.where(a == _INF, np.where(b > 0.0, _INF, 0.0), out)
        out = np.where(a == 0.0, np.where(b > 0.0, 0.0, _INF), out)
        out = np.where(np.isnan(a) | np.isnan(b), _NAN, out)
        return np.where((b == 0.0) | (a == 1.0), 1.0, out)[()]


# ------------------------------------------------------- sin, cos (FDLIBM k_sin.c, k_cos.c)
_INV_PIO2 = 6.36619772367581382433e-01
_TWO_PI = 6.28318530717958623200e00  # 2 pi rounded to a double
_SIN_BIG = 1.6470993291652855e06  # 2**20 pi / 2: beyond it, first x mod _TWO_PI (exact fmod)
_PIO2_1 = 1.57079632673412561417e00  # pi/2, its leading 33 bits: n * _PIO2_1 is exact
_PIO2_2 = 6.07710050630396597660e-11  # the next 33 bits: n * _PIO2_2 is exact too
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - _PIO2_1 - _PIO2_2
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@_compiled
def _kernel_sin(r: float) -> float:
    z = r * r
    return r + (z * r) * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))


@_compiled
def _kernel_cos(r: float) -> float:
    z = r * r
    q = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + z * q)


@_compiled
def _reduce_pio2(x, shift):
    """x = n pi/2 + r (pi/2 in three parts, FDLIBM's e_rem_pio2.c), |r| <= pi/4, and the
    quadrant (n + shift) mod 4, taken in floating point (exact; no integer overflow for huge
    x). Floats or arrays."""
    fn = np.floor(x * _INV_PIO2 + 0.5)
    r0 = x - fn * _PIO2_1
    w = fn * _PIO2_2
    r1 = r0 - w
    qf = fn + shift
    return r1 - (fn * _PIO2_2T - ((r0 - r1) - w)), qf - 4.0 * np.floor(qf * 0.25)


@_compiled
def _sincos_s(x: float, shift: int) -> float:
    """sin x (shift 0) or cos x (shift 1)."""
    if x != x or x == _INF or x == -_INF:
        return _NAN
    if abs(x) > _SIN_BIG:
        x = np.fmod(x, _TWO_PI)
    r, q = _reduce_pio2(x, shift)
    if q == 0.0:
        v = _kernel_sin(r)
    elif q == 1.0:
        v = _kernel_cos(r)
    elif q == 2.0:
        v = -_kernel_sin(r)
    else:
        v = -_kernel_cos(r)
    return min(max(v, -1.0), 1.0)


@_compiled
def sin_s(x: float) -> float:
    """sin x (scalar)."""
    return _sincos_s(x, 0)


@_compiled
def cos_s(x: float) -> float:
    """cos x (scalar)."""
    return _sincos_s(x, 1)


def _sincos(x, shift: int):
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        fin = np.isfinite(x)
        xs = np.where(fin, x, 0.0)
        xs = np.where(np.abs(xs) > _SIN_BIG, np.fmod(xs, _TWO_PI), xs)
        r, q = _py(_reduce_pio2)(xs, shift)
        ks, kc = _py(_kernel_sin)(r), _py(_kernel_cos)(r)
        v = np.where(q == 0, ks, np.where(q == 1, kc, np.where(q == 2, -ks, -kc)))
        v = np.minimum(np.maximum(v, -1.0), 1.0)
        return np.where(fin, v, _NAN)[()]


def sin(x):
    """sin x on arrays: :func:`sin_s`'s operations, elementwise."""
    return _sincos(x, 0)


def cos(x):
    """cos x on arrays: :func:`cos_s`'s operations, elementwise."""
    return _sincos(x, 1)


# ------------------------------------------------------------------ tanh (Cephes tanh.c)
_TP0 = -9.64399179425052238628e-01
_TP1 = -9.92877231001918586564e01
_TP2 = -1.61468768441708447952e03
_TQ0 = 1.12811678491632931402e02
_TQ1 = 2.23548839060100448583e03
_TQ2 = 4.84406305325125486048e03


@_compiled
def _tanh_small(z):
    """tanh z for 0 <= z < 0.625: Cephes's rational form. Floats or arrays."""
    s = z * z
    return z + z * s * ((_TP0 * s + _TP1) * s + _TP2) / (((s + _TQ0) * s + _TQ1) * s + _TQ2)


@_compiled
def tanh_s(x: float) -> float:
    """tanh x (scalar): the rational form below 0.625, 1 - 2 / (e**2|x| + 1) above."""
    if x != x:
        return x
    z = abs(x)
    if z > 22.0:
        t = 1.0
    elif z >= 0.625:
        t = 1.0 - 2.0 / (exp_s(2.0 * z) + 1.0)
    else:
        t = _tanh_small(z)
    return t if x >= 0.0 else -t


def tanh(x):
    """tanh x on arrays: :func:`tanh_s`'s operations, elementwise."""
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        z = np.abs(x)
        big = 1.0 - 2.0 / (exp(2.0 * np.minimum(z, 22.0)) + 1.0)
        t = np.where(z > 22.0, 1.0, np.where(z >= 0.625, big, _py(_tanh_small)(z)))
        return np.where(np.isnan(x), x, np.where(x >= 0.0, t, -t))[()]


@_compiled
def expit_s(x: float) -> float:
    """The logistic sigmoid 1 / (1 + e**-x) (scalar)."""
    return 1.0 / (1.0 + exp_s(-x))


def expit(x):
    """The logistic sigmoid 1 / (1 + e**-x) on arrays (the thesis's logsig, Eq. 5.4)."""
    with np.errstate(over="ignore"):
        return (1.0 / (1.0 + exp(-np.asarray(x, dtype=float))))[()]


# ------------------------------------------------------------------ products and solves
def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for 1-D or 2-D operands by numpy's own einsum loop (never BLAS)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    sa = "ij" if a.ndim == 2 else "j"
    sb = "jk" if b.ndim == 2 else "j"
    out = sa.replace("j", "") + sb.replace("j", "")
    return np.einsum(f"{sa},{sb}->{out}", a, b, optimize=False)


def seq_sum(x: np.ndarray) -> np.ndarray:
    """Sum over the last axis, strictly left to right from 0.0."""
    x = np.asarray(x, dtype=float)
    if x.shape[-1] == 0:
        return np.zeros(x.shape[:-1])
    return np.cumsum(x, axis=-1)[..., -1] + 0.0


@_compiled
def _cholesky_core(M: np.ndarray, g: np.ndarray, L: np.ndarray, z: np.ndarray,
                   h: np.ndarray) -> bool:
    """Cholesky factor of ``M`` into ``L``, then ``L z = g`` and ``L^T h = z`` into ``z`` and
    ``h``; every sum left to right from 0.0. False when ``M`` is not positive definite in
    floating point."""
    n = M.shape[0]
    for j in range(n):
        acc = 0.0
        for k in range(j):
            acc = acc + L[j, k] * L[j, k]
        d = M[j, j] - acc
        if not (d > 0.0) or not math.isfinite(d):
            return False
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, n):
            acc = 0.0
            for k in range(j):
                acc = acc + L[i, k] * L[j, k]
            L[i, j] = (M[i, j] - acc) / ljj
    for j in range(n):
        acc = 0.0
        for k in range(j):
            acc = acc + L[j, k] * z[k]
        z[j] = (g[j] - acc) / L[j, j]
    for j in range(n - 1, -1, -1):
        acc = 0.0
        for k in range(j + 1, n):
            acc = acc + L[k, j] * h[k]
        h[j] = (z[j] - acc) / L[j, j]
    return True


def cholesky_solve(M: np.ndarray, g: np.ndarray) -> np.ndarray | None:
    """Solve M h = g for a symmetric positive definite M by Cholesky, sums left to right;
    None when M is not positive definite in floating point or the result is not finite
    (one loop, compiled by numba when it is there: the same bits either way)."""
    M = np.ascontiguousarray(M, dtype=float)
    g = np.ascontiguousarray(g, dtype=float)
    n = M.shape[0]
    L, z, h = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    with np.errstate(all="ignore"):
        if not _cholesky_core(M, g, L, z, h):
            return None
    return h if np.all(np.isfinite(h)) else None


@_compiled
def _gram_solve_one(gram: np.ndarray, rhs: np.ndarray, keep: np.ndarray, tol: float,
                    L: np.ndarray, z: np.ndarray, v: np.ndarray) -> None:
    """One system of :func:`gram_solve_rank` (into ``v``; ``keep`` updated in place)."""
    G = gram.shape[0]
    for j in range(G):
        for i in range(G):
            L[i, j] = 0.0
        if not keep[j]:
            L[j, j] = 1.0
            continue
        d = gram[j, j]
        for k in range(j):
            d = d - L[j, k] * L[j, k]
        if not (d > tol * gram[j, j]):
            keep[j] = False
            L[j, j] = 1.0
            continue
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, G):
            s = gram[i, j]
            for k in range(j):
                s = s - L[i, k] * L[j, k]
            L[i, j] = s / ljj
    for j in range(G):
        if not keep[j]:
            z[j] = 0.0
            continue
        s = rhs[j]
        for k in range(j):
            s = s - L[j, k] * z[k]
        z[j] = s / L[j, j]
    for j in range(G - 1, -1, -1):
        if not keep[j]:
            v[j] = 0.0
            continue
        s = z[j]
        for i in range(j + 1, G):
            s = s - L[i, j] * v[i]
        v[j] = s / L[j, j]


@_compiled
def _gram_solve_all(gram: np.ndarray, rhs: np.ndarray, keep: np.ndarray, tol: float,
                    v: np.ndarray) -> None:
    G = gram.shape[1]
    L = np.empty((G, G))
    z = np.empty(G)
    for p in range(gram.shape[0]):
        _gram_solve_one(gram[p], rhs[p], keep[p], tol, L, z, v[p])


def gram_solve_rank(gram: np.ndarray, rhs: np.ndarray, keep: np.ndarray, tol: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Solve the normal equations ``gram[p] v = rhs[p]`` (P, G, G) of unit columns for every
    p by Cholesky in gene order with a rank rule: a column whose squared distance from the span
    of the kept columns before it is at most ``tol`` of its own squared norm is dropped (weight
    0), as is every column with ``keep`` False. Returns ``(v, kept)``, the same bits with and
    without numba (one loop, compiled or not)."""
    P, G = rhs.shape
    gram = np.ascontiguousarray(gram, dtype=float)
    rhs = np.ascontiguousarray(rhs, dtype=float)
    kept = np.array(keep, dtype=np.bool_, copy=True)
    v = np.zeros((P, G))
    if P and G:
        _gram_solve_all(gram, rhs, kept, float(tol), v)
    return v, kept


def lstsq(A: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """Least-squares ``x`` of ``A x ~ b`` (m, n) by the normal equations of A's columns scaled
    to unit norm, solved by :func:`gram_solve_rank` (a column the columns before it span within
    ``tol`` gets coefficient 0, where LAPACK's SVD would give the minimum-norm solution)."""
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    norm = np.sqrt(seq_sum(A.T * A.T))
    live = np.isfinite(norm) & (norm > 0.0)
    scale = np.where(live, norm, 1.0)
    U = np.where(live, A / scale, 0.0)
    gram = np.einsum("ki,kj->ij", U, U, optimize=False)
    rhs = np.einsum("ki,k->i", U, b, optimize=False)
    v, _ = gram_solve_rank(gram[None], rhs[None], live[None], tol)
    return np.where(live, v[0] / scale, 0.0)
