"""Side-by-side comparisons: GEP against the baselines, beside the thesis's published numbers.

- :func:`compare_steady`: GEP and the ANN on one steady-state table with the same random split
  (the thesis's 63/18 by default), scored by :mod:`gepwb.metrics`, next to Tables 8.2 and 8.5.
- :func:`compare_dynamic`: the five dynamic baselines and GEP-NARX on a training and a
  validation record, each scored twice, one-step-ahead and in free-run simulation (never mixed
  up); a model with a ``focus`` is fitted both ways (simulation, our default, and the thesis's
  one-step prediction), side by side.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from baselines.ann import SteadyANN
from baselines.elman import ElmanNARX
from baselines.ffnn import FFNNNARX
from baselines.hammerstein import HammersteinModel
from baselines.narx_sigmoid import SigmoidNARX
from baselines.rbf import RBFNARX
from gepwb import GEPRegressor, metrics, thesis
from gepwb.data import read_csv, split_indices
from gepwb.engine.narx import GEPNARX
from gepwb.workflows.dynamic_run import evaluate
from rig.signals import n_levels

#: Tables 8.2 and 8.5 (test set): R, MSE and MAPE as printed (None where not printed; the
#: ANN's MSE is on normalised data, so not comparable)
PUBLISHED_STEADY = {
    (model, target): {"R": pub["R"], "MSE": pub["MSE"] if model == "GEP" else None,
                      "MAPE": pub.get("MAPE")}
    for (model, target, split), pub in thesis.PUBLISHED_STEADY.items() if split == "test"
}

#: Table 8.13 (validation): test R and MAPE of the neural NARX models
PUBLISHED_DYNAMIC = {kind: (thesis.TABLE_8_13[(kind, "test")]["R"],
                            thesis.TABLE_8_13[(kind, "test")]["MAPE"])
                     for kind in ("ffnn", "rbf", "elman")}

STEADY_FEATURES = ("spark_advance_deg", "throttle_pct", "speed_rpm")


def compare_steady(csv: str, targets: Sequence[str] = ("torque_nm", "bsfc_g_per_kwh"),
                   features: Sequence[str] = STEADY_FEATURES, test_size: int = 18,
                   seed: int = 0, generations: int = 2000, n_runs: int = 4,
                   n_jobs: int = 1, keep_predictions: bool = False,
                   on_model: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """One row per (model, target): train/test R, MSE, MAPE, fit seconds, published figures
    (and, with ``keep_predictions``, the test-set predictions as ``test_pred``).
    ``on_model(text)`` is told which fit starts ("GEP for torque_nm (1 of 4)")."""
    ds = read_csv(csv, require=[*targets, *features])
    X = ds.matrix(list(features))
    tr, te = split_indices(ds.n_rows, test_size=test_size, seed=seed)
    rows = []
    for target in targets:
        y = ds.column(target)
        models = {
            "GEP": GEPRegressor(generations=generations, n_runs=n_runs, n_jobs=n_jobs,
                                functions="+,-,*,/,sqrt,exp,ln,sq", random_state=seed),
            "ANN": SteadyANN(hidden=15 if "bsfc" in target else 13, random_state=seed),
        }
        for name, model in models.items():
            if on_model is not None:
                on_model(f"{name} for {target} ({len(rows) + 1} of "
                         f"{len(models) * len(targets)})")
            t0 = time.perf_counter()
            if name == "GEP":
                model.fit(X[tr], y[tr], feature_names=list(features))
            else:
                model.fit(X[tr], y[tr])
            secs = time.perf_counter() - t0
            pred = model.predict(X)
            row: dict[str, Any] = {"model": name, "target": target, "fit_seconds": secs}
            for split, idx in (("train", tr), ("test", te)):
                s = metrics.scores(y[idx], pred[idx])
                row.update({f"{split}_{k}": s[k] for k in ("R", "MSE", "MAPE")})
            if keep_predictions:
                row["test_pred"] = pred[te].tolist()
            pub = PUBLISHED_STEADY.get((name, target), {})
            row.update({f"thesis_test_{k}": v for k, v in pub.items()})
            rows.append(row)
    return rows


def default_dynamic_models(seed: int = 0) -> dict[str, Any]:
    """The five baselines with the thesis's structures (Hammerstein at order 1 when the
    input has two levels: a higher polynomial order is then unidentifiable), and GEP in NARX
    form."""
    return {
        "hammerstein": HammersteinModel(order=2, na=4, nb=3, random_state=seed),
        "narx": SigmoidNARX(na=5, nb=4, nk=1, random_state=seed),
        "ffnn": FFNNNARX(na=4, nb=4, hidden=10, random_state=seed),
        "rbf": RBFNARX(na=4, nb=4, hidden=10, random_state=seed),
        "elman": ElmanNARX(na=4, nb=4, hidden=10, random_state=seed),
        "gep": GEPNARX(na=3, nb=3, nk=1, generations=1000, random_state=seed),
    }


#: what a model without a ``focus`` parameter minimises, shown in its focus column
FIXED_FOCUS = {"rbf": "one-step (OLS, no option)",
               "elman": "one-step, recurrent (no option)"}
FOCUSES = ("simulation", "prediction")


def focus_variants(name: str, model: Any, focuses: Sequence[str] = FOCUSES
                   ) -> list[tuple[str, Any]]:
    """``(focus label, unfitted model)`` for each of ``focuses`` when the model has a
    ``focus`` parameter (``simulation``: free-run error, our default; ``prediction``: the
    thesis's one-step fit), else the model once, labelled by what it minimises."""
    params = model.get_params()
    if "focus" not in params:
        return [(FIXED_FOCUS.get(name, "fixed"), model)]
    return [(f, type(model)(**{**params, "focus": f})) for f in focuses]


def orders_text(model: Any) -> str:
    """The model's lag orders (and polynomial order / hidden units) as ``na=4 nb=4 nk=1``."""
    p = model.get_params()
    return " ".join(f"{k}={p[k]}" for k in ("order", "na", "nb", "nk", "hidden") if k in p)


def compare_dynamic(train_csv: str, validation_csv: str, input_col: str = "throttle_pct",
                    output_col: str = "torque_nm", seed: int = 0,
                    models: dict[str, Any] | None = None,
                    on_model: Callable[[str], None] | None = None,
                    focuses: Sequence[str] = FOCUSES) -> list[dict[str, Any]]:
    """One row per model and focus: one-step and free-run R / MSE / MAPE on train and
    validation, the orders, the settings and the fit time.

    A model with a ``focus`` parameter is fitted once per entry of ``focuses``
    (:func:`focus_variants`), so the simulation-focused fit (the default) and the thesis's
    one-step fit stand side by side; the others (RBF, Elman) once. ``on_model(text)`` is
    told which fit starts ("elman (5 of 10)")."""
    tr = read_csv(train_csv, require=[input_col, output_col])
    va = read_csv(validation_csv, require=[input_col, output_col])
    u, y = tr.column(input_col), tr.column(output_col)
    uv, yv = va.column(input_col), va.column(output_col)
    models = models or default_dynamic_models(seed)
    if "hammerstein" in models and n_levels(u) <= models["hammerstein"].order:
        models["hammerstein"].set_params(order=1)
    fits = [(name, focus, model) for name, m in models.items()
            for focus, model in focus_variants(name, m, focuses)]
    rows = []
    for name, focus, model in fits:
        if on_model is not None:
            shown = f", focus {focus}" if focus in FOCUSES else ""
            on_model(f"{name}{shown} ({len(rows) + 1} of {len(fits)})")
        t0 = time.perf_counter()
        model.fit(u, y)
        secs = time.perf_counter() - t0
        row: dict[str, Any] = {"model": name, "focus": focus, "orders": orders_text(model),
                               "fit_seconds": secs}
        if name == "hammerstein":
            row["order"] = model.order
            row["stable"] = bool(model.stable_)
        for split, (uu, yy) in (("train", (u, y)), ("validation", (uv, yv))):
            res = evaluate(model, uu, yy, split)
            for mode in ("one_step", "free_run"):
                block = res["scores"][mode]
                for k in ("R", "MSE", "MAPE"):
                    row[f"{split}_{mode}_{k}"] = block.get(k)
                if mode == "free_run":
                    row[f"{split}_free_run_diverged"] = block.get("diverged", False)
        if name in PUBLISHED_DYNAMIC and focus != "simulation":  # beside the thesis's own fit
            row["thesis_test_R"], row["thesis_test_MAPE"] = PUBLISHED_DYNAMIC[name]
        row["settings"] = {k: v for k, v in model.get_params().items()
                           if isinstance(v, (int, float, str, bool, type(None)))}
        rows.append(row)
    return rows


def format_table(rows: list[dict[str, Any]], columns: Sequence[str]) -> str:
    """A plain-text table of ``columns`` (floats to 5 significant digits)."""
    def cell(v: Any) -> str:
        if v is None:
            return "-"
        if isinstance(v, (float, np.floating)):
            return f"{v:.5g}"
        return str(v)

    table = [list(columns)] + [[cell(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(columns))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True))
                     for row in table)


def thesis_eq_8_1(sa: np.ndarray, tp: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The thesis's published GEP torque formula, Eq. 8.1, as printed (SA deg, TP %, n rpm).

    Its term 8.48 sin(2.99 n) has a period of 2.1 rpm: on the 250 rpm grid of the tests it
    takes pseudo-random values (aliasing), so the formula fits the grid but is no model of
    speed in between (it jumps by ~17 Nm from 2000 to 2001 rpm)."""
    sa, tp, n = (np.asarray(v, dtype=float) for v in (sa, tp, n))
    return (4.93 * (1 + np.sin(2 * sa**2 * tp - 40.85))
            + (8.48 * np.sin(2.99 * n) + (2 * sa + 8.48) / np.sin(8.48))
            + tp * np.sin(np.sin(tp + sa / n + 1.057)))


def thesis_eq_8_2(sa: np.ndarray, tp: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The thesis's published GEP BSFC formula, Eq. 8.2, as printed (log read as ln); its
    cos(3.62 n) and cos(n SA) terms alias on the speed grid in the same way."""
    sa, tp, n = (np.asarray(v, dtype=float) for v in (sa, tp, n))
    with np.errstate(invalid="ignore"):
        return ((np.cos(tp + 2 * sa / n) * (9.9516 + np.cos(-17.8228)))
                * (np.cos(np.cos(tp) - (np.log(np.log(tp)) - 3.62 * n)) + 4.7926)
                * (np.cos(sa + 0.6181 * np.cos(n * sa + 7.6941)) + 7.6941))
