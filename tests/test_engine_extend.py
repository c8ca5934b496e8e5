"""The extension points: a primitive and a fitness registered from Python evolve and export
consistently, and removing a record removes it from every generated table."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp

import gepwb
from gepwb.engine import evaluate as ev
from gepwb.engine import fitness as fit_mod
from gepwb.engine import primitives as prims
from gepwb.errors import GepwbError
from gepwb.export import load_python_model

CC = shutil.which("cc") or shutil.which("gcc")


@pytest.fixture
def registry():
    """Restore both registries (order included) after the test."""
    saved_p, saved_f = dict(prims.PRIMITIVES), dict(fit_mod.MEASURES)
    yield
    prims.PRIMITIVES.clear()
    prims.PRIMITIVES.update(saved_p)
    prims._VERSION[0] += 1
    fit_mod.MEASURES.clear()
    fit_mod.MEASURES.update(saved_f)
    fit_mod._VERSION[0] += 1


def _data():
    rng = np.random.default_rng(4)
    X = rng.uniform(-2.5, 2.5, (60, 2))
    return X, 2.5 * np.sinh(X[:, 0]) + X[:, 1]


def _uses(formula, name: str) -> bool:
    def walk(t):
        return t[0] == "f" and (t[1] == name or any(walk(c) for c in t[2]))

    return any(walk(g) for g in formula.genes)


def _c_predict(tmp_path, source: str, X: np.ndarray) -> np.ndarray:
    src, lib = tmp_path / "model.c", tmp_path / "model.so"
    src.write_text(source)
    subprocess.run([CC, "-std=c99", "-O2", "-shared", "-fPIC", "-o", str(lib), str(src), "-lm"],
                   check=True)
    fn = ctypes.CDLL(str(lib)).model
    fn.restype = ctypes.c_double
    fn.argtypes = [ctypes.c_double] * X.shape[1]
    return np.array([fn(*map(float, row)) for row in X])


def test_a_registered_primitive_and_fitness_evolve_and_export(registry, tmp_path):
    gepwb.register_primitive("sinh", 1, numpy=np.sinh, sympy=sp.sinh, c="sinh({0})",
                             latex=r"\sinh\left({0}\right)")
    gepwb.register_fitness("logcosh", term=lambda e: np.log(np.cosh(e)))
    X, y = _data()
    # select_final="best": every row trains (no validation carve-out), so best_loss_ is the
    # loss over all of X
    model = gepwb.GEPRegressor(functions="add,mul,sinh", fitness="logcosh", generations=60,
                               population=40, random_state=1, select_final="best").fit(
                                   X, y, feature_names=["a", "b"])
    assert _uses(model.best_, "sinh")
    if ev.HAVE_NUMBA:  # the compiled path took both records
        from gepwb.engine import kernel_numba

        assert kernel_numba.supports(model.spec_.functions, "logcosh")
    pred = model.predict(X)
    # the fitness really is the registered one: the mean log cosh of the residuals
    assert model.best_loss_ == pytest.approx(np.mean(np.log(np.cosh(pred - y))), rel=1e-9)
    py = load_python_model(model.to_python())(a=X[:, 0], b=X[:, 1])
    np.testing.assert_allclose(py, pred, rtol=1e-9, atol=1e-9)
    a, b = sp.symbols("a b")
    lam = sp.lambdify((a, b), model.sympy(), "numpy")(X[:, 0], X[:, 1])
    np.testing.assert_allclose(lam, pred, rtol=1e-9, atol=1e-9)
    assert r"\sinh\left(" in model.latex()
    if CC is None:
        pytest.skip("no C compiler (cc or gcc) to check the C export")
    np.testing.assert_allclose(_c_predict(tmp_path, model.to_c(), X), pred, rtol=1e-9,
                               atol=1e-9)


def test_an_uncompilable_primitive_runs_on_numpy_with_one_warning(registry):
    gepwb.register_primitive("pyabs", 1, numpy=lambda a: np.frompyfunc(abs, 1, 1)(a).astype(float),
                             sympy=sp.Abs, python="np.abs({0})")
    X, y = _data()
    kw = dict(functions="add,sub,mul,pyabs", generations=8, population=20, random_state=0)
    if ev.HAVE_NUMBA:
        with pytest.warns(RuntimeWarning, match="cannot be compiled"):
            model = gepwb.GEPRegressor(**kw).fit(X, y)
        assert ev.resolve_backend("auto", model.spec_) == "numpy"
    else:
        model = gepwb.GEPRegressor(**kw).fit(X, y)
    same = gepwb.GEPRegressor(eval_backend="numpy", **kw).fit(X, y)
    assert model.best_ == same.best_
    py = load_python_model(model.to_python())(x0=X[:, 0], x1=X[:, 1])
    np.testing.assert_allclose(py, model.predict(X), rtol=1e-12)


def _dispatch_text() -> str:
    if not ev.HAVE_NUMBA:
        return ""
    from gepwb.engine import kernel_numba

    return kernel_numba.generated_source()[0]


def _torch_table() -> tuple[str, ...]:
    try:
        import torch  # noqa: F401
    except ImportError:
        return ()
    from gepwb.export.torch_export import _torch_forms

    return tuple(_torch_forms())


def _tables() -> dict[str, set[str]]:
    """The words of every table generated from the records."""
    from gepwb.export.names import code_reserved

    texts = {"dispatch": _dispatch_text(), "help": prims.function_help(),
            "python": " ".join(sorted(prims.python_reserved_names())),
            "c": " ".join(sorted(prims.c_called_names())),
            "reserved": " ".join(sorted(code_reserved())),
            "aliases": " ".join(f"{k}={v}" for k, v in prims.aliases().items()),
            "guarded": " ".join(prims.guarded_args()),
            "torch": " ".join(_torch_table())}
    return {k: set(re.findall(r"[A-Za-z_]\w*", v)) for k, v in texts.items()}


@pytest.mark.parametrize("name, word", [("log10", "gepwb_plog10"), ("tanh", "tanh")])
def test_removing_a_record_removes_it_from_every_table(registry, name, word):
    before = _tables()
    assert name in before["help"] and word in before["c"]
    assert name in before["dispatch"] or not ev.HAVE_NUMBA
    gepwb.unregister_primitive(name)
    for table, words in _tables().items():
        assert name not in words and word not in words, table
    with pytest.raises(ValueError, match="unknown function"):
        prims.resolve_functions([name])
    from gepwb.export.sympy_export import formula_from_json

    bad = ('{"format": "gepwb.formula", "version": 1, "linker": "add", "feature_names": ["a"], '
           f'"genes": [["f", "{name}", [["x", 0]]]]}}')
    with pytest.raises(GepwbError, match="unknown function"):
        formula_from_json(bad)


def test_removing_log10_removes_its_pole_rule_torch_form_and_tree_label(registry):
    from gepwb.engine.envelope import apply_interval
    from gepwb.engine.karva import Formula
    from gepwb.report.trees import _label

    node = ("f", "log10", (("x", 0),))
    near_zero = [(np.array([-1.0]), np.array([1.0]))]
    assert prims.guarded_args()["log10"] == 0 and _label(node, ["a"]) == "log"
    assert not np.isfinite(apply_interval("log10", near_zero)[0]).any()
    assert "log10" in _torch_table() or not _torch_table()
    gepwb.unregister_primitive("log10")
    assert "log10" not in prims.guarded_args() and _label(node, ["a"]) == "log10"
    assert "log10" not in _torch_table()
    if _torch_table():
        from gepwb.export.torch_export import to_torch

        with pytest.raises(GepwbError, match="unknown function 'log10'"):
            to_torch(Formula((node,), "add", ("a",)))


def test_a_registered_guarded_arg_drives_the_pole_rule(registry):
    from gepwb.engine.envelope import apply_interval

    def plog(x):
        ok = np.abs(x) > prims.EPS
        return np.where(ok, np.log(np.abs(np.where(ok, x, 1.0))), 0.0)

    def bounds(a):  # one (lo, hi) pair; deliberately loose: [-50, 50] for any input
        return (-50.0, 50.0)

    gepwb.register_primitive("plog", 1, numpy=plog, sympy=lambda x: sp.log(sp.Abs(x)),
                             interval=bounds, guarded_arg=0, label="plg")
    gepwb.register_primitive("loose", 1, numpy=plog, sympy=lambda x: sp.log(sp.Abs(x)),
                             interval=bounds)
    across, away = [(np.array([-1.0]), np.array([1.0]))], [(np.array([1.0]), np.array([2.0]))]
    assert np.isinf(apply_interval("plog", across)[1]).all()  # the guard can trigger
    assert apply_interval("plog", away)[1].tolist() == [50.0]
    assert apply_interval("loose", across)[1].tolist() == [50.0]  # no guarded_arg: no pole
    assert prims.guarded_args()["plog"] == 0 and prims.tree_label("plog") == "plg"
    assert prims.tree_label("loose") == "loose"
    with pytest.raises(ValueError, match="guarded_arg"):
        gepwb.register_primitive("bad", 1, numpy=plog, sympy=sp.log, guarded_arg=1)


def test_torch_forms_of_registered_primitives(registry):
    torch = pytest.importorskip("torch")
    from gepwb.engine.karva import Formula
    from gepwb.export.torch_export import to_torch

    X = np.linspace(-2.0, 2.0, 41)[:, None]
    # no torch=: derived from the SymPy builder (protection Piecewise included)
    gepwb.register_primitive(
        "pinv2", 1, numpy=lambda x: np.where(np.abs(x) > 1e-10, 1.0 / np.where(
            np.abs(x) > 1e-10, x, 1.0), 2.0),
        sympy=lambda x: sp.Piecewise((1 / x, sp.Abs(x) > 1e-10), (2, True)))
    gepwb.register_primitive("sinh", 1, numpy=np.sinh, sympy=sp.sinh)
    # torch= given: that one is used, not a derived one
    calls = []
    gepwb.register_primitive("twice", 1, numpy=lambda x: 2 * x, sympy=lambda x: 2 * x,
                             torch=lambda x: calls.append(1) or 2 * x)
    for name in ("pinv2", "sinh", "twice"):
        f = Formula((("f", name, (("x", 0),)),), "add", ("a",))
        with torch.no_grad():
            got = to_torch(f)(torch.from_numpy(X)).numpy()
        np.testing.assert_allclose(got, f.evaluate(X), rtol=1e-12, atol=1e-12)
    assert calls
    # a builder SymPy cannot print for torch: one clear error naming the primitive
    gepwb.register_primitive("odd", 1, numpy=np.sinh, python="np.sinh({0})",
                             sympy=lambda x: sp.Function("gepwb_opaque")(x))
    f = Formula((("f", "odd", (("x", 0),)),), "add", ("a",))
    with pytest.raises(GepwbError, match="'odd'.*torch="):
        to_torch(f)(torch.from_numpy(X))


def test_registration_is_checked(registry):
    with pytest.raises(ValueError, match="already registered"):
        gepwb.register_primitive("add", 2, numpy=np.add, sympy=lambda a, b: a + b)
    with pytest.raises(ValueError, match="arity"):
        gepwb.register_primitive("f3", 3, numpy=np.add, sympy=lambda a, b, c: a + b + c)
    with pytest.raises(ValueError, match="already registered"):
        gepwb.register_fitness("rmse", term=lambda e: e * e)
    gepwb.unregister_fitness("mae")
    with pytest.raises(ValueError, match="unknown fitness"):
        fit_mod.FitnessSpec("mae")


def test_derived_exports_follow_the_sympy_builder(registry):
    from gepwb.engine.extend import derive_c, derive_python

    assert derive_python(sp.sinh, 1) == "(np.sinh({0}))"
    assert derive_c(lambda a, b: sp.atan2(a, b), 2) == "(atan2({0}, {1}))"
    rec = gepwb.register_primitive("asinh", 1, numpy=np.arcsinh, sympy=sp.asinh)
    assert rec.py == "(np.arcsinh({0}))" and rec.c == "(asinh({0}))" and rec.interval is None


def test_registered_records_reach_parallel_workers(registry):
    gepwb.register_primitive("sinh", 1, numpy=np.sinh, sympy=sp.sinh)
    gepwb.register_fitness("logcosh", term=lambda e: np.log(np.cosh(e)))
    X, y = _data()
    kw = dict(functions="add,mul,sinh", fitness="logcosh", generations=10, population=16,
              n_runs=2, random_state=3)
    one = gepwb.GEPRegressor(n_jobs=1, **kw).fit(X, y)
    two = gepwb.GEPRegressor(n_jobs=2, **kw).fit(X, y)  # loky workers: records by value
    assert one.runs_ == two.runs_ and one.best_ == two.best_
