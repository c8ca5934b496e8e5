"""Dynamic part of the replication report (thesis §8.2.3-8.2.5): fits, sweeps and numbers.

Every model is a :class:`gepwb.dynamic_model.DynamicModel`, fitted on the PRBS record and
scored on it and on the square-wave validation record twice, one-step-ahead and in free-run
simulation (:func:`gepwb.dynamic_model.evaluate`); the two are kept apart everywhere. The order
sweeps are the models' own ``sweep`` classmethods, one grid entry per task.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

import numpy as np

from gepwb.data import read_csv

INPUT, OUTPUT = "throttle_pct", "torque_nm"
#: Table 8.7 (na = nb = 1..7, n = 2) and Table 8.8 (polynomial order 2..4, na = 4): MSE
TABLE_8_7 = (151.312, 129.072, 31.28, 17.782, 20.127, 22.939, 23.124)
TABLE_8_8 = {2: {"MSE": 17.782, "gamma": [-0.0124]},
             3: {"MSE": 5.891e3, "gamma": [-0.0853, 0.0014]},
             4: {"MSE": 6.908e15, "gamma": [22.6186, -1.664, 0.0269]}}
#: Table 8.10 (sigmoidnet NARX, order 1..7): MSE
TABLE_8_10 = (42.596, 39.362, 38.513, 37.008, 36.644, 48.513, 81.156)
#: Tables 8.11 (FFNN) and 8.12 (Elman): R by (nu = ny, hidden units)
_GRID = [(m, h) for m in (2, 3, 4) for h in (7, 8, 9, 10)]
TABLE_8_11 = dict(zip(_GRID, (0.98403, 0.98418, 0.9841, 0.98481, 0.9851, 0.9855, 0.9856,
                              0.9865, 0.9854, 0.9861, 0.9868, 0.9871), strict=True))
TABLE_8_12 = dict(zip(_GRID, (0.98777, 0.98843, 0.98852, 0.98942, 0.98936, 0.98958, 0.98962,
                              0.98981, 0.99085, 0.99143, 0.99158, 0.99172), strict=True))
#: Table 8.13: (model, split) -> {R, MSE, MAPE} as printed (MSE on normalised data)
TABLE_8_13 = {
    ("ffnn", "train"): {"R": 0.98742, "MSE": 0.00019, "MAPE": 1.6708},
    ("ffnn", "test"): {"R": 0.97317, "MSE": 0.00049, "MAPE": 2.2111},
    ("rbf", "train"): {"R": 0.97846, "MSE": 0.00036, "MAPE": 2.3236},
    ("rbf", "test"): {"R": 0.97727, "MSE": 0.00042, "MAPE": 2.4624},
    ("elman", "train"): {"R": 0.99172, "MSE": 0.00013, "MAPE": 1.3457},
    ("elman", "test"): {"R": 0.97812, "MSE": 0.00040, "MAPE": 1.9483},
}
LABELS = {"hammerstein": "Hammerstein (polynomial + ARX, RLS)", "narx": "NARX sigmoidnet",
          "ffnn": "FFNN NARX (LM)", "rbf": "RBF NARX (OLS)", "elman": "Elman NARX",
          "gep": "GEP NARX"}


#: models with a ``focus`` parameter: fitted both ways (simulation, prediction) side by side
FOCUS_KINDS = ("ffnn", "narx", "gep", "hammerstein")


def other_focus(params: dict[str, Any]) -> str:
    """The focus a model of ``params`` is not fitted with (the default is simulation)."""
    return "prediction" if params.get("focus", "simulation") == "simulation" else "simulation"


def focus_label(kind: str, res: dict[str, Any]) -> str:
    """What a fitted model minimised: its ``focus``, or (RBF, Elman) what it always fits."""
    from gepwb.workflows.compare import FIXED_FOCUS

    return str(res["model"].get_params().get("focus", FIXED_FOCUS.get(kind, "fixed")))


def model_class(kind: str):
    """The DynamicModel class of a report model name."""
    if kind == "hammerstein":
        from baselines.hammerstein import HammersteinModel as cls
    elif kind == "narx":
        from baselines.narx_sigmoid import SigmoidNARX as cls
    elif kind == "ffnn":
        from baselines.ffnn import FFNNNARX as cls
    elif kind == "rbf":
        from baselines.rbf import RBFNARX as cls
    elif kind == "elman":
        from baselines.elman import ElmanNARX as cls
    elif kind == "gep":
        from gepwb.engine.narx import GEPNARX as cls
    else:
        raise ValueError(f"unknown dynamic model {kind!r}")
    return cls


def records(train_csv: str, val_csv: str, samples: int | None = None) -> dict[str, np.ndarray]:
    """Input, output and time of both records (the first ``samples`` of each when given)."""
    out = {}
    for key, path in (("train", train_csv), ("validation", val_csv)):
        ds = read_csv(path, require=[INPUT, OUTPUT])
        sl = slice(None) if samples is None else slice(0, int(samples))
        t = ds.column("time_s") if "time_s" in ds.columns else np.arange(ds.n_rows, dtype=float)
        out[f"u_{key}"], out[f"y_{key}"] = ds.column(INPUT)[sl], ds.column(OUTPUT)[sl]
        out[f"t_{key}"] = t[sl]
    return out


@contextlib.contextmanager
def _one_torch_thread(kind: str):
    """Elman trains with torch: one thread, so the result does not depend on the workers."""
    if kind != "elman":
        yield
        return
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def fit_dynamic(kind: str, params: dict[str, Any], train_csv: str, val_csv: str,
                samples: int | None, seed: int) -> dict[str, Any]:
    """Fit one model; its scores and outputs (one-step and free run) on both records."""
    from gepwb.dynamic_model import evaluate

    rec = records(train_csv, val_csv, samples)
    model = model_class(kind)(**params, random_state=seed)
    with _one_torch_thread(kind):
        t0 = time.perf_counter()
        model.fit(rec["u_train"], rec["y_train"])
        secs = time.perf_counter() - t0
        res = {split: evaluate(model, rec[f"u_{split}"], rec[f"y_{split}"], split)
               for split in ("train", "validation")}
    return {"kind": kind, "params": dict(params), "seed": seed, "fit_seconds": secs,
            "model": model, "max_lag": int(model.max_lag_),
            "scores": {s: r["scores"] for s, r in res.items()},
            "validation_free_run": res["validation"]["free_run"],
            "validation_one_step": res["validation"]["one_step"]}


def sweep_entry(kind: str, entry: dict[str, Any], params: dict[str, Any], train_csv: str,
                val_csv: str, samples: int | None, seed: int) -> list[dict[str, Any]]:
    """One grid entry of a model's sweep (its own ``sweep`` classmethod), as rows."""
    rec = records(train_csv, val_csv, samples)
    with _one_torch_thread(kind):
        return model_class(kind).sweep(rec["u_train"], rec["y_train"], rec["u_validation"],
                                       rec["y_validation"], grid=[entry],
                                       **{**params, "random_state": seed})


def hammerstein_attempt(train_csv: str, order: int = 2, **params: Any) -> dict[str, Any]:
    """Try the thesis's structure (polynomial order 2) on the PRBS record; the error if any."""
    from baselines.hammerstein import HammersteinModel
    from gepwb.errors import ModelError

    rec = records(train_csv, train_csv)
    try:
        HammersteinModel(order=order, **params).fit(rec["u_train"], rec["y_train"])
    except ModelError as exc:
        return {"order": order, "fitted": False, "message": str(exc)}
    return {"order": order, "fitted": True, "message": ""}


def published_hammerstein(val_csv: str, samples: int | None = None) -> dict[str, Any]:
    """Table 8.6's model under both sign readings: roots of A, stability, and its free run on
    our validation input (NaN from the sample where it diverges)."""
    from baselines.hammerstein import TABLE_8_6, from_published_table_8_6

    rec = records(val_csv, val_csv, samples)
    out: dict[str, Any] = {"table": TABLE_8_6}
    for sign in ("thesis", "flipped"):
        m = from_published_table_8_6(sign)
        sim = m.simulate(rec["u_validation"], rec["y_validation"][: m.max_lag_],
                         allow_unstable=True)
        bad = np.flatnonzero(~np.isfinite(sim))
        out[sign] = {"roots": [complex(z) for z in m.roots_], "stable": bool(m.stable_),
                     "max_abs_root": float(np.max(np.abs(m.roots_))),
                     "diverged_at": int(bad[0]) if bad.size else None,
                     "diverged_at_s": float(rec["t_validation"][bad[0]]) if bad.size else None,
                     "free_run": sim}
    return out


def two_level_evidence(train_csv: str) -> dict[str, Any]:
    """Why a two-level PRBS cannot identify x = u + gamma_2 u^2: u^2 is affine in u."""
    from baselines.hammerstein import count_levels

    u = records(train_csv, train_csv)["u_train"]
    levels = np.unique(u)
    X = np.column_stack([np.ones_like(u), u, u**2])
    coef, *_ = np.linalg.lstsq(X[:, :2], u**2, rcond=None)
    resid = u**2 - X[:, :2] @ coef
    return {"levels": levels.tolist(), "n_levels": count_levels(u),
            "rank_1_u_u2": int(np.linalg.matrix_rank(X / np.linalg.norm(X, axis=0))),
            "u2_as_affine": coef.tolist(), "max_abs_residual": float(np.max(np.abs(resid)))}


def thesis_r(kind: str, na: int, hidden: int) -> float | None:
    table = TABLE_8_11 if kind == "ffnn" else TABLE_8_12
    return table.get((int(na), int(hidden)))
