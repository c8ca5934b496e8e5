"""Exports that drop the protections the envelope box proves idle (issue 11, "Envelope validity").

Each case states by hand which protections can trigger over its box; the exports with the box
must still give the evaluator's numbers (``Formula.evaluate`` / ``GEPRegressor.predict``) on
20,000 random points of the whole box, including formulas where one protection can trigger and
must stay (with points exactly on its trigger), and must really drop the others (outside the
box the plain form no longer equals the evaluator).
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from trees import C_, F_, X_

from gepwb.engine.karva import Formula
from gepwb.engine.primitives import PRIMITIVES
from gepwb.export import load_python_model, parse_sympy_string, to_c, to_python, to_sympy
from gepwb.export.latex_export import latex_expression_line, to_latex
from gepwb.export.protections import find_protections, plain_python
from gepwb.export.sympy_export import to_sympy_string

NAMES = ("speed_rpm", "throttle_pct")
GCC = shutil.which("gcc")


def formula(*genes, intercept=0.5, slope=2.0) -> Formula:
    return Formula(tuple(genes), "add", NAMES, intercept, slope)


# (formula, box, idle flags in preorder, worked out by hand from the box)
CASES = [
    # x1 in [1, 2]: the divisor never reaches 0
    (formula(F_("div", X_(0), X_(1))), ([-3, 1], [3, 2]), [True]),
    # x1 in [-1, 1] holds 0: the protection stays
    (formula(F_("div", X_(0), X_(1))), ([-3, -1], [3, 1]), [False]),
    # |x1 - 3| >= 1 for x1 in [0, 2]
    (formula(F_("div", X_(0), F_("sub", X_(1), C_(3)))), ([0, 0], [1, 2]), [True]),
    # x1 - 3 crosses 0 for x1 in [0, 4]
    (formula(F_("div", X_(0), F_("sub", X_(1), C_(3)))), ([0, 0], [1, 4]), [False]),
    # ln(x0) for x0 in [0.5, 2]: the logarithm is fine, its value crosses 0 at x0 = 1, so the
    # division's protection can trigger (and does, at x0 = 1)
    (formula(F_("div", C_(1.5), F_("ln", X_(0))), F_("mul", X_(1), C_(0.25))),
     ([0.5, 0], [2, 1]), [False, True]),
    # x0 in [2, 3]: ln(x0) >= ln 2 > 0, both idle
    (formula(F_("div", C_(1.5), F_("ln", X_(0))), F_("mul", X_(1), C_(0.25))),
     ([2, 0], [3, 1]), [True, True]),
    # 1/x0 in [-1, -1/3] for x0 in [-3, -1]: the inverse and the logarithm are idle
    (formula(F_("ln", F_("inv", X_(0))), X_(1)), ([-3, 0], [-1, 1]), [True, True]),
    # x0 * x1 reaches 0 (x1 = 0): the decimal logarithm stays; the division by x0 is idle
    (formula(F_("log10", F_("mul", X_(0), X_(1))), F_("div", X_(1), X_(0))),
     ([1, -1], [2, 0]), [False, True]),
    # the threshold itself: |b| <= 1e-10 holds at b = 1e-10, not at b = 2e-10
    (formula(F_("div", X_(0), X_(1))), ([1, 1e-10], [2, 1]), [False]),
    (formula(F_("div", X_(0), X_(1))), ([1, 2e-10], [2, 1]), [True]),
]


def box_points(box, n: int = 20_000, seed: int = 0, triggers=()) -> np.ndarray:
    """``n`` uniform points of the box, its corners and rows on given trigger points."""
    lo, hi = (np.asarray(b, dtype=float) for b in box)
    rng = np.random.default_rng(seed)
    pts = lo + rng.random((n, lo.size)) * (hi - lo)
    corners = np.array([[hi[j] if (k >> j) & 1 else lo[j] for j in range(lo.size)]
                        for k in range(2 ** lo.size)])
    return np.vstack([pts, corners, *(np.atleast_2d(t) for t in triggers)])


def close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-9) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    return bool(np.all(same | (np.abs(a - b) <= rtol * np.maximum(1.0, np.abs(b)))))


def sympy_values(expr: sp.Expr, X: np.ndarray, names=NAMES) -> np.ndarray:
    syms = [sp.Symbol(n) for n in names]
    fn = sp.lambdify(syms, expr, "numpy")
    with np.errstate(all="ignore"):
        return np.broadcast_to(np.asarray(fn(*X.T), dtype=float), (X.shape[0],))


def python_values(src: str, X: np.ndarray, names=NAMES) -> np.ndarray:
    model = load_python_model(src)
    return model(**{n: X[:, j] for j, n in enumerate(names)})


@pytest.mark.parametrize("case", range(len(CASES)))
def test_idle_protections_are_the_hand_worked_ones(case: int) -> None:
    f, box, idle = CASES[case]
    prot = find_protections(f, box)
    assert [flag for _, _, flag in prot.sites] == idle
    assert prot.n_idle == sum(idle) and prot.n_total == len(idle)
    assert prot.note().startswith(f"{sum(idle)} of {len(idle)} protection")
    assert find_protections(f).n_idle == 0  # no box: nothing is proven


# points where a kept protection triggers, per case (the evaluator's branch must survive)
TRIGGERS = {1: [[0.7, 0.0]], 3: [[0.2, 3.0]], 4: [[1.0, 0.5]], 7: [[1.5, 0.0]],
            8: [[1.5, 1e-10]]}


@pytest.mark.parametrize("case", range(len(CASES)))
def test_exports_with_the_box_give_the_evaluators_numbers_on_the_whole_box(case: int) -> None:
    f, box, idle = CASES[case]
    X = box_points(box, triggers=TRIGGERS.get(case, ()))
    ref = f.evaluate(X)
    text = to_sympy_string(f, box=box)
    assert text.count("Piecewise") <= idle.count(False)
    assert close(sympy_values(parse_sympy_string(text, list(NAMES)), X), ref)
    assert close(sympy_values(to_sympy(f, box=box), X), ref)
    src = to_python(f, box=box)
    assert close(python_values(src, X), ref)
    assert "BOX = {'speed_rpm': " in src and "proven idle over the box" in src
    for t in TRIGGERS.get(case, ()):  # the kept protection gives the protected value there
        assert close(python_values(src, np.atleast_2d(t)), f.evaluate(np.atleast_2d(t)))


def test_dropped_protections_are_really_gone_outside_the_box() -> None:
    f, box, _ = CASES[0]  # x0 / x1 over x1 in [1, 2]
    outside = np.array([[2.0, 0.0]])  # the evaluator's protected value: 1
    assert f.evaluate(outside)[0] == pytest.approx(0.5 + 2.0 * 1.0)
    src = to_python(f, box=box)
    assert "_pdiv" not in src and "(speed_rpm/throttle_pct)" in src
    assert not np.isfinite(python_values(src, outside)[0])  # plain division by 0
    assert "Piecewise" not in to_sympy_string(f, box=box)
    exact = to_python(f)  # without the box every protection is kept
    assert "_pdiv" in exact and python_values(exact, outside)[0] == f.evaluate(outside)[0]
    assert "Piecewise" in to_sympy_string(f)


def test_only_the_helpers_still_used_are_written() -> None:
    f, box, _ = CASES[4]  # div kept, ln idle
    src, c_src = to_python(f, box=box), to_c(f, box=box)
    assert "def _pdiv(" in src and "def _pln(" not in src and "np.log(abs(" in src
    assert "gepwb_pdiv(" in c_src and "gepwb_pln" not in c_src and "log(fabs(" in c_src
    assert "1 of 2 protections proven idle over the box and dropped; kept: div" in \
        src.replace("\n", " ")


@pytest.mark.parametrize("name", [n for n, p in PRIMITIVES.items() if p.guarded_arg is not None])
def test_plain_templates_equal_the_protected_form_away_from_the_guard(name: str) -> None:
    prim = PRIMITIVES[name]
    rng = np.random.default_rng(3)
    args = [rng.uniform(-5, 5, 1000) for _ in range(prim.arity)]
    g = args[prim.guarded_arg]
    args[prim.guarded_arg] = np.where(np.abs(g) < 1e-3, 1e-3, g)
    names = [f"a{k}" for k in range(prim.arity)]
    src = plain_python(prim).format(*names)
    got = eval(src, {"np": np, "abs": abs}, dict(zip(names, args, strict=True)))  # noqa: S307
    want = prim.numpy(*args)
    # the exported templates call numpy's functions, the engine gepwb.portable's: the same
    # value to within 2 ulp (exactly, for the correctly rounded div and inv)
    assert np.all(np.abs(got - want) <= 2 * np.spacing(np.abs(want)))
    if name in ("div", "inv"):
        assert np.array_equal(got, want)


@pytest.mark.skipif(GCC is None, reason="gcc not found")
def test_c_exports_with_the_box_agree_on_the_box(tmp_path: Path) -> None:
    src = "\n".join(to_c(f, name=f"model_{i}", box=box) for i, (f, box, _) in enumerate(CASES))
    (tmp_path / "m.c").write_text(src)
    lib = tmp_path / "libm.so"
    res = subprocess.run([GCC, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared",
                          "-fPIC", str(tmp_path / "m.c"), "-o", str(lib), "-lm"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    so = ctypes.CDLL(str(lib))
    for i, (f, box, _) in enumerate(CASES):
        fn = getattr(so, f"model_{i}")
        fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double] * 2
        X = box_points(box, n=2000, seed=i, triggers=TRIGGERS.get(i, ()))
        got = np.array([fn(*row) for row in X])
        assert close(got, f.evaluate(X)), i


def test_latex_legend_says_what_the_box_proves() -> None:
    f, box, _ = CASES[4]
    tex = to_latex(f, target="torque_nm", box=box)
    assert "% valid inside the box speed_rpm in [0.5, 2], throttle_pct in [0, 1]" in tex
    assert "% 1 of 2 protections proven idle over the box and dropped; kept: div" in tex
    assert "div: a / b is 1 where |b| <= 1e-10" in tex and "ln:" not in tex
    f, box, _ = CASES[5]
    rows = box_points(box, n=50)
    tex = to_latex(f, target="torque_nm", box=box, X=rows)
    assert "none is needed inside the box" in tex and "points of the box" in tex


def test_signs_fixed_by_the_box_drop_the_absolute_values() -> None:
    f = formula(F_("sqrt", X_(0)), F_("mul", F_("pow", X_(1), C_(0.5)), X_(0)))
    assert "Abs" in to_sympy_string(f)
    for box, abs_left in ((([1, 0], [2, 3])), False), ((([1, -1], [2, 3])), True):
        text = to_sympy_string(f, box=box)
        assert ("Abs(throttle_pct)" in text) is abs_left and "Abs(speed_rpm)" not in text
        X = box_points(box)
        assert close(sympy_values(parse_sympy_string(text, list(NAMES)), X), f.evaluate(X))
        line = latex_expression_line(to_latex(f, box=box, X=X[:200]))
        assert (r"\left|" in line) is abs_left


# ----------------------------------------------------------------------------- evolved models


@pytest.fixture(scope="module")
def evolved():
    """GEP fits with protected functions on the steady-state data, 3 seeds x 2 targets."""
    from gepwb.data import read_csv
    from gepwb.engine.regressor import GEPRegressor

    ds = read_csv(Path(__file__).resolve().parents[1] / "datasets" / "steady_state_81.csv")
    feats = ["spark_advance_deg", "throttle_pct", "speed_rpm"]
    X = ds.matrix(feats)
    out = []
    for target in ("torque_nm", "bsfc_g_per_kwh"):
        for seed in (1, 2, 3):
            m = GEPRegressor(functions="+,-,*,/,ln,inv,sqrt", generations=150, population=40,
                             random_state=seed)
            m.fit(X, ds.column(target), feature_names=feats)
            out.append((target, seed, m))
    saturn = Path(__file__).resolve().parents[1] / "datasets/maps/saturn_1p9l_fuel_map.csv"
    if saturn.is_file():  # a real map (bundled): speed and torque never negative, so |x| drops too
        ds = read_csv(saturn)
        m = GEPRegressor(functions="+,-,*,/,sqrt,exp,ln,sq", generations=300, random_state=1)
        m.fit(ds.matrix(["speed_rpm", "torque_nm"]), ds.column("fuel_g_per_s"),
              feature_names=["speed_rpm", "torque_nm"])
        out.append(("fuel_g_per_s", 1, m))
    return out


def test_evolved_exports_with_the_box_agree_with_predict_on_20000_points(evolved) -> None:
    from gepwb.workflows.export import model_box

    dropped = total = 0
    for target, seed, m in evolved:
        box = model_box(m)
        prot = find_protections(m.best_, box)
        dropped, total = dropped + prot.n_idle, total + prot.n_total
        X = box_points(box, seed=seed)
        ref = m.predict(X)
        names = tuple(m.best_.feature_names)
        assert close(python_values(to_python(m.best_, box=box), X, names), ref), (target, seed)
        text = to_sympy_string(m.best_, box=box)
        assert close(sympy_values(parse_sympy_string(text, list(names)), X, names), ref)
        assert text.count("Piecewise") <= prot.n_total - prot.n_idle
        assert close(sympy_values(to_sympy(m.best_, box=box), X, names), ref)
        assert m.to_python(envelope=True) == to_python(m.best_, box=box)  # the estimator's own
        assert m.to_c(envelope=True) == to_c(m.best_, box=box)
        assert m.sympy(envelope=True) == to_sympy(m.best_, box=box)
        assert m.to_python() == to_python(m.best_)  # by default every protection is kept
    assert total > 0 and dropped > 0  # the fits use protected functions, and some are dropped


def test_evolve_run_folder_drops_idle_protections_and_says_so(tmp_path: Path, capsys) -> None:
    from gepwb.cli.main import main
    from gepwb.workflows.evolve import evolve_steady

    data = Path(__file__).resolve().parents[1] / "datasets" / "steady_state_81.csv"
    engine = {"functions": "+,-,*,/,ln,inv", "generations": 100, "population": 30,
              "random_state": 4}
    runs = []
    for k in range(2):  # the same seed twice: byte-identical files
        res = evolve_steady(data=data, target="torque_nm", out=tmp_path / f"run{k}",
                            features=["spark_advance_deg", "throttle_pct", "speed_rpm"],
                            engine=engine)
        runs.append(res.folder)
    for name in ("formula.txt", "formula.json", "formula.py", "formula.c", "formula.tex",
                 "envelope.json"):
        assert (runs[0] / name).read_bytes() == (runs[1] / name).read_bytes(), name
    env = json.loads((runs[0] / "envelope.json").read_text())
    best = res.model.best_
    prot = find_protections(best, ([env["box"][n][0] for n in best.feature_names],
                                   [env["box"][n][1] for n in best.feature_names]))
    assert env["dropped_protections"] == prot.n_idle and env["protections"] == prot.n_total
    assert env["protections_note"] == prot.note()
    if prot.n_total:
        assert prot.note() in (runs[0] / "formula.py").read_text().replace("\n", " ")
    capsys.readouterr()
    assert main(["export", str(runs[0]), "--format", "sympy"]) == 0
    out = capsys.readouterr()
    assert out.out == (runs[0] / "formula.txt").read_text()
    assert "proven idle over the box" in out.err or "no protected function" in out.err
    assert main(["export", str(runs[0]), "--format", "python", "--exact"]) == 0
    out = capsys.readouterr()
    assert out.err == "" and "BOX = " not in out.out
    assert main(["export", str(runs[0]), "--format", "latex"]) == 0
    assert capsys.readouterr().out == (runs[0] / "formula.tex").read_text()


def test_latex_keeps_a_protection_that_triggers_on_the_rows() -> None:
    # (sqrt(x0) x1) / x1 + x1: SymPy's plain form cancels x1 to sqrt(x0), but at x1 = 0 the
    # formula's protected division is 1 (the Saturn map's rows at torque 0 hit exactly this)
    from gepwb.export.faithful import evaluate_expr, faithful_expression

    f = formula(F_("add", F_("div", F_("mul", F_("sqrt", X_(0)), X_(1)), X_(1)), X_(1)))
    box = ([701, 0], [5500, 135])
    rows = np.array([[701.0, 0.0], [3000.0, 0.0], [5500.0, 0.0], [1200.0, 40.0],
                     [4000.0, 135.0], [2500.0, 80.0]])
    assert find_protections(f, box).kept() == ["div"]
    form = faithful_expression(f, rows, box=box)
    assert form.protected == ("pdiv",) and form.error <= form.allowed
    cols = {n: rows[:, j] for j, n in enumerate(NAMES)}
    assert np.allclose(evaluate_expr(form.expr, cols, len(rows)), f.evaluate(rows), rtol=1e-5)
    plain = to_sympy(f, exact=False)  # what used to be printed: wrong by ~100 at x1 = 0
    assert np.max(np.abs(sympy_values(plain, rows) - f.evaluate(rows))) > 10
    tex = to_latex(f, target="torque_nm", X=rows, box=box)
    assert r"\operatorname{pdiv}" in latex_expression_line(tex)
    assert "%   pdiv: a / b is 1 where |b| <= 1e-10" in tex and "NOT within" not in tex
    free = formula(F_("add", F_("div", F_("mul", F_("sqrt", X_(0)), X_(1)), X_(1)), X_(1)))
    tex = to_latex(free, X=rows[3:], box=box)  # no row on the trigger: the plain form is exact
    assert "pdiv" not in tex and "NOT within" not in tex
