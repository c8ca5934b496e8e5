"""Nguyen and Keijzer problem definitions, the recovery check and `gepwb bench srbench`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sympy as sp

from gepwb.cli.main import main
from gepwb.workflows.srbench import recovered, round_constants, run_suite, score_model
from gepwb.workflows.srbench_problems import X1, X2, X3, suite

# (name, train rows, test rows, train box lo, hi): McDermott et al. (2012), Table 2
SIZES = {
    "Nguyen-1": (20, 20, [-1], [1]), "Nguyen-7": (20, 20, [0], [2]),
    "Nguyen-8": (20, 20, [0], [4]), "Nguyen-9": (100, 100, [-1, -1], [1, 1]),
    "Nguyen-11": (100, 100, [0, 0], [1, 1]), "Nguyen-12": (20, 20, [-1, -1], [1, 1]),
    "Keijzer-1": (21, 2001, [-1], [1]), "Keijzer-3": (61, 6001, [-3], [3]),
    "Keijzer-4": (201, 201, [0], [10]), "Keijzer-5": (1000, 10000, [-1, 1, -1], [1, 2, 1]),
    "Keijzer-6": (50, 120, [1], [50]), "Keijzer-7": (100, 991, [1], [100]),
    "Keijzer-8": (101, 1001, [0], [100]), "Keijzer-10": (100, 101 * 101, [0, 0], [1, 1]),
    "Keijzer-14": (20, 601 * 601, [-3, -3], [3, 3]),
}

# independent numpy forms of a few truths
TRUTHS = {
    "Nguyen-4": lambda x: x**6 + x**5 + x**4 + x**3 + x**2 + x,
    "Nguyen-5": lambda x: np.sin(x**2) * np.cos(x) - 1,
    "Nguyen-7": lambda x: np.log(x + 1) + np.log(x**2 + 1),
    "Nguyen-10": lambda x, y: 2 * np.sin(x) * np.cos(y),
    "Nguyen-12": lambda x, y: x**4 - x**3 + 0.5 * y**2 - y,
    "Keijzer-1": lambda x: 0.3 * x * np.sin(2 * np.pi * x),
    "Keijzer-4": lambda x: x**3 * np.exp(-x) * np.cos(x) * np.sin(x)
    * (np.sin(x) ** 2 * np.cos(x) - 1),
    "Keijzer-5": lambda x, y, z: 30 * x * z / ((x - 10) * y**2),
    "Keijzer-9": np.arcsinh,
    "Keijzer-11": lambda x, y: x * y + np.sin((x - 1) * (y - 1)),
    "Keijzer-15": lambda x, y: x**3 / 5 + y**3 / 2 - y - x,
}


def _by_name():
    return {p.name: p for s in ("nguyen", "keijzer") for p in suite(s)}


def test_suites_have_the_published_problems_in_order():
    assert [p.name for p in suite("nguyen")] == [f"Nguyen-{i}" for i in range(1, 13)]
    assert [p.name for p in suite("keijzer")] == [f"Keijzer-{i}" for i in range(1, 16)]
    with pytest.raises(ValueError):
        suite("korns")


@pytest.mark.parametrize("name", sorted(SIZES))
def test_sampling_sizes_and_ranges(name):
    n_train, n_test, lo, hi = SIZES[name]
    Xtr, ytr, Xte, yte = _by_name()[name].sample(0)
    assert Xtr.shape == (n_train, len(lo)) and Xte.shape == (n_test, len(lo))
    assert np.all(Xtr >= np.array(lo) - 1e-12) and np.all(Xtr <= np.array(hi) + 1e-12)
    assert ytr.shape == (n_train,) and yte.shape == (n_test,)
    assert np.all(np.isfinite(ytr)) and np.all(np.isfinite(yte))


@pytest.mark.parametrize("name", sorted(TRUTHS))
def test_targets_match_independent_formulas(name):
    Xtr, ytr, Xte, yte = _by_name()[name].sample(3)
    np.testing.assert_allclose(ytr, TRUTHS[name](*Xtr.T), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(yte, TRUTHS[name](*Xte.T), rtol=1e-12, atol=1e-12)


def test_harmonic_target_and_seeding():
    p = _by_name()["Keijzer-6"]
    _, y, Xte, yte = p.sample(0)
    assert y[0] == 1.0 and y[3] == pytest.approx(1 + 1 / 2 + 1 / 3 + 1 / 4)
    assert Xte[-1, 0] == 120.0 and yte[-1] == pytest.approx(sum(1 / i for i in range(1, 121)))
    n1 = _by_name()["Nguyen-1"]
    a, b = n1.sample(0), n1.sample(0)
    assert all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))
    assert not np.array_equal(n1.sample(1)[0], a[0])
    assert not np.array_equal(a[0], a[2])  # the test set is a second, independent draw


def test_round_constants():
    e = round_constants(1.00000000002 * X1**3 + 0.30000000001 * X1 + 1e-13
                        + sp.sin(6.283185307179586 * X1))
    assert e == X1**3 + sp.Rational(3, 10) * X1 + sp.sin(2 * sp.pi * X1)


@pytest.mark.parametrize("name, expr, expected", [
    ("Nguyen-1", 1.0000000001 * X1 * (X1**2 + X1) + X1 + 1e-12, True),
    ("Nguyen-1", 1.001 * X1**3 + X1**2 + X1, False),
    ("Nguyen-8", sp.sqrt(sp.Abs(X1)), True),  # x >= 0 in Nguyen-8
    ("Nguyen-7", sp.log(sp.Abs(X1 + 1)) + sp.log(sp.Abs(X1**2 + 1)), True),
    ("Keijzer-1", 0.3 * X1 * sp.sin(6.283185307179586 * X1), True),
    ("Keijzer-9", sp.log(X1 + sp.sqrt(X1**2 + 1)), True),
    ("Keijzer-5", 30 * X1 * X3 / (X2**2 * (X1 - 10)) + 0 * X2, True),
    ("Keijzer-14", 8 / (2 + X1**2 + X2**2 + 1e-4), False),
    ("Nguyen-12", X1**4 - X1**3 + X2**2 / 2 - X2 + sp.Symbol("w"), False),
    ("Nguyen-12", sp.sympify("x1**4 - x1**3 + 0.5*x2**2 - x2"), True),  # plain symbols
])
def test_recovery(name, expr, expected):
    p = _by_name()[name]
    Xtr, _, Xte, yte = p.sample(0)
    assert recovered(p, expr, Xtr, Xte, yte) is expected


def test_run_suite_with_the_truth_solves_and_recovers_everything():
    def oracle(problem, data, seed, params):
        fn = sp.lambdify(problem.variables, problem.truth, "numpy")
        return score_model(problem, lambda X: fn(*X.T), problem.truth, data, 0.0)

    res = run_suite("nguyen", ["1", "Nguyen-10", "nguyen-11"], seeds=2, fit=oracle)
    assert [p["problem"] for p in res["problems"]] == ["Nguyen-1", "Nguyen-10", "Nguyen-11"]
    assert res["solved"] == res["recovered"] == res["runs"] == 6
    assert res["solution_rate"] == 1.0 and res["recovery_rate"] == 1.0

    def constant(problem, data, seed, params):
        return score_model(problem, lambda X: np.zeros(len(X)), sp.Integer(0), data, 0.0)

    def formless(problem, data, seed, params):
        fn = sp.lambdify(problem.variables, problem.truth, "numpy")
        return score_model(problem, lambda X: fn(*X.T), None, data, 0.0)

    res = run_suite("nguyen", ["2"], seeds=1, fit=formless)
    assert res["solved"] == 1 and res["recovered"] == 0
    assert res["problems"][0]["runs"][0]["formula"] == ""

    res = run_suite("keijzer", ["12"], seeds=1, fit=constant)
    assert res["solved"] == 0 and res["problems"][0]["median_test_r2"] < 0.1
    with pytest.raises(ValueError):
        run_suite("nguyen", ["Nguyen-13"])


def test_cli_srbench(tmp_path, capsys):
    out = tmp_path / "sr.json"
    assert main(["bench", "srbench", "--suite", "nguyen", "--problems", "1,8", "--seeds", "1",
                 "--generations", "30", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert [p["problem"] for p in res["problems"]] == ["Nguyen-1", "Nguyen-8"]
    run = res["problems"][0]["runs"][0]
    assert set(run) >= {"test_r2", "solved", "recovered", "seconds", "formula", "seed"}
    assert math.isfinite(run["test_r2"]) and run["n_evaluations"] > 0
    assert "srbench nguyen: solved" in capsys.readouterr().out
    assert main(["bench", "srbench", "--suite", "nguyen", "--problems", "99"]) == 2
    assert "gepwb: error: unknown problem" in capsys.readouterr().err
