"""gepwb.portable: one implementation of the elementary functions and small solves, whose bits
do not depend on the CPU (issue 20). Checked against mpmath at 120 bits (an independent
reference), against its own compiled form to the bit, and on known solutions."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from gepwb import portable as pm

mpmath.mp.prec = 120
RNG = np.random.default_rng(20)

#: name -> (array form, scalar form, exact reference, inputs, largest error in ulp)
CASES = {
    "exp": (pm.exp, pm.exp_s, mpmath.exp,
            np.r_[RNG.uniform(-745, 709.7, 1500), RNG.normal(size=1500)], 1.0),
    "log": (pm.log, pm.log_s, mpmath.log,
            np.r_[10 ** RNG.uniform(-300, 300, 1500), RNG.uniform(0.5, 2, 1500)], 1.0),
    "log10": (pm.log10, pm.log10_s, mpmath.log10, 10 ** RNG.uniform(-300, 300, 1500), 2.0),
    "sin": (pm.sin, pm.sin_s, mpmath.sin,
            np.r_[RNG.uniform(-100, 100, 1500), RNG.uniform(-1e6, 1e6, 1500)], 1.0),
    "cos": (pm.cos, pm.cos_s, mpmath.cos,
            np.r_[RNG.uniform(-100, 100, 1500), RNG.uniform(-1e6, 1e6, 1500)], 1.0),
    "tanh": (pm.tanh, pm.tanh_s, mpmath.tanh,
             np.r_[RNG.uniform(-30, 30, 1500), RNG.uniform(-1, 1, 1500)], 2.0),
    "expit": (pm.expit, pm.expit_s, lambda v: 1 / (1 + mpmath.exp(-v)),
              RNG.uniform(-40, 40, 1500), 2.0),
}
SPECIAL = np.array([0.0, -0.0, 1e-310, -1e-310, 5e-324, 0.625, -0.625, 22.0, 709.78, -745.1,
                    710.0, -746.0, 1e20, -1e300, math.pi, np.inf, -np.inf, np.nan])


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) / np.spacing(np.abs(want))


@pytest.mark.parametrize("name", sorted(CASES))
def test_within_its_ulp_bound_of_the_exact_value(name):
    vec, _, exact, x, bound = CASES[name]
    want = np.array([float(exact(mpmath.mpf(float(v)))) for v in x])
    got = vec(x)
    finite = want != 0.0
    assert np.max(_ulps(got[finite], want[finite])) <= bound


@pytest.mark.parametrize("name", sorted(CASES))
def test_array_compiled_and_python_forms_give_the_same_bits(name):
    vec, scalar, _, x, _ = CASES[name]
    x = np.r_[x, SPECIAL]
    with np.errstate(all="ignore"):
        got = vec(x)
        assert np.array_equal(got, [scalar(float(v)) for v in x], equal_nan=True)
        assert np.array_equal(got, [scalar.py_func(float(v)) for v in x], equal_nan=True)


@pytest.mark.parametrize("name", ["exp", "log", "sin", "cos", "tanh"])
def test_special_values_are_numpys(name):
    with np.errstate(all="ignore"):
        mine, ref = CASES[name][0](SPECIAL), getattr(np, name)(SPECIAL)
    # beyond 2**20 pi/2 sin and cos lose digits in the argument reduction (module docstring)
    finite = np.isfinite(ref) & np.isfinite(mine) & (np.abs(SPECIAL) < 1e6)
    assert np.array_equal(np.isnan(mine), np.isnan(ref))
    edge = ~np.isfinite(ref) & ~np.isnan(ref)
    assert np.array_equal(mine[edge], ref[edge])
    assert np.all(np.abs(mine[finite] - ref[finite]) <= 2 * np.spacing(np.abs(ref[finite])))
    assert np.all(np.abs(pm.sin(np.r_[1e20, -1e300])) <= 1.0)


def test_power_follows_numpys_rules_and_exp_log():
    a = np.array([0.0, 0.0, 0.0, 1.0, np.inf, np.inf, 2.0, 0.5, 2.0, np.nan, np.nan, 0.5, 3.0])
    b = np.array([1.0, -1.0, 0.0, np.nan, 1.0, -1.0, np.inf, np.inf, -np.inf, 0.0, 1.0,
                  -np.inf, 2.0])
    with np.errstate(all="ignore"):
        want = np.power(a, b)
    got = pm.power(a, b)
    assert np.array_equal(got[:-1], want[:-1], equal_nan=True)
    assert got[-1] == pytest.approx(9.0, rel=1e-15)
    assert np.array_equal(got, [pm.power_s(u, v) for u, v in zip(a, b, strict=True)],
                          equal_nan=True)
    x, e = RNG.uniform(0, 10, 500), RNG.uniform(-20, 20, 500)
    exact = np.array([float(mpmath.mpf(u) ** mpmath.mpf(v)) for u, v in zip(x, e, strict=True)])
    # exp(b ln a): the error grows with t = |b ln a| (at most ~46 here): t/2 ulp from rounding
    # the product, t ulp from ln a's last bit, amplified by the exponent
    assert np.all(_ulps(pm.power(x, e), exact) <= 2 + 2 * np.abs(e * np.log(x)))


def test_equal_and_collinear_columns_share_exactly_and_spanned_ones_get_zero():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 3))
    cols = np.column_stack([x[:, 0], x[:, 1], x[:, 1], x[:, 0] + x[:, 1], x[:, 2]])
    U = cols / np.sqrt(np.sum(cols * cols, axis=0))
    y = U @ np.array([1.0, 2.0, 0.0, 0.0, -1.0])
    gram, rhs = (U.T @ U)[None], (U.T @ y)[None]
    v, kept = pm.gram_solve_rank(gram, rhs, np.ones((1, 5), bool), 1e-10)
    # column 2 equals column 1 and column 3 lies in the span of 0 and 1: both dropped
    assert kept.tolist() == [[True, True, False, False, True]]
    assert v[0] == pytest.approx([1.0, 2.0, 0.0, 0.0, -1.0], abs=1e-12)


def test_cholesky_solve_and_lstsq_recover_known_solutions():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(60, 7))
    x = rng.normal(size=7)
    M = A.T @ A + np.eye(7)
    assert pm.cholesky_solve(M, M @ x) == pytest.approx(x, rel=1e-12)
    assert pm.cholesky_solve(-M, x) is None  # not positive definite
    assert pm.lstsq(A, A @ x) == pytest.approx(x, rel=1e-10)
    assert pm.matmul(A, x) == pytest.approx(A @ x, rel=1e-13)
    assert pm.matmul(A.T, A) == pytest.approx(A.T @ A, rel=1e-13)


def _seq(terms) -> float:
    """A plain left-to-right float sum from 0.0 (not ``sum``: Python 3.12's is compensated)."""
    acc = 0.0
    for t in terms:
        acc = acc + t
    return acc


def _cholesky_reference(M: np.ndarray, g: np.ndarray) -> np.ndarray | None:
    """The textbook Cholesky solve written with Python floats, every sum left to right."""
    n = len(g)
    L = [[0.0] * n for _ in range(n)]
    for j in range(n):
        d = float(M[j, j]) - _seq(L[j][k] * L[j][k] for k in range(j))
        if not d > 0.0 or not np.isfinite(d):
            return None
        L[j][j] = float(np.sqrt(d))
        for i in range(j + 1, n):
            L[i][j] = (float(M[i, j]) - _seq(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    z = [0.0] * n
    for j in range(n):
        z[j] = (float(g[j]) - _seq(L[j][k] * z[k] for k in range(j))) / L[j][j]
    h = [0.0] * n
    for j in range(n - 1, -1, -1):
        h[j] = (z[j] - _seq(L[k][j] * h[k] for k in range(j + 1, n))) / L[j][j]
    return np.array(h)


def test_cholesky_solve_is_the_left_to_right_textbook_solve_compiled_or_not():
    """The compiled loop, its Python form and a plain-float reference agree to the bit."""
    rng = np.random.default_rng(5)
    for t in range(200):
        n = int(rng.integers(1, 13))
        A = rng.normal(size=(n + 3, n)) * 10 ** rng.uniform(-3, 3, n)
        M = (A.T @ A) * (-1 if t % 9 == 0 else 1)
        g = rng.normal(size=n)
        want = _cholesky_reference(M, g)
        got = pm.cholesky_solve(M, g)
        L, z, h = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        ok = pm._cholesky_core.py_func(M, g, L, z, h)
        if want is None:
            assert got is None and not ok
            continue
        assert got.tobytes() == want.tobytes() == h.tobytes()
