"""Steady-state part of the replication report (thesis §8.2.1-8.2.2): the fits and numbers.

One fit is one task (:func:`fit_steady`) so the report can run them on several workers; each
returns its fitted model with the predictions on every row and the scores of Tables 8.2/8.5
(R Eq. 8.3, MSE Eq. 8.4, plain MAE, MAPE by the measurement). :func:`thesis_formulas` evaluates
the thesis's printed Eqs. 8.1, 8.2 and its ANN closed form (§8.2.1.3) on our data.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from baselines.ann import SteadyANN
from baselines.ann_export import thesis_printed_bsfc, thesis_printed_torque
from gepwb import GEPRegressor, metrics
from gepwb.data import read_csv, split_indices
from gepwb.engine.envelope import check_envelope, envelope_record, target_band
from gepwb.thesis import PUBLISHED_STEADY, TABLE_8_1
from gepwb.workflows.compare import thesis_eq_8_1, thesis_eq_8_2

FEATURES = ("spark_advance_deg", "throttle_pct", "speed_rpm")
#: the thesis's names for the features, used in the formulas (Eqs. 8.1-8.2)
SYMBOLS = ("SA", "TP", "n")
#: target column -> (symbol, unit, ANN hidden units of §8.2.1.2, GEP linker of the thesis)
TARGETS = {"torque_nm": ("T", "Nm", 13, "add"), "bsfc_g_per_kwh": ("BSFC", "g/kWh", 15, "mul")}
#: Tables 8.1, 8.2 and 8.5 as printed (gepwb.thesis)
PUBLISHED = PUBLISHED_STEADY
SCORES = ("R", "MSE", "MAE", "MAPE")


def split(n_rows: int, test_size: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    return split_indices(n_rows, test_size=test_size, seed=seed)


def _scores(y: np.ndarray, pred: np.ndarray) -> dict[str, float]:
    return {"R": metrics.r(y, pred), "MSE": metrics.mse(y, pred), "MAE": metrics.mae(y, pred),
            "MAPE": metrics.mape(y, pred)}


def make_model(kind: str, target: str, seed: int, params: dict[str, Any]):
    """The estimator of one steady task: "ANN", "GEP" (our defaults) or "GEP-thesis"."""
    if kind == "ANN":
        return SteadyANN(**{"hidden": TARGETS[target][2], **params}, random_state=seed)

    if kind == "GEP-thesis":
        params = {"linker": TARGETS[target][3], **params}
    return GEPRegressor(**params, random_state=seed)


def fit_steady(csv: str, target: str, kind: str, params: dict[str, Any], seed: int,
               test_size: int) -> dict[str, Any]:
    """Fit one model on the training rows; predictions on all rows and train/test scores."""
    ds = read_csv(csv, require=[*FEATURES, target])
    X, y = ds.matrix(list(FEATURES)), ds.column(target)
    tr, te = split(ds.n_rows, test_size, seed)
    model = make_model(kind, target, seed, params)
    t0 = time.perf_counter()
    if kind == "ANN":
        model.fit(X[tr], y[tr])
    else:
        model.fit(X[tr], y[tr], feature_names=list(SYMBOLS))
    secs = time.perf_counter() - t0
    pred = np.asarray(model.predict(X), dtype=float)
    return {"csv": csv, "target": target, "kind": kind, "params": dict(params),
            "seed": seed, "fit_seconds": secs, "model": model, "pred": pred,
            "train": _scores(y[tr], pred[tr]), "test": _scores(y[te], pred[te])}


def envelope(res: dict[str, Any], csv: str, train_idx: np.ndarray) -> dict[str, Any]:
    """The GEP formula's envelope over the box of the training inputs
    (:func:`gepwb.engine.envelope.check_envelope`, band of the training target)."""
    ds = read_csv(csv, require=[*FEATURES, res["target"]])
    X = ds.matrix(list(FEATURES))[train_idx]
    band = target_band(ds.column(res["target"])[train_idx])
    return envelope_record(check_envelope(res["model"].best_, X.min(axis=0), X.max(axis=0),
                                          band, seed=res["seed"]))


def ranges(csv: str) -> list[dict[str, Any]]:
    """Table 8.1: min and max of each column in our data beside the printed ones."""
    ds = read_csv(csv, require=list(TABLE_8_1))
    return [{"column": c, "min": float(ds.column(c).min()), "max": float(ds.column(c).max()),
             "thesis_min": lo, "thesis_max": hi} for c, (lo, hi) in TABLE_8_1.items()]


def thesis_formulas(csv: str) -> dict[str, Any]:
    """The thesis's printed formulas on our 81 rows: Eq. 8.1 (T), Eq. 8.2 (BSFC), and the
    ANN closed form (T as printed, BSFC bracketed by logsig(U12) = 0 and 1)."""
    ds = read_csv(csv, require=[*FEATURES, *TARGETS])
    sa, tp, n = (ds.column(c) for c in FEATURES)
    T, B = ds.column("torque_nm"), ds.column("bsfc_g_per_kwh")
    out: dict[str, Any] = {}
    with np.errstate(all="ignore"):
        cases = {"eq_8_1": (T, thesis_eq_8_1(sa, tp, n)), "eq_8_2": (B, thesis_eq_8_2(sa, tp, n)),
                 "ann_torque": (T, thesis_printed_torque(sa, tp, n)),
                 "ann_bsfc_u12_0": (B, thesis_printed_bsfc(sa, tp, n, logsig_u12=0.0)),
                 "ann_bsfc_u12_1": (B, thesis_printed_bsfc(sa, tp, n, logsig_u12=1.0))}
        for key, (y, p) in cases.items():
            ok = np.isfinite(p)
            out[key] = {"n_finite": int(ok.sum()), "n_rows": int(p.size),
                        "min": float(np.nanmin(p)) if ok.any() else None,
                        "max": float(np.nanmax(p)) if ok.any() else None,
                        **({k: float(v) for k, v in _scores(y[ok], p[ok]).items()}
                           if ok.sum() > 2 else {k: None for k in SCORES})}
    return out


def published(kind: str, target: str, split_name: str) -> dict[str, float]:
    return PUBLISHED.get(("GEP" if kind.startswith("GEP") else kind, target, split_name), {})
