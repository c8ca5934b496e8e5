"""Derivatives of formulas: the primitives' derivative rules and forward differentiation of trees.

A primitive's ``derivative`` rule (:class:`gepwb.engine.primitives.Primitive`) takes its
argument trees and returns one tree per argument: the partial derivative of the primitive with
respect to that argument, written with the registered primitives (``("f", name, children)``),
constants (``("c", v)``) and the one helper :data:`SIGN` (``sign(x)``, needed by ``sqrt|x|``
and ``|a|^b``). The rules state the derivative of the *plain* form; where a protection
triggers (``|b| <= 1e-10`` of a division, ...) the pole rule of the interval pass makes every
bound through that node unbounded, so a certificate never rests on the protected branch.

:func:`diff` differentiates a whole tree by the chain rule, node by node (forward mode: the
derivative of a node is the sum over its arguments of partial times the argument's
derivative). Sub-trees that do not contain the feature have the exact derivative 0 and are
pruned, so the derivative of ``w * g(x0) + h(x1)`` by ``x0`` is ``w * g'(x0)`` only.
:func:`formula_tree` writes a :class:`~gepwb.engine.karva.Formula` (``intercept + slope *
link(genes)``) as one tree. The derivative trees are evaluated on points by
:func:`evaluate_tree` and bounded over boxes by :func:`interval_tree` (many boxes at once).

A primitive without a rule makes :func:`diff` raise :class:`NoDerivative`: the caller then
says "not certified", never certified.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # karva imports the genome, which imports the primitives, which import us
    from gepwb.engine.karva import Formula

Tree = tuple[Any, ...]

SIGN = "_sign"  # sign(x): -1, 0 or 1; a helper of the rules, not a primitive of the set
ZERO: Tree = ("c", 0.0)
ONE: Tree = ("c", 1.0)


class NoDerivative(ValueError):
    """A formula uses a primitive that has no derivative rule."""


# ----------------------------------------------------------------------------- builders


def const(v: float) -> Tree:
    """A constant leaf."""
    return ("c", float(v))


def _is_const(t: Tree, v: float | None = None) -> bool:
    return t[0] == "c" and (v is None or t[1] == v)


def f(name: str, *args: Tree) -> Tree:
    """The node ``name(*args)``, simplified where an argument is the constant 0 or 1 (and
    folded where ``name`` is + - * on two constants): derivative trees stay small."""
    if name == "add":
        a, b = args
        if _is_const(a, 0.0):
            return b
        if _is_const(b, 0.0):
            return a
        if _is_const(a) and _is_const(b):
            return const(a[1] + b[1])
    elif name == "sub":
        a, b = args
        if _is_const(b, 0.0):
            return a
        if _is_const(a) and _is_const(b):
            return const(a[1] - b[1])
        if _is_const(a, 0.0):
            return f("mul", const(-1.0), b)
    elif name == "mul":
        a, b = args
        if _is_const(a, 0.0) or _is_const(b, 0.0):
            return ZERO
        if _is_const(a, 1.0):
            return b
        if _is_const(b, 1.0):
            return a
        if _is_const(a) and _is_const(b):
            return const(a[1] * b[1])
    return ("f", name, tuple(args))


def neg(t: Tree) -> Tree:
    """``-t``."""
    return f("mul", const(-1.0), t)


# ----------------------------------------------------------------------------- built-in rules


def _pow_partials(a: Tree, b: Tree) -> tuple[Tree, Tree]:
    """d|a|^b/da = b |a|^(b-1) sign(a); d|a|^b/db = |a|^b ln|a|."""
    da = f("mul", f("mul", b, f("pow", a, f("sub", b, ONE))), ("f", SIGN, (a,)))
    db = f("mul", f("pow", a, b), f("ln", a))
    return da, db


#: the partial derivatives of every built-in primitive, by name
BUILTIN_RULES: dict[str, Callable[..., tuple[Tree, ...]]] = {
    "add": lambda a, b: (ONE, ONE),
    "sub": lambda a, b: (ONE, const(-1.0)),
    "mul": lambda a, b: (b, a),
    "div": lambda a, b: (f("inv", b), neg(f("div", a, f("sq", b)))),
    "pow": _pow_partials,
    "exp": lambda x: (f("exp", x),),
    "ln": lambda x: (f("inv", x),),
    "log10": lambda x: (f("mul", const(1.0 / np.log(10.0)), f("inv", x)),),
    "sqrt": lambda x: (f("mul", const(0.5), f("mul", ("f", SIGN, (x,)),
                                                  f("inv", f("sqrt", x)))),),
    "sq": lambda x: (f("mul", const(2.0), x),),
    "cube": lambda x: (f("mul", const(3.0), f("sq", x)),),
    "inv": lambda x: (neg(f("sq", f("inv", x))),),
    "sin": lambda x: (f("cos", x),),
    "cos": lambda x: (neg(f("sin", x)),),
    "tanh": lambda x: (f("sub", ONE, f("sq", f("tanh", x))),),
}


# ----------------------------------------------------------------------------- differentiation


def _rule(name: str) -> Callable[..., tuple[Tree, ...]]:
    from gepwb.engine.primitives import PRIMITIVES

    p = PRIMITIVES.get(name)
    rule = None if p is None else getattr(p, "derivative", None)
    if rule is None:
        raise NoDerivative(f"the primitive {name!r} has no derivative rule")
    return rule


def uses_feature(t: Tree, k: int) -> bool:
    """True when the tree reads feature ``k``."""
    if t[0] == "x":
        return t[1] == k
    if t[0] == "c":
        return False
    return any(uses_feature(c, k) for c in t[2])


def diff(t: Tree, k: int) -> Tree:
    """The derivative tree of ``t`` with respect to feature ``k`` (raises NoDerivative)."""
    memo: dict[int, Tree] = {}

    def d(node: Tree) -> Tree:
        key = id(node)
        if key in memo:
            return memo[key]
        if node[0] == "x":
            out = ONE if node[1] == k else ZERO
        elif node[0] == "c" or not uses_feature(node, k):
            out = ZERO
        elif node[1] == SIGN:
            out = ZERO  # piecewise constant (its jump lies where the rules' poles are)
        else:
            partials = _rule(node[1])(*node[2])
            out = ZERO
            for part, child in zip(partials, node[2], strict=True):
                out = f("add", out, f("mul", part, d(child)))
        memo[key] = out
        return out

    return d(t)


def formula_tree(formula: Formula) -> Tree:
    """The whole formula ``intercept + slope * link(gene_1, ..., gene_G)`` as one tree."""
    op = "add" if formula.linker == "add" else "mul"
    linked = formula.genes[0]
    for g in formula.genes[1:]:
        linked = f(op, linked, g)
    return f("add", const(formula.intercept), f("mul", const(formula.slope), linked))


# ----------------------------------------------------------------------------- evaluation


def _walk(t: Tree, leaf: Callable[[Tree], Any], node: Callable[[str, list], Any]) -> Any:
    memo: dict[int, Any] = {}

    def ev(n: Tree) -> Any:
        key = id(n)
        if key not in memo:
            memo[key] = leaf(n) if n[0] != "f" else node(n[1], [ev(c) for c in n[2]])
        return memo[key]

    return ev(t)


def evaluate_tree(t: Tree, X: np.ndarray) -> np.ndarray:
    """Values of a tree on the rows of ``X`` (rows, features), by the primitives' numpy forms."""
    from gepwb.engine.primitives import PRIMITIVES

    X = np.atleast_2d(np.asarray(X, dtype=float))
    n = X.shape[0]

    def leaf(n_: Tree) -> np.ndarray:
        return X[:, n_[1]] if n_[0] == "x" else np.full(n, n_[1], dtype=float)

    def node(name: str, args: list) -> np.ndarray:
        if name == SIGN:
            return np.sign(args[0])
        return PRIMITIVES[name].numpy(*args)

    with np.errstate(all="ignore"):
        return np.asarray(_walk(t, leaf, node), dtype=float) + np.zeros(n)


def sign_interval(x: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The interval of sign(x): a point where x keeps one sign, [-1, 1] where it may not."""
    lo, hi = x
    bad = np.isnan(lo) | np.isnan(hi)
    return (np.where(bad, -1.0, np.sign(lo)), np.where(bad, 1.0, np.sign(hi)))


def interval_tree(t: Tree, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of a tree over many boxes at once: ``lo``, ``hi`` of shape (boxes, features);
    returns two arrays (boxes,), under the envelope's pole rule (unbounded where a protection
    could trigger or a primitive has no interval function)."""
    from gepwb.engine.interval_pass import apply_interval

    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    n = lo.shape[0]

    def leaf(n_: Tree) -> tuple[np.ndarray, np.ndarray]:
        if n_[0] == "x":
            return (np.ascontiguousarray(lo[:, n_[1]]), np.ascontiguousarray(hi[:, n_[1]]))
        v = np.full(n, n_[1], dtype=float)
        return v, v.copy()

    def node(name: str, args: list) -> tuple[np.ndarray, np.ndarray]:
        if name == SIGN:
            return sign_interval(args[0])
        return apply_interval(name, args)

    with np.errstate(all="ignore"):
        out_lo, out_hi = _walk(t, leaf, node)
    return np.asarray(out_lo, dtype=float) + np.zeros(n), np.asarray(out_hi, dtype=float) + \
        np.zeros(n)
