"""The GEP loop: success on Ferreira's problem, determinism, parallel runs, checkpoints."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from gepwb import GEPRegressor
from gepwb.engine.algorithm import Data, GEPConfig, OperatorRates, run_gep
from gepwb.engine.fitness import FitnessSpec
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import decode
from gepwb.engine.parallel import run_many
from gepwb.errors import GepwbError

FERREIRA_X = np.array([2.81, 6, 7.043, 8, 10, 11.38, 12, 14, 15, 20.0])
FERREIRA_Y = FERREIRA_X**4 + FERREIRA_X**3 + FERREIRA_X**2 + FERREIRA_X


def ferreira_setup(generations=50):
    spec = GenomeSpec.build(head=6, n_genes=3, feature_names=["a"], functions="+,-,*,/")
    rates = OperatorRates(mutation=0.051, inversion=0.0, one_point=0.2, two_point=0.5,
                          dc_mutation=0, dc_inversion=0, dc_transposition=0,
                          constant_mutation=0)
    cfg = GEPConfig(population=30, generations=generations, rates=rates, selection="roulette",
                    fitness=FitnessSpec("selection-range", linear_scaling=False))
    return spec, cfg, Data(FERREIRA_X[None, :].copy(), FERREIRA_Y)


def test_ferreira_symbolic_regression_is_solved_and_the_formula_is_exact():
    spec, cfg, data = ferreira_setup()
    results = run_many(spec, cfg, data, random_state=2001, n_runs=12)
    solved = [r for r in results if r.fitness >= 1000 - 1e-9]
    assert len(solved) >= 10  # Ferreira reports success in nearly every run
    import sympy as sp

    from gepwb.export.sympy_export import to_sympy

    for r in solved[:3]:
        f = decode(spec, r.genes, r.consts, "add")
        x = np.linspace(1, 30, 50)[:, None]
        np.testing.assert_allclose(f.evaluate(x), (x**4 + x**3 + x**2 + x)[:, 0], rtol=1e-9)
        # the exact SymPy form is Ferreira's target polynomial wherever no protection branch
        # triggers (|a| > 1e-10), not just some expression
        expr = to_sympy(f)
        (a,) = sorted(expr.free_symbols, key=str)
        assert str(a) == "a"
        for v in ("-7", "-2.5", "-0.3", "0.5", "1", "3", "11", "29.5"):
            q = sp.Rational(v)
            got = float(expr.subs(a, q))
            want = float(q**4 + q**3 + q**2 + q)
            assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_elitism_makes_the_best_loss_monotone():
    spec, cfg, data = ferreira_setup(generations=40)
    r = run_gep(spec, cfg, data, seed=5)
    best = [row["train_loss"] for row in r.history]
    assert all(b2 <= b1 for b1, b2 in zip(best, best[1:], strict=False))
    assert len(r.history) == 41 and r.history[0]["nevals"] == 30


def test_target_fitness_stops_early():
    spec, cfg, data = ferreira_setup(generations=500)
    from dataclasses import replace

    r = run_gep(spec, replace(cfg, target_loss=0.0), data, seed=1)
    assert r.loss == 0.0 and r.generations < 500


def _problem():
    rng = np.random.default_rng(0)
    X = rng.uniform(1, 4, (40, 2))
    y = X[:, 0] ** 2 + 3 * X[:, 1]
    return X, y


def test_same_seed_same_result_for_one_and_two_workers():
    X, y = _problem()
    kw = dict(generations=40, population=30, n_runs=3, random_state=11)
    m1 = GEPRegressor(n_jobs=1, **kw).fit(X, y)
    m2 = GEPRegressor(n_jobs=2, **kw).fit(X, y)
    assert m1.runs_ == m2.runs_
    assert m1.best_ == m2.best_
    np.testing.assert_array_equal(m1.predict(X), m2.predict(X))
    m3 = GEPRegressor(n_jobs=1, **{**kw, "random_state": 12}).fit(X, y)
    assert m3.runs_ != m1.runs_


def test_checkpoint_resume_reproduces_the_uninterrupted_run(tmp_path):
    X, y = _problem()
    kw = dict(population=20, random_state=3, checkpoint_every=10, n_runs=1)  # one run: one file
    full = GEPRegressor(generations=40, **kw).fit(X, y)
    ck = tmp_path / "run.ckpt"
    GEPRegressor(generations=20, checkpoint=str(ck), **kw).fit(X, y)
    assert ck.exists()
    # the first run stopped at 20; a budget of 40 extends it from the checkpoint
    extended = GEPRegressor(generations=40, checkpoint=str(ck), **kw).fit(X, y)
    assert extended.best_ == full.best_
    assert extended.n_evaluations_ == full.n_evaluations_
    with pytest.raises(GepwbError, match="another run"):  # other parameters: refused
        GEPRegressor(generations=40, checkpoint=str(ck), **{**kw, "random_state": 9}).fit(X, y)


def test_resuming_a_finished_run_gives_its_champion(tmp_path):
    # constant optimisation improves the elite's constants, not its genes: the hall of fame
    # must take the improved copy (it kept the first one, so a resumed run, whose hall of
    # fame starts from the saved population, ended with another champion)
    X, y = _problem()
    ck = tmp_path / "done.ckpt"
    kw = dict(population=20, generations=30, random_state=5, n_runs=1, compact_runs=0,
              functions="+,-,*")
    full = GEPRegressor(**kw).fit(X, y)
    GEPRegressor(checkpoint=str(ck), **kw).fit(X, y)
    resumed = GEPRegressor(checkpoint=str(ck), **kw).fit(X, y)
    assert resumed.runs_ == full.runs_


def test_checkpoint_resume_after_interruption(tmp_path):
    X, y = _problem()
    ck = tmp_path / "run.ckpt"
    # one run (no compact runs), so that ``progress`` counts its generations
    kw = dict(population=20, generations=30, random_state=4, checkpoint_every=10, n_runs=1,
              compact_runs=0)
    full = GEPRegressor(**kw).fit(X, y)

    class Stop(Exception):
        pass

    def interrupt(gen):
        if gen == 25:
            raise Stop

    with pytest.raises(Stop):
        GEPRegressor(checkpoint=str(ck), progress=interrupt, **kw).fit(X, y)
    resumed = GEPRegressor(checkpoint=str(ck), **kw).fit(X, y)
    assert resumed.best_ == full.best_
    assert [h["train_loss"] for h in resumed.history_] == [h["train_loss"] for h in full.history_]
    assert resumed.n_evaluations_ == full.n_evaluations_


def test_history_tracks_train_and_test_metrics():
    X, y = _problem()
    m = GEPRegressor(generations=15, population=20, random_state=0).fit(
        X[:30], y[:30], X_test=X[30:], y_test=y[30:])
    assert len(m.history_) == 16
    last = m.history_[-1]
    pred = m.predict(X[30:])
    # the final choice counts losses within 1e-6 standard deviations of y as equal (an exact
    # fit here), so the history's best and the chosen model agree to that
    tol = 1e-6 * np.std(y[:30])
    assert last["test_rmse"] == pytest.approx(np.sqrt(np.mean((pred - y[30:]) ** 2)), abs=tol)
    assert last["train_loss"] == pytest.approx(m.best_loss_, abs=tol)


def test_deap_selection_functions_can_be_plugged_in():
    from functools import partial

    from deap import tools

    X, y = _problem()
    sel = partial(tools.selTournament, tournsize=3)
    kw = dict(generations=10, population=16, random_state=0, selection=sel)
    a = GEPRegressor(**kw).fit(X, y)
    b = GEPRegressor(**kw).fit(X, y)
    assert a.best_ == b.best_


def test_bad_input_is_refused():
    from gepwb.data import DataError

    X, y = _problem()
    with pytest.raises(DataError, match="constant"):
        GEPRegressor(generations=2).fit(X, np.ones(len(y)))
    bad = X.copy()
    bad[0, 0] = np.nan
    with pytest.raises(DataError, match="NaN"):
        GEPRegressor(generations=2).fit(bad, y)
    with pytest.raises(DataError, match="rows"):
        GEPRegressor(generations=2).fit(X, y[:-1])
    with pytest.raises(ValueError, match="unknown function"):
        GEPRegressor(generations=2, functions="+,foo").fit(X, y)


def test_sklearn_parameter_protocol():
    m = GEPRegressor(head=10)
    assert m.get_params()["head"] == 10
    assert m.set_params(head=5) is m and m.head == 5
    assert m.clone().get_params() == m.get_params()


@pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="dask not installed")
def test_dask_backend_gives_the_same_result():
    from distributed import Client, LocalCluster

    X, y = _problem()
    kw = dict(generations=10, population=16, n_runs=2, random_state=5)
    local = GEPRegressor(n_jobs=1, **kw).fit(X, y)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address=None) as cluster, Client(cluster):
        remote = GEPRegressor(n_jobs=2, backend="dask", **kw).fit(X, y)
    assert remote.runs_ == local.runs_


def test_numpy_and_numba_backends_evolve_the_same_run():
    from gepwb.engine.evaluate import HAVE_NUMBA

    if not HAVE_NUMBA:
        pytest.skip("numba not installed")
    X, y = _problem()
    kw = dict(generations=25, population=20, random_state=8, functions="+,-,*,/")
    a = GEPRegressor(eval_backend="numpy", **kw).fit(X, y)
    b = GEPRegressor(eval_backend="numba", **kw).fit(X, y)
    # both evaluators sum left to right with the same formulas: the same run, to the bit
    assert [h["train_loss"] for h in a.history_] == [h["train_loss"] for h in b.history_]
    assert a.best_ == b.best_
    np.testing.assert_array_equal(a.predict(X), b.predict(X))


def test_on_generation_reports_every_generation_and_changes_nothing():
    X, y = _problem()
    kw = dict(generations=12, population=16, n_runs=2, random_state=2)
    calls = []
    hooked = GEPRegressor(on_generation=lambda *a: calls.append(a), **kw).fit(X, y)
    plain = GEPRegressor(**kw).fit(X, y)
    assert hooked.best_ == plain.best_ and hooked.runs_ == plain.runs_
    # the 2 runs, then the 2 compact runs (GEPRegressor's default)
    assert [(r, g) for r, g, _ in calls] == [(r, g) for r in range(4) for g in range(13)]
    best_run = [loss for r, _, loss in calls if r == hooked.best_run_]
    assert best_run == [h["train_loss"] for h in hooked.history_]
    parallel = []
    GEPRegressor(n_jobs=2, on_generation=lambda *a: parallel.append(a), **kw).fit(X, y)
    assert [(r, g) for r, g, _ in parallel] == [(k, 12) for k in range(4)]  # once per run


def test_the_loop_uses_the_toolbox_and_fills_the_hall_of_fame_each_generation(monkeypatch):
    from deap import tools

    from gepwb.engine import algorithm

    spec, cfg, data = ferreira_setup(generations=7)
    counts = {"select": 0, "vary": 0, "evaluate": 0, "hof": 0}
    real_build, real_update = algorithm.build_toolbox, tools.HallOfFame.update

    def counting_toolbox(*args, **kwargs):
        tb = real_build(*args, **kwargs)
        for name in ("select", "vary", "evaluate"):
            fn = getattr(tb, name)

            def wrapped(*a, _fn=fn, _name=name, **k):
                counts[_name] += 1
                return _fn(*a, **k)

            tb.register(name, wrapped)
        return tb

    def counting_update(self, population):
        counts["hof"] += 1
        return real_update(self, population)

    monkeypatch.setattr(algorithm, "build_toolbox", counting_toolbox)
    monkeypatch.setattr(tools.HallOfFame, "update", counting_update)
    r = run_gep(spec, cfg, data, seed=3)
    # the hall of fame: generation 0, each generation, and once more after the last one's
    # callbacks (constant optimisation may improve the best there)
    assert counts == {"select": 7, "vary": 7, "evaluate": 8, "hof": 9}
    assert r.history == [dict(row) for row in r.logbook] and len(r.history) == 8
