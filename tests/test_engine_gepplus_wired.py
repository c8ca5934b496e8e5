"""GEP+ wired into GEPRegressor.fit and ``gepwb evolve``: the final formula never blows up
inside the envelope, pareto.csv is a non-dominated front that holds the chosen model, and
envelope.json records the box and the verdict."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gepwb import GEPRegressor
from gepwb.engine.pareto import non_dominated_mask, read_pareto_csv, select_nsga2

ROOT = Path(__file__).resolve().parents[1]
STEADY = ROOT / "datasets" / "steady_state_81.csv"
# the real engine map bundled in datasets/maps (NREL ADVISOR, see datasets/README.md)
SATURN = ROOT / "datasets" / "maps" / "saturn_1p9l_fuel_map.csv"
FUNCTIONS = "+,-,*,/,sqrt,exp,ln,sq"
RIG_FEATURES = ["spark_advance_deg", "throttle_pct", "speed_rpm"]


def _table(path: Path, target: str, features: list[str]) -> tuple[np.ndarray, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True)
    return np.column_stack([data[f] for f in features]), np.asarray(data[target], dtype=float)


def _problems() -> list[tuple[str, np.ndarray, np.ndarray, list[str]]]:
    out = []
    for target in ("torque_nm", "bsfc_g_per_kwh"):
        X, y = _table(STEADY, target, RIG_FEATURES)
        out.append((target, X, y, RIG_FEATURES))
    if SATURN.exists():
        feats = ["speed_rpm", "torque_nm"]
        X, y = _table(SATURN, "fuel_g_per_s", feats)
        out.append(("saturn fuel", X, y, feats))
    return out


def _blows_up(model: GEPRegressor, X: np.ndarray, y: np.ndarray, seed: int) -> float:
    """Fraction of 20,000 uniform points of the training box where the formula is not finite
    or leaves [min(y) - range(y), max(y) + range(y)] (an independent check: plain uniform
    sampling, not the envelope module's Sobol' points)."""
    rng = np.random.default_rng(1000 + seed)
    lo, hi = X.min(axis=0), X.max(axis=0)
    pts = lo + rng.random((20_000, X.shape[1])) * (hi - lo)
    with np.errstate(all="ignore"):
        vals = model.predict(pts)
    r = np.ptp(y)
    bad = ~np.isfinite(vals) | (vals < y.min() - r) | (vals > y.max() + r)
    return float(bad.mean())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_final_formula_never_blows_up_inside_the_box(seed):
    for name, X, y, feats in _problems():
        model = GEPRegressor(generations=300, functions=FUNCTIONS, random_state=seed)
        model.fit(X, y, feature_names=feats)
        assert _blows_up(model, X, y, seed) == 0.0, (name, seed, str(model.sympy(exact=False)))
        assert model.envelope_.ok and model.envelope_.verdict in ("certified", "sampled")
        front = model.pareto_
        assert len(front) >= 3
        assert sum(r["chosen"] for r in front) == 1
        chosen = next(r for r in front if r["chosen"])
        assert chosen["formula"] == model.best_
        comp = np.array([r["complexity"] for r in front])
        loss = np.array([r["train_loss"] for r in front])
        assert non_dominated_mask(comp, loss).all()
        # the choice: simplest within 2 % of the best loss on every training row (evolution
        # rows and validation carve-out pooled), computed here independently (RMSE on X, y)
        pooled = np.array([np.sqrt(np.mean((r["formula"].evaluate(X) - y) ** 2)) for r in front])
        ok = pooled <= pooled.min() * 1.02
        assert ok[front.index(chosen)] or model.notes_
        assert chosen["complexity"] == comp[ok].min() or model.notes_


def test_a_blow_up_never_wins_even_without_the_gate():
    """With the interval gate off in evolution ("final"), the runs' raw champions can blow up
    between the grid points; the final model never does."""
    X, y = _table(STEADY, "bsfc_g_per_kwh", RIG_FEATURES)
    for seed in range(3):
        raw = GEPRegressor(generations=300, functions=FUNCTIONS, random_state=seed,
                           envelope="off", select_final="best").fit(X, y, RIG_FEATURES)
        kept = GEPRegressor(generations=300, functions=FUNCTIONS, random_state=seed,
                            select_final="best").fit(X, y, RIG_FEATURES)
        assert _blows_up(kept, X, y, seed) == 0.0
        if _blows_up(raw, X, y, seed) > 0:  # the checks replaced a champion that blows up
            # (the archive admits only models that pass; the final check then confirms)
            assert kept.best_ != raw.best_ and kept.envelope_.ok


@pytest.mark.parametrize("linker", ["add", "weighted"])
def test_the_gate_certifies_the_final_formula(linker):
    X, y = _table(STEADY, "torque_nm", RIG_FEATURES)
    model = GEPRegressor(generations=150, functions=FUNCTIONS, random_state=4, linker=linker,
                         envelope="gate").fit(X, y, RIG_FEATURES)
    assert _blows_up(model, X, y, 4) == 0.0
    # under the gate every archived model has a finite interval bound, for add inside the
    # band too (a weighted sum's loose bound leaves the band to the sampled check)
    from gepwb.engine.envelope import formula_interval, inside_band, target_band

    lo, hi = X.min(axis=0), X.max(axis=0)
    band = target_band(y) if linker == "add" else (-np.inf, np.inf)
    for row in model.pareto_:
        b = formula_interval(row["formula"], lo, hi)["bounds"]
        assert inside_band(b[0], b[1], band)  # the carve-out's band is inside


def test_same_seed_same_model_and_runs_and_threads_agree():
    X, y = _table(STEADY, "torque_nm", RIG_FEATURES)
    kw = dict(generations=60, population=30, functions=FUNCTIONS, random_state=7, n_runs=2)
    a = GEPRegressor(n_jobs=1, **kw).fit(X, y, RIG_FEATURES)
    b = GEPRegressor(n_jobs=2, backend="threading", **kw).fit(X, y, RIG_FEATURES)
    assert a.best_ == b.best_ and a.runs_ == b.runs_
    assert [r["formula"] for r in a.pareto_] == [r["formula"] for r in b.pareto_]


def test_too_few_rows_skip_the_carve_out_with_a_note():
    rng = np.random.default_rng(0)
    X = rng.uniform(1, 2, (12, 1))
    model = GEPRegressor(generations=20, random_state=0).fit(X, 3 * X[:, 0] + 1)
    assert any("no validation carve-out" in n for n in model.notes_)
    assert all(np.isnan(r["validation_loss"]) for r in model.pareto_)


def test_user_bounds_are_the_envelope_and_bad_ones_are_refused():
    from gepwb.data import DataError

    X, y = _table(STEADY, "torque_nm", RIG_FEATURES)
    bounds = "spark_advance_deg=0:12,throttle_pct=40:100,speed_rpm=1500:3500"
    model = GEPRegressor(generations=40, random_state=0, bounds=bounds).fit(X, y, RIG_FEATURES)
    assert model.envelope_.lower == (0.0, 40.0, 1500.0)
    with pytest.raises(DataError, match="bounds"):
        GEPRegressor(generations=5, bounds="speed_rpm=1:2").fit(X, y, RIG_FEATURES)


def test_nsga2_selection_runs_and_keeps_the_front_wide():
    X, y = _table(STEADY, "torque_nm", RIG_FEATURES)
    model = GEPRegressor(generations=80, random_state=3, selection="nsga2",
                         functions=FUNCTIONS).fit(X, y, RIG_FEATURES)
    assert len(model.pareto_) >= 3 and np.isfinite(model.best_loss_)
    # the ranking it uses is DEAP's selNSGA2: the k = 1 pick is on the first front
    loss, comp = np.array([3.0, 1.0, 2.0, 0.5]), np.array([1, 5, 2, 9])
    assert select_nsga2(loss, comp, 1)[0] in (0, 1, 2, 3)


def test_evolve_run_folder_has_pareto_and_envelope(tmp_path):
    from gepwb.workflows.evolve import evolve_steady

    res = evolve_steady(data=STEADY, target="bsfc_g_per_kwh", features=RIG_FEATURES,
                        out=tmp_path / "run", test_frac=0.2, split_seed=1,
                        engine=dict(generations=200, functions=FUNCTIONS, random_state=1))
    rows = read_pareto_csv(res.folder / "pareto.csv")
    header = (res.folder / "pareto.csv").read_text().splitlines()[0]
    assert header == "complexity,train_loss,validation_loss,formula,chosen"
    assert len(rows) >= 3 and sum(r["chosen"] for r in rows) == 1
    comp = np.array([r["complexity"] for r in rows])
    loss = np.array([r["train_loss"] for r in rows])
    assert non_dominated_mask(comp, loss).all()
    chosen = next(r for r in rows if r["chosen"])
    assert chosen["formula"] == (res.folder / "formula.txt").read_text().strip()
    model_rows = res.model.pareto_
    assert [float(r["train_loss"]) for r in model_rows] == [r["train_loss"] for r in rows]
    env = json.loads((res.folder / "envelope.json").read_text())
    X = res.X[res.train_idx]
    assert env["box"] == {f: [float(X[:, i].min()), float(X[:, i].max())]
                          for i, f in enumerate(RIG_FEATURES)}
    assert env["verdict"] in ("certified", "sampled")
    lo, hi = env["output_bounds"]
    band = env["target_band"]
    assert band[0] <= lo <= hi <= band[1]
    if env["certified"]:  # interval bounds hold every value in the box, the data's too
        assert env["method"] == "interval"
        inner = res.model.predict(X)
        assert lo <= inner.min() and inner.max() <= hi
    else:  # the extremes of the dense sample
        assert env["method"] == "sampling" and env["n_samples"] > 20_000
