"""The exporters against the reference semantics (Formula.evaluate) and against SymPy.

Trees are built here by hand and at random, with every primitive, on inputs that hit every
protection branch (b = 0 for div, x = 0 and |x| < EPS for ln/log10/inv, negative x for
sqrt/ln/pow). Independent expectations: the protection values stated in
gepwb.engine.primitives' docstring, and formulas derived by hand in SymPy.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp
from trees import C_, F_, X_

from gepwb.engine.karva import Formula
from gepwb.engine.primitives import PRIMITIVES
from gepwb.errors import GepwbError
from gepwb.export import (
    formula_from_json,
    formula_to_json,
    load_python_model,
    parse_sympy_string,
    to_c,
    to_latex,
    to_python,
    to_sympy,
    to_sympy_string,
)
from gepwb.export.latex_export import latex_expression_line

NAMES = ("speed_rpm", "torque_nm", "u")


def inputs(n_random: int = 40, seed: int = 1) -> np.ndarray:
    """Random rows plus rows that hit every protection branch."""
    rng = np.random.default_rng(seed)
    special = np.array(
        [
            [0.0, 0.0, 0.0],
            [-1.5, 0.0, 2.0],
            [1e-12, -1e-12, 0.5],
            [-0.3, 2.0, -1.0],
            [2.0, -1e-11, 0.0],
            [-2.0, -0.7, -1e-13],
            [1.0, 1.0, 1.0],
        ]
    )
    return np.vstack([special, rng.uniform(-2.0, 2.0, size=(n_random, 3))])


def random_tree(rng: np.random.Generator, depth: int, first: str | None = None) -> tuple:
    if first is None and (depth == 0 or rng.random() < 0.25):
        if rng.random() < 0.7:
            return X_(int(rng.integers(3)))
        return C_(round(float(rng.uniform(-2.0, 2.0)), 3))
    name = first or str(rng.choice(list(PRIMITIVES)))
    return F_(name, *(random_tree(rng, depth - 1) for _ in range(PRIMITIVES[name].arity)))


def random_formulas(n: int, seed: int = 7) -> list[Formula]:
    """Random 1-3 gene formulas whose reference values are finite, moderate and well
    conditioned on inputs().

    Each primitive roots at least one gene, so every one is exercised.
    """
    rng = np.random.default_rng(seed)
    X = inputs()
    roots = list(PRIMITIVES)
    out: list[Formula] = []
    while len(out) < n:
        n_genes = int(rng.integers(1, 4))
        root = roots[len(out) % len(roots)]
        genes = tuple(random_tree(rng, 3, first=root if g == 0 else None) for g in range(n_genes))
        linker = "add" if rng.random() < 0.6 else "mul"
        f = Formula(genes, linker, NAMES, float(rng.uniform(-5, 5)), float(rng.uniform(-3, 3)))
        y = f.evaluate(X)
        if not (np.all(np.isfinite(y)) and np.max(np.abs(y)) < 1e6):
            continue
        # well conditioned only: a last-digit difference between libms (numpy's own SIMD
        # exp/sin vs the C library's) must not be amplified, e.g. by sin of a huge number
        y_nudged = f.evaluate(X * (1.0 + 1e-13))
        if np.all(np.abs(y_nudged - y) <= 1e-10 * np.maximum(np.abs(y), 1.0)):
            out.append(f)
    return out


# protection cases: (formula gene, row of inputs() where it bites, expected value at that row)
PROTECTION_CASES = [
    (F_("div", X_(0), X_(1)), 1, 1.0),  # b = 0 -> 1
    (F_("div", X_(0), F_("sub", X_(1), X_(1))), 3, 1.0),  # composite b = 0 -> 1
    (F_("div", X_(2), X_(1)), 2, 1.0),  # |b| = 1e-12 <= EPS -> 1
    (F_("inv", X_(2)), 4, 1.0),  # x = 0 -> 1
    (F_("inv", X_(2)), 5, 1.0),  # |x| = 1e-13 -> 1
    (F_("ln", X_(1)), 0, 0.0),  # x = 0 -> 0
    (F_("ln", X_(1)), 2, 0.0),  # |x| = 1e-12 -> 0
    (F_("ln", X_(0)), 1, math.log(1.5)),  # negative x -> ln|x|
    (F_("log10", X_(1)), 1, 0.0),  # x = 0 -> 0
    (F_("log10", X_(0)), 5, math.log10(2.0)),  # negative x -> log10|x|
    (F_("sqrt", X_(0)), 5, math.sqrt(2.0)),  # negative x -> sqrt|x|
    (F_("pow", X_(0), C_(0.5)), 3, math.sqrt(0.3)),  # negative base -> |a|^b
    (F_("pow", X_(1), X_(2)), 5, 0.7**-1e-13),  # negative base, variable exponent
]


def protection_formulas() -> list[Formula]:
    return [Formula((g,), "add", NAMES) for g, _, _ in PROTECTION_CASES]


def nested_formulas() -> list[Formula]:
    """Protected functions inside protected functions, where SymPy's own evaluation pushes
    ``1/Piecewise`` into branches (a ``zoo`` branch) and turns ``|Piecewise| > EPS`` into
    ``ITE`` conditions (which the numpy printer would simplify with complex identities)."""
    inner = [
        F_("ln", X_(1)),
        F_("log10", X_(1)),
        F_("inv", X_(1)),
        F_("div", X_(1), X_(2)),
        F_("sub", X_(1), X_(1)),
        F_("sqrt", X_(1)),
        F_("mul", X_(1), F_("ln", X_(2))),
    ]
    genes = []
    for arg in inner:
        genes += [F_("div", X_(0), arg), F_("inv", arg), F_("ln", arg), F_("log10", arg)]
        genes += [F_("div", X_(0), F_(outer, arg)) for outer in ("ln", "sqrt", "inv", "sq")]
        genes.append(F_("div", X_(0), F_("div", arg, X_(0))))
    return [Formula((g,), "add", NAMES, 0.5, 2.0) for g in genes]


INF = F_("exp", F_("exp", C_(9.0)))  # exp(e^9) overflows to inf in IEEE doubles
NAN = F_("sub", INF, INF)  # inf - inf


def constant_formulas() -> list[Formula]:
    """Subtrees without variables that overflow: every export must keep IEEE semantics."""
    genes = [
        F_("mul", X_(0), INF),  # x * inf: -inf, nan (x = 0), inf
        F_("div", X_(0), INF),  # x / inf = 0
        F_("div", X_(0), NAN),  # |nan| > EPS is false: protected division gives 1
        F_("add", X_(1), F_("ln", F_("mul", X_(0), NAN))),  # ln of nan: protected, 0
        F_("inv", F_("add", X_(2), NAN)),  # 1 / nan: protected, 1
        F_("div", X_(0), F_("pow", F_("sub", C_(1.5), C_(1.5)), C_(-0.5))),  # x / |0|^-0.5 = 0
        F_("div", X_(0), F_("pow", F_("sub", X_(1), X_(1)), C_(-0.5))),  # SymPy: x / zoo
    ]
    return [Formula((g,), "add", NAMES) for g in genes]


def all_formulas() -> list[Formula]:
    return protection_formulas() + nested_formulas() + constant_formulas() + random_formulas(24)


def columns(X: np.ndarray) -> dict[str, np.ndarray]:
    return {name: X[:, i] for i, name in enumerate(NAMES)}


def sympy_values(expr: sp.Expr, X: np.ndarray) -> np.ndarray:
    symbols = sorted(expr.free_symbols, key=lambda s: s.name)
    fn = sp.lambdify(symbols, expr, "numpy")
    cols = columns(X)
    with np.errstate(all="ignore"):
        out = fn(*(cols[s.name] for s in symbols))
    return np.broadcast_to(np.asarray(out, dtype=float), (X.shape[0],))


# ----------------------------------------------------------------------------- protections


@pytest.mark.parametrize("case", range(len(PROTECTION_CASES)))
def test_protection_branch_values_in_every_export(case: int) -> None:
    gene, row, expected = PROTECTION_CASES[case]
    f = Formula((gene,), "add", NAMES)
    X = inputs()
    assert f.evaluate(X)[row] == pytest.approx(expected, rel=1e-12)
    py = load_python_model(to_python(f))(**columns(X))
    assert py[row] == pytest.approx(expected, rel=1e-12)
    text = to_sympy_string(f)
    assert sympy_values(parse_sympy_string(text, NAMES), X)[row] == pytest.approx(expected)
    assert sympy_values(to_sympy(f), X)[row] == pytest.approx(expected)


# ----------------------------------------------------------------------------- SymPy


def test_to_sympy_matches_a_hand_derivation() -> None:
    a, b = sp.Symbol("speed_rpm"), sp.Symbol("torque_nm")
    gene1 = F_("div", X_(0), F_("add", X_(1), C_(2.0)))
    gene2 = F_("cube", F_("sub", X_(0), C_(0.5)))
    f = Formula((gene1, gene2), "mul", NAMES, intercept=1.5, slope=-2.0)
    expected = sp.Rational(3, 2) - 2 * a / (b + 2) * (a - sp.Rational(1, 2)) ** 3
    assert sp.simplify(sp.nsimplify(to_sympy(f, exact=False)) - expected) == 0
    exact = to_sympy(f, exact=True)
    assert exact.has(sp.Piecewise)
    # the exact form's protected branch: b + 2 = 0 gives a / b = 1
    assert float(exact.subs({a: 3.0, b: -2.0})) == pytest.approx(1.5 - 2.0 * 1.0 * 2.5**3)
    assert {s.name for s in exact.free_symbols} == {"speed_rpm", "torque_nm"}
    assert sp.Symbol("speed_rpm") in exact.free_symbols


def test_plain_form_agrees_with_exact_form_away_from_protection() -> None:
    X = inputs()[7:]  # random rows only: no protection bites
    for f in random_formulas(12, seed=3):
        np.testing.assert_allclose(
            sympy_values(to_sympy(f, exact=False), X), f.evaluate(X), rtol=1e-9, atol=1e-9
        )


def test_sympy_exact_and_string_round_trip_reproduce_evaluate() -> None:
    X = inputs()
    for f in all_formulas():
        ref = f.evaluate(X)
        np.testing.assert_allclose(sympy_values(to_sympy(f), X), ref, rtol=1e-9, atol=1e-12)
        text = to_sympy_string(f)
        parsed = sp.sympify(text, locals={n: sp.Symbol(n) for n in NAMES})
        assert sp.parse_expr(text) is not None  # plain parse_expr needs nothing else
        np.testing.assert_allclose(sympy_values(parsed, X), ref, rtol=1e-9, atol=1e-12)


def test_constant_subtrees_keep_the_evaluators_ieee_values() -> None:
    X = inputs()
    expected = [
        np.where(X[:, 0] > 0, np.inf, np.where(X[:, 0] < 0, -np.inf, np.nan)),
        np.zeros(len(X)),
        np.ones(len(X)),
        X[:, 1],
        np.ones(len(X)),
        np.zeros(len(X)),
        np.zeros(len(X)),
    ]
    for f, want in zip(constant_formulas(), expected, strict=True):
        np.testing.assert_array_equal(f.evaluate(X), want)
        got = sympy_values(parse_sympy_string(to_sympy_string(f), NAMES), X)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(load_python_model(to_python(f))(**columns(X)), want)


def test_sympy_string_keeps_constants_in_full_precision() -> None:
    c = 0.1 + 0.2  # 0.30000000000000004: 15 digits would lose it
    f = Formula((F_("mul", X_(0), C_(c)),), "add", NAMES, intercept=1 / 3, slope=1.0)
    text = to_sympy_string(f)
    assert repr(c) in text and repr(1 / 3) in text
    expr = parse_sympy_string(text, NAMES)
    a = sp.Symbol("speed_rpm")
    assert float(expr.coeff(a)) == c
    assert float(expr.subs(a, 0)) == 1 / 3


# ----------------------------------------------------------------------------- JSON


def test_json_round_trip_is_lossless() -> None:
    for f in all_formulas():
        back = formula_from_json(formula_to_json(f))
        assert back == f
        assert repr(back.intercept) == repr(f.intercept) and repr(back.slope) == repr(f.slope)
    tiny = Formula((F_("add", X_(0), C_(5e-324)),), "mul", NAMES, intercept=math.pi, slope=-0.0)
    back = formula_from_json(formula_to_json(tiny))
    assert back.genes[0][2][1][1] == 5e-324 and math.copysign(1, back.slope) == -1
    nan = Formula((X_(2),), "add", NAMES, intercept=float("nan"), slope=float("inf"))
    back = formula_from_json(formula_to_json(nan))
    assert math.isnan(back.intercept) and back.slope == math.inf


@pytest.mark.parametrize(
    "genes",
    [
        [["f", "nosuch", [["x", 0]]]],
        [["f", "div", [["x", 0]]]],
        [["x", 3]],
        [["c", "abc"]],
        [],
    ],
)
def test_json_rejects_bad_trees(genes: list) -> None:
    obj = {
        "format": "gepwb.formula",
        "version": 1,
        "linker": "add",
        "feature_names": list(NAMES),
        "intercept": 0.0,
        "slope": 1.0,
        "genes": genes,
    }
    with pytest.raises(GepwbError):
        formula_from_json(obj)


def test_json_rejects_non_formula_text() -> None:
    with pytest.raises(GepwbError):
        formula_from_json("{not json")
    with pytest.raises(GepwbError):
        formula_from_json('{"format": "other"}')


# ----------------------------------------------------------------------------- Python


def test_python_export_reproduces_evaluate() -> None:
    X = inputs()
    for f in all_formulas():
        src = to_python(f)
        assert "import gepwb" not in src and "from gepwb" not in src
        for helper in ("_pdiv", "_pinv", "_pln", "_plog10"):
            assert src.count(f"def {helper}(") <= 1
        got = load_python_model(src)(**columns(X))
        assert got.shape == (X.shape[0],)
        np.testing.assert_allclose(got, f.evaluate(X), rtol=1e-9, atol=0)


def test_python_export_broadcasts_scalars_and_names_the_function() -> None:
    f = Formula((F_("add", X_(0), F_("mul", X_(1), C_(2.0))),), "add", NAMES, 1.0, 3.0)
    model = load_python_model(to_python(f, name="torque"), name="torque")
    got = model(speed_rpm=1.0, torque_nm=np.array([0.0, 1.0, 2.0]), u=0.0)
    np.testing.assert_allclose(got, [4.0, 10.0, 16.0])  # 1 + 3 (a + 2 b)
    scalar = model(speed_rpm=1.0, torque_nm=2.0, u=5.0)
    assert isinstance(scalar, np.ndarray) and scalar.shape == () and float(scalar) == 16.0
    const = load_python_model(to_python(Formula((C_(2.0),), "add", NAMES, 0.5, 2.0)))
    np.testing.assert_array_equal(const(speed_rpm=np.zeros(4), torque_nm=0.0, u=0.0), 4.5)
    assert const(speed_rpm=np.zeros(4), torque_nm=0.0, u=0.0).shape == (4,)
    with pytest.raises(TypeError):
        model(1.0, 2.0, 3.0)  # keyword-only


def test_python_export_source_stays_small_for_nested_cubes() -> None:
    gene = X_(0)
    for _ in range(10):
        gene = F_("cube", F_("add", gene, C_(0.1)))
    f = Formula((gene,), "add", NAMES)
    src = to_python(f)
    assert len(src) < 5000
    x = np.array([-0.5, 0.0, 0.3])
    X = np.column_stack([x, x, x])
    np.testing.assert_allclose(load_python_model(src)(**columns(X)), f.evaluate(X), rtol=1e-12)


@pytest.mark.parametrize("bad", ["lambda", "np", "2x", "a-b", "_t1"])
def test_python_export_maps_unusable_names_to_code_names(bad: str) -> None:
    from gepwb.export.names import code_names

    src = to_python(Formula((F_("mul", X_(0), C_(2.0)),), "add", (bad,)))
    (arg,) = code_names([bad])
    assert arg != bad and arg.isidentifier()
    np.testing.assert_array_equal(load_python_model(src)(**{arg: np.array([1.5])}), [3.0])


@pytest.mark.parametrize("bad", ["", "a'b", "x\\ny", "__import__('os')"])
def test_python_export_rejects_bad_names(bad: str) -> None:
    with pytest.raises(GepwbError):
        to_python(Formula((X_(0),), "add", (bad,)))


# ----------------------------------------------------------------------------- LaTeX


def test_latex_parses_in_mathtext_for_every_primitive() -> None:
    from matplotlib.mathtext import MathTextParser

    parser = MathTextParser("agg")
    formulas = [
        Formula(
            (F_(p.name, *([F_("add", X_(0), C_(1.25))] + [X_(1)])[: p.arity]),),
            "add",
            NAMES,
            2.5,
            -0.75,
        )
        for p in PRIMITIVES.values()
    ]
    for f in formulas + all_formulas():
        tex = to_latex(f, target="fuel_g_per_s")
        line = latex_expression_line(tex)
        assert "\\begin" not in line and "\\text" not in line
        parser.parse(f"${line}$", dpi=72)


def test_latex_legend_states_each_protection_used() -> None:
    gene = F_("add", F_("div", X_(0), X_(1)), F_("ln", X_(2)))
    tex = to_latex(Formula((gene,), "add", NAMES, 1.0, 2.0))
    comments = [ln for ln in tex.splitlines() if ln.startswith("%")]
    assert any("|b| <= 1e-10" in ln and "1" in ln for ln in comments)  # div
    assert any("ln|x| is 0" in ln for ln in comments)
    assert not any("log10" in ln or "1 / x" in ln for ln in comments)  # not used
    line = latex_expression_line(tex)
    assert "\\frac" in line and "\\log" in line and "\\left|" in line


def test_latex_shows_the_output_scaling() -> None:
    f = Formula((F_("mul", X_(0), X_(1)),), "add", NAMES, intercept=-3.25, slope=0.5)
    line = latex_expression_line(to_latex(f, target="y"))
    assert line.startswith("y = -3.25 + 0.5 \\left(")
    f2 = Formula((X_(0),), "add", NAMES, intercept=4.0, slope=-2.0)
    assert latex_expression_line(to_latex(f2)).startswith("4.0 - 2.0 \\left(")


# ----------------------------------------------------------------------------- C

GCC = shutil.which("gcc")


@pytest.fixture(scope="module")
def c_library(tmp_path_factory: pytest.TempPathFactory):
    """All test formulas in ONE translation unit (checks the helper guards), as a .so."""
    if GCC is None:
        pytest.skip("gcc not found")
    formulas = all_formulas()
    src = "\n".join(to_c(f, name=f"model_{i}") for i, f in enumerate(formulas))
    d = tmp_path_factory.mktemp("cexport")
    (d / "models.c").write_text(src)
    lib = d / "libmodels.so"
    cmd = [
        GCC,
        "-std=c99",
        "-O2",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-shared",
        "-fPIC",
        str(d / "models.c"),
        "-o",
        str(lib),
        "-lm",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    so = ctypes.CDLL(str(lib))
    fns = []
    for i in range(len(formulas)):
        fn = getattr(so, f"model_{i}")
        fn.restype = ctypes.c_double
        fn.argtypes = [ctypes.c_double] * len(NAMES)
        fns.append(fn)
    return formulas, fns


def test_c_export_reproduces_evaluate(c_library) -> None:
    formulas, fns = c_library
    X = inputs()
    for f, fn in zip(formulas, fns, strict=True):
        got = np.array([fn(*map(float, row)) for row in X])
        np.testing.assert_allclose(got, f.evaluate(X), rtol=1e-12, atol=0)


def test_c_export_protection_values(c_library) -> None:
    formulas, fns = c_library
    X = inputs()
    for (_, row, expected), fn in zip(PROTECTION_CASES, fns, strict=False):
        assert fn(*map(float, X[row])) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("bad", ["int", "exp", "gepwb_pdiv", "a.b", "_g2"])
def test_c_export_maps_unusable_names_to_code_names(bad: str) -> None:
    from gepwb.export.names import code_names

    src = to_c(Formula((X_(0),), "add", (bad,)))
    (arg,) = code_names([bad])
    assert arg != bad and f"double model(double {arg})" in src


@pytest.mark.parametrize("bad", ["", "a\"b", "x{y}"])
def test_c_export_rejects_bad_names(bad: str) -> None:
    with pytest.raises(GepwbError):
        to_c(Formula((X_(0),), "add", (bad,)))
