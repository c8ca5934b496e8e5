"""The steady-state ANN of thesis §8.2.1, its closed-form export and its CLI."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import sympy

from baselines import ann_export
from baselines.ann import SteadyANN, round_up_leading
from gepwb.cli.main import main
from gepwb.data import write_csv
from gepwb.errors import GepwbError, ModelError

FEATURES = ["spark_advance_deg", "throttle_pct", "speed_rpm"]


def thesis_grid() -> np.ndarray:
    """The 81 test points of §7.3: SA {0,5,10} x TP {50,75,100} x N 1500..3500 step 250."""
    sa, tp, n = np.meshgrid([0, 5, 10], [50, 75, 100], np.arange(1500, 3501, 250), indexing="ij")
    return np.column_stack([sa.ravel(), tp.ravel(), n.ravel()]).astype(float)


def engine_like(X: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth torque / BSFC surface of roughly the thesis's ranges, with 0.3 % noise."""
    sa, tp, n = X.T
    k = n / 1000.0
    rng = np.random.default_rng(seed)
    torque = (40 + 45 * (1 - np.exp(-(tp - 30) / 25))) * (1 - 0.04 * (k - 3) ** 2)
    torque *= (1 + 0.01 * sa - 0.0006 * sa**2) * (1 + rng.normal(0, 0.003, len(n)))
    bsfc = (200 + 9000 / torque + 20 * (k - 2.5) ** 2) * (1 + rng.normal(0, 0.003, len(n)))
    return torque, bsfc


def small_net(**kw) -> SteadyANN:
    args = dict(hidden=4, n_restarts=2, max_nfev=400, random_state=3)
    args.update(kw)
    return SteadyANN(**args)


# ----------------------------------------------------------------------------- the network


@pytest.mark.parametrize("decay", [0.0, 1e-3])
def test_jacobian_is_exact(decay):
    rng = np.random.default_rng(0)
    n, h, m = 3, 5, 12
    Xn = rng.uniform(0, 1, (m, n))
    t = rng.uniform(0.2, 0.8, m)
    w = rng.normal(0, 1.5, SteadyANN.n_weights(n, h))
    J = SteadyANN.jacobian(w, Xn, t, h, decay)
    eps = 1e-6
    fd = np.empty_like(J)
    for i in range(w.size):
        dw = np.zeros_like(w)
        dw[i] = eps
        fd[:, i] = (
            SteadyANN.residuals(w + dw, Xn, t, h, decay)
            - SteadyANN.residuals(w - dw, Xn, t, h, decay)
        ) / (2 * eps)
    assert J.shape == (m + (w.size if decay else 0), w.size)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9)


def test_forward_matches_eq_5_3_and_5_5_by_hand():
    """One hidden unit, one input: y_n = logsig(w2 logsig(w1 x + b1) + b2)."""
    w = np.array([2.0, -0.5, 1.5, 0.25])  # W1, b1, W2, b2
    _, o = SteadyANN.forward(w, np.array([[0.3]]), 1)
    h = 1 / (1 + math.exp(-(2.0 * 0.3 - 0.5)))
    assert o[0] == pytest.approx(1 / (1 + math.exp(-(1.5 * h + 0.25))), rel=1e-14)


def test_learns_a_known_smooth_function():
    rng = np.random.default_rng(5)
    X = rng.uniform(0.5, 2.0, (160, 2))
    y = 3.0 + np.sin(2 * X[:, 0]) + X[:, 1] ** 2
    model = SteadyANN(hidden=8, n_restarts=2, weight_decay=0.0, random_state=1)
    assert model.fit(X[:120], y[:120]) is model and model.hidden_ == 8
    pred = model.predict(X[120:])
    assert np.corrcoef(pred, y[120:])[0, 1] > 0.9999
    assert np.sqrt(np.mean((pred - y[120:]) ** 2)) < 0.005 * np.ptp(y)
    assert model.score(X[120:], y[120:]) > 0.9998


def test_thesis_normalisation_reproduces_table_8_1_values():
    X = thesis_grid()
    torque, bsfc = engine_like(X)
    bsfc_table = 248.41 + (458.49 - 248.41) * (bsfc - bsfc.min()) / np.ptp(bsfc)
    m = small_net(hidden=2, max_nfev=20).fit(X, bsfc_table)
    np.testing.assert_array_equal(m.x_scale_, [10.0, 100.0, 3500.0])  # Table 8.1 inputs
    assert m.y_scale_ == 500.0 and m.y_shift_ == 0.0  # Table 8.1 BSFC
    assert round_up_leading(92.8) == 100.0 and round_up_leading(10.0) == 10.0


def test_table_8_1_torque_value_30_is_unreachable_by_logsig():
    X = thesis_grid()
    torque, _ = engine_like(X)
    with pytest.raises(ModelError, match="outside \\(0, 1\\)"):
        SteadyANN(scales=[10, 100, 3500, 30]).fit(X, torque)


def test_minmax_normalisation_and_same_seed_same_result():
    X = thesis_grid()
    torque, _ = engine_like(X)
    a = small_net(normalisation="minmax").fit(X, torque)
    b = small_net(normalisation="minmax").fit(X, torque)
    np.testing.assert_array_equal(a.weights_, b.weights_)
    t = (torque - a.y_shift_) / a.y_scale_
    assert t.min() == pytest.approx(0.1) and t.max() == pytest.approx(0.9)
    assert np.corrcoef(a.predict(X), torque)[0, 1] > 0.99


def test_hidden_trial_chooses_among_the_sizes():
    X = thesis_grid()
    torque, _ = engine_like(X)
    m = small_net(hidden_trial=range(2, 5), max_nfev=200).fit(X, torque)
    assert set(m.trial_scores_) == {2, 3, 4}
    finite = {h: s for h, s in m.trial_scores_.items() if math.isfinite(s)}
    assert m.hidden_ == max(finite, key=finite.get)
    assert m.W1_.shape == (m.hidden_, 3)


@pytest.mark.parametrize(
    "kw, X, y, err, match",
    [
        ({}, [[1.0], [np.nan], [2.0]], [1.0, 2.0, 3.0], GepwbError, "NaN"),
        ({}, [[1.0], [2.0]], [1.0, 2.0, 3.0], GepwbError, "rows"),
        ({"normalisation": "zscore"}, [[1.0], [2.0], [3.0]], [1, 2, 3], GepwbError, "minmax"),
        ({"weight_decay": 0.0, "hidden": 4}, [[1.0], [2.0], [3.0]], [1, 2, 3], ModelError,
         "needs at least"),
        ({}, [[1.0], [2.0], [3.0]], [-1.0, 2.0, 3.0], ModelError, "logsig"),
    ],
)  # fmt: skip
def test_bad_input_is_a_clear_error(kw, X, y, err, match):
    with pytest.raises(err, match=match):
        small_net(**kw).fit(np.array(X), np.array(y, dtype=float))


# ----------------------------------------------------------------------------- closed form


@pytest.mark.parametrize("normalisation", ["thesis", "minmax"])
def test_closed_form_reproduces_predictions(normalisation):
    X = thesis_grid()
    torque, _ = engine_like(X)
    m = small_net(hidden=6, normalisation=normalisation).fit(X, torque)
    X_new = np.random.default_rng(9).uniform([0, 50, 1500], [10, 100, 3500], (200, 3))
    want = m.predict(X_new)
    kwargs = {f: X_new[:, i] for i, f in enumerate(FEATURES)}

    source = ann_export.to_python(m, FEATURES, target="torque_nm")
    assert "import numpy as np" in source and "sympy" not in source and "scipy" not in source
    got = ann_export.load_python(source)(**kwargs)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=0)

    expr = ann_export.sympy_expr(m, FEATURES)
    assert {s.name for s in expr.free_symbols} == set(FEATURES)
    f = sympy.lambdify([sympy.Symbol(n) for n in FEATURES], expr, "numpy")
    np.testing.assert_allclose(f(*X_new.T), want, rtol=1e-9, atol=0)

    parsed = sympy.sympify(ann_export.to_text(m, FEATURES))
    g = sympy.lambdify([sympy.Symbol(n) for n in FEATURES], parsed, "numpy")
    np.testing.assert_allclose(g(*X_new.T), want, rtol=1e-9, atol=0)

    tex = ann_export.latex(m, FEATURES, target="torque_nm")
    assert tex.count("U_{") == 2 * 6 and "\\mathit{speed\\_rpm}" in tex


def test_export_rejects_bad_feature_names():
    X = thesis_grid()
    torque, _ = engine_like(X)
    m = small_net(hidden=2, max_nfev=20).fit(X, torque)
    with pytest.raises(GepwbError, match="identifier"):
        ann_export.to_python(m, ["a", "b", "lambda"])
    with pytest.raises(GepwbError, match="feature names"):
        ann_export.to_python(m, ["a", "b"])


def test_thesis_printed_torque_formula_cannot_reach_the_data():
    """§8.2.1.3 prints T = 30 logsig(W): below 30 Nm, yet Table 8.1 gives 40.7-92.8 Nm."""
    sa, tp, n = thesis_grid().T
    T = ann_export.thesis_printed_torque(sa, tp, n)
    assert np.all(T < 30.0) and T.max() < 40.7
    # Nor does another scale repair it: the printed W varies too little over the test grid.
    assert T.max() / T.min() < 92.8 / 40.7


def test_thesis_printed_bsfc_formula_lacks_u12():
    sa, tp, n = thesis_grid().T
    with pytest.raises(ModelError, match="U12"):
        ann_export.thesis_printed_bsfc(sa, tp, n)
    lo = np.minimum(*(ann_export.thesis_printed_bsfc(sa, tp, n, s) for s in (0.0, 1.0)))
    hi = np.maximum(*(ann_export.thesis_printed_bsfc(sa, tp, n, s) for s in (0.0, 1.0)))
    assert np.all(hi < 500.0) and np.all(lo > 0.0)
    assert hi.max() / lo.min() < 458.49 / 248.41  # cannot span Table 8.1's BSFC range


# ----------------------------------------------------------------------------- CLI


@pytest.fixture()
def steady_csv(tmp_path):
    X = thesis_grid()
    torque, bsfc = engine_like(X)
    path = tmp_path / "steady.csv"
    write_csv(path, [*FEATURES, "torque_nm", "bsfc_g_per_kwh"], np.column_stack([X, torque, bsfc]))
    return path


def _cli(csv_path, out, *extra):
    return main(["baseline", "ann", "--data", str(csv_path), "--target", "torque_nm",
                 "--features", ",".join(FEATURES), "--test-size", "18", "--seed", "1",
                 "--restarts", "2", "--out", str(out), *extra])  # fmt: skip


def test_cli_writes_the_run_folder(steady_csv, tmp_path, capsys):
    out = tmp_path / "run"
    assert _cli(steady_csv, out, "--hidden", "6") == 0
    assert "test: R" in capsys.readouterr().out
    names = {p.name for p in out.iterdir()}
    assert {"manifest.json", "metrics.json", "predictions.csv", "formula.tex", "formula.py",
            "formula.txt", "parity.png", "weights.json"} <= names  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["test"]["R"] > 0.99 and metrics["train"]["R"] > 0.99
    with (out / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 81 and sum(r["split"] == "test" for r in rows) == 18
    data = np.loadtxt(steady_csv, delimiter=",", skiprows=1)
    model = ann_export.load_python((out / "formula.py").read_text())
    pred = model(**{f: data[:, i] for i, f in enumerate(FEATURES)})
    np.testing.assert_allclose(pred, [float(r["y_pred"]) for r in rows], rtol=1e-9, atol=0)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["parameters"]["hidden_used"] == 6 and "data_sha256" in manifest
    assert json.loads((out / "weights.json").read_text())["architecture"] == "3-6-1"


def test_cli_hidden_trial(steady_csv, tmp_path):
    out = tmp_path / "run"
    assert _cli(steady_csv, out, "--hidden-trial", "3-4", "--max-nfev", "200") == 0
    weights = json.loads((out / "weights.json").read_text())
    assert set(weights["trial_scores_R"]) == {"3", "4"}


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--target", "nope_nm"], "nope_nm"),
        (["--features", "spark_advance_deg,torque_nm"], "also listed"),
        (["--test-size", "80"], "too few rows"),
        (["--normalisation", "minmax", "--weight-decay", "-1"], "weight_decay"),
    ],
)
def test_cli_bad_input_exits_2_without_folder(steady_csv, tmp_path, capsys, extra, match):
    out = tmp_path / "run"
    assert _cli(steady_csv, out, *extra) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gepwb: error:") and match in err and "\n" not in err
    assert not out.exists()
