"""Derivative rules of the primitives (gepwb.engine.derivatives) against SymPy, and their bounds.

Every built-in primitive's rule is checked against SymPy's ``diff`` of the primitive's plain
form on random points away from its poles; the interval bound of each derivative over random
boxes must contain the derivative's values sampled inside them.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from gepwb.engine import derivatives as dv
from gepwb.engine.primitives import BUILTIN_NAMES, PRIMITIVES

A, B = sp.symbols("a b", real=True)


def _points(name: str, rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """Random points where the plain form is smooth (away from 0 for poles, modest exp)."""
    mag = rng.uniform(0.3, 3.0, (n, 2))
    sign = np.where(rng.random((n, 2)) < 0.5, -1.0, 1.0)
    pts = mag * sign
    if name == "pow":
        pts[:, 1] = rng.uniform(-2.0, 2.0, n)
    return pts


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_rule_matches_sympy_diff(name: str) -> None:
    prim = PRIMITIVES[name]
    args = (A, B)[: prim.arity]
    expr = prim.sympy_plain(*args)
    leaves = [("x", k) for k in range(prim.arity)]
    partials = prim.derivative(*leaves)
    assert len(partials) == prim.arity
    X = _points(name, np.random.default_rng(7))
    for k, part in enumerate(partials):
        exact = sp.lambdify((A, B), sp.diff(expr, args[k]), "numpy")
        want = np.broadcast_to(np.asarray(exact(X[:, 0], X[:, 1]), dtype=float), (len(X),))
        got = dv.evaluate_tree(part, X)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12, err_msg=f"{name} d{k}")


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_diff_of_a_primitive_is_its_rule(name: str) -> None:
    """diff of name(x0[, x1]) by x0 is the first partial (the chain rule with dx0/dx0 = 1)."""
    prim = PRIMITIVES[name]
    node = ("f", name, tuple(("x", k) for k in range(prim.arity)))
    X = _points(name, np.random.default_rng(3))
    got = dv.evaluate_tree(dv.diff(node, 0), X)
    want = dv.evaluate_tree(prim.derivative(*node[2])[0], X)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_interval_bound_contains_sampled_derivative(name: str) -> None:
    """Over random boxes, the bound of the derivative tree holds every sampled value."""
    prim = PRIMITIVES[name]
    node = ("f", name, tuple(("x", k) for k in range(prim.arity)))
    rng = np.random.default_rng(11)
    for k in range(prim.arity):
        tree = dv.diff(node, k)
        for _ in range(25):
            a = rng.uniform(-3.0, 3.0, (2, 2))
            lo, hi = a.min(axis=0), a.max(axis=0)
            if name == "pow":
                lo[1], hi[1] = np.sort(rng.uniform(-2.0, 2.0, 2))
            qlo, qhi = dv.interval_tree(tree, lo[None, :], hi[None, :])
            pts = lo + rng.random((400, 2)) * (hi - lo)
            vals = dv.evaluate_tree(tree, pts)
            ok = np.isfinite(vals)
            assert np.all(vals[ok] >= qlo[0]) and np.all(vals[ok] <= qhi[0]), \
                (name, k, lo, hi, qlo, qhi)


def test_formula_tree_and_weighted_sum() -> None:
    """The derivative of a + w1 g1 + w2 g2 by x0 is w1 g1' (g2 does not use x0)."""
    from gepwb.engine.karva import Formula

    g1 = ("f", "mul", (("c", 3.0), ("f", "sq", (("x", 0),))))
    g2 = ("f", "exp", (("x", 1),))
    F = Formula((g1, g2), "add", ("u", "v"), 2.0, 1.0)
    tree = dv.diff(dv.formula_tree(F), 0)
    X = np.array([[1.0, 5.0], [-2.0, 0.0]])
    np.testing.assert_allclose(dv.evaluate_tree(tree, X), 6.0 * X[:, 0])
    assert not dv.uses_feature(tree, 1)


def test_primitive_without_rule_raises() -> None:
    import gepwb

    gepwb.register_primitive("plainsinh", 1, numpy=np.sinh, sympy=sp.sinh)
    try:
        with pytest.raises(dv.NoDerivative):
            dv.diff(("f", "plainsinh", (("x", 0),)), 0)
    finally:
        gepwb.unregister_primitive("plainsinh")
