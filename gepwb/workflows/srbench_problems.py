"""The Nguyen and Keijzer symbolic-regression benchmarks, as published.

Definitions and sampling follow the tables of McDermott et al. (2012, "Genetic programming
needs better benchmarks", GECCO, Table 2), which collect them from their sources:

- **Nguyen-1..12**: Uy, Hoai, O'Neill, McKay and Galván-López (2011), "Semantically-based
  crossover in genetic programming: application to real-valued symbolic regression", Genetic
  Programming and Evolvable Machines 12(2), 91-119, Table 2. Training: 20 points drawn
  uniformly in the range (100 for the two-variable Nguyen-9..11). The paper gives no separate
  test set; here the test set is a second, independent draw of the same size and range.
- **Keijzer-1..15**: Keijzer (2003), "Improving symbolic regression with interval arithmetic
  and linear scaling", EuroGP 2003, LNCS 2610, 70-82. Training and test sets as tabled by
  McDermott et al.: ``E[a, b, s]`` is the grid from a to b with step s (both ends included),
  ``U[a, b, n]`` n uniform draws in [a, b].

Each :class:`Problem` holds its ground truth as a SymPy expression in the real symbols
``x1, x2, ...`` (Keijzer-6, the harmonic number of an integer x, is ``harmonic(x1)``), and
:meth:`Problem.sample` makes the (seeded) training and test sets.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import product

import numpy as np
import sympy as sp

X1, X2, X3 = sp.symbols("x1 x2 x3", real=True)

# a sampling rule: (rng) -> rows (n, d)
Sampler = Callable[[np.random.Generator], np.ndarray]


def uniform(lo: tuple[float, ...], hi: tuple[float, ...], n: int) -> Sampler:
    """``U[lo, hi, n]``: n points drawn uniformly in the box."""
    return lambda rng: rng.uniform(lo, hi, size=(n, len(lo)))


def grid(lo: tuple[float, ...], hi: tuple[float, ...], step: tuple[float, ...]) -> Sampler:
    """``E[lo, hi, step]``: the evenly spaced grid, both ends included (a product in 2-D)."""
    axes = [a + s * np.arange(int(round((b - a) / s)) + 1)
            for a, b, s in zip(lo, hi, step, strict=True)]
    rows = np.array(list(product(*axes)), dtype=float)
    return lambda rng: rows.copy()


@dataclass(frozen=True)
class Problem:
    """One benchmark: name, ground truth, variables and how to sample train and test data."""

    name: str
    truth: sp.Expr
    variables: tuple[sp.Symbol, ...]
    train: Sampler
    test: Sampler

    @property
    def feature_names(self) -> list[str]:
        return [v.name for v in self.variables]

    def target(self, X: np.ndarray) -> np.ndarray:
        """The ground truth on rows ``X`` (the harmonic number by its sum, exactly)."""
        if self.truth.has(sp.harmonic):
            return np.array([sum(1.0 / i for i in range(1, int(round(x)) + 1))
                             for x in X[:, 0]])
        fn = sp.lambdify(self.variables, self.truth, "numpy")
        with np.errstate(all="ignore"):
            return np.broadcast_to(np.asarray(fn(*X.T), dtype=float), (X.shape[0],)).copy()

    def sample(self, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(X_train, y_train, X_test, y_test) for a seed (grids do not depend on it)."""
        rng = np.random.default_rng([seed, _stable_id(self.name)])
        Xtr = self.train(rng)
        Xte = self.test(rng)
        return Xtr, self.target(Xtr), Xte, self.target(Xte)


def _stable_id(name: str) -> int:
    return int.from_bytes(name.encode(), "little") % (2**63)


def _nguyen() -> list[Problem]:
    x, y = X1, X2
    one = ((-1.0,), (1.0,))
    two = ((-1.0, -1.0), (1.0, 1.0))
    rows = [
        ("Nguyen-1", x**3 + x**2 + x, (x,), one, 20),
        ("Nguyen-2", x**4 + x**3 + x**2 + x, (x,), one, 20),
        ("Nguyen-3", x**5 + x**4 + x**3 + x**2 + x, (x,), one, 20),
        ("Nguyen-4", x**6 + x**5 + x**4 + x**3 + x**2 + x, (x,), one, 20),
        ("Nguyen-5", sp.sin(x**2) * sp.cos(x) - 1, (x,), one, 20),
        ("Nguyen-6", sp.sin(x) + sp.sin(x + x**2), (x,), one, 20),
        ("Nguyen-7", sp.log(x + 1) + sp.log(x**2 + 1), (x,), ((0.0,), (2.0,)), 20),
        ("Nguyen-8", sp.sqrt(x), (x,), ((0.0,), (4.0,)), 20),
        ("Nguyen-9", sp.sin(x) + sp.sin(y**2), (x, y), two, 100),
        ("Nguyen-10", 2 * sp.sin(x) * sp.cos(y), (x, y), two, 100),
        ("Nguyen-11", x**y, (x, y), ((0.0, 0.0), (1.0, 1.0)), 100),
        ("Nguyen-12", x**4 - x**3 + y**2 / 2 - y, (x, y), two, 20),
    ]
    return [Problem(name, truth, vs, uniform(*box, n), uniform(*box, n))
            for name, truth, vs, box, n in rows]


def _keijzer() -> list[Problem]:
    x, y, z = X1, X2, X3
    k1 = sp.Rational(3, 10) * x * sp.sin(2 * sp.pi * x)
    sq3 = ((-3.0, -3.0), (3.0, 3.0))
    tr2 = uniform(*sq3, 20)
    te2 = grid(*sq3, (0.01, 0.01))
    one_d = [
        ("Keijzer-1", k1, grid((-1.0,), (1.0,), (0.1,)), grid((-1.0,), (1.0,), (0.001,))),
        ("Keijzer-2", k1, grid((-2.0,), (2.0,), (0.1,)), grid((-2.0,), (2.0,), (0.001,))),
        ("Keijzer-3", k1, grid((-3.0,), (3.0,), (0.1,)), grid((-3.0,), (3.0,), (0.001,))),
        ("Keijzer-4",
         x**3 * sp.exp(-x) * sp.cos(x) * sp.sin(x) * (sp.sin(x) ** 2 * sp.cos(x) - 1),
         grid((0.0,), (10.0,), (0.05,)), grid((0.05,), (10.05,), (0.05,))),
        ("Keijzer-6", sp.harmonic(x), grid((1.0,), (50.0,), (1.0,)),
         grid((1.0,), (120.0,), (1.0,))),
        ("Keijzer-7", sp.log(x), grid((1.0,), (100.0,), (1.0,)),
         grid((1.0,), (100.0,), (0.1,))),
        ("Keijzer-8", sp.sqrt(x), grid((0.0,), (100.0,), (1.0,)),
         grid((0.0,), (100.0,), (0.1,))),
        ("Keijzer-9", sp.asinh(x), grid((0.0,), (100.0,), (1.0,)),
         grid((0.0,), (100.0,), (0.1,))),
    ]
    out = [Problem(n, t, (x,), tr, te) for n, t, tr, te in one_d]
    k5_box = ((-1.0, 1.0, -1.0), (1.0, 2.0, 1.0))
    out.insert(4, Problem("Keijzer-5", 30 * x * z / ((x - 10) * y**2), (x, y, z),
                          uniform(*k5_box, 1000), uniform(*k5_box, 10000)))
    out.append(Problem("Keijzer-10", x**y, (x, y), uniform((0.0, 0.0), (1.0, 1.0), 100),
                       grid((0.0, 0.0), (1.0, 1.0), (0.01, 0.01))))
    two_d = [
        ("Keijzer-11", x * y + sp.sin((x - 1) * (y - 1))),
        ("Keijzer-12", x**4 - x**3 + y**2 / 2 - y),
        ("Keijzer-13", 6 * sp.sin(x) * sp.cos(y)),
        ("Keijzer-14", 8 / (2 + x**2 + y**2)),
        ("Keijzer-15", x**3 / 5 + y**3 / 2 - y - x),
    ]
    out += [Problem(n, t, (x, y), tr2, te2) for n, t in two_d]
    return out


SUITES: dict[str, Callable[[], list[Problem]]] = {"nguyen": _nguyen, "keijzer": _keijzer}


def suite(name: str) -> list[Problem]:
    """The problems of a suite ("nguyen" or "keijzer"), in their published order."""
    try:
        return SUITES[name]()
    except KeyError:
        raise ValueError(f"unknown suite {name!r}; choose from {', '.join(SUITES)}") from None
