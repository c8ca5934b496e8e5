"""The report's shape-constraint section (issue 25): ``gepwb report --shape ...`` fits the
default GEP torque model once more under the constraints and sets it beside the unconstrained
one: scores, the constraints' verdicts, both formulas, and their partial-dependence curves.

A partial-dependence curve of feature X (Friedman 2001, "Greedy function approximation",
Annals of Statistics 29(5), Eq. 40) is the mean prediction over the training rows with X set
to each value of a grid across the training box; a monotone model has monotone curves (the
converse does not hold: the curves average away what the shape certificate checks point by
point).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gepwb.data import read_csv
from gepwb.engine.pareto import formula_complexity
from gepwb.engine.shape import parse_shape, parse_shapes
from gepwb.errors import GepwbError
from gepwb.report import figures
from gepwb.report.doc import Figure, Heading, Para, Table
from gepwb.workflows.report_steady import FEATURES, SYMBOLS, fit_steady

#: the steady target the constraints are for (the features are the rig's SA, TP, n)
TARGET = "torque_nm"
GRID = 41


def symbol_constraints(texts: Sequence[str]) -> list[str]:
    """The constraints with column names (``increasing:throttle_pct``) written in the report's
    feature symbols (``increasing:TP``), as the fits name their features; raises GepwbError
    (one line) for a constraint that does not parse."""
    names = dict(zip(FEATURES, SYMBOLS, strict=True))
    out = []
    for t in texts:
        kind, sep, arg = str(t).partition(":")
        text = f"{kind}{sep}{names.get(arg.strip(), arg.strip())}" if sep and \
            kind.strip() not in ("bounds",) else str(t)
        try:
            parse_shape(text, SYMBOLS)
        except GepwbError:
            try:  # the message in the columns' names, as the user wrote them
                parse_shape(str(t), FEATURES)
            except GepwbError as exc:
                raise GepwbError(f"--shape: {exc}") from None
            raise
        out.append(text)
    return out


def fit_shaped(csv: str, params: dict[str, Any], seed: int, test_size: int,
               shape: Sequence[str]) -> dict[str, Any]:
    """The default GEP torque fit under ``shape`` (symbols), with its verdicts' records."""
    res = fit_steady(csv, TARGET, "GEP", {**params, "shape": list(shape)}, seed, test_size)
    res["shape"] = [r.record() for r in res["model"].shape_]
    res["notes"] = [n for n in getattr(res["model"], "notes_", [])
                    if "shape" in n or "contradicts" in n]
    return res


def partial_dependence(model: Any, X: np.ndarray, k: int, n: int = GRID
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(grid, mean prediction): feature ``k`` set to each of ``n`` values across the rows'
    range, the prediction averaged over the rows (Friedman 2001, Eq. 40)."""
    grid = np.linspace(float(X[:, k].min()), float(X[:, k].max()), n)
    Xg = np.repeat(X[None, :, :], n, axis=0)
    Xg[:, :, k] = grid[:, None]
    pred = np.asarray(model.predict(Xg.reshape(-1, X.shape[1])), dtype=float)
    return grid, pred.reshape(n, X.shape[0]).mean(axis=1)


def _verdicts(res: dict[str, Any]) -> str:
    return "; ".join(f"{r['constraint']} {r['verdict']}" for r in res.get("shape", [])) or "—"


def _table(ctx: dict[str, Any], plain: dict[str, Any], shaped: dict[str, Any],
           shape: Sequence[str]) -> Table:
    rows = []
    for label, res in (("GEP", plain), (f"GEP, {', '.join(shape)}", shaped)):
        rows.append([label, res["train"]["R"], res["test"]["R"], res["test"]["MSE"],
                     formula_complexity(res["model"].best_), _verdicts(res)])
    return Table("Torque: the default GEP model without and with the shape constraints "
                 "(the same split, seed and budget).",
                 ["model", "train R", "test R", "test MSE", "nodes", "shape verdicts"], rows,
                 source=f"{ctx['command']} (seed {ctx['seed']})", key="shape_constraints")


def _pd_panels(plain: dict[str, Any], shaped: dict[str, Any], X: np.ndarray,
               shape: Sequence[str]) -> list[dict[str, Any]]:
    kinds = {c.feature: c.kind for c in parse_shapes(list(shape), SYMBOLS) if c.feature is not None}
    panels = []
    for k, name in enumerate(FEATURES):
        grid, a = partial_dependence(plain["model"], X, k)
        _, b = partial_dependence(shaped["model"], X, k)
        label = SYMBOLS[k] + (f" ({kinds[k]})" if k in kinds else "")
        panels.append({"title": label, "xlabel": name, "x": grid,
                       "curves": {"GEP": a, "GEP, shape-constrained": b}})
    return panels


def section(ctx: dict[str, Any], R: dict[str, Any]) -> list[Any]:
    """Heading, note, table, the two formulas and the partial-dependence figure."""
    plain, shaped = R["steady"][TARGET]["GEP"], R["shape"][TARGET]["GEP"]
    shape = R["shape_constraints"]
    ds = read_csv(plain["csv"], require=list(FEATURES))
    X = ds.matrix(list(FEATURES))[ctx["train_idx"]]
    notes = shaped.get("notes", [])
    blocks: list[Any] = [
        Heading(2, "Shape constraints"),
        Para(f"The default GEP torque model is fitted a second time with `--shape "
             f"{' --shape '.join(shape)}`: evolution gives no fitness to a formula whose "
             "outputs on probe lines through the training box break a constraint, and the "
             "final choice takes only a formula that the interval certificate of its "
             "derivative (`certified`) or a dense sample of it (`sampled`) shows keeps every "
             "constraint over the box. The curves below are partial dependences: the mean "
             "prediction over the training rows with one feature swept across its range."),
        _table(ctx, plain, shaped, shape),
        Para(f"Formula without constraints: `{plain['model'].sympy(exact=False)}`; with them: "
             f"`{shaped['model'].sympy(exact=False)}`."),
    ]
    if notes:
        blocks.append(Para("Notes of the constrained fit: " + "; ".join(notes) + "."))
    blocks.append(Figure("shape_partial_dependence",
                         "Partial dependence of torque on each feature, the unconstrained and "
                         "the shape-constrained GEP model (training rows, seed "
                         f"{ctx['seed']}); the constrained features are marked.",
                         figures.partial_dependence(_pd_panels(plain, shaped, X, shape),
                                                    "torque [Nm]")))
    return blocks


def json_part(R: dict[str, Any]) -> dict[str, Any]:
    """report.json's ``shape``: the constraints, the fit's scores, verdicts and formula."""
    if "shape" not in R:
        return {}
    res = R["shape"][TARGET]["GEP"]
    return {"constraints": R["shape_constraints"], "target": TARGET, "train": res["train"],
            "test": res["test"], "verdicts": res["shape"], "notes": res.get("notes", []),
            "formula": str(res["model"].sympy(exact=False)), "pred": res["pred"]}
