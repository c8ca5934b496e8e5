"""RBF NARX with OLS centre selection (thesis §8.2.5.2.2; Chen, Cowan and Grant 1991)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from baselines.rbf import RBFNARX, gaussian_design, orthogonal_least_squares
from gepwb.data import DataError
from gepwb.dynamic import divergence_bound
from gepwb.dynamic_model import evaluate
from gepwb.errors import ModelError


def dynamic_scores(model, u, y):
    """Flat one-step / free-run MSE and R (None where the free run diverged) and the flag."""
    s = evaluate(model, u, y)["scores"]
    flat = {f"{mode}_{k}": s[mode][k] for mode in s for k in ("MSE", "R")}
    return {**flat, "free_run_diverged": s["free_run"]["diverged"]}


def arx_record(n: int, seed: int, noise: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.2 u(t-2), multi-level input."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.0, 1.0, size=n // 10 + 1), 10)[:n]
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 1.5 * y[t - 1] - 0.7 * y[t - 2] + 0.5 * u[t - 1] + 0.2 * u[t - 2]
    return u, y + noise * rng.normal(size=n)


@pytest.fixture(scope="module")
def arx_fit():
    u, y = arx_record(2000, seed=1)
    t0 = time.perf_counter()
    model = RBFNARX().fit(u, y)  # thesis structure: nu = ny = 4, 10 units
    return model, u, y, time.perf_counter() - t0


def test_ols_selects_the_generating_centre_first():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(400, 3))
    candidates = x[rng.choice(400, 60, replace=False)]
    true = 37
    design = gaussian_design(x, candidates, 1.5)
    target = 2.5 * design[:, true] - 0.4
    sel, err = orthogonal_least_squares(design, target, 10)
    assert sel[0] == true
    assert err[0] == pytest.approx(1.0, abs=1e-12)
    assert len(sel) == 1  # target fully explained: selection stops


def test_ols_finds_a_sparse_combination_and_its_err_sum_is_the_explained_variance():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(500, 2))
    design = gaussian_design(x, x[:80], 0.3)  # narrow units: weakly correlated columns
    d = 1.0 * design[:, 5] - 2.0 * design[:, 40] + 0.7 * design[:, 66] + 0.3
    sel, err = orthogonal_least_squares(design, d + 1e-9 * rng.normal(size=500), 3)
    assert set(sel) == {5, 40, 66}
    noisy = d + 0.05 * rng.normal(size=500)
    sel, err = orthogonal_least_squares(design, noisy, 6)
    # Chen et al.: sum of the error-reduction ratios = 1 - SSE/SST of the LS fit on the selection
    a = np.column_stack([np.ones(500), design[:, sel]])
    resid = noisy - a @ np.linalg.lstsq(a, noisy, rcond=None)[0]
    sst = np.sum((noisy - noisy.mean()) ** 2)
    assert sum(err) == pytest.approx(1.0 - resid @ resid / sst, rel=1e-9)
    assert all(e1 >= 0 for e1 in err)


def test_rbf_on_known_arx_system_beats_mean_predictor_clearly(arx_fit):
    model, _, _, seconds = arx_fit
    uv, yv = arx_record(1000, seed=4)
    s = dynamic_scores(model, uv, yv)
    naive = np.var(yv[model.max_lag_:])  # MSE of predicting the mean
    assert not s["free_run_diverged"]
    assert s["free_run_MSE"] < 0.1 * naive
    assert s["one_step_MSE"] < 0.02 * naive
    assert s["free_run_R"] > 0.97 and s["one_step_R"] > 0.99
    assert seconds < 60.0


def test_centres_are_training_regressors_and_width_about_twice_their_spacing(arx_fit):
    model, u, y, _ = arx_fit
    p = json.loads(json.dumps(model.parameters_dict()))
    rows = p["centre_rows"]
    # the regressor [y(t-1..4), u(t-1..4)] at each chosen row t, built here by hand
    manual = np.array([[y[t - i] for i in range(1, 5)] + [u[t - j] for j in range(1, 5)]
                       for t in rows])
    np.testing.assert_allclose(np.asarray(p["centres"]), manual, rtol=1e-12, atol=1e-12)
    lagged = np.column_stack([y[4 - i:-i] for i in range(1, 5)]
                             + [u[4 - j:-j] for j in range(1, 5)])
    np.testing.assert_allclose(p["scaler_mean"], lagged.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(p["scaler_scale"], lagged.std(axis=0), atol=1e-12)
    c = np.asarray(p["centres_standardised"])
    dist = np.sqrt(((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=2))
    np.fill_diagonal(dist, np.inf)
    ratio = p["width_standardised"] / dist.min(axis=1).mean()
    assert 1.5 <= ratio <= 2.7
    assert len(rows) == 10 and len(set(rows)) == 10


def test_parameters_reproduce_the_network_output(arx_fit):
    model, _, _, _ = arx_fit
    p = model.parameters_dict()
    uv, yv = arx_record(200, seed=5)
    x = np.column_stack([yv[4 - i:-i] for i in range(1, 5)] + [uv[4 - j:-j] for j in range(1, 5)])
    xs = (x - np.asarray(p["scaler_mean"])) / np.asarray(p["scaler_scale"])
    c = np.asarray(p["centres_standardised"])
    sq = ((xs[:, None, :] - c[None, :, :]) ** 2).sum(axis=2)
    out = p["bias"] + np.exp(-sq / p["width_standardised"] ** 2) @ np.asarray(p["weights"])
    np.testing.assert_allclose(model.predict(uv, yv)[4:], out, rtol=1e-12, atol=1e-12)


def test_output_weights_are_the_least_squares_solution(arx_fit):
    model, u, y, _ = arx_fit
    resid = y[4:] - model.predict(u, y)[4:]
    x = np.column_stack([y[4 - i:-i] for i in range(1, 5)] + [u[4 - j:-j] for j in range(1, 5)])
    xs = (x - model.scaler_mean_) / model.scaler_scale_
    design = np.column_stack([np.ones(resid.size),
                              gaussian_design(xs, model.centres_, model.width_)])
    # normal equations: the residual is orthogonal to every column of the design
    assert np.max(np.abs(design.T @ resid)) < 1e-8 * np.linalg.norm(resid) * np.sqrt(resid.size)


def test_diverging_free_run_gives_nan_not_a_silent_number():
    u, y = arx_record(300, seed=6)
    model = RBFNARX(na=2, nb=2, hidden=4).fit(u, y)
    # a Gaussian net's output is bounded by |bias| + sum |w|; blow the weights up to cross the
    # divergence bound and check that the free run stops with NaN instead of a number
    model.weights_ = model.weights_ * 1e7
    sim = model.simulate(u, y)
    bad = np.flatnonzero(np.isnan(sim))
    assert bad.size > 0 and np.all(np.isnan(sim[bad[0]:]))
    assert np.all(np.abs(sim[:bad[0]]) <= divergence_bound(y))


def test_same_seed_same_model_and_bad_input():
    u, y = arx_record(400, seed=7)
    m1 = RBFNARX(na=2, nb=2, hidden=5, random_state=3).fit(u, y)
    m2 = RBFNARX(na=2, nb=2, hidden=5, random_state=3).fit(u, y)
    assert m1.parameters_dict() == m2.parameters_dict()
    assert m1.max_lag_ == 2 and not hasattr(m1.clone(), "weights_")
    with pytest.raises(ModelError, match="not fitted"):
        RBFNARX().simulate(u, y)
    with pytest.raises(DataError, match="width_factor"):
        RBFNARX(width_factor=0).fit(u, y)
    with pytest.raises(DataError, match="hidden"):
        RBFNARX(hidden=0).fit(u, y)
    bad = u.copy()
    bad[3] = np.inf
    with pytest.raises(DataError, match="non-finite"):
        RBFNARX().fit(bad, y)
    with pytest.raises(DataError, match="too short"):
        m1.simulate(u[:2], y)
    with pytest.raises(ModelError, match="no usable centre"):
        RBFNARX(na=1, nb=1).fit(u, np.full_like(u, 3.0))


def test_structure_sweep_rows():
    u, y = arx_record(500, seed=8)
    uv, yv = arx_record(300, seed=9)
    grid = [{"na": m, "nb": m, "hidden": h} for m in (2, 3) for h in (3, 6)]
    rows = RBFNARX.sweep(u, y, uv, yv, grid=grid)
    assert [(r["na"], r["nb"], r["hidden"]) for r in rows] == [
        (2, 2, 3), (2, 2, 6), (3, 3, 3), (3, 3, 6)]
    for r in rows:
        assert r["n_centres"] <= r["hidden"]
        keys = {"train_one_step_R", "validation_free_run_MSE", "validation_free_run_diverged"}
        assert keys <= r.keys()
    # more units, same orders: the training one-step error falls (OLS adds terms)
    assert rows[1]["train_one_step_MSE"] < rows[0]["train_one_step_MSE"]


def test_rig_prbs_fit_validates_on_square_wave():
    from pathlib import Path

    from gepwb.data import read_csv

    root = Path(__file__).resolve().parents[1] / "datasets"
    if not (root / "prbs_2000.csv").exists() or not (root / "square_wave.csv").exists():
        pytest.skip("rig records datasets/prbs_2000.csv, square_wave.csv not generated")
    cols = ["throttle_pct", "torque_nm"]
    tr = read_csv(root / "prbs_2000.csv", require=cols)
    va = read_csv(root / "square_wave.csv", require=cols)
    model = RBFNARX().fit(tr.column("throttle_pct"), tr.column("torque_nm"))
    uv, yv = va.column("throttle_pct"), va.column("torque_nm")
    s = dynamic_scores(model, uv, yv)
    # one-step at least the thesis's RBF test R 0.97727 (Table 8.13); the free run, which the
    # table does not separate, must stay bounded and beat predicting the mean (a pure Gaussian
    # net of 10 units, without a linear term, drifts in free run on this two-level record)
    assert s["one_step_R"] > 0.97727
    assert not s["free_run_diverged"]
    assert s["free_run_MSE"] < 0.75 * np.var(yv[model.max_lag_:])
