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

from gepwb import portable as pm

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
    """d|a|^b/da = b |a|^(b-1) sign(a), written b / (sign(a) |a|^(1-b)) for a constant b < 1
    (the same where a != 0, and its bound where a reaches 0 is then one-sided, not the whole
    line); d|a|^b/db = |a|^b ln|a|."""
    if _is_const(b) and b[1] < 1.0:
        da = f("mul", b, f("inv", f("mul", ("f", SIGN, (a,)), f("pow", a, const(1.0 - b[1])))))
    else:
        da = f("mul", f("mul", b, f("pow", a, f("sub", b, ONE))), ("f", SIGN, (a,)))
    db = f("mul", f("pow", a, b), f("ln", a))
    return da, db


def _sqrt_partial(x: Tree) -> tuple[Tree]:
    """d sqrt|x|/dx = sign(x) / (2 sqrt|x|), written 0.5 / (sign(x) sqrt|x|): where x reaches 0
    at an end of its interval the bound is one-sided ([c, inf]), not [0, inf]."""
    return (f("mul", const(0.5), f("inv", f("mul", ("f", SIGN, (x,)), f("sqrt", x)))),)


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
    "sqrt": _sqrt_partial,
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


def interval_tree(t: Tree, lo: np.ndarray, hi: np.ndarray, extended: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of a tree over many boxes at once: ``lo``, ``hi`` of shape (boxes, features);
    returns two arrays (boxes,), under the envelope's pole rule (unbounded where a protection
    could trigger or a primitive has no interval function); with ``extended`` the built-ins'
    plain forms where defined (:func:`extended_interval`: one-sided bounds at poles)."""
    from gepwb.engine.interval_pass import apply_interval

    apply = extended_interval if extended else apply_interval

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
        return apply(name, args)

    with np.errstate(all="ignore"):
        out_lo, out_hi = _walk(t, leaf, node)
    return np.asarray(out_lo, dtype=float) + np.zeros(n), np.asarray(out_hi, dtype=float) + \
        np.zeros(n)


def continuous(t: Tree, lo: np.ndarray, hi: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ok, lo, hi): ok True for the boxes (rows of ``lo``, ``hi``) over which the tree is a
    continuous function: every node's pole-rule bound finite (no protection can trigger, no
    pole), no sign(x) whose argument may be 0, no |a|^b whose base and non-constant exponent
    may both be 0 (|a|^b jumps from 1 to 0 there); lo, hi the tree's pole-rule bounds
    (:func:`interval_tree`)."""
    from gepwb.engine.interval_pass import apply_interval

    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    n = lo.shape[0]
    ok = np.ones(n, dtype=bool)

    def leaf(n_: Tree) -> tuple[np.ndarray, np.ndarray]:
        if n_[0] == "x":
            return (np.ascontiguousarray(lo[:, n_[1]]), np.ascontiguousarray(hi[:, n_[1]]))
        v = np.full(n, n_[1], dtype=float)
        return v, v.copy()

    def node(name: str, args: list, kids: tuple) -> tuple[np.ndarray, np.ndarray]:
        if name == SIGN:
            a = args[0]
            ok[:] &= (a[0] > 0) | (a[1] < 0)
            return sign_interval(a)
        if name == "pow" and kids[1][0] != "c":
            (alo, ahi), (blo, bhi) = args
            ok[:] &= ~((alo <= 0) & (ahi >= 0) & (blo <= 0) & (bhi >= 0))
        out = apply_interval(name, args)
        ok[:] &= np.isfinite(out[0]) & np.isfinite(out[1])
        return out

    memo: dict[int, Any] = {}

    def ev(m: Tree) -> Any:
        key = id(m)
        if key not in memo:
            memo[key] = leaf(m) if m[0] != "f" else node(m[1], [ev(c) for c in m[2]], m[2])
        return memo[key]

    with np.errstate(all="ignore"):
        out_lo, out_hi = ev(t)
    return ok, np.asarray(out_lo, dtype=float) + np.zeros(n), np.asarray(out_hi, dtype=float) \
        + np.zeros(n)


# ----------------------------------------------------------------------------- extended bounds
# The plain form's derivative where it is defined: an argument that reaches a pole (1/x at
# x = 0, ln|x| at 0, |a|^b at a = 0 with b < 0) gives a one-sided bound (inv([0, h]) is
# [1/h, inf]) instead of the pole rule's whole line, and 0 * inf counts as 0 (the set-based
# product of an interval holding 0 with one that is unbounded on a side: every finite value
# of the other factor times 0 is 0). These bounds are valid only where the function that was
# differentiated is continuous over the box (:func:`continuous`): a derivative >= 0 wherever
# it exists, except on finitely many points of a line, then makes that function nondecreasing
# along the line (the shape module checks that before it uses them).

_INF = np.inf
_ULP = np.finfo(float).eps


def _widen(lo: np.ndarray, hi: np.ndarray, ulps: float | np.ndarray = 1.0
           ) -> tuple[np.ndarray, np.ndarray]:
    """Outward by ``ulps`` relative units (and one subnormal step); NaN or an empty
    interval (lo = inf or hi = -inf) becomes the whole line."""
    with np.errstate(all="ignore"):
        wlo = lo - np.abs(lo) * (ulps * _ULP)
        whi = hi + np.abs(hi) * (ulps * _ULP)
        wlo = np.nextafter(np.where(np.isnan(wlo), lo, wlo), -_INF)
        whi = np.nextafter(np.where(np.isnan(whi), hi, whi), _INF)
    bad = np.isnan(lo) | np.isnan(hi) | (lo == _INF) | (hi == -_INF) | (lo > hi)
    return np.where(bad, -_INF, wlo), np.where(bad, _INF, whi)


def _corner_set(vals: list[np.ndarray], ulps: float | np.ndarray = 1.0
                ) -> tuple[np.ndarray, np.ndarray]:
    stack = np.stack(vals)
    return _widen(stack.min(axis=0), stack.max(axis=0), ulps)


def _xmul(a: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The set-based product: corners, 0 * inf taken as 0."""
    with np.errstate(all="ignore"):
        prods = [x * y for x in a for y in b]
    prods = [np.where(np.isnan(p), 0.0, p) for p in prods]
    return _corner_set(prods)


def _xinv(x: tuple) -> tuple[np.ndarray, np.ndarray]:
    """1/x where x != 0: one-sided where x reaches 0 at an end, the whole line where x holds
    0 inside (or is [0, 0])."""
    lo, hi = x
    with np.errstate(all="ignore"):
        r_lo = np.where(hi == 0, -_INF, 1.0 / hi)
        r_hi = np.where(lo == 0, _INF, 1.0 / lo)
    out_lo, out_hi = _widen(r_lo, r_hi)
    bad = ((lo < 0) & (hi > 0)) | ((lo == 0) & (hi == 0))
    return np.where(bad, -_INF, out_lo), np.where(bad, _INF, out_hi)


def _xabs(x: tuple) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = x
    straddle = (lo < 0) & (hi > 0)
    m = np.where(straddle, 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return m, np.maximum(np.abs(lo), np.abs(hi))


def _xlog(fn: Callable[[np.ndarray], np.ndarray], x: tuple) -> tuple[np.ndarray, np.ndarray]:
    """log|x| where x != 0 (gepwb.portable's log: 2 ulp, widened by 4)."""
    m, big = _xabs(x)
    with np.errstate(all="ignore"):
        return _widen(fn(m), fn(big), 4.0)


def _xpow(a: tuple, b: tuple) -> tuple[np.ndarray, np.ndarray]:
    """|a|^b where defined: b ln|a| is bilinear, so the extremes lie at the corners (the
    limits 0^b = 0 or inf, and 1 where b holds 0); portable.power's error is 2 + 2 |b ln a|
    ulp, widened by twice that."""
    m, big = _xabs(a)
    with np.errstate(all="ignore"):
        vals = [pm.power(x, e) for x in (m, big) for e in (b[0], b[1])]
        logs = np.abs(np.log(np.stack([m, big])))  # |ln 0| = inf: that corner is exact
        logs = np.where(np.isfinite(logs), logs, 0.0).max(axis=0)
        spread = np.nan_to_num(np.abs(np.stack([b[0], b[1]])).max(axis=0) * logs, nan=0.0,
                               posinf=1e300)
    holds0 = (b[0] <= 0) & (b[1] >= 0)
    vals.append(np.where(holds0, 1.0, vals[0]))
    lo, hi = _corner_set(vals, 4.0 + 4.0 * spread)
    bad = np.zeros(lo.shape, dtype=bool)
    for v in vals:
        bad |= np.isnan(v)
    bad |= (big == 0) & (b[0] <= 0)  # |0|^b with b <= 0 only: nothing defined to bound
    return np.where(bad, -_INF, lo), np.where(bad, _INF, hi)


def _xmonotone(fn: Callable[[np.ndarray], np.ndarray], x: tuple, ulps: float
               ) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(all="ignore"):
        return _widen(fn(x[0]), fn(x[1]), ulps)


def _extended_forms() -> dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]]:
    def periodic(x: tuple) -> tuple[np.ndarray, np.ndarray]:
        return np.full(x[0].shape, -1.0), np.full(x[0].shape, 1.0)

    return {
        "add": lambda a, b: _widen(a[0] + b[0], a[1] + b[1]),
        "sub": lambda a, b: _widen(a[0] - b[1], a[1] - b[0]),
        "mul": _xmul,
        "div": lambda a, b: _xmul(a, _xinv(b)),
        "inv": _xinv,
        "ln": lambda x: _xlog(pm.log, x),
        "log10": lambda x: _xlog(pm.log10, x),
        "pow": _xpow,
        "sqrt": lambda x: _widen(*(np.sqrt(v) for v in _xabs(x))),
        "sq": lambda x: _widen(*(v * v for v in _xabs(x))),
        "cube": lambda x: _xmonotone(lambda v: v * v * v, x, 2.0),
        "exp": lambda x: _xmonotone(pm.exp, x, 2.0),
        "tanh": lambda x: _xmonotone(pm.tanh, x, 4.0),
        "sin": periodic,
        "cos": periodic,
    }


_EXTENDED: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {}


def extended_interval(name: str, args: list) -> tuple[np.ndarray, np.ndarray]:
    """A built-in primitive's bound of its plain form where defined: the pole-rule bound
    (:func:`gepwb.engine.interval_pass.apply_interval`) wherever that is finite, the extended
    form (module section above) where it is not; a user's primitive keeps the pole rule."""
    from gepwb.engine.interval_pass import apply_interval
    from gepwb.engine.primitives import PRIMITIVES

    lo, hi = apply_interval(name, args)
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    prim = PRIMITIVES.get(name)
    if prim is None or prim.interval is not _builtin_interval(name):
        return lo, hi
    open_ = ~(np.isfinite(lo) & np.isfinite(hi))
    if open_.any():
        _extend(name, args, lo, hi, open_)
    return _signed(name, args, lo, hi)


def _signed(name: str, args: list, lo: np.ndarray, hi: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """The bound met with the sign the value is known to have (outward rounding may take
    sqrt([0, 1]) to [-5e-324, 1], whose inverse would then be unbounded): sqrt, sq, exp and
    |a|^b are >= 0; a product of two factors of one sign is >= 0, of two of opposite signs
    <= 0."""
    if name in ("sqrt", "sq", "exp", "pow"):
        return np.maximum(lo, 0.0), hi
    if name == "mul":
        (alo, ahi), (blo, bhi) = args
        pos = ((alo >= 0) & (blo >= 0)) | ((ahi <= 0) & (bhi <= 0))
        neg_ = ((alo >= 0) & (bhi <= 0)) | ((ahi <= 0) & (blo >= 0))
        return np.where(pos, np.maximum(lo, 0.0), lo), np.where(neg_, np.minimum(hi, 0.0), hi)
    return lo, hi


def _extend(name: str, args: list, lo: np.ndarray, hi: np.ndarray, open_: np.ndarray) -> None:
    """The extended forms into ``lo``, ``hi`` where ``open_`` (the pole rule gave no bound)."""
    if not _EXTENDED:
        _EXTENDED.update(_extended_forms())
    sub = [(np.broadcast_to(a[0], lo.shape)[open_], np.broadcast_to(a[1], lo.shape)[open_])
           for a in args]
    bad = np.zeros(int(open_.sum()), dtype=bool)
    for a in sub:
        bad |= np.isnan(a[0]) | np.isnan(a[1]) | (a[0] > a[1])
    with np.errstate(all="ignore"):
        xlo, xhi = _EXTENDED[name](*sub)
    lo[open_] = np.where(bad, -_INF, xlo)
    hi[open_] = np.where(bad, _INF, xhi)


def _builtin_interval(name: str) -> Any:
    """The interval function the built-in record of ``name`` has (None for other names): a
    user's record under a built-in name keeps the pole rule."""
    from gepwb.engine import intervals as iv

    return getattr(iv, "pow_" if name == "pow" else name, None) if name in _FORM_NAMES else None


_FORM_NAMES = frozenset(("add", "sub", "mul", "div", "inv", "ln", "log10", "pow", "sqrt", "sq",
                         "cube", "exp", "tanh", "sin", "cos"))
