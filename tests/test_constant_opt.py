"""Levenberg-Marquardt on the expressed constants, written back into the Dc constant arrays."""

from __future__ import annotations

import numpy as np
import pytest

from gepwb.engine.constant_opt import (
    ConstantOptConfig,
    optimise_constants,
    optimise_population,
    used_constants,
)
from gepwb.engine.evaluate import HAVE_NUMBA
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import decode

BACKENDS = ["numpy", "numba"] if HAVE_NUMBA else ["numpy"]


def _line_problem():
    """One gene add(mul(?, x), ?): symbols 0 add, 1 mul, 2 x, 3 ?; Karva order reads the
    second ``?`` (under mul) after the first (under add), through Dc = [4, 1, 0]."""
    spec = GenomeSpec.build(head=2, n_genes=1, feature_names=["x"], functions="+,*",
                            n_constants=5)
    gene = np.array([[0, 1, 3, 3, 2, 4, 1, 0]])  # head 2, tail 3, Dc 3
    consts = np.array([[9.0, -3.0, 8.0, 7.0, 1.0]])  # slot 4 is c2 (add's ?), slot 1 is c1
    x = np.linspace(-2.0, 3.0, 40)
    return spec, gene, consts, x[None, :], 2.5 * x + 0.7


def test_used_constants_follow_the_expressed_leaves():
    spec, gene, _, _, _ = _line_problem()
    assert used_constants(spec, gene) == [(0, 4), (0, 1)]


@pytest.mark.parametrize("backend", BACKENDS)
def test_lm_recovers_line_constants_and_writes_them_back(backend):
    spec, gene, consts, XT, y = _line_problem()
    res = optimise_constants(spec, gene, consts, XT, y, max_iterations=50,
                             linear_scaling=False, backend=backend)
    assert res.consts[0, 1] == pytest.approx(2.5, abs=1e-8)
    assert res.consts[0, 4] == pytest.approx(0.7, abs=1e-8)
    # the unused slots are untouched, the input is not modified
    assert res.consts[0, [0, 2, 3]].tolist() == [9.0, 8.0, 7.0]
    assert consts[0, 1] == -3.0
    assert res.rmse_after < 1e-10 < res.rmse_before
    assert res.n_parameters == 2 and res.n_evaluations >= 3 and not res.skipped
    formula = decode(spec, gene, res.consts, "add")
    np.testing.assert_allclose(formula.evaluate(XT.T), y, atol=1e-8)


def test_lm_with_linear_scaling_fits_what_scaling_cannot():
    # y = exp(1.3 x): scaling alone cannot fix the inner constant of exp(? * x)
    spec = GenomeSpec.build(head=2, n_genes=1, feature_names=["x"], functions="exp,*",
                            n_constants=3)
    # symbols 0 exp, 1 mul, 2 x, 3 ?; exp(mul(?, x))
    gene = np.array([[0, 1, 3, 2, 2, 0, 0, 0]])
    consts = np.array([[0.4, 0.0, 0.0]])
    x = np.linspace(0.0, 1.0, 30)
    y = 3.0 * np.exp(1.3 * x) - 1.0
    res = optimise_constants(spec, gene, consts, x[None, :], y, max_iterations=40)
    assert res.consts[0, 0] == pytest.approx(1.3, abs=1e-7)
    assert res.slope == pytest.approx(3.0, abs=1e-6)
    assert res.intercept == pytest.approx(-1.0, abs=1e-6)


def test_too_few_rows_or_no_constants_are_skipped():
    spec, gene, consts, XT, y = _line_problem()
    res = optimise_constants(spec, gene, consts, XT[:, :1], y[:1], linear_scaling=False)
    assert res.skipped and np.array_equal(res.consts, consts)
    assert res.n_evaluations == 1
    spec0 = GenomeSpec.build(head=2, n_genes=1, feature_names=["x"], functions="+,*")
    g0 = np.array([[0, 2, 2, 2, 2]])
    res0 = optimise_constants(spec0, g0, np.zeros((1, 0)), XT, y)
    assert res0.skipped == "no constants expressed"


def test_population_budget_and_determinism():
    rng = np.random.default_rng(4)
    spec = GenomeSpec.build(head=5, n_genes=2, feature_names=["a", "b"],
                            functions="+,-,*,/,sq", n_constants=4)
    genes, consts = spec.random_population(rng, 30)
    X = rng.uniform(0.5, 2.0, size=(63, 2))
    y = 1.7 * X[:, 0] ** 2 / (X[:, 1] + 0.3) + 0.2
    loss = rng.random(30)
    loss[3] = np.nan
    config = ConstantOptConfig(n_best=4, max_iterations=5)
    c1, c2 = consts.copy(), consts.copy()
    idx1, rmse1, spent1 = optimise_population(spec, genes, c1, loss, X.T.copy(), y, "add",
                                              config)
    idx2, rmse2, spent2 = optimise_population(spec, genes, c2, loss, X.T.copy(), y, "add",
                                              config)
    assert idx1.tolist() == np.argsort(loss)[:4].tolist()
    assert np.array_equal(c1, c2) and np.array_equal(rmse1, rmse2) and spent1 == spent2 > 0
    untouched = np.setdiff1d(np.arange(30), idx1)
    assert np.array_equal(c1[untouched], consts[untouched])
    skipped = optimise_population(spec, genes, c1, loss, X.T, y, "add",
                                  ConstantOptConfig(every=2), generation=1)
    assert skipped[2] == 0
    with pytest.raises(ValueError):
        ConstantOptConfig(max_iterations=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_lm_repeats_on_a_chromosome_with_nearly_collinear_constants(backend):
    """This chromosome's Jacobian has two columns equal to 7 digits (two constants that act
    alike). scipy's MINPACK, which LM used before, read heap memory past the Jacobian there and
    took 28 or 33 evaluations from one call to the next; every call must now agree to the bit."""
    rng = np.random.default_rng(0)
    spec = GenomeSpec.build(head=8, n_genes=3, feature_names=["a", "b"], functions="+,-,*,/",
                            n_constants=10, constant_range=(-10, 10))
    genes, consts = spec.random_population(rng, 200)
    X = rng.uniform(-3, 3, (2, 40))
    y = X[0] ** 2 + 3 * X[1] - X[0] * X[1] / 2
    runs = [optimise_constants(spec, genes[45], consts[45], X, y, backend=backend)
            for _ in range(6)]
    assert len(used_constants(spec, genes[45])) == 3
    assert runs[0].rmse_after < runs[0].rmse_before
    for r in runs[1:]:
        assert r.n_evaluations == runs[0].n_evaluations
        assert r.consts.tobytes() == runs[0].consts.tobytes()


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("scaling", [True, False])
def test_compiled_residuals_are_the_numpy_ones_to_the_bit(scaling):
    from gepwb.engine.constant_opt import _Problem

    spec, gene, consts, XT, _ = _line_problem()
    rng = np.random.default_rng(4)
    y = rng.normal(3.0, 2.0, XT.shape[1])
    out = rng.normal(0.0, 1e3, (7, XT.shape[1]))
    out[1] = 5.0  # constant: b = 0, a = mean(y)
    out[2, 3] = np.nan  # a non-finite output: b = 0, a = 0, residuals 1e150 where not finite
    out[3, 0] = np.inf
    out[4] *= 1e-160  # variance below 1e-300
    out[5] = 1e200  # the residuals overflow
    probs = {b: _Problem(spec, gene, consts, XT, y, "add", scaling, b, [(0, 4), (0, 1)])
             for b in ("numpy", "numba")}
    assert probs["numba"].kernel is not None and probs["numpy"].kernel is None
    want, got = probs["numpy"]._residuals(out), probs["numba"]._residuals(out)
    for w, g in zip(want, got, strict=True):
        assert w.tobytes() == g.tobytes()
    assert np.all(np.isfinite(got[0])) and got[0][2, 3] == 1e150
