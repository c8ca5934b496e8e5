"""Floor 1: Levenberg-Marquardt that repeats to the bit, for GEP's constants and the baselines.

The thesis trains its networks by Levenberg-Marquardt (§5.6.2, Eq. 5.31):

    dw = -(J^T J + mu D)^-1 J^T e,

where mu falls after a step that lowers the cost and rises after one that does not. Here D is
the identity (``scale=False``, Eq. 5.31 as printed) or Marquardt's scaling, the running maximum of
``diag(J^T J)`` (``scale=True``, what MINPACK's ``mode=1`` and scipy's ``x_scale="jac"`` do), and
mu follows the gain-ratio rule of Madsen, Nielsen & Tingleff (2004, *Methods for non-linear least
squares problems*, Alg. 3.16): after an accepted step with gain ratio rho, mu is multiplied by
``max(1/3, 1 - (2 rho - 1)^3)``; after a rejected one by nu (2, doubling each time).

Why not ``scipy.optimize.least_squares(method="lm")``: scipy 1.15+'s C translation of MINPACK
reads one element past the Jacobian in ``qrfac`` when it recomputes a column norm after
cancellation (nearly collinear columns; ``enorm(m-j, ...)`` where the Fortran reads ``m-j``
elements from 1-based row ``j+1``, i.e. ``m-j-1`` from 0-based ``j+1``). For the last column that
element lies outside the array, so the fit depends on whatever the heap holds there: it differed
between processes and between calls in one process (valgrind: "Invalid read of size 8 ... enorm
... qrfac ... LMDER", "0 bytes after a block"). Every fit here is a function of its inputs only:

- the sums ``J^T J``, ``J^T e`` and ``e^T e`` are ``numpy.einsum`` loops (numpy's own, in a fixed
  order, never threaded);
- the small linear solve is our own Cholesky (:func:`gepwb.portable.cholesky_solve`), the same
  bits on every CPU;
- the caller's residual and Jacobian functions run with BLAS and
  LAPACK held to one thread (:func:`one_blas_thread`): OpenBLAS's results for a 100x100 solve or
  a 12000x100 product differ between one thread and several, and a joblib/loky worker runs with
  fewer threads than the main process.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from gepwb.portable import cholesky_solve

#: why a fit stopped, by status
MESSAGES = {
    0: "the maximum number of function evaluations was reached",
    1: "the relative reduction of the cost is below ftol",
    2: "the relative step is below xtol",
    3: "the scaled gradient is below gtol",
    4: "no step lowers the cost (mu grew past its limit)",
    -1: "the start gives non-finite residuals",
}
#: mu beyond which no step is tried any more (relative to the scale of J^T J)
MU_LIMIT = 1e16

_LOCK = threading.RLock()
_CONTROLLER = None
_LIMITER = None
_DEPTH = 0


def _controller():
    """One threadpoolctl controller for the process (made once: it lists the loaded libraries)."""
    global _CONTROLLER
    with _LOCK:
        if _CONTROLLER is None:
            from threadpoolctl import ThreadpoolController

            _CONTROLLER = ThreadpoolController()
        return _CONTROLLER


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS/LAPACK (OpenBLAS, MKL, ...) on one thread inside the block, whatever the process has.

    Results of threaded BLAS depend on the number of threads, and that number differs between
    the main process and joblib's workers; inside this block it does not. The limit is the
    process's (BLAS has no per-thread setting), so blocks entered from several threads at once
    share it: the first one in sets it and the last one out restores the original.
    """
    global _LIMITER, _DEPTH
    with _LOCK:
        if _DEPTH == 0:
            _LIMITER = _controller().limit(limits=1, user_api="blas")
        _DEPTH += 1
    try:
        yield
    finally:
        with _LOCK:
            _DEPTH -= 1
            if _DEPTH == 0 and _LIMITER is not None:
                _LIMITER.restore_original_limits()
                _LIMITER = None


@dataclass(frozen=True)
class LMResult:
    """The end of a fit: parameters, their residuals and cost (``0.5 e^T e``), calls, status."""

    x: np.ndarray
    fun: np.ndarray
    cost: float
    nfev: int
    njev: int
    status: int

    @property
    def message(self) -> str:
        return MESSAGES[self.status]

    @property
    def success(self) -> bool:
        return self.status > 0


def _sumsq(r: np.ndarray) -> float:
    return float(np.einsum("i,i->", r, r))


def levenberg_marquardt(
    fun: Callable[[np.ndarray], np.ndarray], jac: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray, *, max_nfev: int = 100, ftol: float = 1e-8, xtol: float = 1e-8,
    gtol: float = 1e-8, scale: bool = True, mu0: float = 1e-3,
) -> LMResult:
    """Minimise ``0.5 |fun(x)|^2`` from ``x0`` by Levenberg-Marquardt (Eq. 5.31, see the module).

    ``fun`` gives the residuals (m,), ``jac`` their Jacobian (m, n); ``max_nfev`` counts calls of
    ``fun`` (the start included), ``jac`` is called once per accepted step. Stops when a step
    lowers the cost by less than ``ftol`` of it, when the step is below ``xtol`` of ``|x|``
    (scaled), when the scaled gradient (the largest cosine between the residuals and a column of
    J) is below ``gtol``, or when ``max_nfev`` is spent. A trial point with non-finite residuals
    is rejected like any step that raises the cost. The result's ``x`` is never worse than
    ``x0``.
    """
    x = np.array(x0, dtype=float, copy=True).ravel()
    with one_blas_thread():
        return _iterate(fun, jac, x, int(max_nfev), ftol, xtol, gtol, scale, mu0)


def _iterate(fun, jac, x, max_nfev, ftol, xtol, gtol, scale, mu0) -> LMResult:
    n = x.size
    r = np.asarray(fun(x), dtype=float).ravel()
    nfev, njev = 1, 0
    cost = 0.5 * _sumsq(r)
    if not math.isfinite(cost):
        return LMResult(x, r, cost, nfev, njev, -1)
    d = np.zeros(n)
    mu = cap = 0.0
    while True:
        J = np.asarray(jac(x), dtype=float).reshape(r.size, n)
        njev += 1
        A = np.einsum("ki,kj->ij", J, J)
        g = np.einsum("ki,k->i", J, r)
        diag = np.diagonal(A).copy()
        d = np.maximum(d, diag) if scale else np.ones(n)
        dd = np.where(d > 0, d, 1.0)
        col = np.sqrt(np.where(diag > 0, diag, 1.0))
        if cost == 0 or np.max(np.abs(g) / col) <= gtol * math.sqrt(2 * cost):
            return LMResult(x, r, cost, nfev, njev, 3)
        if njev == 1:
            top = float(np.max(np.where(np.isfinite(diag), diag, 0.0) / dd))
            mu = mu0 * top if top > 0 else mu0
            cap = MU_LIMIT * max(1.0, top)
        nu = 2.0
        while True:
            if nfev >= max_nfev:
                return LMResult(x, r, cost, nfev, njev, 0)
            if mu >= cap:
                return LMResult(x, r, cost, nfev, njev, 4)
            h = _step(A, g, mu * dd)
            if h is None:
                mu, nu = mu * nu, nu * 2
                continue
            xs = math.sqrt(float(np.einsum("i,i,i->", dd, x, x)))
            hs = math.sqrt(float(np.einsum("i,i,i->", dd, h, h)))
            if hs <= xtol * (xs + xtol):
                return LMResult(x, r, cost, nfev, njev, 2)
            x_new = x + h
            r_new = np.asarray(fun(x_new), dtype=float).ravel()
            nfev += 1
            with np.errstate(over="ignore", invalid="ignore"):  # a non-finite trial is refused
                cost_new = 0.5 * _sumsq(r_new)
                # reduction predicted by the linear model: 0.5 h^T (mu D h - g)
                pred = 0.5 * float(np.einsum("i,i->", h, mu * dd * h - g))
            rho = (cost - cost_new) / pred if math.isfinite(cost_new) and pred > 0 else -1.0
            if rho > 0:
                break
            mu, nu = mu * nu, nu * 2
        small = cost - cost_new <= ftol * cost and pred <= ftol * cost
        x, r, cost = x_new, r_new, cost_new
        mu *= max(1 / 3, 1 - (2 * rho - 1) ** 3)
        if small:
            return LMResult(x, r, cost, nfev, njev, 1)
        if nfev >= max_nfev:
            return LMResult(x, r, cost, nfev, njev, 0)


def _step(A: np.ndarray, g: np.ndarray, damping: np.ndarray) -> np.ndarray | None:
    """Solve (A + diag(damping)) h = -g by Cholesky (:func:`gepwb.portable.cholesky_solve`, a
    loop of our own: LAPACK's ``potrf`` in OpenBLAS rounds differently on different CPUs);
    None when that matrix is not positive definite in floating point (the caller then raises
    mu)."""
    M = A.copy()
    M.flat[:: M.shape[0] + 1] += damping  # the diagonal (np.diag_indices_from costs more)
    if not np.all(np.isfinite(M)):
        return None
    return cholesky_solve(M, -g)
