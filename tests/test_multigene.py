"""The weighted linker (multigene regression): least-squares weights, the decoded formula, the
interval bound, complexity, constant optimisation and the run around them."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from gepwb import GEPRegressor
from gepwb.engine import multigene as mg
from gepwb.engine.algorithm import Data, GEPConfig, run_gep
from gepwb.engine.constant_opt import optimise_constants
from gepwb.engine.evaluate import HAVE_NUMBA, unique_gene_outputs
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import decode
from gepwb.engine.pareto import chromosome_complexity, formula_complexity
from gepwb.export.sympy_export import to_sympy

FUNCS = "+,-,*,/,sqrt,sq,exp,ln"


def _spec(genes: int = 4, head: int = 3) -> GenomeSpec:
    return GenomeSpec.build(head=head, n_genes=genes, feature_names=["x", "z"],
                            functions=FUNCS, n_constants=5)


def test_weights_are_the_least_squares_solution():
    rng = np.random.default_rng(0)
    parts = rng.normal(size=(6, 4, 40))
    y = rng.normal(size=40)
    a, w = mg.fit_weights(parts, y)
    for i in range(6):
        M = np.column_stack([np.ones(40), parts[i].T])
        ref = np.linalg.lstsq(M, y, rcond=None)[0]
        assert np.allclose(a[i], ref[0], atol=1e-8) and np.allclose(w[i], ref[1:], atol=1e-8)


def test_a_flat_gene_gets_weight_zero_and_equal_genes_share_one():
    x = np.linspace(0.0, 1.0, 30)
    y = 2.0 + 3.0 * x
    parts = np.stack([np.full(30, 5.0), x, x])[None]  # a constant gene, then x twice
    a, w = mg.fit_weights(parts, y)
    assert w[0, 0] == 0.0
    assert w[0, 1] == pytest.approx(1.5, rel=1e-8) and w[0, 2] == pytest.approx(1.5, rel=1e-8)
    assert a[0] == pytest.approx(2.0, abs=1e-8)


def test_a_non_finite_gene_scores_as_nan_outputs_do():
    parts = np.ones((1, 2, 10))
    parts[0, 1, 3] = np.inf
    parts[0, 0] = np.arange(10.0)
    from gepwb.engine.fitness import FitnessSpec

    fit, loss, a, w = mg.score_indexed(FitnessSpec(), parts[0], np.array([[0, 1]]),
                                       np.arange(10.0))
    assert fit[0] == 0.0 and loss[0] == np.inf


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_sums_are_the_numpy_ones_to_the_bit():
    rng = np.random.default_rng(3)
    for _ in range(20):
        # rows within one block of the compiled normal equations, and across several
        G, n = int(rng.integers(1, 13)), int(rng.choice([rng.integers(3, 90),
                                                         rng.integers(120, 700)]))
        parts = rng.normal(size=(5, G, n)) * 10.0 ** rng.uniform(-6, 6, size=(5, G, 1))
        parts[0, 0] = 7.0
        parts[1, 0, 0] = np.nan
        y = rng.normal(size=n) * 100.0
        a1, w1 = mg.fit_weights(parts, y, compiled=True)
        a2, w2 = mg.fit_weights(parts, y, compiled=False)
        assert np.array_equal(a1, a2) and np.array_equal(w1, w2)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_the_compiled_weight_solve_is_the_array_one_to_the_bit():
    """Collinear genes (equal, opposite, scaled), flat and dead genes, non-finite systems and
    chromosomes: the compiled loop and the array operations give the same weights."""
    rng = np.random.default_rng(11)
    for _ in range(60):
        P, G, n = int(rng.integers(1, 7)), int(rng.integers(1, 13)), int(rng.integers(4, 40))
        parts = rng.normal(size=(P, G, n)) * 10.0 ** rng.uniform(-4, 4, size=(P, G, 1))
        for p in range(P):  # copies of earlier genes, some negated or scaled
            for g in range(1, G):
                if rng.random() < 0.3:
                    parts[p, g] = parts[p, int(rng.integers(0, g))] * rng.choice([1.0, -1.0, 3.0])
        parts[0, 0] = 2.0
        fm = parts.mean(axis=2)
        fc = parts - fm[..., None]
        norm2 = np.einsum("pgn,pgn->pg", fc, fc)
        finite = rng.random(P) > 0.1
        live, scale = mg._live_scale(finite, norm2)
        u = np.where(live[..., None], fc / scale[..., None], 0.0)
        gram = np.einsum("pgn,phn->pgh", u, u)
        rhs = np.einsum("pgn,n->pg", u, rng.normal(size=n))
        if P > 1:
            gram[1, 0, -1] = np.nan
        want = mg._solve_weights_arrays(gram.copy(), rhs.copy(), live, scale, fm, finite, 0.7)
        got = mg._solve_weights(gram.copy(), rhs.copy(), live, scale, fm, finite, 0.7)
        assert want[0].tobytes() == got[0].tobytes() and want[1].tobytes() == got[1].tobytes()


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("measure", ["rmse", "mse", "mae", "r2", "selection-range"])
def test_compiled_scores_are_the_numpy_losses_to_the_bit(measure):
    # the compiled path predicts and scores each individual in one pass (on 1-3 threads);
    # the numpy path is combine + fitness.losses + selection_fitness
    from gepwb.engine.fitness import FitnessSpec

    fz = FitnessSpec(measure)
    rng = np.random.default_rng(5)
    for _ in range(10):
        # rows within one block of the compiled normal equations, and across several
        G, n = int(rng.integers(1, 13)), int(rng.choice([rng.integers(3, 90),
                                                         rng.integers(120, 700)]))
        uout = rng.normal(size=(7 * G, n)) * 10.0 ** rng.uniform(-3, 3, size=(7 * G, 1))
        uout[0, 1], uout[1, 2], uout[2] = np.nan, np.inf, 3.0  # NaN, inf, a flat gene
        index = rng.integers(0, 7 * G, size=(6, G))
        y = rng.normal(size=n) * 50.0
        want = mg.score_indexed(fz, uout, index, y, compiled=False)
        for threads in (1, 2, 3):
            got = mg.score_indexed(fz, uout, index, y, compiled=True, threads=threads)
            for g, w in zip(got, want, strict=True):
                assert np.array_equal(g, w)


def _population(spec: GenomeSpec, n: int = 40, seed: int = 1):
    return spec.random_population(np.random.default_rng(seed), n)


def test_the_decoded_formula_is_the_engines_prediction_to_the_bit():
    spec = _spec()
    genes, consts = _population(spec)
    rng = np.random.default_rng(2)
    X = rng.uniform(0.5, 2.0, size=(50, 2))
    y = 1.0 + X[:, 0] ** 2 - 0.5 * X[:, 1]
    uout, index = unique_gene_outputs(spec, genes, consts, np.ascontiguousarray(X.T), "numpy")
    parts = uout[index]
    a, w = mg.fit_weights(parts, y)
    pred = mg.combine(parts, a, w)
    for i in range(len(genes)):
        f = decode(spec, genes[i], consts[i], "weighted", a[i], w[i])
        assert f.linker == "add" and f.slope == 1.0
        got = f.evaluate(X)
        both = np.isfinite(pred[i])
        assert np.array_equal(np.isfinite(got), both)
        assert np.array_equal(got[both], pred[i][both])
        # the nodes counted in evolution are the decoded formula's
        assert chromosome_complexity(spec, genes[i:i + 1], w[i:i + 1])[0] == \
            formula_complexity(f)


def test_the_formula_is_intercept_plus_weighted_genes_in_sympy():
    from gepwb.engine.karva import Formula

    spec = _spec(genes=2)
    genes, consts = _population(spec, 1)
    f = decode(spec, genes[0], consts[0], "weighted", 0.25, np.array([2.0, 0.0]))
    plain = decode(spec, genes[0], consts[0], "add")
    first = to_sympy(Formula(plain.genes[:1], "add", plain.feature_names))
    # gene 2 has weight 0 and is gone; gene 1 is scaled by 2, plus the intercept
    assert sp.simplify(to_sympy(f) - (sp.Rational(1, 4) + 2 * first)) == 0


def test_interval_bound_holds_every_sampled_output():
    spec = _spec(genes=5)
    genes, consts = _population(spec, 200, seed=4)
    rng = np.random.default_rng(5)
    a, w = rng.normal(size=200), rng.normal(size=(200, 5))
    w[:, 1] = 0.0
    lo, hi = np.array([0.5, 1.0]), np.array([2.0, 3.0])
    from gepwb.engine.interval_pass import population_intervals

    for backend in ("numpy", "auto"):
        ilo, ihi = population_intervals(spec, genes, consts, lo, hi, "weighted", a, w,
                                        backend=backend) if backend == "auto" else \
            mg.weighted_bounds(spec, genes, consts, lo, hi, a, w)
        pts = rng.uniform(lo, hi, size=(2000, 2))
        out = mg.scaled_outputs(spec, genes, consts, np.ascontiguousarray(pts.T), "weighted",
                                a, w, "numpy")
        bounded = np.isfinite(ilo) & np.isfinite(ihi)
        assert bounded.sum() > 50
        with np.errstate(invalid="ignore"):
            inside = (out >= ilo[:, None] - 1e-9 * (1 + abs(ilo[:, None]))) & \
                     (out <= ihi[:, None] + 1e-9 * (1 + abs(ihi[:, None])))
        assert np.all(inside[bounded])


def test_constant_optimisation_refits_the_weights_for_every_trial():
    spec = GenomeSpec.build(head=1, n_genes=2, feature_names=["x"], functions="*",
                            n_constants=1)
    # gene 1: x * c, gene 2: x * x; the weights absorb c, so the fit of 3 + 2 x + 0.5 x^2 is
    # exact whatever c is, and LM (refitting the weights for every trial) must keep it so
    x = np.linspace(-1.0, 2.0, 25)
    y = 3.0 + 2.0 * x + 0.5 * x * x
    mul, xs, c = 0, spec.n_functions, spec.const_symbol
    genes = np.array([[mul, xs, c, 0, 0], [mul, xs, xs, 0, 0]], dtype=np.int64)
    consts = np.array([[0.7], [0.1]])
    res = optimise_constants(spec, genes, consts, x[None], y, "weighted")
    assert res.rmse_before < 1e-9 and res.rmse_after <= res.rmse_before + 1e-12
    w = np.asarray(res.slope)
    assert w.shape == (2,) and w[0] * res.consts[0, 0] == pytest.approx(2.0, rel=1e-6)
    assert res.intercept == pytest.approx(3.0, abs=1e-6)


def test_a_weighted_run_recovers_a_sum_of_terms_and_repeats():
    rng = np.random.default_rng(0)
    X = rng.uniform(1.0, 3.0, size=(60, 2))
    y = 4.0 + 2.5 * X[:, 0] ** 2 - 1.5 * np.sqrt(X[:, 1]) + 0.8 * X[:, 0] * X[:, 1]
    kw = dict(generations=300, n_runs=1, random_state=3, linker="weighted", head=3, genes=6)
    m = GEPRegressor(**kw).fit(X, y, feature_names=["x", "z"])
    assert m.score(X, y) > 0.9999
    assert m.best_.linker == "add"  # the weights are folded into the genes
    again = GEPRegressor(**kw).fit(X, y, feature_names=["x", "z"])
    assert again.best_ == m.best_
    chosen = [p for p in m.pareto_ if p["chosen"]]
    assert chosen and chosen[0]["complexity"] == formula_complexity(m.best_)


def test_a_weighted_checkpoint_resumes_to_the_uninterrupted_run(tmp_path):
    spec = _spec()
    X = np.random.default_rng(1).uniform(1.0, 2.0, size=(2, 30))
    data = Data(X, X[0] ** 2 + X[1])
    full = run_gep(spec, GEPConfig(generations=40, linker="weighted"), data, 7)
    ck = str(tmp_path / "w.ckpt")
    run_gep(spec, GEPConfig(generations=20, linker="weighted", checkpoint=ck), data, 7)
    resumed = run_gep(spec, GEPConfig(generations=40, linker="weighted", checkpoint=ck),
                      data, 7)
    assert np.array_equal(resumed.genes, full.genes)
    assert np.array_equal(resumed.consts, full.consts)
    assert np.array_equal(np.asarray(resumed.slope), np.asarray(full.slope))
    assert np.asarray(full.slope).shape == (spec.n_genes,)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("functions", ["+,-,*,/", FUNCS])
def test_threads_and_evaluators_score_a_population_to_the_same_bits(functions):
    from gepwb.engine.fitness import FitnessSpec

    spec = GenomeSpec.build(head=3, n_genes=6, feature_names=["x", "z"], functions=functions,
                            n_constants=5)
    genes, consts = _population(spec, 60, seed=8)
    rng = np.random.default_rng(9)
    XT = np.ascontiguousarray(rng.uniform(0.5, 2.0, size=(2, 5000)))
    y = XT[0] ** 2 + np.sqrt(XT[1])
    one = mg.evaluator(spec, FitnessSpec(), XT, y, "numba", threads=1)(genes, consts)
    # the numpy evaluator's exp, log and sqrt may differ from the C library's in the last bit
    # (the kernels' own test); on arithmetic alone the two evaluators agree to the bit
    refs = [one] if functions == FUNCS else [
        one, mg.evaluator(spec, FitnessSpec(), XT, y, "numpy", threads=1)(genes, consts)]
    for threads in (2, 3):
        refs.append(mg.evaluator(spec, FitnessSpec(), XT, y, "numba", threads=threads)(
            genes, consts))
    for got in refs[1:]:
        for r, g in zip(one, got, strict=True):
            assert np.array_equal(r, g)


def test_the_weighted_linker_without_linear_scaling_is_a_one_line_error():
    from gepwb.data import DataError

    X = np.arange(40.0).reshape(20, 2)
    with pytest.raises(DataError, match="linker 'weighted'.*least squares"):
        GEPRegressor(linear_scaling=False, generations=2).fit(X, X[:, 0] + 1.0)
