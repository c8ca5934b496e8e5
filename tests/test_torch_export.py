"""to_torch: the numbers of the numpy evaluator, and gradients that match finite differences."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from gepwb.engine.genome import GenomeSpec  # noqa: E402
from gepwb.engine.karva import Formula, decode  # noqa: E402
from gepwb.engine.primitives import BUILTIN_NAMES, PRIMITIVES  # noqa: E402
from gepwb.errors import GepwbError  # noqa: E402
from gepwb.export.torch_export import _torch_forms, to_torch  # noqa: E402

FUNCTION_SETS = ["+,-,*,/,sqrt,exp,ln,sq", "+,-,*,/,pow,log10,cube,1/x,sin,cos,tanh"]


def test_every_primitive_has_a_torch_form():
    assert set(_torch_forms()) == set(PRIMITIVES)
    # the built-ins' forms live in their records, none is derived
    assert all(PRIMITIVES[n].torch is not None for n in BUILTIN_NAMES)


def _population(functions: str, seed: int, n: int = 120):
    rng = np.random.default_rng(seed)
    spec = GenomeSpec.build(head=6, n_genes=3, feature_names=["a", "b", "c"],
                            functions=functions, n_constants=4, constant_range=(-2.0, 2.0))
    genes, consts = spec.random_population(rng, n)
    return spec, genes, consts, rng


@pytest.mark.parametrize("functions", FUNCTION_SETS)
@pytest.mark.parametrize("linker", ["add", "mul"])
def test_forward_matches_numpy_evaluator(functions, linker):
    spec, genes, consts, rng = _population(functions, 1)
    X = rng.uniform(-3, 3, size=(200, 3))
    X[:5, 0] = 0.0  # protections triggered on purpose
    X[5:10, 1] = X[5:10, 0]
    n_rows = n_finite = 0
    for i in range(genes.shape[0]):
        formula = decode(spec, genes[i], consts[i], linker, 0.25, -1.5)
        expected = formula.evaluate(X)
        with torch.no_grad():
            got = to_torch(formula)(torch.from_numpy(X)).numpy()
        assert got.dtype == np.float64
        fin = np.isfinite(expected)
        assert np.array_equal(fin, np.isfinite(got)), formula
        # rows where the formula amplifies a 20-ulp change of its inputs past 1e-13 (sin of a
        # huge argument, say) are ill-conditioned: torch's functions and the engine's
        # (gepwb.portable; its pow is exp(b ln a), a few ulp off where |b ln a| is large) may
        # differ by those few ulp there
        with np.errstate(invalid="ignore"):
            wobble = np.abs(formula.evaluate(X * (1 + 4.5e-15)) - expected)
        stable = fin & (wobble <= 1e-13 * (1 + np.abs(expected)))
        np.testing.assert_allclose(got[stable], expected[stable], rtol=1e-12, atol=1e-12,
                                   err_msg=str(formula))
        n_rows += stable.sum()
        n_finite += fin.sum()
    assert n_rows > 0.95 * n_finite


def _fd_gradient(formula: Formula, X: np.ndarray, h: float = 1e-6) -> np.ndarray:
    g = np.empty_like(X)
    for j in range(X.shape[1]):
        up, down = X.copy(), X.copy()
        up[:, j] += h
        down[:, j] -= h
        g[:, j] = (formula.evaluate(up) - formula.evaluate(down)) / (2 * h)
    return g


@pytest.mark.parametrize("functions", FUNCTION_SETS)
def test_gradients_match_finite_differences(functions):
    spec, genes, consts, rng = _population(functions, 2, n=80)
    X = rng.uniform(0.5, 2.0, size=(40, 3))
    checked = 0
    for i in range(genes.shape[0]):
        formula = decode(spec, genes[i], consts[i], "add", 0.1, 2.0)
        y = formula.evaluate(X)
        if not np.all(np.isfinite(y)) or np.abs(y).max() > 1e6:
            continue
        fd = _fd_gradient(formula, X)
        fd_half = _fd_gradient(formula, X, h=5e-7)
        # keep rows where the formula is smooth (both steps agree): protections are kinks
        smooth = np.all(np.abs(fd - fd_half) <= 1e-5 * (1 + np.abs(fd)), axis=1)
        if smooth.sum() < 10:
            continue
        Xt = torch.tensor(X[smooth], requires_grad=True)
        to_torch(formula)(Xt).sum().backward()
        np.testing.assert_allclose(Xt.grad.numpy(), fd[smooth], rtol=1e-5, atol=1e-6,
                                   err_msg=str(formula))
        checked += 1
    assert checked > 20


def test_gradient_reaches_constants_and_is_nan_free_at_protections():
    # y = 2.5 * a / b + 0.7 with b = 0 on one row: protected there (value 1), finite gradient
    tree = ("f", "add", (("f", "div", (("f", "mul", (("c", 2.5), ("x", 0))), ("x", 1))),
                         ("c", 0.7)))
    formula = Formula((tree,), "add", ("a", "b"))
    m = to_torch(formula, ["a", "b"])
    X = torch.tensor([[1.0, 2.0], [3.0, 0.0]], dtype=torch.float64, requires_grad=True)
    out = m(X)
    assert out.tolist() == [2.5 * 1.0 / 2.0 + 0.7, 1.0 + 0.7]
    out.sum().backward()
    assert torch.all(torch.isfinite(X.grad)) and torch.all(torch.isfinite(m.constants.grad))
    # d/d(2.5) = a / b on row 0, 0 on the protected row; d/d(0.7) = 1 per row
    assert m.constants.grad.tolist() == [0.5, 2.0]
    assert X.grad[1].tolist() == [0.0, 0.0]
    assert m.slope.grad.item() == pytest.approx(out.sum().item() - 2 * 0.0)


def test_bad_input():
    formula = Formula((("x", 0),), "add", ("a",))
    with pytest.raises(GepwbError):
        to_torch(formula, ["b"])
    with pytest.raises(GepwbError):
        to_torch(formula)(torch.zeros((3, 2), dtype=torch.float64))
    with pytest.raises(GepwbError):
        to_torch(Formula((("f", "mystery", (("x", 0),)),), "add", ("a",)))


def test_regressor_to_torch_matches_predict_and_finite_differences():
    from gepwb.engine.regressor import GEPRegressor

    rng = np.random.default_rng(5)
    X = rng.uniform(0.5, 2.0, size=(60, 2))
    y = X[:, 0] ** 2 / X[:, 1] + 0.3 * X[:, 1]
    model = GEPRegressor(generations=30, functions="+,-,*,/,sqrt", random_state=1).fit(X, y)
    module = model.to_torch()
    Xt = torch.tensor(X, requires_grad=True)
    out = module(Xt)
    np.testing.assert_allclose(out.detach().numpy(), model.predict(X), rtol=1e-12, atol=1e-12)
    out.sum().backward()
    h = 1e-6
    for j in range(2):
        up, down = X.copy(), X.copy()
        up[:, j] += h
        down[:, j] -= h
        fd = (model.predict(up) - model.predict(down)) / (2 * h)
        np.testing.assert_allclose(Xt.grad.numpy()[:, j], fd, rtol=1e-5, atol=1e-6)
