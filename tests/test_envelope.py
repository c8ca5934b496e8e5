"""Envelope validity: interval certificates, the sampling fallback and envelope.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gepwb.engine import envelope as env
from gepwb.engine.envelope import (
    box_samples,
    check_envelope,
    formula_interval,
    parse_bounds,
    population_intervals,
    target_band,
    write_envelope_json,
)
from gepwb.engine.evaluate import HAVE_NUMBA
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import Formula, decode

X = ("x", 0)


def f(name, *args):
    return ("f", name, tuple(args))


def c(v):
    return ("c", float(v))


def one(tree, names=("x",), intercept=0.0, slope=1.0):
    return Formula((tree,), "add", tuple(names), intercept, slope)


def test_pole_inside_the_box_fails():
    formula = one(f("div", X, f("sub", X, c(1))))  # x / (x - 1), pole at x = 1
    assert formula_interval(formula, [0.0], [2.0])["bounds"] == (-np.inf, np.inf)
    xs = np.linspace(0, 2, 5)  # a grid that hits x = 1, where the protection gives 1
    res = check_envelope(formula, [0.0], [2.0], target_band(formula.evaluate(xs[:, None])))
    assert res.verdict == "failed" and res.method == "sampling" and not res.ok
    assert abs(res.worst_point[0] - 1.0) < 0.01


def test_square_plus_one_is_certified():
    formula = one(f("add", f("sq", X), c(1)))
    res = check_envelope(formula, [-1.0], [2.0], (0.0, 10.0))
    assert res.verdict == "certified" and res.method == "interval" and res.ok
    lo, hi = res.output_bounds
    assert lo <= 1.0 and hi >= 5.0
    assert lo > 1.0 - 1e-12 and hi < 5.0 + 1e-12  # tight: x^2 has no dependency problem
    # the same as x*x would be a sound but wider superset: [-2, 4] + 1
    wide = formula_interval(one(f("add", f("mul", X, X), c(1))), [-1.0], [2.0])["bounds"]
    assert wide[0] <= -1.0 + 1e-12 and wide[1] >= 5.0


def test_protection_inactive_when_divisor_is_away_from_zero():
    formula = one(f("div", X, f("add", X, c(2))))
    res = check_envelope(formula, [0.0], [1.0], (-1.0, 2.0))
    assert res.verdict == "certified" and res.protections_inactive
    lo, hi = res.output_bounds
    assert lo <= 0.0 and hi >= 1 / 3
    near = check_envelope(one(f("ln", X)), [0.0], [1.0], (-100.0, 100.0))
    assert near.method == "sampling" and not near.protections_inactive


def test_log_reaching_zero_is_unbounded_and_sampling_decides():
    formula = one(f("ln", f("add", X, c(1))))  # ln|x + 1| over [-1, 1]: -inf at x = -1
    assert formula_interval(formula, [-1.0], [1.0])["bounds"][0] == -np.inf
    res = check_envelope(formula, [-1.0], [1.0], (-1.0, 1.0))
    assert res.method == "sampling" and res.verdict == "failed"


def test_exp_overflow_is_not_certified():
    formula = one(f("exp", f("exp", X)))
    assert formula_interval(formula, [0.0], [10.0])["bounds"][1] == np.inf


def test_unknown_primitive_leaves_it_to_sampling(monkeypatch):
    from gepwb.engine import interval_pass

    known = env.interval_function
    for module in (env, interval_pass):  # the tree walk's and the pole rule's look-up
        monkeypatch.setattr(module, "interval_function",
                            lambda n: None if n == "tanh" else known(n))
    formula = one(f("tanh", X))
    iv = formula_interval(formula, [-1.0], [1.0])
    assert iv["unknown"] == ["tanh"] and iv["bounds"] == (-np.inf, np.inf)
    res = check_envelope(formula, [-1.0], [1.0], (-2.0, 2.0))
    assert res.verdict == "sampled" and res.ok
    assert res.n_samples >= 20_000
    assert -np.tanh(1) - 1e-12 <= res.output_bounds[0] < -0.99 * np.tanh(1)


def test_record_interval_functions_are_applied_element_by_element():
    def scalar_add(a, b):
        assert isinstance(a[0], float) and isinstance(b[1], float)
        return a[0] + b[0], a[1] + b[1]

    lo, hi = env._elementwise(scalar_add)((np.array([0.0, 1.0]), np.array([1.0, 2.0])),
                                          (np.array(0.5), np.array(0.75)))
    assert lo.tolist() == [0.5, 1.5] and hi.tolist() == [1.75, 2.75]


@pytest.mark.parametrize("functions", ["+,-,*,/,sqrt,exp,ln,sq",
                                       "+,-,*,/,pow,log10,cube,1/x,sin,cos,tanh"])
def test_population_intervals_are_sound_and_match_the_tree_walk(functions):
    rng = np.random.default_rng(7)
    spec = GenomeSpec.build(head=5, n_genes=2, feature_names=["a", "b"], functions=functions,
                            n_constants=3, constant_range=(-3.0, 3.0))
    genes, consts = spec.random_population(rng, 150)
    lo, hi = np.array([-2.0, 0.5]), np.array([1.5, 4.0])
    ilo, ihi = population_intervals(spec, genes, consts, lo, hi, "add", 0.3, 1.7,
                                    backend="numpy")
    cache: dict = {}
    for part in (slice(0, 70), slice(40, 150), slice(0, 150)):  # cold, warm, all cached
        clo, chi = population_intervals(spec, genes[part], consts[part], lo, hi, "add", 0.3,
                                        1.7, cache, backend="numpy")
        assert np.array_equal(clo, ilo[part]) and np.array_equal(chi, ihi[part])
    pts = box_samples(lo, hi, seed=1, log2_n=11)
    n_finite = 0
    for i in range(genes.shape[0]):
        formula = decode(spec, genes[i], consts[i], "add", 0.3, 1.7)
        tree_lo, tree_hi = formula_interval(formula, lo, hi)["bounds"]
        assert (tree_lo, tree_hi) == (float(ilo[i]), float(ihi[i]))
        vals = formula.evaluate(pts)
        if np.isfinite(ilo[i]) and np.isfinite(ihi[i]):
            n_finite += 1
            assert np.all(np.isfinite(vals))
            assert np.all(vals >= ilo[i]) and np.all(vals <= ihi[i]), formula
        else:
            fin = vals[np.isfinite(vals)]
            assert np.all(fin >= ilo[i]) and np.all(fin <= ihi[i])
    assert n_finite > 30


@pytest.mark.parametrize("name", ["sin", "cos"])
def test_periodic_bounds_are_sound_and_tight(name):
    rng = np.random.default_rng(11)
    for _ in range(200):
        a = rng.uniform(-10, 10)
        b = a + rng.exponential(2.0)
        lo, hi = formula_interval(one(f(name, X)), [a], [b])["bounds"]
        xs = np.linspace(a, b, 20001)
        v = getattr(np, name)(xs)
        assert lo <= v.min() and hi >= v.max()
        assert lo > v.min() - 1e-6 and hi < v.max() + 1e-6


def test_envelope_json(tmp_path):
    formula = one(f("div", X, f("sub", X, c(1))), names=("speed_rpm",))
    res = check_envelope(formula, [0.0], [2.0], (-5.0, 5.0))
    rec = json.loads(write_envelope_json(tmp_path / "envelope.json", res).read_text())
    assert rec["box"] == {"speed_rpm": [0.0, 2.0]}
    assert rec["verdict"] == "failed" and rec["certified"] is False
    assert rec["interval_bounds"] == [None, None]
    assert set(rec["worst_point"]) == {"speed_rpm"}
    ok = check_envelope(one(f("sq", X), names=("speed_rpm",)), [1.0], [2.0], (0.0, 9.0))
    rec = json.loads(write_envelope_json(tmp_path / "ok.json", ok).read_text())
    assert rec["certified"] is True and rec["method"] == "interval"
    assert rec["output_bounds"][0] <= 1.0 <= 4.0 <= rec["output_bounds"][1]


def test_parse_bounds():
    lo, hi = parse_bounds("b=0:1, a=-2.5:3", ["a", "b"])
    assert lo.tolist() == [-2.5, 0.0] and hi.tolist() == [3.0, 1.0]
    for bad in ["a=0:1", "a=1:0,b=0:1", "a=0:1,a=0:1,b=0:1", "c=0:1", "a=x:1,b=0:1", "a0:1"]:
        with pytest.raises(ValueError):
            parse_bounds(bad, ["a", "b"])


def test_box_validation():
    with pytest.raises(ValueError):
        check_envelope(one(X), [1.0], [0.0], (0.0, 1.0))
    with pytest.raises(ValueError):
        check_envelope(one(X), [0.0, 1.0], [1.0, 2.0], (0.0, 1.0))


def test_gated_evaluator_takes_fitness_from_unbounded_individuals():
    from gepwb.engine import algorithm as alg
    from gepwb.engine.envelope import gated_evaluator

    rng = np.random.default_rng(2)
    spec = GenomeSpec.build(head=5, n_genes=2, feature_names=["a", "b"], functions="+,-,*,/",
                            n_constants=3)
    X = rng.uniform([0.0, -1.0], [2.0, 1.0], size=(30, 2))
    y = X[:, 0] / (2.0 + X[:, 1])
    config = alg.GEPConfig(population=60)
    raw = alg.build_toolbox(spec, config, alg.Data(np.ascontiguousarray(X.T), y)).evaluate
    lo, hi = X.min(axis=0), X.max(axis=0)
    genes, consts = spec.random_population(rng, 60)
    fit, loss, a, b = raw(genes, consts)
    gfit, gloss, ga, gb = gated_evaluator(raw, spec, "add", lo, hi)(genes, consts)
    ilo, ihi = population_intervals(spec, genes, consts, lo, hi, "add", a, b)
    bounded = np.isfinite(ilo) & np.isfinite(ihi)
    assert 0 < bounded.sum() < 60  # both kinds occur
    assert np.array_equal(gfit[bounded], fit[bounded])
    assert np.all(gfit[~bounded] == 0.0) and np.all(np.isinf(gloss[~bounded]))
    band = target_band(y)
    bfit = gated_evaluator(raw, spec, "add", lo, hi, band)(genes, consts)[0]
    assert np.all(bfit[~(bounded & (ilo >= band[0]) & (ihi <= band[1]))] == 0.0)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("functions,linker", [("+,-,*,/,sqrt,sq,cube,1/x", "add"),
                                              ("+,-,*,/", "mul"),
                                              ("+,-,*,/,sqrt,exp,ln,sq", "add"),
                                              ("+,-,*,/,pow,log10,sin,cos,tanh", "mul")])
def test_compiled_population_bounds_are_the_numpy_pass(functions, linker):
    """One compiled call per population: the same bits as the numpy pass on IEEE-exact
    primitives, within a few ulps (and the same unbounded individuals) on the others, and
    sound on a dense sample of the box either way."""
    rng = np.random.default_rng(3)
    spec = GenomeSpec.build(head=6, n_genes=3, feature_names=["a", "b"], functions=functions,
                            n_constants=4, constant_range=(-3.0, 3.0))
    genes, consts = spec.random_population(rng, 400)
    lo, hi = np.array([-2.0, 1e-3]), np.array([1.5, 4.0])
    a, b = rng.normal(size=400), rng.normal(size=400)
    bounds = env.population_bounds(spec, linker, lo, hi)
    assert bounds is not None
    clo, chi = bounds(genes, consts, a, b)
    nlo, nhi = population_intervals(spec, genes, consts, lo, hi, linker, a, b,
                                    backend="numpy")
    auto = population_intervals(spec, genes, consts, lo, hi, linker, a, b)
    assert np.array_equal(auto[0], clo) and np.array_equal(auto[1], chi)  # auto = compiled
    exact = "exp" not in functions and "pow" not in functions
    for got, want in ((clo, nlo), (chi, nhi)):
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        if exact:
            assert np.array_equal(got, want)
        else:
            fin = np.isfinite(want)
            np.testing.assert_allclose(got[fin], want[fin], rtol=1e-13, atol=0)
    assert 40 < np.isfinite(clo).sum() < 400
    pts = box_samples(lo, hi, seed=2, log2_n=9)
    for i in np.flatnonzero(np.isfinite(clo) & np.isfinite(chi))[:60]:
        vals = decode(spec, genes[i], consts[i], linker, a[i], b[i]).evaluate(pts)
        assert np.all(np.isfinite(vals)) and np.all((vals >= clo[i]) & (vals <= chi[i]))


def _gate_problem(seed: int, functions: str, head: int = 6):
    """A population of 80 on 40 rows of a/(2+b): the raw evaluate, the box and the target."""
    from gepwb.engine import algorithm as alg

    rng = np.random.default_rng(seed)
    spec = GenomeSpec.build(head=head, n_genes=3, feature_names=["a", "b"],
                            functions=functions, n_constants=3)
    X = rng.uniform([0.0, -1.0], [2.0, 1.0], size=(40, 2))
    y = X[:, 0] / (2.0 + X[:, 1])
    raw = alg.build_toolbox(spec, alg.GEPConfig(population=80),
                            alg.Data(np.ascontiguousarray(X.T), y)).evaluate
    genes, consts = spec.random_population(rng, 80)
    return spec, raw, X.min(axis=0), X.max(axis=0), y, genes, consts


def test_the_gate_takes_the_compiled_bounds_and_keeps_its_verdicts():
    from gepwb.engine.envelope import gated_evaluator

    spec, raw, lo, hi, y, genes, consts = _gate_problem(4, "+,-,*,/,sqrt,sq")
    band = target_band(y)
    fast = gated_evaluator(raw, spec, "add", lo, hi, band)(genes, consts)
    slow = gated_evaluator(raw, spec, "add", lo, hi, band, backend="numpy")(genes, consts)
    for f, s in zip(fast, slow, strict=True):
        assert np.array_equal(f, s)
    assert 0 < np.count_nonzero(fast[0]) < 80


def test_a_primitive_without_an_interval_function_passes_the_gate_to_sampling():
    import sympy as sp

    import gepwb
    from gepwb.engine.envelope import expresses, gated_evaluator

    gepwb.register_primitive("sinh_noiv", 1, numpy=np.sinh, sympy=sp.sinh, scalar=np.sinh)
    try:
        spec, raw, lo, hi, _, genes, consts = _gate_problem(6, "+,/,sinh_noiv", head=5)
        fit = raw(genes, consts)[0]
        uses = expresses(spec, genes, np.array([2]))
        assert 0 < uses.sum() < 80
        for backend in ("auto", "numpy"):
            gfit = gated_evaluator(raw, spec, "add", lo, hi, backend=backend)(genes, consts)[0]
            assert np.array_equal(gfit[uses], fit[uses])  # unknown: left to sampling
            ilo, ihi = population_intervals(spec, genes[~uses], consts[~uses], lo, hi, "add",
                                            backend=backend)
            assert np.array_equal(gfit[~uses] > 0, (fit[~uses] > 0) & np.isfinite(ilo)
                                  & np.isfinite(ihi))
            assert (gfit[~uses] == 0).any()  # poles of the divisions are still gated
    finally:
        gepwb.unregister_primitive("sinh_noiv")
