"""Same seed, same result, whatever the process: the main one, a joblib (loky) worker, or twice
in one.

The defect these guard against: scipy's MINPACK (``least_squares(method="lm")``) reads one
element past its Jacobian array (qrfac's column-norm recompute), so an LM fit depended on heap
memory, and OpenBLAS gives other bits with another thread count (loky workers run with fewer BLAS
threads than the main process). Fits now use :mod:`gepwb.levmar`. The worker comparisons run in a
loky process pool of two, as ``--jobs 2`` does.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from joblib import Parallel, delayed

from gepwb.data import read_csv, split_indices
from gepwb.engine.evaluate import HAVE_NUMBA
from gepwb.levmar import levenberg_marquardt, one_blas_thread

DATA = Path(__file__).resolve().parents[1] / "datasets"
BACKENDS = ["numpy", "numba"] if HAVE_NUMBA else ["numpy"]


def _bits(a) -> bytes:
    return np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes()


def _in_worker(fn, *args):
    """``fn(*args)`` in a loky worker process (two of them, as ``--jobs 2``)."""
    return Parallel(n_jobs=2, backend="loky")(delayed(fn)(*args) for _ in range(2))


def _gep_lm(functions: str = "+,-,*,/,sqrt,exp,ln,sq", eval_backend: str = "auto"
            ) -> tuple[bytes, str, int]:
    """The quick report's GEP torque fit with constant optimisation on. With scipy's MINPACK it
    alternated between two results in one process and between processes (train R 0.99328174019
    or 0.99328174039, 2 of 5 runs the second)."""
    from gepwb import GEPRegressor

    ds = read_csv(str(DATA / "steady_state_81.csv"))
    X = ds.matrix(["spark_advance_deg", "throttle_pct", "speed_rpm"])
    y = ds.column("torque_nm")
    tr, _ = split_indices(ds.n_rows, test_size=18, seed=0)
    m = GEPRegressor(generations=40, n_runs=1, population=50, functions=functions,
                     constant_optimisation=True, random_state=0,
                     eval_backend=eval_backend).fit(X[tr], y[tr])
    return _bits(m.predict(X)), str(m.sympy(exact=False)), int(m.n_evaluations_)


def _narx_simulation() -> tuple[bytes, bytes]:
    """A quick report sweep entry's sigmoidnet, fitted for simulation. With MINPACK it gave one
    fit in the main process and another in a worker, and varied from call to call."""
    from baselines.narx_sigmoid import SigmoidNARX

    ds = read_csv(str(DATA / "prbs_2000.csv"))
    u, y = ds.column("throttle_pct")[:600], ds.column("torque_nm")[:600]
    m = SigmoidNARX(na=2, nb=1, n_restarts=1, max_nfev=10, random_state=0).fit(u, y)
    return _bits(m.theta_), _bits(np.nan_to_num(m.predict(u, y, steps_ahead=None)))


# ------------------------------------------------------------------ the LM itself


def test_lm_recovers_known_parameters_and_respects_its_budget():
    x = np.linspace(0.0, 3.0, 30)
    y = 2.5 * np.exp(-1.3 * x) + 0.5

    def fun(t):
        return t[0] * np.exp(-t[1] * x) + t[2] - y

    def jac(t):
        e = np.exp(-t[1] * x)
        return np.stack([e, -t[0] * x * e, np.ones_like(x)], axis=1)

    res = levenberg_marquardt(fun, jac, np.array([10.0, 0.01, -3.0]), max_nfev=200,
                              ftol=1e-15, xtol=1e-15, gtol=1e-15)
    assert res.x == pytest.approx([2.5, 1.3, 0.5], rel=1e-9)
    assert res.success and res.nfev <= 200 and res.cost < 1e-20
    short = levenberg_marquardt(fun, jac, np.array([10.0, 0.01, -3.0]), max_nfev=4)
    assert short.nfev == 4 and short.status == 0
    assert short.cost <= 0.5 * float(np.sum(fun(np.array([10.0, 0.01, -3.0])) ** 2))
    # Rosenbrock as residuals: minimum at (1, 1)
    rb = levenberg_marquardt(lambda t: np.array([10 * (t[1] - t[0] ** 2), 1 - t[0]]),
                             lambda t: np.array([[-20 * t[0], 10.0], [-1.0, 0.0]]),
                             np.array([-1.2, 1.0]), max_nfev=500, xtol=1e-15)
    assert rb.x == pytest.approx([1.0, 1.0], abs=1e-10)
    bad = levenberg_marquardt(lambda t: np.array([np.inf, 0.0]), lambda t: np.eye(2),
                              np.zeros(2))
    assert bad.status == -1 and not bad.success


def test_lm_on_nearly_collinear_columns_repeats_under_heap_churn():
    """The case MINPACK got wrong: two Jacobian columns almost equal (the cancellation branch
    of its QR). Here the fit is the same whatever was allocated before it."""
    x = np.linspace(-1.0, 1.0, 40)
    y = np.sin(2 * x) + 0.3 * x

    def fun(t):
        return t[0] * np.sin(t[1] * x) + t[2] * np.sin((t[1] + 1e-7) * x) + t[3] * x - y

    def jac(t):
        return np.stack([np.sin(t[1] * x), (t[0] + t[2]) * x * np.cos(t[1] * x),
                         np.sin((t[1] + 1e-7) * x), x], axis=1)

    runs, junk = set(), []
    for k in range(8):
        junk.append(np.random.default_rng(k).random(37 * k + 5))
        r = levenberg_marquardt(fun, jac, np.array([0.4, 1.5, 0.5, 0.0]), max_nfev=15,
                                ftol=1e-15, xtol=1e-15, gtol=1e-15)
        runs.add((_bits(r.x), r.nfev))
    assert len(runs) == 1


def test_one_blas_thread_limits_inside_and_restores_after():
    from threadpoolctl import threadpool_info

    def blas():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas()
    seen = []

    def inside():
        with one_blas_thread():
            seen.append(blas())

    with one_blas_thread():
        assert all(n == 1 for n in blas())
        t = threading.Thread(target=inside)
        t.start()
        t.join()
    assert blas() == before
    assert all(n == 1 for n in seen[0])


# ------------------------------------------------------------------ fits, process to process


@pytest.mark.parametrize("backend", BACKENDS)
def test_gep_with_constant_optimisation_repeats_in_one_process(backend):
    first = _gep_lm(eval_backend=backend)
    for _ in range(2):
        assert _gep_lm(eval_backend=backend) == first


def test_gep_with_constant_optimisation_same_in_a_worker_process():
    main = _gep_lm()
    for worker in _in_worker(_gep_lm):
        assert worker == main


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed (nothing to compare)")
def test_gep_with_constant_optimisation_same_with_and_without_numba():
    """+, -, *, / and sqrt are correctly rounded, so both evaluators give the same bits, and LM
    must not add a difference of its own."""
    arithmetic = "+,-,*,/,sqrt,sq"
    assert _gep_lm(arithmetic, "numba") == _gep_lm(arithmetic, "numpy")


def test_narx_fitted_for_simulation_same_in_a_worker_and_twice_in_one_process():
    main = _narx_simulation()
    assert _narx_simulation() == main
    for worker in _in_worker(_narx_simulation):
        assert worker == main
