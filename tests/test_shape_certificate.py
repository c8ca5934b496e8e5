"""The sharper shape certificate (gepwb.engine.shape.box_bounds, derivatives' extended bounds).

- the extended bound of every built-in's first and second derivatives (one-sided at a pole)
  holds every value of SymPy's derivative sampled in the box where that value is finite;
- formulas that break a constraint right beside a pole face, or that jump (a protected pole
  inside the box, |x| at its kink), are never certified;
- formulas that keep it, with a pole on the box's face (sqrt at 0, the Saturn fuel map's
  chosen formula of seed 1), are certified now (they were only sampled before);
- a random-formula check: whatever is certified passes finite differences on dense lines.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from trees import C_ as _c
from trees import F_ as _f
from trees import X_ as _x

from gepwb.engine import derivatives as dv
from gepwb.engine import shape as sh
from gepwb.engine.karva import Formula
from gepwb.engine.primitives import BUILTIN_NAMES, PRIMITIVES

NAMES = ("u", "v")
LO, HI = np.array([0.0, 0.0]), np.array([6.0, 4.0])
A, B = sp.symbols("a b", real=True)


def _formula(*genes: tuple, intercept: float = 0.0) -> Formula:
    return Formula(tuple(genes), "add", NAMES, intercept, 1.0)


def _boxes(rng: np.random.Generator, arity: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random boxes, a third of them with an argument's interval ending at 0 (a pole face)."""
    out = []
    for i in range(n):
        a = rng.uniform(-3.0, 3.0, (2, arity))
        lo, hi = a.min(axis=0), a.max(axis=0)
        if i % 3 == 0:
            k = int(rng.integers(arity))
            lo[k], hi[k] = (0.0, abs(hi[k]) + 0.1) if i % 2 else (-abs(lo[k]) - 0.1, 0.0)
        out.append((lo, hi))
    return out


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_extended_bound_holds_sympy_derivatives(name: str) -> None:
    prim = PRIMITIVES[name]
    args = (A, B)[: prim.arity]
    expr = prim.sympy_plain(*args)
    node = ("f", name, tuple(_x(k) for k in range(prim.arity)))
    rng = np.random.default_rng(5)
    for k in range(prim.arity):
        for order in (1, 2):
            tree, want = node, expr
            for _ in range(order):
                tree, want = dv.diff(tree, k), sp.diff(want, args[k])
            # away from 0 (where the points are) sign(x)' is 0
            want = want.replace(lambda e: isinstance(e, sp.DiracDelta), lambda e: sp.S.Zero)
            exact = sp.lambdify(args, want, "numpy")
            for lo, hi in _boxes(rng, prim.arity, 24):
                if name == "pow":
                    lo[1], hi[1] = np.sort(rng.uniform(-2.0, 2.0, 2))
                qlo, qhi = dv.interval_tree(tree, lo[None, :], hi[None, :], extended=True)
                pts = lo + rng.random((300, prim.arity)) * (hi - lo)
                pts = pts[np.all(np.abs(pts) > 1e-6, axis=1)]
                with np.errstate(all="ignore"):
                    vals = np.broadcast_to(np.asarray(exact(*pts.T), dtype=float), (len(pts),))
                ok = np.isfinite(vals)
                assert np.all(vals[ok] >= qlo[0]) and np.all(vals[ok] <= qhi[0]), \
                    (name, k, order, lo, hi, qlo, qhi)


def test_one_sided_bound_at_a_pole() -> None:
    """d sqrt(v)/dv over v in [0, 1/4] is at least 1 (and unbounded above)."""
    q = dv.diff(_f("sqrt", _x(1)), 1)
    lo, hi = dv.interval_tree(q, np.array([[0.0, 0.0]]), np.array([[1.0, 0.25]]), extended=True)
    assert 0.99 < lo[0] <= 1.0 and hi[0] == np.inf
    plo, phi = dv.interval_tree(q, np.array([[0.0, 0.0]]), np.array([[1.0, 0.25]]))
    assert plo[0] == -np.inf and phi[0] == np.inf  # the pole rule: no bound at all


NEAR_POLES = [
    # falls beyond v = 1/36, right beside the pole face v = 0
    ("increasing:v", _formula(_f("sqrt", _x(1)), _f("mul", _c(-3.0), _x(1)))),
    # df/du = v - sqrt(v): 0 on the face v = 0, negative on (0, 1)
    ("increasing:u", _formula(_f("mul", _x(0), _x(1)),
                              _f("mul", _c(-1.0), _f("mul", _x(0), _f("sqrt", _x(1)))))),
    # 1/(u - 3): falls wherever it is defined, but jumps up at u = 3
    ("decreasing:u", _formula(_f("inv", _f("sub", _x(0), _c(3.0))))),
    # 1/(3 - u): rises wherever it is defined, jumps down at u = 3
    ("increasing:u", _formula(_f("div", _c(1.0), _f("sub", _c(3.0), _x(0))))),
    # |u - 3| and sqrt|u - 3|: their kink at u = 3
    ("increasing:u", _formula(_f("pow", _f("sub", _x(0), _c(3.0)), _c(1.0)))),
    ("increasing:u", _formula(_f("sqrt", _f("sub", _x(0), _c(3.0))))),
    ("concave:u", _formula(_f("pow", _f("sub", _x(0), _c(3.0)), _c(1.0)))),
    # sqrt(v) - 0.001 is -0.001 on the face v = 0
    ("positive", _formula(_f("sqrt", _x(1)), intercept=-0.001)),
    # ln|v| - 0.1 v rises from -inf at v = 0 (up to v = 10): not decreasing
    ("decreasing:v", _formula(_f("ln", _x(1)), _f("mul", _c(-0.1), _x(1)))),
    # cos(|0|^-1.5) + u: NaN everywhere, though its derivatives are 1 and 0 (found by the
    # random-formula check below)
    ("concave:v", _formula(_f("cos", _f("pow", _c(0.0), _c(-1.5))), _x(0))),
    ("increasing:u", _formula(_f("cos", _f("pow", _c(0.0), _c(-1.5))), _x(0))),
]


@pytest.mark.parametrize("text, formula", NEAR_POLES)
def test_near_a_pole_a_violator_is_never_certified(text: str, formula: Formula) -> None:
    r = sh.check_shape(formula, sh.parse_shape(text, NAMES), LO, HI, y_range=10.0)
    assert r.verdict != "certified", r


SATURN_SEED1 = (  # a chosen formula of `gepwb evolve --shape ...`, Saturn map, seed 1, 22 Dec
    _f("mul", _c(-3.533680070112133e-13),
       _f("mul", _f("mul", _x(1), _x(0)), _f("sq", _x(0)))),
    _f("mul", _c(2.239083296810752e-09),
       _f("mul", _f("mul", _x(0), _x(1)), _f("sub", _x(0), _x(1)))),
    _f("mul", _c(1.1869475635793918e-08), _f("mul", _f("sq", _x(0)), _f("sqrt", _x(1)))),
    _f("mul", _c(3.2347200823130634e-05), _f("sq", _x(1))),
)


@pytest.mark.parametrize("text, formula, lo, hi", [
    ("increasing:v", _formula(_f("sqrt", _x(1))), LO, HI),
    ("concave:v", _formula(_f("sqrt", _f("add", _x(1), _c(1.0)))), LO, HI),
    ("increasing:u", _formula(_f("mul", _x(0), _f("sqrt", _x(1))),
                              _f("mul", _c(-0.01), _f("mul", _x(0), _x(1)))), LO, HI),
    ("increasing:v", _formula(_f("mul", _x(0), _f("sqrt", _x(1))),
                              _f("mul", _c(-0.01), _f("mul", _x(0), _x(1)))), LO, HI),
    ("positive", _formula(_f("sqrt", _x(1)), intercept=1e-3), LO, HI),
    ("increasing:u", Formula(SATURN_SEED1, "add", ("speed", "torque"), 0.20221286610288902, 1.0),
     np.array([701.0, 0.0]), np.array([5500.0, 135.807])),
    ("increasing:v", Formula(SATURN_SEED1, "add", ("speed", "torque"), 0.20221286610288902, 1.0),
     np.array([701.0, 0.0]), np.array([5500.0, 135.807])),
])
def test_monotone_with_a_pole_on_the_face_is_certified(text: str, formula: Formula,
                                                       lo: np.ndarray, hi: np.ndarray) -> None:
    c = sh.parse_shape(text, NAMES)
    r = sh.check_shape(formula, c, lo, hi, y_range=6.0)
    assert r.verdict == "certified", r
    # independently: finite differences of the formula on dense lines through the box
    k = 0 if c.feature is None else c.feature
    pts = sh.line_points(lo, hi, k, 64, 513, seed=4, edges=True)
    V = formula.evaluate(pts).reshape(1, 64, 513)
    h = float(hi[k] - lo[k]) / 512
    assert not sh.line_violations(c, V, h, sh.tolerance(c, lo, hi, 6.0))[0]


def _random_tree(rng: np.random.Generator, depth: int) -> tuple:
    if depth == 0 or rng.random() < 0.25:
        if rng.random() < 0.6:
            return _x(int(rng.integers(2)))
        return _c(float(rng.choice([-2.0, -1.0, -0.5, 0.5, 1.0, 2.0, 3.0])))
    name = str(rng.choice(BUILTIN_NAMES))
    return _f(name, *(_random_tree(rng, depth - 1) for _ in range(PRIMITIVES[name].arity)))


@pytest.mark.parametrize("n, seed", [
    (36, 2026), pytest.param(400, 7, marks=pytest.mark.slow)])
def test_whatever_is_certified_keeps_its_shape_on_dense_lines(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    texts = ["increasing:u", "decreasing:v", "increasing:v", "convex:u", "concave:v",
             "positive"]
    certified = 0
    for i in range(n):
        F = _formula(_random_tree(rng, 3), intercept=float(rng.choice([0.0, 5.0])))
        c = sh.parse_shape(texts[i % len(texts)], NAMES)
        r = sh.check_shape(F, c, LO, HI, y_range=10.0)
        if r.verdict != "certified":
            continue
        certified += 1
        k = 0 if c.feature is None else c.feature
        pts = sh.line_points(LO, HI, k, 32, 257, seed=i, edges=True)
        with np.errstate(all="ignore"):
            V = F.evaluate(pts).reshape(1, 32, 257)
        h = float(HI[k] - LO[k]) / 256
        assert not sh.line_violations(c, V, h, sh.tolerance(c, LO, HI, 10.0))[0], (c.text, F)
    assert certified >= n // 8


def test_summary_prints_one_line_per_constraint(tmp_path, capsys) -> None:
    """`gepwb evolve` with three constraints: three `shape:` lines, in the order given, each
    naming its verdict, and envelope.json's `shape` list in the same order."""
    import json

    from gepwb.cli.main import main

    shapes = ["increasing:throttle_pct", "positive", "bounds:-50,400"]
    rc = main(["evolve", "--data", "steady_state_81", "--target", "torque_nm",
               "--features", "spark_advance_deg,throttle_pct,speed_rpm", "--seed", "3",
               "--generations", "15", "--population", "20", "--compact-runs", "0",
               *[a for s in shapes for a in ("--shape", s)], "--out", str(tmp_path / "r"),
               "--no-progress"])
    assert rc == 0
    lines = [ln.strip() for ln in capsys.readouterr().out.splitlines()
             if ln.strip().startswith("shape")]
    assert len(lines) == 3, lines
    for ln, s in zip(lines, shapes, strict=True):
        assert s.split(",")[0] in ln and any(v in ln for v in ("certified", "sampled"))
    record = json.loads((tmp_path / "r" / "envelope.json").read_text())["shape"]
    assert [r["constraint"] for r in record] == ["increasing:throttle_pct", "positive",
                                                 "bounds:-50,400"]


def test_summary_line_names_an_unbounded_side() -> None:
    """√torque's derivative is +inf at torque 0: the certified bound reads [lo, inf]."""
    from gepwb.cli.summary import shape_lines

    line = shape_lines([sh.ShapeResult("increasing:t", "certified", 0, (2.4e-4, np.inf),
                                       "interval")])[0][1]
    assert line.endswith("derivative in [0.00024, inf]")
