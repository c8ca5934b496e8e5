"""GEP-NARX fitted for simulation: a known nonlinear NARX system is recovered in free run, and
the run folder's formula.py simulates exactly what predictions.csv holds."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from gepwb.dynamic import Lags
from gepwb.engine import narx_fitness as nf
from gepwb.engine.narx import GEPNARX


def system(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 0.5 y(t-1) - 0.1 y(t-2) + 0.8 u(t-1) - 0.2 u(t-1)^2, u a random staircase."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1, 1, n // 8 + 1), 8)[:n]
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 0.5 * y[t - 1] - 0.1 * y[t - 2] + 0.8 * u[t - 1] - 0.2 * u[t - 1] ** 2
    return u, y


def write(path, u, y) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["u", "y"])
        w.writerows(zip(u.tolist(), y.tolist(), strict=True))


def test_evolve_narx_recovers_a_nonlinear_system_in_free_run(tmp_path):
    u, y = system(500, 0)
    uv, yv = system(400, 1)
    write(tmp_path / "train.csv", u, y)
    write(tmp_path / "val.csv", uv, yv)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "gepwb.cli.main", "evolve-narx", "--data",
           str(tmp_path / "train.csv"), "--validate", str(tmp_path / "val.csv"), "--input", "u",
           "--output", "y", "--na", "2", "--nb", "1", "--nk", "1", "--functions", "+,-,*",
           "--generations", "600", "--seed", "0", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    for name in ("formula.json", "formula.txt", "formula.tex", "formula.py", "formula.c",
                 "predictions.csv", "metrics.json", "parameters.json", "manifest.json"):
        assert (out / name).is_file(), name
    assert "y(t) =" in (out / "formula.tex").read_text()
    assert "y{\\left(t - 1 \\right)}" in (out / "formula.tex").read_text()
    metrics = json.loads((out / "metrics.json").read_text())
    # free-run RMSE on the validation record from sample max_lag on, recomputed here
    with open(out / "predictions.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["row", "split", "y_true", "y_one_step", "y_free_run"]
    val = [r for r in rows if r["split"] == "validation"]
    assert len(val) == yv.size
    free = np.array([float(r["y_free_run"]) for r in val])
    assert np.allclose([float(r["y_true"]) for r in val], yv)
    assert np.array_equal(free[:2], yv[:2])
    rmse = float(np.sqrt(np.mean((free[2:] - yv[2:]) ** 2)))
    assert rmse < 0.01 * float(np.std(yv))
    assert metrics["validation"]["free_run"]["RMSE"] == pytest.approx(rmse, rel=1e-6, abs=1e-12)
    # formula.py: simulate() reproduces the free run, model() one step
    spec = importlib.util.spec_from_file_location("narx_formula", out / "formula.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sim = mod.simulate(y_init=yv[:2], u=uv)
    assert sim.shape == yv.shape and np.array_equal(sim[:2], yv[:2])
    assert np.max(np.abs(sim - free)) < 1e-6
    one = np.array([float(r["y_one_step"]) for r in val])
    step = mod.model(y_lag1=yv[1:-1], y_lag2=yv[:-2], u_lag1=uv[1:-1])
    assert np.max(np.abs(step - one[2:])) < 1e-6


def test_free_run_batch_matches_the_models_own_simulation():
    u, y = system(300, 3)
    m = GEPNARX(na=2, nb=1, generations=20, functions="+,-,*,/", focus="prediction",
                random_state=1).fit(u, y)
    c = nf.compile_formula(m.formula_)
    thetas = np.vstack([c.theta, c.theta * 1.01])
    batch = nf.free_run_batch(c.fn, thetas, u, y, m.lags_, m.bound_)
    own = m.simulate(u, y)
    finite = np.isfinite(own)
    assert np.allclose(batch[0][finite], own[finite], rtol=1e-9, atol=1e-12)
    assert np.array_equal(np.isfinite(batch[0]), finite)
    # k-step batch with k=1 is the one-step prediction, k=2 the dynamic module's k-step
    for k in (1, 2):
        ks = nf.k_step_batch(c.fn, c.theta[None, :], u, y, m.lags_, k)[0]
        assert np.allclose(ks, m.predict(u, y, steps_ahead=k), rtol=1e-9, atol=1e-12)


def test_diverging_candidates_never_win():
    u, y = system(300, 4)
    lags = Lags(2, 1, 1)
    # y(t) = 1 + 3 y(t-1): explodes in free run although its one-step error is finite
    from gepwb.engine.karva import Formula

    f = Formula((("x", 0),), "add", ("y_lag1", "y_lag2", "u_lag1"), 1.0, 3.0)
    bound = 1e3 * max(np.abs(y).max(), 1.0)
    assert nf.formula_error(f, "simulation", u, y, lags, bound) == np.inf
    assert np.isfinite(nf.formula_error(f, "prediction", u, y, lags, bound))


@pytest.mark.parametrize("focus", ["simulation", "k-step"])
def test_focus_refines_constants_on_the_chosen_error(focus):
    u, y = system(300, 5)
    lags = Lags(2, 1, 1)
    from gepwb.engine.karva import Formula

    # the right structure with wrong constants: refinement finds the system's
    true = [("f", "mul", (("c", 0.4), ("x", 0))), ("f", "mul", (("c", -0.2), ("x", 1))),
            ("f", "mul", (("c", 0.7), ("x", 2))),
            ("f", "mul", (("c", -0.1), ("f", "mul", (("x", 2), ("x", 2)))))]
    f = Formula(tuple(true), "add", ("y_lag1", "y_lag2", "u_lag1"), 0.0, 1.0)
    bound = 1e3
    before = nf.formula_error(f, focus, u, y, lags, bound, k=5)
    g, after = nf.optimise_constants(f, focus, u, y, lags, bound, k=5)
    assert after < 1e-12 < before
    assert after == pytest.approx(nf.formula_error(g, focus, u, y, lags, bound, k=5))


def test_focus_is_checked():
    from gepwb.errors import GepwbError

    u, y = system(100, 6)
    with pytest.raises(GepwbError, match="focus"):
        GEPNARX(focus="sideways", generations=2).fit(u, y)


def test_orders_are_chosen_on_the_training_record():
    u, y = system(600, 7)
    chosen, rows = GEPNARX.select_orders(u, y)
    assert chosen["nk"] == 1 and chosen["na"] >= 2 and chosen["nb"] >= 1
    assert min(r["tail_free_run_MSE"] for r in rows) < 1e-12
    # a given order is kept, the others chosen
    kept, rows = GEPNARX.select_orders(u, y, na=3)
    assert kept["na"] == 3 and all(r["na"] == 3 for r in rows)


def test_chosen_orders_and_model_do_not_depend_on_validate(tmp_path):
    from gepwb.workflows.evolve_narx import evolve_narx

    u, y = system(300, 8)
    uv, yv = system(200, 9)
    write(tmp_path / "train.csv", u, y)
    write(tmp_path / "val.csv", uv, yv)
    common = dict(data=tmp_path / "train.csv", input_col="u", output_col="y",
                  orders={"na": None, "nb": None, "nk": None},
                  engine={"generations": 30, "functions": "+,-,*", "n_runs": 1})
    a = evolve_narx(out=tmp_path / "a", **common)
    b = evolve_narx(out=tmp_path / "b", validate=tmp_path / "val.csv", **common)
    assert (a.model.na, a.model.nb, a.model.nk) == (b.model.na, b.model.nb, b.model.nk)
    assert (tmp_path / "a" / "formula.json").read_text() == \
        (tmp_path / "b" / "formula.json").read_text()


# -- the simulation fitness inside the loop (gepwb.engine.narx_kernel) -------------------------
def _population(n: int, seed: int, functions: str = "+,-,*,/,sq,tanh"):
    from gepwb.engine.regressor import GEPRegressor

    spec = GEPRegressor(functions=functions)._spec(Lags(2, 1, 1).names())
    rng = np.random.default_rng(seed)
    genes, consts = spec.random_population(rng, n)
    return spec, genes, consts, rng.normal(size=n), 0.3 * rng.normal(size=n)


@pytest.mark.parametrize("window", [0, 7])
def test_compiled_population_runs_equal_the_formulas_own(window):
    """The compiled kernel's run of each chromosome equals the numpy free run (or windowed
    multiple-shooting run) of its decoded formula, NaN where it diverges."""
    from gepwb.engine import narx_kernel as nk
    from gepwb.engine.evaluate import HAVE_NUMBA

    if not HAVE_NUMBA:
        pytest.skip("numba not installed")
    u, y = system(200, 10)
    lags = Lags(2, 1, 1)
    spec, genes, consts, a, b = _population(40, 0)
    alive = np.ones(40, dtype=bool)
    alive[3] = False
    args = (spec, genes, consts, a, b, alive, u, y, lags, "add", 50.0, window)
    fast = nk.simulate_population(*args, backend="numba")
    slow = nk.simulate_population(*args, backend="numpy")
    assert np.array_equal(np.isnan(fast), np.isnan(slow))
    assert np.isnan(fast).any() and np.isfinite(fast[:, -1]).any()  # both kinds present
    assert np.allclose(fast[np.isfinite(fast)], slow[np.isfinite(slow)], rtol=1e-9, atol=1e-9)
    assert np.all(np.isnan(fast[3, 2:])) and np.array_equal(fast[:, :2], np.tile(y[:2], (40, 1)))
    if window:  # each window starts again from the measured outputs
        from gepwb.engine.karva import decode

        i = int(np.flatnonzero(~np.isnan(fast[:, -1]))[0])
        c = nf.compile_formula(decode(spec, genes[i], consts[i], "add", a[i], b[i]))
        free = nf.free_run_batch(c.fn, c.theta[None, :], u, y, lags, 50.0)[0]
        # the first window is the free run; the second starts again from measured outputs
        w = slice(2, 2 + window)
        assert np.allclose(fast[i, w], free[w], rtol=1e-9, atol=1e-12)
        second = nf.free_run_batch(c.fn, c.theta[None, :], u[window:], y[window:], lags,
                                   50.0)[0]
        assert np.allclose(fast[i, window + 2:2 * window + 2], second[2:window + 2],
                           rtol=1e-9, atol=1e-12)


def test_simulation_fitness_gives_a_diverging_chromosome_nothing():
    from gepwb.engine import narx_kernel as nk
    from gepwb.engine.fitness import FitnessSpec

    u, y = system(200, 11)
    lags = Lags(2, 1, 1)
    spec, genes, consts, a, b = _population(30, 1, "+,-,*")

    def one_step(g, c):  # scaling that makes every chromosome explode, one that keeps it
        n = g.shape[0]
        return np.ones(n), np.ones(n), np.zeros(n), np.where(np.arange(n) % 2, 1e6, 1e-9)

    ev = nk.simulation_evaluator(spec, FitnessSpec("rmse"), "add", "numpy", u, y, lags,
                                 1e3)(one_step)
    fit, loss, _, _ = ev(genes, consts)
    odd = np.arange(30) % 2 == 1
    assert np.all(np.isinf(loss[odd])) and np.all(fit[odd] == 0.0)
    assert np.all(np.isfinite(loss[~odd])) and np.all(fit[~odd] > 0.0)


def test_warm_start_switches_to_the_simulation_fitness():
    """With a warm start the run's champion is scored by its free run (the hall of fame
    restarts at the switch), the same with the switch at generation 0; the same seed gives the
    same model, whatever the number of jobs."""
    u, y = system(300, 12)
    kw = dict(na=2, nb=1, nk=1, functions="+,-,*", generations=40, n_runs=2, random_state=3)
    for warm in (0.0, 0.5):
        m = GEPNARX(warm_start=warm, **kw).fit(u, y)
        for run in m.runs_:  # free-run RMSE of the run's champion, never its one-step loss
            assert run["loss"] >= 0.0
        assert m.training_error_ == pytest.approx(
            nf.formula_error(m.formula_, "simulation", u, y, m.lags_, m.bound_), rel=1e-12)
        again = GEPNARX(warm_start=warm, n_jobs=2, **kw).fit(u, y)
        assert again.formula_ == m.formula_
    with pytest.raises(Exception, match="warm_start"):
        GEPNARX(warm_start=1.5, **kw).fit(u, y)
