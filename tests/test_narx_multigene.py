"""GEP-NARX's multigene method (issue 23): exact on known polynomial NARX systems.

The expectations are independent of the fit: the systems' own difference equations (their
terms and coefficients, compared after SymPy expands the exported formula), central finite
differences for the forward sensitivities, and the least-squares solution for FROLS.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from gepwb.cli.main import main
from gepwb.data import DataError
from gepwb.dynamic import Lags
from gepwb.engine import narx_multigene as mg
from gepwb.engine.narx import GEPNARX
from gepwb.engine.narx_terms import TermModel
from gepwb.errors import GepwbError
from gepwb.export import to_sympy

Y1, Y2, U1, U2 = sp.symbols("y_lag1 y_lag2 u_lag1 u_lag2")
A1, B1 = sp.symbols("u1_lag1 u2_lag1")

#: (true terms as {monomial: coefficient}, orders, inputs, one step y(t) from lags)
SYSTEMS = {
    "two_lags": ({Y1: 0.5, Y2: -0.2, U1: 0.8, Y1 * U1: 0.1, U1**2: -0.3},
                 {"na": 2, "nb": 1, "nk": 1}, 1),
    "with_intercept": ({sp.Integer(1): 0.2, Y1: 0.6, U1: 0.3, U2: 0.25, Y1**2: -0.15,
                        U1 * U2: 0.1}, {"na": 1, "nb": 2, "nk": 1}, 1),
    "two_inputs": ({Y1: 0.4, A1: 0.5, B1: -0.3, A1 * B1: 0.2, Y1 * B1: -0.1},
                   {"na": 1, "nb": 1, "nk": 1}, 2),
}


def simulate_system(name: str, n: int, seed: int, noise: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """A record of the system: uniform random inputs in [-1, 1], the output from zero; with
    ``noise`` > 0, white noise of that share of the output's std added to the output."""
    terms, orders, n_inputs = SYSTEMS[name]
    rng = np.random.default_rng(seed)
    U = rng.uniform(-1.0, 1.0, (n, n_inputs))
    lags = Lags(orders["na"], orders["nb"], orders["nk"], n_inputs)
    syms = [sp.Symbol(s) for s in lags.names()]
    step = sp.lambdify(syms, sum(c * m for m, c in terms.items()), "math")
    y = np.zeros(n)
    for t in range(lags.max_lag, n):
        vals = [y[t - k] for k in range(1, orders["na"] + 1)]
        for i in range(n_inputs):
            vals += [U[t - orders["nk"] - k, i] for k in range(orders["nb"])]
        y[t] = step(*vals)
    if noise:
        y = y + noise * np.std(y) * rng.standard_normal(n)
    return (U[:, 0] if n_inputs == 1 else U), y


def coefficients(expr: sp.Expr) -> dict[sp.Expr, float]:
    """The monomials of an expanded formula and their coefficients."""
    poly = sp.Poly(sp.expand(expr), *sorted(expr.free_symbols, key=str))
    return {sp.Mul(*[s**k for s, k in zip(poly.gens, mono, strict=True)]): float(c)
            for mono, c in poly.terms()}


def check_exact(expr: sp.Expr, truth: dict[sp.Expr, float], rel: float, other: float) -> None:
    got = coefficients(expr)
    largest = max(abs(v) for v in got.values())
    for mono, c in truth.items():
        assert got.get(mono, 0.0) == pytest.approx(c, rel=rel), (mono, got)
    extra = {m: v for m, v in got.items() if m not in truth and abs(v) > other * largest}
    assert not extra, extra


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_known_polynomial_system_is_recovered_exactly(name):
    truth, orders, _ = SYSTEMS[name]
    u, y = simulate_system(name, 600, 0)
    uv, yv = simulate_system(name, 400, 1)
    m = GEPNARX(**orders, method="multigene", generations=20).fit(u, y)
    check_exact(to_sympy(m.formula_, exact=False), truth, 1e-6, 1e-9)
    sim = m.simulate(uv, yv)
    rmse = math.sqrt(float(np.mean((sim[m.max_lag_:] - yv[m.max_lag_:]) ** 2)))
    assert rmse <= 1e-6 * float(np.std(yv))
    assert any(r["chosen"] for r in m.pareto_)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_noisy_output_keeps_the_true_terms(name):
    """5 % output noise: every other term at most 1 % of the largest, the true ones within 10 %."""
    truth, orders, _ = SYSTEMS[name]
    u, y = simulate_system(name, 2000, 0, noise=0.05)
    m = GEPNARX(**orders, method="multigene").fit(u, y)
    check_exact(to_sympy(m.formula_, exact=False), truth, 0.10, 0.01)


def test_frols_picks_the_true_columns_and_their_least_squares_weights():
    rng = np.random.default_rng(3)
    P = rng.standard_normal((200, 8))
    y = 2.0 * P[:, 5] - 0.5 * P[:, 1] + 0.25 * P[:, 7]
    path = mg.frols(P, y, 8)
    assert sorted(path.order) == [1, 5, 7]
    w = dict(zip(path.order, path.weights(3), strict=True))
    assert w[5] == pytest.approx(2.0, rel=1e-12) and w[1] == pytest.approx(-0.5, rel=1e-12)
    assert w[7] == pytest.approx(0.25, rel=1e-12)


def test_forward_sensitivities_match_central_differences():
    rng = np.random.default_rng(0)
    n = 300
    u = rng.uniform(-1, 1, n)
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 0.5 * np.tanh(0.7 * y[t - 1]) - 0.2 * y[t - 2] + 0.8 * u[t - 1] / (1.5 + u[t - 1])
    terms = (("f", "tanh", (("f", "mul", (("c", 0.6), ("x", 0))),)), ("x", 1),
             ("f", "div", (("x", 2), ("f", "add", (("c", 1.4), ("x", 2))))),
             ("f", "sq", (("x", 0),)))
    model = TermModel(terms, True, 3, 2)
    theta = model.initial_theta([0.4, -0.1, 0.7, 0.05], 0.01)
    rec = mg.Record(u[:, None], y, Lags(2, 1, 1, 1))
    sims = mg.Simulators(model, 2)
    _, jac, _ = mg.simulate(sims, theta, rec, 3)
    fd = np.zeros_like(jac)
    for p in range(theta.size):
        hi, lo = theta.copy(), theta.copy()
        hi[p] += 1e-6
        lo[p] -= 1e-6
        fd[..., p] = (mg.simulate(sims, hi, rec, 3, False)[0]
                      - mg.simulate(sims, lo, rec, 3, False)[0]) / 2e-6
    assert np.max(np.abs(fd - jac)) < 1e-7 * np.max(np.abs(jac))
    # and the free-run refinement finds the constants inside tanh and the division
    fitted = mg.refine(sims, theta, rec)
    assert fitted[[0, 1, 2, 5, 6]] == pytest.approx([0.5, -0.2, 0.8, 0.7, 1.5], rel=1e-6)


def test_a_diverging_candidate_never_wins():
    model = TermModel((("x", 0),), False, 1, 1)
    good = mg.Candidate(model, np.ones(1), "a", 0.5, 0.5, 0.5, size=3)
    wild = mg.Candidate(model, np.ones(1), "b", math.inf, math.inf, math.inf, size=1)
    half = mg.Candidate(model, np.ones(1), "c", math.inf, 0.01, math.inf, size=1)
    assert mg.choose([wild, half, good]) is good
    assert mg.choose([wild]) is None


def test_same_formula_on_numpy_and_numba_evaluators():
    u, y = simulate_system("with_intercept", 400, 2, noise=0.05)
    fits = [GEPNARX(na=1, nb=2, nk=1, method="multigene", generations=10, backend=b).fit(u, y)
            for b in ("numpy", "numba")]
    assert fits[0].formula_ == fits[1].formula_


def test_cli_writes_pareto_and_exports_the_true_terms(tmp_path: Path, capsys):
    u, y = simulate_system("two_inputs", 500, 0)
    uv, yv = simulate_system("two_inputs", 300, 1)
    for name, (U, yy) in {"train": (u, y), "val": (uv, yv)}.items():
        rows = "\n".join(f"{float(a)!r},{float(b)!r},{float(c)!r}"
                         for (a, b), c in zip(U, yy, strict=True))
        (tmp_path / f"{name}.csv").write_text("a,b,out\n" + rows + "\n")
    run = tmp_path / "run"
    assert main(["evolve-narx", "--data", str(tmp_path / "train.csv"), "--validate",
                 str(tmp_path / "val.csv"), "--input", "a,b", "--output", "out", "--na", "1",
                 "--nb", "1", "--nk", "1", "--method", "multigene", "--generations", "10",
                 "--out", str(run), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["validation"]["free_run"]["RMSE"] <= 1e-6 * float(np.std(yv))
    header = (run / "pareto.csv").read_text().splitlines()[0]
    assert header.startswith("terms,nodes,stage,estimation_free_run_nmse")
    assert main(["export", str(run), "--format", "sympy"]) == 0
    expr = sp.sympify(capsys.readouterr().out.strip().splitlines()[-1])
    check_exact(expr, SYSTEMS["two_inputs"][0], 1e-6, 1e-9)


DAISY = os.environ.get("GEPWB_DAISY")


@pytest.mark.slow
@pytest.mark.skipif(not DAISY, reason="GEPWB_DAISY (the DaISy records' folder) not given")
@pytest.mark.parametrize(("name", "cols", "fit", "val", "limit"), [
    ("exchanger", ("q", "th"), slice(0, 2000), slice(2000, 4000), 0.35),
    ("ballbeam", ("u", "y"), slice(0, 500), slice(-500, None), 0.0529)])
def test_daisy_free_run_beats_the_peers(name, cols, fit, val, limit):
    """DaISy 97-002 (the heat exchanger: its README's split; target 0.35, SysIdentPy FROLS
    0.725) and 96-004 (ball and beam, first 500 samples to fit, last 500 to validate; FROLS
    0.0529, chosen on the validation half itself): the default fit's free-run RMSE."""
    data = np.genfromtxt(Path(DAISY) / f"{name}.csv", delimiter=",", names=True)
    u, y = data[cols[0]], data[cols[1]]
    orders, _ = GEPNARX.select_orders(u[fit], y[fit], method="multigene")
    m = GEPNARX(**orders, method="multigene").fit(u[fit], y[fit])
    sim = m.simulate(u[val], y[val])
    rmse = math.sqrt(float(np.mean((sim[m.max_lag_:] - y[val][m.max_lag_:]) ** 2)))
    assert rmse < limit


def test_same_formula_for_any_number_of_workers():
    u, y = simulate_system("two_lags", 400, 4, noise=0.05)
    fits = [GEPNARX(na=2, nb=1, nk=1, method="multigene", generations=10, n_jobs=j).fit(u, y)
            for j in (1, 2)]
    assert fits[0].formula_ == fits[1].formula_


def test_stability_certificate_bounds_the_lag_derivatives():
    """y(t) = 0.5 y1 - 0.2 y2 + 0.8 u1 + 0.1 y1 u1 - 0.3 u1^2: |df/dy1| + |df/dy2| is
    0.5 + 0.1 u1 + 0.2 at most, 0.7 + 0.1 max(u1) over the box (below 1: a contraction)."""
    u, y = simulate_system("two_lags", 600, 0)
    m = GEPNARX(na=2, nb=1, nk=1, method="multigene", generations=10).fit(u, y)
    st = m.stability_
    assert st["certified"] is True
    lo, hi = st["box"]["u_lag1"]
    assert hi == pytest.approx(float(np.max(u[:-1])))
    assert st["bound_sum_abs_df_dy"] == pytest.approx(0.7 + 0.1 * hi, rel=1e-6)


def test_multigene_refuses_the_one_step_focus():
    u, y = simulate_system("two_lags", 100, 0)
    with pytest.raises(GepwbError, match="fits for simulation"):
        GEPNARX(na=2, nb=1, method="multigene", focus="prediction").fit(u, y)
    with pytest.raises(GepwbError, match="method"):
        GEPNARX(na=2, nb=1, method="frols").fit(u, y)


@pytest.mark.parametrize("name", ["two_lags", "with_intercept"])
def test_order_selection_finds_the_true_orders(name):
    """Noise-free: the smallest orders that hold the system simulate the tail exactly."""
    _, orders, _ = SYSTEMS[name]
    u, y = simulate_system(name, 600, 0)
    chosen, rows = GEPNARX.select_orders(u, y, method="multigene")
    assert chosen == orders
    assert len(rows) == len(mg.ORDER_GRID)


def test_multigene_refuses_a_record_too_short_for_its_carve_out():
    u, y = simulate_system("two_lags", 24, 0)
    with pytest.raises(DataError, match="too short for GEP-NARX's multigene method"):
        GEPNARX(na=2, nb=1, nk=1, method="multigene", generations=2).fit(u, y)
