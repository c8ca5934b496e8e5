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

from baselines.hammerstein import HammersteinModel, count_levels, from_published_table_8_6
from gepwb.data import read_csv
from gepwb.dynamic_model import evaluate
from gepwb.errors import ModelError
from gepwb.thesis import TABLE_8_6, TABLE_8_11, TABLE_8_12
from gepwb.workflows.compare import FIXED_FOCUS

INPUT, OUTPUT = "throttle_pct", "torque_nm"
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
    rec = records(train_csv, train_csv)
    try:
        HammersteinModel(order=order, **params).fit(rec["u_train"], rec["y_train"])
    except ModelError as exc:
        return {"order": order, "fitted": False, "message": str(exc)}
    return {"order": order, "fitted": True, "message": ""}


def published_hammerstein(val_csv: str, samples: int | None = None) -> dict[str, Any]:
    """Table 8.6's model under both sign readings: roots of A, stability, and its free run on
    our validation input (NaN from the sample where it diverges)."""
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
