"""Karva decoding and the vectorised evaluators, checked against SymPy."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from gepwb.engine import evaluate as ev
from gepwb.engine.fitness import FitnessSpec, score_population
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import decode, decode_gene, expressed_length
from gepwb.engine.primitives import ALL_FUNCTIONS, PRIMITIVES
from gepwb.engine.selection import roulette, tournament

BACKENDS = ["numpy"] + (["numba"] if ev.HAVE_NUMBA else [])


def _sym(spec, symbols, dc=(), consts=()):
    """A one-gene chromosome from symbol names (a Karva string)."""
    names = [f.name for f in spec.functions]
    code = []
    for s in symbols:
        if s in names:
            code.append(names.index(s))
        elif s == "?":
            code.append(spec.const_symbol)
        else:
            code.append(spec.n_functions + list(spec.feature_names).index(s))
    gene = np.array(code + [spec.n_functions] * (spec.coding_length - len(code)) + list(dc)
                    + [0] * (spec.dc - len(dc)), dtype=np.int64)
    c = np.array(list(consts) + [0.0] * (spec.n_constants - len(consts)))
    return gene, c


def test_ferreira_example_gene_decodes_to_its_tree():
    # Ferreira (2001) Fig. 2: Q*-+abcd  ->  sqrt((a - b) * (c + d))
    spec = GenomeSpec.build(head=4, n_genes=1, feature_names=list("abcd"),
                            functions="sqrt,*,-,+")
    gene, c = _sym(spec, ["sqrt", "mul", "sub", "add", "a", "b", "c", "d"])
    assert expressed_length(gene[: spec.coding_length], spec.arity_table()) == 8
    tree = decode_gene(spec, gene, c)
    assert tree == ("f", "sqrt", (("f", "mul", (("f", "sub", (("x", 0), ("x", 1))),
                                                ("f", "add", (("x", 2), ("x", 3))))),))
    a, b, cc, d = sp.symbols("a b c d")
    expected = sp.sqrt(sp.Abs((a - b) * (cc + d)))
    X = np.random.default_rng(0).normal(size=(25, 4))
    want = sp.lambdify((a, b, cc, d), expected, "numpy")(*X.T)
    for backend in BACKENDS:
        got = ev.population_outputs(spec, gene[None, None], c[None, None], X.T.copy(), "add",
                                    backend)[0]
        np.testing.assert_allclose(got, want, rtol=1e-13)


def test_constants_fill_question_marks_in_karva_order():
    spec = GenomeSpec.build(head=3, n_genes=1, feature_names=["x"], functions="+,*",
                            n_constants=4)
    # + ? * ? x ...  with Dc 2,0  ->  c[2] + c[0] * x
    gene, c = _sym(spec, ["add", "?", "mul", "?", "x"], dc=[2, 0], consts=[1.5, 9, -3.25, 7])
    tree = decode_gene(spec, gene, c)
    assert tree == ("f", "add", (("c", -3.25), ("f", "mul", (("c", 1.5), ("x", 0)))))
    X = np.linspace(-2, 2, 9)[:, None]
    for backend in BACKENDS:
        got = ev.population_outputs(spec, gene[None, None], c[None, None], X.T.copy(), "add",
                                    backend)[0]
        np.testing.assert_allclose(got, -3.25 + 1.5 * X[:, 0], rtol=1e-15)


def _sympy_of(tree, syms):
    if tree[0] == "x":
        return syms[tree[1]]
    if tree[0] == "c":
        return sp.Float(tree[1], 17)
    return PRIMITIVES[tree[1]].sympy(*(_sympy_of(t, syms) for t in tree[2]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_random_chromosomes_match_sympy(backend):
    spec = GenomeSpec.build(head=5, n_genes=2, feature_names=["a", "b"],
                            functions=ALL_FUNCTIONS, n_constants=3, constant_range=(-2, 2))
    rng = np.random.default_rng(42)
    genes, consts = spec.random_population(rng, 60)
    X = rng.uniform(-3, 3, size=(12, 2))
    X[0] = [0.0, 0.0]  # hits the protections: division by 0, ln 0, 1/0
    X[1] = [-1.0, 0.0]
    out = ev.population_outputs(spec, genes, consts, X.T.copy(), "mul", backend)
    syms = sp.symbols("a b")
    checked = 0
    for i in range(60):
        f = decode(spec, genes[i], consts[i], "mul")
        expr = sp.Mul(*[_sympy_of(t, syms) for t in f.genes])
        for r in range(12):
            try:
                want = complex(expr.subs({syms[0]: X[r, 0], syms[1]: X[r, 1]}).evalf(30))
            except (TypeError, ValueError, ZeroDivisionError):
                continue
            if not np.isfinite(want) or abs(want.imag) > 1e-9 or abs(want.real) > 1e12:
                continue
            got = out[i, r]
            if not np.isfinite(got):  # IEEE 0 * inf = nan where SymPy simplifies 0 * x to 0
                continue
            assert np.isclose(got, want.real, rtol=1e-8, atol=1e-9), (i, r, expr)
            checked += 1
    assert checked > 300


@pytest.mark.parametrize("functions, head, rtol", [
    # IEEE-rounded primitives: the two kernels compute the same bits
    ("add,sub,mul,div,sqrt,sq,cube,inv", 8, 0.0),
    # the C library's and numpy's exp/log/pow/tanh agree to an ulp or so; compositions of up
    # to 17 nodes amplify that to ~2.6e-9 at worst on this sample (measured), never more
    ("add,sub,mul,div,pow,exp,ln,log10,sqrt,sq,cube,inv,tanh", 8, 1e-8),
    # sin and cos only on moderate arguments: for |x| beyond ~1e15 numpy's vectorised
    # trigonometry and the C library reduce the argument differently (both are "right")
    ("add,sub,mul,sin,cos,tanh", 4, 1e-12),
])
def test_numpy_and_numba_kernels_agree(functions, head, rtol):
    if not ev.HAVE_NUMBA:
        pytest.skip("numba not installed")
    spec = GenomeSpec.build(head=head, n_genes=3, feature_names=["a", "b", "c"],
                            functions=functions, n_constants=5)
    rng = np.random.default_rng(7)
    genes, consts = spec.random_population(rng, 300)
    XT = rng.normal(size=(3, 30)) * 4
    a = ev.population_outputs(spec, genes, consts, XT, "add", "numpy")
    b = ev.population_outputs(spec, genes, consts, XT, "add", "numba")
    fa, fb = np.isfinite(a), np.isfinite(b)
    assert np.array_equal(fa, fb)
    # every finite output within rtol (no output may differ by an arbitrary amount), and the
    # overwhelming majority to the last few bits
    np.testing.assert_allclose(a[fa], b[fb], rtol=rtol, atol=0)
    assert np.isclose(a[fa], b[fb], rtol=1e-12, atol=0).mean() > 0.999


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_each_primitive_agrees_between_kernels_to_an_ulp(name):
    if not ev.HAVE_NUMBA:
        pytest.skip("numba not installed")
    prim = PRIMITIVES[name]
    spec = GenomeSpec.build(head=1, n_genes=1, feature_names=["a", "b"], functions=[name])
    # root = the primitive, then its arguments a (and b)
    gene = np.array([0, 1, 2][: 1 + prim.arity] + [1] * (spec.coding_length - 1 - prim.arity))
    grid = np.array([-50, -3.5, -1, -1e-11, 0, 1e-11, 0.5, 1, 2.25, 7, 30.0])
    A, B = np.meshgrid(grid, grid)
    XT = np.vstack([A.ravel(), B.ravel()])
    out = [ev.population_outputs(spec, gene[None, None], np.zeros((1, 1, 0)), XT, "add", be)[0]
           for be in ("numpy", "numba")]
    want = prim.numpy(*XT[: prim.arity]) if prim.arity == 2 else prim.numpy(XT[0])
    for got in out:
        fin = np.isfinite(want)
        assert np.array_equal(np.isfinite(got), fin)
        np.testing.assert_allclose(got[fin], want[fin], rtol=4e-16, atol=0)


def test_identical_expressed_genes_are_evaluated_once(monkeypatch):
    spec = GenomeSpec.build(head=4, n_genes=2, feature_names=["a", "b"], functions="+,*")
    rng = np.random.default_rng(3)
    genes, consts = spec.random_population(rng, 10)
    genes[:] = genes[0]  # every chromosome alike ...
    genes[:, :, -1] = rng.integers(spec.n_functions, spec.n_symbols, (10, 2))  # ... but the
    # last tail symbol, which only a full head of binary functions could express
    genes[:, :, 0] = 0
    genes[:, :, 1 : spec.head] = spec.n_functions  # short ORF: + a a
    seen = []
    real = ev.eval_genes_numpy

    def counting(spec_, g, c, XT):
        seen.append(g.shape[0])
        return real(spec_, g, c, XT)

    monkeypatch.setattr(ev, "eval_genes_numpy", counting)
    ev.population_outputs(spec, genes, consts, rng.normal(size=(2, 5)), "add", "numpy")
    assert seen == [1]


def test_nan_and_inf_never_reach_selection():
    spec = FitnessSpec("rmse")
    y = np.linspace(0, 1, 6)
    outputs = np.vstack([y + 0.1, np.full(6, np.nan), np.full(6, np.inf), y * 2])
    fit, loss, a, b = score_population(spec, outputs, y)
    assert np.all(np.isfinite(fit)) and fit[1] == 0 and fit[2] == 0
    assert np.isinf(loss[1]) and np.isinf(loss[2])
    rng = np.random.default_rng(0)
    assert not np.isin(roulette(fit, 2000, rng), [1, 2]).any()
    picks = tournament(fit, 2000, rng, 4)
    assert np.isin(picks, [1, 2]).mean() < 0.1  # only all-invalid tournaments pick them


def test_selection_range_fitness_is_ferreiras():
    spec = FitnessSpec("selection-range", linear_scaling=False, selection_range=100,
                       precision=0.01)
    y = np.array([1.0, 2.0, 3.0])
    outputs = np.array([[1.005, 2.0, 3.0], [1.5, 2.0, 203.0]])
    fit, loss, _, _ = score_population(spec, outputs, y)
    assert fit[0] == pytest.approx(300.0)  # within precision counts as exact
    assert fit[1] == pytest.approx(99.5 + 100 + 0)  # an error above M contributes 0
    assert loss[0] == pytest.approx(0.0)


def test_linear_scaling_recovers_intercept_and_slope():
    spec = FitnessSpec("mse", linear_scaling=True)
    x = np.linspace(-1, 1, 20)
    y = 3.0 - 2.5 * x
    fit, loss, a, b = score_population(spec, x[None, :], y)
    assert a[0] == pytest.approx(3.0) and b[0] == pytest.approx(-2.5)
    assert loss[0] == pytest.approx(0.0, abs=1e-20)


def test_compiled_keys_and_scores_match_numpy():
    if not ev.HAVE_NUMBA:
        pytest.skip("numba not installed")
    from gepwb.engine import kernel_numba
    from gepwb.engine.fitness import fitness_names

    for n_const in (0, 4):
        spec = GenomeSpec.build(head=7, n_genes=3, feature_names=["a", "b"],
                                functions="+,-,*,/,sqrt,exp", n_constants=n_const)
        g, c = spec.random_population(np.random.default_rng(n_const), 80)
        assert np.array_equal(ev.gene_keys(spec, g, c), kernel_numba.gene_keys(spec, g, c))
    rng = np.random.default_rng(1)
    y = rng.normal(size=15)
    out = rng.normal(size=(40, 15)) * 3
    out[3, 4], out[5], out[7] = np.nan, np.inf, 1.0
    for name in fitness_names():
        for scaled in (True, False):
            spec = FitnessSpec(name, scaled, 2.0, 0.1)
            for u, v in zip(score_population(spec, out, y),
                            score_population(spec, out, y, compiled=True), strict=True):
                # both sum left to right with the same formulas: the same bits
                np.testing.assert_array_equal(u, v)


def test_sympy_forms_decide_protection_for_concrete_numbers():
    a = sp.Symbol("a")
    for name, args, numeric in [("div", (a, sp.Float(0.0)), (2.0, 0.0)),
                                ("inv", (sp.Float(0.0),), (0.0,)),
                                ("ln", (sp.Float(0.0),), (0.0,)),
                                ("log10", (sp.Integer(0),), (0.0,))]:
        prim = PRIMITIVES[name]
        got = prim.sympy(*args)
        want = float(prim.numpy(*[np.array(v) for v in numeric]))
        if got.free_symbols:  # div keeps no dependence on a once the divisor is 0
            pytest.fail(f"{name}: {got}")
        assert float(got) == want
    assert PRIMITIVES["div"].sympy(a, sp.Float(4.0)) == a / sp.Float(4.0)
