"""Term models of GEP-NARX's multigene path: y(t) = a + sum_j w_j T_j(phi(t); c), compiled.

A *term* is a formula tree over the lagged regressors (``("x", i)`` leaves are the columns of
:func:`gepwb.dynamic.regressors`: the ``na`` past outputs first, then the inputs' lags; thesis
Eq. 8.17) that may hold constants ``("c", v)``: a monomial of the polynomial library or a gene
of an evolved chromosome. A :class:`TermModel` is a weighted sum of such terms with an optional
intercept; its parameter vector is

    theta = (w_1 .. w_J, [a], c_1 .. c_K)

(the weights, the intercept when the model has one, then every constant inside the terms, tree
by tree). :func:`compile_simulator` turns a model into Python source of its free run over stretches
of a record and, optionally, of the exact Jacobian of that run by forward sensitivities
(``S(t) = df/dtheta + sum_i df/dy(t-i) S(t-i)``, the recursion ``baselines/simulation_fit.py``
uses for the neural models). The constants are lifted into variables so that
:func:`gepwb.engine.derivatives.diff` gives their partials exactly; each distinct sub-tree is
computed once per step; every elementary function is its scalar form, :mod:`gepwb.portable`'s
(the same bits on every CPU).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gepwb.engine import derivatives as dv
from gepwb.engine.karva import Formula, Tree
from gepwb.engine.narx_fitness import _constants as tree_constants
from gepwb.engine.narx_fitness import with_theta
from gepwb.engine.primitives import PRIMITIVES


def monomials(n_regressors: int, degree: int) -> list[Tree]:
    """Every monomial of the regressors of degree 1 .. ``degree`` (``x_i``, ``x_i * x_j`` with
    i <= j, ...), in graded lexicographic order: the polynomial NARX library (FROLS's)."""
    out: list[Tree] = []
    level: list[tuple[int, ...]] = [(i,) for i in range(n_regressors)]
    for _ in range(degree):
        out += [_product(idx) for idx in level]
        level = [(*idx, j) for idx in level for j in range(idx[-1], n_regressors)]
    return out


def _product(idx: tuple[int, ...]) -> Tree:
    tree: Tree = ("x", idx[0])
    for i in idx[1:]:
        tree = ("f", "mul", (tree, ("x", i)))
    return tree


def lift_constants(tree: Tree, first: int) -> tuple[Tree, int]:
    """The tree with its k-th constant replaced by the leaf ``("x", first + k)``; and the next
    free index."""
    nxt = [first]

    def walk(t: Tree) -> Tree:
        if t[0] == "c":
            nxt[0] += 1
            return ("x", nxt[0] - 1)
        if t[0] == "x":
            return t
        return ("f", t[1], tuple(walk(c) for c in t[2]))

    return walk(tree), nxt[0]


def set_constants(tree: Tree, values: Sequence[float]) -> Tree:
    """The tree with its constants replaced, depth first, by ``values``
    (:func:`gepwb.engine.narx_fitness.with_theta`'s walk)."""
    one = Formula((tree,), "add", (), 0.0, 1.0)
    return with_theta(one, np.array([*map(float, values), 0.0, 1.0])).genes[0]


@dataclass(frozen=True)
class TermModel:
    """``a + sum_j w_j T_j`` over ``n_regressors`` lagged regressors, of which the first
    ``na`` are past outputs; ``theta`` as the module says."""

    terms: tuple[Tree, ...]
    intercept: bool
    n_regressors: int
    na: int

    @property
    def n_constants(self) -> tuple[int, ...]:
        return tuple(len(tree_constants(t)) for t in self.terms)

    @property
    def n_params(self) -> int:
        return len(self.terms) + int(self.intercept) + sum(self.n_constants)

    def initial_theta(self, weights: Sequence[float], a: float = 0.0) -> np.ndarray:
        """theta from the weights (and intercept) with the terms' own constants."""
        consts = [v for t in self.terms for v in tree_constants(t)]
        return np.array([*map(float, weights), *([float(a)] if self.intercept else []),
                         *consts], dtype=float)

    def split(self, theta: np.ndarray) -> tuple[np.ndarray, float, list[Tree]]:
        """(weights, intercept, terms with theta's constants) of a parameter vector."""
        J = len(self.terms)
        w = np.asarray(theta[:J], dtype=float)
        a = float(theta[J]) if self.intercept else 0.0
        pos = J + int(self.intercept)
        trees = []
        for t, k in zip(self.terms, self.n_constants, strict=True):
            trees.append(set_constants(t, theta[pos:pos + k]) if k else t)
            pos += k
        return w, a, trees

    def formula(self, theta: np.ndarray, names: Sequence[str]) -> Formula:
        """The model as the engine's :class:`Formula` (the weighted linker's form:
        ``w_j * T_j`` genes linked by add, terms of weight 0 left out)."""
        w, a, trees = self.split(theta)
        genes = tuple(("f", "mul", (("c", float(wj)), t))
                      for wj, t in zip(w, trees, strict=True) if wj != 0.0)
        return Formula(genes or (("c", 0.0),), "add", tuple(names), a, 1.0)

    def columns(self, phi: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """The terms' values on the rows of ``phi`` (rows, J), with theta's constants."""
        trees = list(self.terms) if theta is None else self.split(theta)[2]
        return np.column_stack([dv.evaluate_tree(t, phi) for t in trees]) if trees \
            else np.zeros((np.atleast_2d(phi).shape[0], 0))


#: primitives written inline as operators in the generated source (the same IEEE operation
#: as their numpy and scalar forms); the others call their scalar form
INLINE = {"add": "({0} + {1})", "sub": "({0} - {1})", "mul": "({0} * {1})",
          "sq": "({0} * {0})", "neg": "(-{0})"}


class _Source:
    """Python source of many trees over scalars ``_z<i>``, each distinct sub-tree one
    statement (shared between the trees)."""

    def __init__(self, indent: str) -> None:
        self.indent = indent
        self.lines: list[str] = []
        self.names: dict[Tree, str] = {}
        self.used: set[str] = set()

    def expr(self, t: Tree) -> str:
        if t[0] == "x":
            return f"_z{int(t[1])}"
        if t[0] == "c":
            return repr(float(t[1]))
        if t in self.names:
            return self.names[t]
        args = [self.expr(c) for c in t[2]]
        if t[1] == dv.SIGN:
            text = f"_sign({args[0]})"
        elif t[1] in INLINE and PRIMITIVES[t[1]].arity == len(args):
            text = INLINE[t[1]].format(*args)
        else:
            if PRIMITIVES[t[1]].scalar is None:
                raise dv.NoDerivative(f"primitive {t[1]!r} has no scalar form")
            self.used.add(t[1])
            text = f"_p_{t[1]}({', '.join(args)})"
        name = f"_v{len(self.names)}"
        self.lines.append(f"{self.indent}{name} = {text}")
        self.names[t] = name
        return name


def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else (0.0 if x == 0.0 else x))


#: run(theta, u_part, y, starts, length, lo, hi) -> (outputs (W, L), d outputs / d theta
#: (W, L, P), or None for the value-only run)
Simulator = Callable[..., tuple[np.ndarray, "np.ndarray | None"]]


def compile_simulator(model: TermModel, max_lag: int, sensitivities: bool = True
                      ) -> Simulator:
    """The free run of ``model`` over stretches of a record, and with ``sensitivities`` its
    exact Jacobian by the forward recursion ``S(t) = df/dtheta + sum_i df/dy(t-i) S(t-i)``:
    Python source generated for the model (scalars; the primitives' scalar forms, so the
    same bits as the numpy forms), sums over the terms left to right as
    :meth:`Formula.evaluate` links them, outputs clipped to [lo, hi] with a zero gradient."""
    R, na, J, ic = model.n_regressors, model.na, len(model.terms), int(model.intercept)
    lifted, nxt = [], R
    for t in model.terms:
        lt, nxt = lift_constants(t, nxt)
        lifted.append(lt)
    src = _Source(" " * 12)
    vals = [src.expr(t) for t in lifted]
    lines = _step_lines(src, lifted, vals, R, nxt, na, ic, sensitivities)
    P = model.n_params
    head = ["def _run(theta, u_part, y, starts, length, lo, hi):",
            "    out = np.empty((len(starts), length))",
            f"    jac = np.zeros((len(starts), length, {P})) if {sensitivities} else None",
            *[f"    _w{j} = float(theta[{j}])" for j in range(J)],
            f"    _a = float(theta[{J}])" if ic else "    _a = 0.0",
            *[f"    _z{R + k} = float(theta[{J + ic + k}])" for k in range(nxt - R)],
            "    for b in range(len(starts)):",
            "        s = int(starts[b])",
            *[f"        _z{i} = float(y[s - {i + 1}])" for i in range(na)],
            *[f"        _S{i} = [0.0] * {P}" for i in range(na)],
            "        for j in range(length):",
            f"            _row = u_part[s - {max_lag} + j]",
            *[f"            _z{i} = float(_row[{i - na}])" for i in range(na, R)]]
    code = "\n".join(head + src.lines + lines) + "\n    return out, jac\n"
    ns: dict[str, object] = {"np": np, "_sign": _sign}
    ns.update({f"_p_{name}": PRIMITIVES[name].scalar for name in src.used})
    exec(compile(code, "<gepwb narx simulator>", "exec"), ns)  # noqa: S102
    return ns["_run"]  # type: ignore[return-value]


def _step_lines(src: _Source, lifted: list[Tree], vals: list[str], R: int, nxt: int, na: int,
                ic: int, sensitivities: bool) -> list[str]:
    """The statements of one step after the terms' values: the output, its clip, and with
    ``sensitivities`` the gradient and the shift of the sensitivity history."""
    ind = " " * 12
    J = len(lifted)
    lin = f"(_w0 * {vals[0]})" if J else "0.0"
    for j in range(1, J):
        lin = f"({lin} + (_w{j} * {vals[j]}))"
    lines = [f"{ind}_f = _a + 1.0 * {lin}" if J else f"{ind}_f = _a"]
    grad: list[str] = []
    if sensitivities:
        dy = [[src.expr(dv.diff(t, i)) for t in lifted] for i in range(na)]
        dc = [f"(_w{j} * {src.expr(dv.diff(t, k)) if dv.uses_feature(t, k) else '0.0'})"
              for k in range(R, nxt) for j, t in enumerate(lifted) if dv.uses_feature(t, k)]
        dth = [*vals, *(["1.0"] if ic else []), *dc]
        for i in range(na):
            acc = "0.0"
            for j in range(J):
                acc = f"({acc} + (_w{j} * {dy[i][j]}))"
            lines.append(f"{ind}_d{i} = {acc}")
        terms = " + ".join(f"_d{i} * _S{i}[p]" for i in range(na)) or "0.0"
        grad = [f"{ind}_dth = [{', '.join(dth)}]",
                f"{ind}_g = [_dth[p] + {terms} for p in range({len(dth)})]"]
    clip = [f"{ind}if _f < lo or _f > hi:",
            f"{ind}    _f = lo if _f < lo else hi",
            *([f"{ind}    _g = [0.0] * len(_g)"] if sensitivities else []),
            f"{ind}out[b, j] = _f"]
    shift = [f"{ind}_z{i} = _z{i - 1}" for i in range(na - 1, 0, -1)]
    shift += [f"{ind}_z0 = _f"] if na else []
    if sensitivities:
        clip.append(f"{ind}jac[b, j] = _g")
        shift += [f"{ind}_S{i} = _S{i - 1}" for i in range(na - 1, 0, -1)]
        shift += [f"{ind}_S0 = _g"] if na else []
    return lines + grad + clip + shift
