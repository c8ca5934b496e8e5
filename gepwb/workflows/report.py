"""``gepwb report``: the replication report, GEP against the ANN and the dynamic models, beside
the thesis (Chapter 8), with a thesis audit.

:func:`write_report` fits every model (one task each, on ``jobs`` joblib workers: each task
is seeded, so the result does not depend on the number of workers), builds one document
(:mod:`gepwb.report.doc`) and writes it, all or nothing through a staging folder, as

- ``report.html``: one self-contained page (inline CSS and SVG figures, MathML equations, no
  script, nothing loaded from anywhere);
- ``report.md`` with ``figure_*.svg`` beside it: the same content for GitHub (equations as
  ``$$`` LaTeX);
- ``report.json``: every table's numbers, the scores, the formulas, the audit's evidence, the
  budget, versions and the SHA-256 of every data file;
- ``manifest.json`` and ``README.md`` (the command that regenerates the folder).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from baselines.ann_export import thesis_printed_bsfc, thesis_printed_torque
from baselines.elman import ElmanNARX
from baselines.ffnn import FFNNNARX
from baselines.narx_sigmoid import SigmoidNARX
from gepwb.data import atomic_write_text, file_sha256, read_csv, write_json
from gepwb.errors import GepwbError, ModelError
from gepwb.report import html, markdown
from gepwb.runfolder import staged_dir, versions, write_manifest
from gepwb.workflows import report_audit, report_dynamic, report_shape, report_steady
from gepwb.workflows.compare import thesis_eq_8_1, thesis_eq_8_2
from gepwb.workflows.report_budget import DEFAULT, QUICK, Budget
from gepwb.workflows.report_content import build_document, json_results

TITLE = "gepwb replication report: GEP, ANN and dynamic models beside the thesis"


def _run_tasks(tasks: list[tuple], jobs: int) -> list[Any]:
    """Run ``(function, kwargs)`` tasks, in order, on ``jobs`` workers (1: in this process)."""
    if jobs <= 1 or len(tasks) <= 1:
        return [f(**kw) for f, kw in tasks]
    import warnings

    from joblib import Parallel, delayed

    with warnings.catch_warnings():  # loky replacing an idle worker: harmless, results kept
        warnings.filterwarnings("ignore", message="A worker stopped")
        return Parallel(n_jobs=jobs, batch_size=1)(delayed(f)(**kw) for f, kw in tasks)


def display_path(path: str | os.PathLike[str]) -> str:
    """A path as shown in the report: relative to the working folder when inside it."""
    rel = os.path.relpath(os.path.abspath(path))
    return rel if not rel.startswith("..") else str(path)


def _tasks(paths: dict[str, str], budget: Budget, seed: int, test_size: int,
           dynamic: bool, bench: bool, shape: Sequence[str] = ()) -> list[tuple[str, tuple]]:
    """(result key, (function, kwargs)) for every fit, the slow ones first."""
    fs, fd, sw = report_steady.fit_steady, report_dynamic.fit_dynamic, report_dynamic.sweep_entry
    out: list[tuple[str, tuple]] = []
    rec = {"train_csv": paths.get("train"), "val_csv": paths.get("validation"),
           "samples": budget.samples, "seed": seed}
    if dynamic:
        for kind in ("ffnn", "narx", "elman", "rbf", "gep", "hammerstein"):
            params = getattr(budget, "gep_narx" if kind == "gep" else kind)
            out.append((f"dyn/{kind}", (fd, {"kind": kind, "params": params, **rec})))
            if kind in report_dynamic.FOCUS_KINDS:  # the other focus, side by side
                other = {**params, "focus": report_dynamic.other_focus(params)}
                out.append((f"dyn_focus/{kind}", (fd, {"kind": kind, "params": other, **rec})))

        grids = {"ffnn": (budget.neural_grid or FFNNNARX.default_grid(), budget.ffnn_sweep),
                 "elman": (budget.neural_grid or ElmanNARX.default_grid(), budget.elman_sweep),
                 "narx": (budget.narx_grid or SigmoidNARX.default_grid(), budget.narx_sweep)}
        for kind, (grid, params) in grids.items():
            out += [(f"sweep/{kind}/{k}", (sw, {"kind": kind, "entry": e, "params": params,
                                                 **rec})) for k, e in enumerate(grid)]
        out += [(f"sweep/hammerstein_linear/{m}", (sw, {
            "kind": "hammerstein", "entry": {"na": m, "nb": m}, "params": {"order": 1}, **rec}))
            for m in range(1, 8)]
        out += [(f"sweep/hammerstein_poly/{k}", (sw, {
            "kind": "hammerstein", "entry": {"order": k},
            "params": {"na": 4, "nb": 4, "nk": 0, "allow_unstable": True}, **rec}))
            for k in range(1, 5)]
        honest = {**budget.ffnn, **budget.ffnn_sweep}
        out.append(("honest_dyn/default", (fd, {"kind": "ffnn", "params": honest, **rec})))
        if bench:
            out.append(("honest_dyn/bench", (fd, {
                "kind": "ffnn", "params": honest, "train_csv": paths["bench_train"],
                "val_csv": paths["bench_validation"], "samples": budget.samples,
                "seed": seed})))
    if shape:  # the shape section's constrained torque fit
        out.append((f"shape/{report_shape.TARGET}/GEP", (report_shape.fit_shaped, {
            "csv": paths["steady"], "params": budget.gep, "seed": seed, "test_size": test_size,
            "shape": list(shape)})))
    for target in report_steady.TARGETS:
        kinds = {"GEP-thesis": budget.gep_thesis, "GEP": budget.gep, "ANN": budget.ann}
        for kind, params in kinds.items():
            out.append((f"steady/{target}/{kind}", (fs, {
                "csv": paths["steady"], "target": target, "kind": kind, "params": params,
                "seed": seed, "test_size": test_size})))
            if bench and kind != "GEP-thesis":
                out.append((f"bench_steady/{target}/{kind}", (fs, {
                    "csv": paths["bench_steady"], "target": target, "kind": kind,
                    "params": params, "seed": seed, "test_size": test_size})))
    return out


def _nest(keys: list[str], values: list[Any]) -> dict[str, Any]:
    """{"a/b/c": v} -> {"a": {"b": {"c": v}}}; sweep entries become lists of rows."""
    out: dict[str, Any] = {}
    for key, val in zip(keys, values, strict=True):
        parts = key.split("/")
        if parts[0] == "sweep":
            out.setdefault("sweeps", {}).setdefault(parts[1], []).extend(val)
            continue
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = val
    return out


def compute(paths: dict[str, str], *, budget: Budget, seed: int, test_size: int,
            dynamic: bool, bench: bool, jobs: int, shape: Sequence[str] = ()
            ) -> dict[str, Any]:
    """Every number of the report (fitted models included, for the formulas and figures)."""
    keyed = _tasks(paths, budget, seed, test_size, dynamic, bench, shape)
    R = _nest([k for k, _ in keyed], _run_tasks([t for _, t in keyed], jobs))
    if shape:
        R["shape_constraints"] = list(shape)
    ds = read_csv(paths["steady"], require=[*report_steady.FEATURES, *report_steady.TARGETS])
    R["y_steady"] = {t: ds.column(t) for t in report_steady.TARGETS}
    sa, tp, n = (ds.column(c) for c in report_steady.FEATURES)

    with np.errstate(all="ignore"):
        R["thesis_preds"] = {"eq_8_1": thesis_eq_8_1(sa, tp, n), "eq_8_2": thesis_eq_8_2(sa, tp, n),
                             "ann_torque": thesis_printed_torque(sa, tp, n)}
    try:
        thesis_printed_bsfc(sa, tp, n)
        R["u12_error"] = "no error"
    except ModelError as exc:
        R["u12_error"] = str(exc)
    tr, _ = report_steady.split(ds.n_rows, test_size, seed)
    R["envelopes"] = {f"{kind}/{t}": report_steady.envelope(fits[kind], paths["steady"], tr)
                      for t, fits in R["steady"].items() for kind in ("GEP", "GEP-thesis")}
    R["ranges"] = report_steady.ranges(paths["steady"])
    R["bench_ranges"] = (report_steady.ranges(paths["bench_steady"]) if bench else
                         [{"min": None, "max": None}] * len(R["ranges"]))
    R["thesis_formulas"] = report_steady.thesis_formulas(paths["steady"])
    R["aliasing"] = report_audit.aliasing()
    R["unit_slips"] = report_audit.unit_slips()
    R["eq_3_27"] = report_audit.eq_3_27()
    if dynamic:
        R["records"] = report_dynamic.records(paths["train"], paths["validation"], budget.samples)
        R["two_level"] = report_dynamic.two_level_evidence(paths["train"])
        R["ham_attempt"] = report_dynamic.hammerstein_attempt(paths["train"], na=4, nb=4, nk=0)
        R["ham_published"] = report_dynamic.published_hammerstein(paths["validation"],
                                                                  budget.samples)
    return R


def _readme(command: str, seconds: float) -> str:
    return "\n".join([
        "# The replication report", "",
        "`report.html` (one self-contained page), `report.md` (GitHub; figures `figure_*.svg`) "
        "and `report.json` (every number, versions, data hashes).", "",
        "Regenerate this folder from the committed datasets with:", "",
        "```", command, "```", "",
        f"It took {seconds:.0f} s on the machine that wrote it. "
        "`python tools/check_replication.py` (from the repository root, as long as the "
        "report) checks that this copy is what the command produces: it runs the command into "
        "a temporary folder and compares every value of the two report.json files exactly "
        "(timings, package versions and the output folder left out). "
        "`tests/test_report_committed.py` checks a part in seconds: the data hashes, the "
        "deterministic numbers (Table 8.1, the thesis's formulas on our data, the audit, the "
        "Hammerstein tables), and the steady ANN and GEP torque scores by re-running those "
        "fits with the budget recorded in report.json.", ""])


def write_report(out_dir: str | os.PathLike[str], *, steady_csv: str,
                 train_csv: str | None = None, validation_csv: str | None = None,
                 bench_steady_csv: str | None = None, bench_train_csv: str | None = None,
                 bench_validation_csv: str | None = None, seed: int = 0,
                 generations: int | None = None, n_runs: int | None = None,
                 test_size: int = 18, quick: bool = False, jobs: int = 1,
                 command: str = "gepwb report", shape: Sequence[str] = ()) -> Path:
    """Compute everything and write the report folder; returns its path. ``shape``: shape
    constraints on the torque model (column names or the report's symbols SA, TP, n): the
    default GEP torque fit is repeated under them, and a section sets the two side by side
    (:mod:`gepwb.workflows.report_shape`)."""
    shape = report_shape.symbol_constraints(shape)
    t0 = time.perf_counter()
    budget = QUICK if quick else DEFAULT
    if generations is not None or n_runs is not None:
        gep = dict(budget.gep)
        gep.update({k: v for k, v in (("generations", generations), ("n_runs", n_runs))
                    if v is not None})
        budget = replace(budget, gep=gep)
    dynamic = bool(train_csv and validation_csv)
    bench = bool(bench_steady_csv) and (not dynamic or bool(bench_train_csv
                                                             and bench_validation_csv))
    paths = {"steady": steady_csv, "train": train_csv, "validation": validation_csv,
             "bench_steady": bench_steady_csv, "bench_train": bench_train_csv,
             "bench_validation": bench_validation_csv}
    paths = {k: str(v) for k, v in paths.items() if v}
    for key, p in paths.items():
        if not Path(p).is_file():
            raise GepwbError(f"{key.replace('_', ' ')} record not found: {p}")
    n_rows = read_csv(steady_csv).n_rows
    tr, te = report_steady.split(n_rows, test_size, seed)
    R = compute(paths, budget=budget, seed=seed, test_size=test_size, dynamic=dynamic,
                bench=bench, jobs=jobs, shape=shape)
    seconds = time.perf_counter() - t0
    prov = {"versions": versions(), "seconds": seconds, "jobs": jobs, "quick": budget.quick,
            "data": {k: (display_path(p), file_sha256(p)) for k, p in paths.items()}}
    ctx = {"command": command, "seed": seed, "test_size": test_size, "n_rows": n_rows,
           "train_idx": tr, "test_idx": te, "budget": budget,
           "names": {k: display_path(p) for k, p in paths.items()}}
    doc = build_document(TITLE, ctx, R, prov, dynamic=dynamic, bench=bench)

    with staged_dir(out_dir) as stage:
        write_manifest(stage, command=command, parameters={
            "seed": seed, "test_size": test_size, "quick": budget.quick, "jobs": jobs,
            **({"shape": list(shape)} if shape else {}),
            **{k: display_path(p) for k, p in paths.items()}}, data_file=display_path(steady_csv))
        for fig in doc.figures():  # beside report.md: a run folder holds no sub-folders
            atomic_write_text(stage / f"figure_{fig.name}.svg", fig.svg + "\n")
        atomic_write_text(stage / "report.html", html.render(doc))
        atomic_write_text(stage / "report.md", markdown.render(doc))
        write_json(stage / "report.json", json_results(ctx, R, prov, doc))
        atomic_write_text(stage / "README.md", _readme(command, seconds))
    return Path(out_dir)
