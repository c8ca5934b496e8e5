"""The report's document (chapters in order) and ``report.json`` from the computed results."""

from __future__ import annotations

from typing import Any

import numpy as np

from gepwb.engine.pareto import formula_complexity
from gepwb.report.doc import Document, Heading, Para
from gepwb.thesis import TABLE_8_13
from gepwb.workflows import (
    report_sections_audit,
    report_sections_dynamic,
    report_sections_steady,
    report_shape,
)
from gepwb.workflows.report_dynamic import focus_label
from gepwb.workflows.report_steady import published

FORMAT = "gepwb.report/1"


def build_document(title: str, ctx: dict[str, Any], R: dict[str, Any], prov: dict[str, Any],
                   *, dynamic: bool, bench: bool) -> Document:
    doc = Document(title)
    run = ("QUICK (small-budget) run: the numbers are not the default report"
           if ctx["budget"].quick else "default budget")
    doc.add(Heading(1, title),
            Para("Every number on this page was computed by the command below from the data "
                 "files listed under Provenance; the thesis's published figures (Toğun 2010, "
                 "Chapter 8) stand beside ours, labelled “thesis”. The rig's records are an "
                 "emulator's, not the thesis's engine: compare models with each other, and "
                 "read the absolute figures with the Honest data section in mind."),
            Para(f"Command: `{ctx['command']}`; seed {ctx['seed']}; {run}."))
    doc.add(*report_sections_steady.section(ctx, R))
    if "shape" in R:
        doc.add(*report_shape.section(ctx, R))
    if dynamic:
        doc.add(*report_sections_dynamic.section(ctx, R))
    doc.add(*report_sections_audit.audit_section(ctx, R, dynamic=dynamic))
    if bench:
        doc.add(*report_sections_audit.honest_section(ctx, R, dynamic=dynamic))
    doc.add(*report_sections_audit.provenance_section(ctx, prov))
    return doc


def _clean(obj: Any) -> Any:
    """JSON-able copy: numpy to Python, complex to [re, im], fitted models dropped."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()
                if not (k == "model" and not isinstance(v, str))}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (complex, np.complexfloating)):
        return [float(obj.real), float(obj.imag)]
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def _formula(res: dict[str, Any]) -> dict[str, Any]:
    m = res["model"]
    if hasattr(m, "best_"):
        return {"sympy": str(m.sympy(exact=False)), "latex": m.latex(),
                "size": formula_complexity(m.best_)}
    if hasattr(m, "formula_"):
        return {"sympy": str(m.sympy(exact=False)), "size": formula_complexity(m.formula_)}
    return {}


def flat_rows(R: dict[str, Any]) -> tuple[list[dict], list[dict]]:
    """One flat row per steady (model, target) and per dynamic model, as `gepwb compare`
    gives them: ``{split}_{score}`` and ``{split}_{one_step|free_run}_{score}``."""
    steady = []
    for target, fits in R["steady"].items():
        for kind, r in fits.items():
            row: dict[str, Any] = {"model": kind, "target": target}
            for split in ("train", "test"):
                row.update({f"{split}_{k}": v for k, v in r[split].items()})
                row.update({f"thesis_{split}_{k}": v
                            for k, v in published(kind, target, split).items()})
            steady.append(row)
    dynamic = []
    for kind, r in R.get("dyn", {}).items():
        row = {"model": kind, "params": r["params"]}
        for split, blocks in r["scores"].items():
            for mode, block in blocks.items():
                row.update({f"{split}_{mode}_{k}": block.get(k) for k in ("R", "MSE", "MAPE")})
                if mode == "free_run":
                    row[f"{split}_free_run_diverged"] = block.get("diverged", False)
        for pub in ("train", "test"):  # the thesis's "test" is beside our validation
            row.update({f"thesis_{pub}_{k}": v for k, v in TABLE_8_13.get((kind, pub), {}
                                                                          ).items()})
        dynamic.append(row)
    return steady, dynamic


def focus_rows(R: dict[str, Any]) -> list[dict]:
    """Both focuses side by side, flat: one row per dynamic fit (the chosen model and, for a
    model with a ``focus``, its fit with the other focus), labelled ``focus``."""
    out = []
    for key in ("dyn", "dyn_focus"):
        for kind, r in R.get(key, {}).items():
            row: dict[str, Any] = {"model": kind, "focus": focus_label(kind, r),
                                   "chosen": key == "dyn", "params": r["params"],
                                   "fit_seconds": r["fit_seconds"]}
            for split, blocks in r["scores"].items():
                for mode, block in blocks.items():
                    row.update({f"{split}_{mode}_{k}": block.get(k) for k in ("R", "MSE",
                                                                               "MAPE")})
            out.append(row)
    return out


def json_results(ctx: dict[str, Any], R: dict[str, Any], prov: dict[str, Any],
                 doc: Document) -> dict[str, Any]:
    """report.json: tables, flat score rows, every fit (scores, settings, predictions,
    formula), the sweeps, the audit's evidence, budget, versions and data hashes."""
    steady = {key: {t: {k: {"train": r["train"], "test": r["test"], "params": r["params"],
                            "fit_seconds": r["fit_seconds"], "pred": r["pred"],
                            "formula": _formula(r)} for k, r in fits.items()}
                    for t, fits in R[key].items()}
              for key in ("steady", "bench_steady") if key in R}
    dyn = {key: {k: {"scores": r["scores"], "params": r["params"], "max_lag": r["max_lag"],
                     "fit_seconds": r["fit_seconds"], "formula": _formula(r)}
                 for k, r in R[key].items()} for key in ("dyn", "dyn_focus", "honest_dyn")
           if key in R}
    audit = {k: R[k] for k in ("thesis_formulas", "unit_slips", "eq_3_27", "two_level",
                               "ham_attempt", "u12_error") if k in R}
    audit["aliasing"] = {k: v for k, v in R["aliasing"].items()
                         if not isinstance(v, np.ndarray)}
    if "ham_published" in R:
        audit["table_8_6"] = {k: ({kk: vv for kk, vv in v.items() if kk != "free_run"}
                                  if isinstance(v, dict) and k != "table" else v)
                              for k, v in R["ham_published"].items()}
    out = {"format": FORMAT, "command": ctx["command"], "seed": ctx["seed"],
           "test_size": ctx["test_size"], "split": {"train": ctx["train_idx"],
                                                   "test": ctx["test_idx"]},
           "budget": ctx["budget"].as_dict(), "seconds": prov["seconds"], "jobs": prov["jobs"],
           "versions": prov["versions"],
           "data": {k: {"path": p, "sha256": h} for k, (p, h) in prov["data"].items()},
           "tables": {t.key or f"table_{i}": t.as_json() for i, t in enumerate(doc.tables())},
           "figures": [f.name for f in doc.figures()],
           "steady": flat_rows(R)[0], "dynamic": flat_rows(R)[1],
           "dynamic_focus": focus_rows(R),
           "fits": {**steady, **dyn}, "sweeps": R.get("sweeps", {}),
           "ranges": R["ranges"], "audit": audit, "envelopes": R.get("envelopes", {}),
           "formula_sizes": R.get("json_extra", {}).get("formula_sizes", {})}
    if "shape" in R:
        out["shape"] = report_shape.json_part(R)
    return _clean(out)
