"""Pareto archive, NSGA-II selection, final choice and pareto.csv, checked against DEAP."""

from __future__ import annotations

import numpy as np
import pytest
from deap import base, tools

from gepwb.engine.evaluate import expressed_lengths
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import decode
from gepwb.engine.pareto import (
    carve_validation,
    choose_model,
    empty_archive,
    final_choice,
    formula_complexity,
    knee_choice,
    knee_figures,
    non_dominated_mask,
    optimism_rate,
    population_complexity,
    read_pareto_csv,
    resample_indices,
    select_nsga2,
    update_archive,
    write_pareto_csv,
)


class _Fit(base.Fitness):
    weights = (-1.0, -1.0)


class _Ind(list):
    def __init__(self, values):
        super().__init__(values)
        self.fitness = _Fit(values)


def _deap_first_front(c, f) -> set[int]:
    pop = [_Ind((float(a), float(b))) for a, b in zip(c, f, strict=True)]
    for i, ind in enumerate(pop):
        ind.i = i
    front = tools.sortNondominated(pop, len(pop), first_front_only=True)[0]
    return {ind.i for ind in front}


@pytest.mark.parametrize("seed", range(20))
def test_non_dominated_matches_deap_sort(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    # integer complexities and rounded losses: many ties, as in real populations
    c = rng.integers(1, 12, size=n)
    f = np.round(rng.exponential(size=n), int(rng.integers(0, 3)))
    mask = non_dominated_mask(c, f)
    assert set(np.flatnonzero(mask)) == _deap_first_front(c, f)


def test_non_finite_loss_is_never_non_dominated():
    c = np.array([1, 2, 3, 4, 5])
    f = np.array([np.nan, np.inf, 0.5, -np.inf, 0.1])
    assert non_dominated_mask(c, f).tolist() == [False, False, True, False, True]
    assert not non_dominated_mask([1, 2], [np.nan, np.inf]).any()


def test_archive_stays_the_non_dominated_set_of_everything_seen():
    rng = np.random.default_rng(3)
    arch = empty_archive()
    all_c, all_f = [], []
    for gen in range(15):
        c = rng.integers(1, 20, size=30)
        f = rng.exponential(size=30) + 1.0 / c
        f[rng.random(30) < 0.1] = np.nan
        items = [(gen, i) for i in range(30)]
        arch = update_archive(arch, c, f, items)
        all_c.extend(c)
        all_f.extend(f)
        mask = non_dominated_mask(np.array(all_c), np.array(all_f))
        expected = {(int(a), float(b)) for a, b in zip(np.array(all_c)[mask],
                                                          np.array(all_f)[mask], strict=True)}
        got = zip(arch.complexity, arch.loss, strict=True)
        assert {(int(a), float(b)) for a, b in got} == expected
        assert np.all(np.diff(arch.complexity) > 0)  # one per complexity, sorted
        assert np.all(np.diff(arch.loss) < 0)
        assert all(it[0] <= gen for it in arch.items)


def test_archive_keeps_the_first_of_equal_points():
    arch = update_archive(empty_archive(), [3, 3], [0.5, 0.5], ["a", "b"])
    arch = update_archive(arch, [3], [0.5], ["c"])
    assert arch.items == ("a",)


@pytest.mark.parametrize("seed", range(10))
def test_select_nsga2_matches_deap(seed):
    rng = np.random.default_rng(100 + seed)
    n = 40
    loss = rng.exponential(size=n)
    comp = rng.integers(1, 15, size=n).astype(float)
    k = int(rng.integers(1, n))
    pop = [_Ind((float(a), float(b))) for a, b in zip(loss, comp, strict=True)]
    for i, ind in enumerate(pop):
        ind.i = i
    expected = [ind.i for ind in tools.selNSGA2(pop, k)]
    assert select_nsga2(loss, comp, k).tolist() == expected


def test_select_nsga2_puts_non_finite_last():
    loss = np.array([np.nan, 1.0, 2.0, np.inf])
    comp = np.array([1.0, 5.0, 3.0, 1.0])
    assert set(select_nsga2(loss, comp, 2).tolist()) == {1, 2}


def test_choose_model_is_the_simplest_within_tolerance():
    comp = np.array([1, 3, 5, 9, 12])
    val = np.array([2.0, 1.05, 1.015, 1.0, np.nan])
    assert choose_model(comp, val, tolerance=0.02) == 2
    assert choose_model(comp, val, tolerance=0.1) == 1
    assert choose_model(comp, val, tolerance=0.0) == 3
    assert choose_model(comp, val, tolerance=0.0, absolute=1.0) == 0
    with pytest.raises(ValueError):
        choose_model([1, 2], [np.nan, np.inf])


def test_complexity_counts_expressed_nodes():
    spec = GenomeSpec.build(head=3, n_genes=2, feature_names=["a", "b"], functions="+,*,sqrt")
    # symbols: 0 add, 1 mul, 2 sqrt, 3 a, 4 b; gene 1: add(a, mul(b, a)) -> 5 nodes; gene 2: b
    g1 = [0, 3, 1, 4, 3, 3, 3]
    g2 = [4, 0, 1, 3, 3, 3, 3]
    genes = np.array([g1, g2])
    f = decode(spec, genes, np.zeros((2, 0)), "add")
    assert formula_complexity(f) == 5 + 1 + 1
    orf = expressed_lengths(spec, genes[None, :, : spec.coding_length])
    assert population_complexity(orf).tolist() == [7]


def test_pareto_csv_round_trips(tmp_path):
    train = [0.1 + 1e-17, 1 / 3, np.pi]
    val = [0.2, float("nan"), 2.0 / 7.0]
    formulas = ["Piecewise((x/y, Abs(y) > 1.0e-10), (1, True))", "x + 1", "x*y"]
    path = write_pareto_csv(tmp_path / "pareto.csv", [3, 5, 9], train, val, formulas, 1)
    text = path.read_text()
    assert text.splitlines()[0] == "complexity,train_loss,validation_loss,formula,chosen"
    rows = read_pareto_csv(path)
    assert [r["formula"] for r in rows] == formulas
    assert [r["train_loss"] for r in rows] == [float(t) for t in train]
    assert rows[0]["validation_loss"] == 0.2 and np.isnan(rows[1]["validation_loss"])
    assert [r["chosen"] for r in rows] == [0, 1, 0]
    with pytest.raises(ValueError):
        write_pareto_csv(tmp_path / "bad.csv", [1], [1.0], [1.0], ["x"], 3)
    assert not (tmp_path / "bad.csv").exists()


def test_validation_carve_out_and_final_choice():
    train, val, note = carve_validation(63, 0.2, seed=5)
    assert note == "" and val.size == 13 and train.size == 50
    assert np.array_equal(np.sort(np.concatenate([train, val])), np.arange(63))
    again = carve_validation(63, 0.2, seed=5)
    assert np.array_equal(again[1], val)
    train, val, note = carve_validation(20, 0.2)
    assert val.size == 0 and train.size == 20 and "no validation carve-out" in note
    with pytest.raises(ValueError):
        carve_validation(100, 0.0)
    comp, tr = np.array([1, 4, 9]), np.array([3.0, 1.0, 0.5])
    assert final_choice(comp, tr, None) == 2
    assert final_choice(comp, tr, np.array([np.nan] * 3)) == 2
    assert final_choice(comp, tr, np.array([1.2, 1.0, 1.01])) == 1


# ----------------------------------------------------------------------------- in the GEP loop


def _run_loop(seed: int, generations: int, gate: bool, lm: bool):
    """The engine's own loop (build_toolbox, start, gep_loop) with the adapters plugged in."""
    from deap import tools as dtools

    from gepwb.engine import algorithm as alg
    from gepwb.engine.constant_opt import ConstantOptConfig, LamarckianStep
    from gepwb.engine.envelope import box_from_data, gated_evaluator
    from gepwb.engine.pareto import ParetoRecorder

    rng = np.random.default_rng(0)
    X = rng.uniform([0.0, 0.0], [2.0, 2.0], size=(63, 2))
    y = 2.5 * X[:, 0] ** 2 / (X[:, 1] + 0.5) + 1.0
    spec = GenomeSpec.build(head=6, n_genes=3, feature_names=["a", "b"],
                            functions="+,-,*,/", n_constants=5)
    config = alg.GEPConfig(population=40, generations=generations)
    data = alg.Data(np.ascontiguousarray(X.T), y)
    tb = alg.build_toolbox(spec, config, data)
    lo, hi = box_from_data(X)
    if gate:
        tb.register("evaluate", gated_evaluator(tb.evaluate, spec, "add", lo, hi))
    state, _ = alg.start(spec, config, tb, seed, "")
    hof, logbook = dtools.HallOfFame(1, similar=np.array_equal), dtools.Logbook()
    record = alg.recorder(alg.tracker(spec, config, data))
    alg.update_hall_of_fame(hof, state)
    pareto = ParetoRecorder(spec)
    pareto(state)
    callbacks = [pareto]
    step = None
    if lm:
        step = LamarckianStep(spec, ConstantOptConfig(n_best=2, every=5, max_iterations=5),
                              data.XT, y, "add", tb.evaluate)
        callbacks.insert(0, step)
    state = alg.gep_loop(state, tb, generations, hof, logbook, record, callbacks,
                         lambda s: False)
    state.extra["loop_evals"] = sum(row["nevals"] for row in logbook)
    return spec, state, hof, pareto.archive, step, (lo, hi)


def test_archive_gate_and_lamarckian_step_in_the_engine_loop():
    from gepwb.engine.envelope import formula_interval

    spec, state, hof, archive, step, (lo, hi) = _run_loop(3, 60, gate=True, lm=True)
    # the archive: several models, non-dominated, strictly simpler-is-worse, all finite
    assert len(archive) >= 3
    assert non_dominated_mask(archive.complexity, archive.loss).all()
    assert np.all(np.diff(archive.complexity) > 0) and np.all(np.diff(archive.loss) < 0)
    # it holds the final population's best loss (or better) at the far end
    assert archive.loss[-1] <= float(np.min(state.pop.loss))
    # every archived model (each passed the gate) is bounded over the box
    for genes, consts, a, b in archive.items:
        f = decode(spec, genes, consts, "add", a, b)
        assert np.all(np.isfinite(formula_interval(f, lo, hi)["bounds"]))
    # LM's evaluations are counted on top of the loop's own (initial population + nevals)
    assert step.n_evaluations > 0
    assert state.n_evals == 40 + state.extra["loop_evals"] + step.n_evaluations


def test_loop_adapters_are_deterministic():
    a = _run_loop(5, 25, gate=True, lm=True)
    b = _run_loop(5, 25, gate=True, lm=True)
    assert np.array_equal(a[1].pop.genes, b[1].pop.genes)
    assert np.array_equal(a[1].pop.consts, b[1].pop.consts)
    assert a[3].loss.tolist() == b[3].loss.tolist()


def test_pareto_csv_from_an_archive_of_the_engine_loop(tmp_path):
    """Archive -> validation losses -> final choice -> pareto.csv: non-dominated in (complexity,
    train loss), several models, exactly one chosen, formulas in formula.txt's SymPy form."""
    from gepwb.export import parse_sympy_string, to_sympy_string

    spec, state, _, archive, _, _ = _run_loop(7, 40, gate=True, lm=False)
    rng = np.random.default_rng(1)
    Xv = rng.uniform([0.0, 0.0], [2.0, 2.0], size=(20, 2))
    yv = 2.5 * Xv[:, 0] ** 2 / (Xv[:, 1] + 0.5) + 1.0
    formulas = [decode(spec, g, c, "add", a, b) for g, c, a, b in archive.items]
    val = np.array([np.sqrt(np.mean((f.evaluate(Xv) - yv) ** 2)) for f in formulas])
    chosen = final_choice(archive.complexity, archive.loss, val)
    texts = [to_sympy_string(f) for f in formulas]
    path = write_pareto_csv(tmp_path / "pareto.csv", archive.complexity, archive.loss, val,
                            texts, chosen)
    rows = read_pareto_csv(path)
    assert len(rows) >= 3 and sum(r["chosen"] for r in rows) == 1
    comp = np.array([r["complexity"] for r in rows])
    train = np.array([r["train_loss"] for r in rows])
    assert non_dominated_mask(comp, train).all()
    assert [r["train_loss"] for r in rows] == archive.loss.tolist()
    picked = rows[chosen]
    assert picked["validation_loss"] <= np.nanmin(val) * 1.02
    assert all(r["complexity"] >= picked["complexity"] for r in rows
               if r["validation_loss"] <= np.nanmin(val) * 1.02)
    expr = parse_sympy_string(picked["formula"], spec.feature_names)
    assert expr.free_symbols  # a formula of the features, parsable back


# ----------------------------------------------------------------------------- the knee


def test_knee_is_the_minimum_of_fitted_error_plus_the_carve_outs_price_of_a_node():
    comp = np.array([2, 5, 10, 20])
    fit = np.array([4.0, 1.0, 0.4, 0.1])
    val = fit + 0.1 * comp  # every node costs exactly 0.1 on the carve-out
    assert optimism_rate(comp, fit, val) == pytest.approx(0.1)
    # expected unseen error 4.2, 1.5, 1.4, 2.1: the minimum at 10 nodes
    same = np.tile(val, (50, 1))
    assert knee_choice(comp, fit, val, same) == 2
    # resamples on which the price is 0.1 -/+ 0.02: the minimum's spread is 0.02 * 10 = 0.2,
    # so 1.5 <= 1.4 + 0.2 is within it and the simpler 5-node model is taken
    lam = 0.1 + np.where(np.arange(50) % 2 == 0, 0.02, -0.02)
    boot = fit[None, :] + lam[:, None] * comp[None, :]
    assert knee_choice(comp, fit, val, boot, spread=1.0) == 1
    assert knee_choice(comp, fit, val, boot, spread=0.0) == 2
    figures = knee_figures(comp, fit, val, boot, spread=1.0)
    assert figures["price"] == pytest.approx(0.1)
    assert figures["expected"] == pytest.approx(1.4)
    assert figures["tolerance"] == pytest.approx(0.2)
    with pytest.raises(ValueError):
        knee_choice([1, 2], [np.nan, np.inf], [1.0, 1.0], np.ones((3, 2)))


def test_knee_keeps_an_exact_small_formula_on_noise_free_data():
    comp = np.array([3, 7, 40])
    fit = np.array([1.0, 1e-20, 1e-24])
    val = np.array([1.1, 1e-20, 1e-24])  # exact from 7 nodes on; more is only rounding
    assert knee_choice(comp, fit, val, np.tile(val, (20, 1)), absolute=1e-12) == 1
    # a carve-out easier than the fitted rows prices nodes at 0, never below
    assert optimism_rate(comp, fit, fit - 0.01) == 0.0


def test_knee_finds_the_true_degree_of_a_noisy_polynomial():
    """Least-squares polynomials of degree 0..8 as the archive (complexity 2 d + 1) of
    y = 1 + 2 x + 3 x^2 + noise: the knee on a carve-out is the true degree 2."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, 60)
    y = 1 + 2 * x + 3 * x**2 + rng.normal(0, 0.3, x.size)
    fit_rows, val_rows, _ = carve_validation(x.size, 0.25, seed=0)
    degrees = np.arange(9)
    coefs = [np.polynomial.polynomial.polyfit(x[fit_rows], y[fit_rows], d) for d in degrees]
    pv = np.array([np.polynomial.polynomial.polyval(x[val_rows], c) for c in coefs])
    pf = np.array([np.polynomial.polynomial.polyval(x[fit_rows], c) for c in coefs])
    yv = y[val_rows]
    fit = np.mean((pf - y[fit_rows]) ** 2, axis=1)
    val = np.mean((pv - yv) ** 2, axis=1)
    boot = np.array([np.mean((pv[:, r] - yv[r]) ** 2, axis=1)
                     for r in resample_indices(yv.size)])
    assert degrees[knee_choice(2 * degrees + 1, fit, val, boot)] == 2


def test_resampled_mse_is_the_mean_squared_error_of_each_resample():
    from gepwb.engine.guards import resampled_mse

    rng = np.random.default_rng(5)
    pred, y = rng.normal(size=13), rng.normal(size=13)
    draws = resample_indices(13, resamples=50, seed=2)
    expected = np.array([np.mean((pred[d] - y[d]) ** 2) for d in draws])
    np.testing.assert_allclose(resampled_mse(pred, y, draws), expected, rtol=1e-12)
    assert np.array_equal(resample_indices(13, resamples=50, seed=2), draws)  # repeatable
    pred[3] = np.nan
    assert np.all(np.isinf(resampled_mse(pred, y, draws)))
