"""Accuracy against time: ``gepwb bench map ... --trace``.

Each seeded fit of :func:`gepwb.workflows.bench.map_comparison` is run in segments that end at
fixed generation counts (the checkpoints, e.g. 50, 100, 200, ... up to ``generations``): the
first segment writes a checkpoint, each later one resumes from it and runs on to the next count
(:mod:`gepwb.engine.checkpoint`: a resumed run equals the uninterrupted one, so the last
checkpoint *is* the plain fit of that many generations). At every checkpoint the final choice
is made as a fit of that length would make it, and the trace records the generation, the CPU
seconds a fit of that length costs (the evolution up to it, every segment summed, plus one final
choice: ``GEPRegressor.timings_``), the chosen model's size and its test R^2. Budgets stay in
generations (same seed, same result); the seconds are only measured.

The trace is run with one worker (``n_jobs=1``) so that the process's CPU time counts every
run; the figures are then CPU seconds of this process only, without start-up or compilation
(the compiled kernels are warmed up by a short fit first, outside the figures).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: the generation counts of a trace (those not past ``generations``; ``generations`` is added)
DEFAULT_CHECKPOINTS = (25, 50, 100, 200, 300, 500, 750, 1000, 1500, 2000, 3000, 5000)


def checkpoints(generations: int, given: Sequence[int] | None = None) -> list[int]:
    """The sorted distinct generation counts of a trace: ``given`` (or
    :data:`DEFAULT_CHECKPOINTS`) up to ``generations``, with ``generations`` itself last."""
    pts = sorted({int(g) for g in (given or DEFAULT_CHECKPOINTS) if 0 < int(g) < generations})
    return pts + [int(generations)]


def traced_fit(X: np.ndarray, y: np.ndarray, Xt: np.ndarray, yt: np.ndarray,
               features: list[str], seed: int, points: Sequence[int],
               params: dict[str, Any]) -> tuple[list[dict[str, Any]], Any]:
    """One seed's trace: a row per checkpoint (generation, cpu_seconds, wall_seconds, size,
    test_r2), and the model of the last checkpoint (the plain fit of that length); the fit is
    extended segment by segment through one checkpoint file."""
    from gepwb import GEPRegressor, metrics
    from gepwb.engine.pareto import formula_complexity

    rows: list[dict[str, Any]] = []
    evolve_cpu = evolve_wall = 0.0
    with tempfile.TemporaryDirectory(prefix="gepwb-trace-") as tmp:
        ckpt = str(Path(tmp) / "trace.ckpt")
        for g in points:
            model = GEPRegressor(random_state=seed, **{
                **params, "n_jobs": 1, "generations": int(g), "checkpoint": ckpt,
                "checkpoint_every": int(g)})
            model.fit(X, y, feature_names=features)
            t = model.timings_
            evolve_cpu += t["evolve_cpu"]
            evolve_wall += t["evolve_wall"]
            rows.append({"generation": int(g),
                         "cpu_seconds": evolve_cpu + t["choose_cpu"],
                         "wall_seconds": evolve_wall + t["choose_wall"],
                         "size": formula_complexity(model.best_),
                         "test_r2": float(metrics.r2(yt, model.predict(Xt)))})
    return rows, model


def summarise(traces: list[list[dict[str, Any]]], reach: float | None) -> dict[str, Any]:
    """Per checkpoint the median over seeds of test R^2, CPU seconds and size; with ``reach``
    the first checkpoint whose median test R^2 is at least it."""
    table = []
    for k, g in enumerate(r["generation"] for r in traces[0]):
        col = [t[k] for t in traces]
        table.append({"generation": g,
                      "median_test_r2": float(np.median([r["test_r2"] for r in col])),
                      "median_cpu_seconds": float(np.median([r["cpu_seconds"] for r in col])),
                      "median_size": float(np.median([r["size"] for r in col]))})
    out: dict[str, Any] = {"checkpoints": table, "reach": reach, "reached": None}
    if reach is not None:
        out["reached"] = next((row for row in table if row["median_test_r2"] >= reach), None)
    return out


def warm_up(X: np.ndarray, y: np.ndarray, features: list[str], params: dict[str, Any]) -> float:
    """A short fit (compilation, caches) before the figures; its wall seconds."""
    from gepwb import GEPRegressor

    t0 = time.perf_counter()
    GEPRegressor(random_state=0, **{**params, "generations": 2, "n_jobs": 1}).fit(
        X, y, feature_names=features)
    return time.perf_counter() - t0


def trace_text(summary: dict[str, Any]) -> list[str]:
    """The trace as printed lines: one per checkpoint, then when the median first reaches."""
    lines = ["trace (median over seeds; CPU seconds per fit of that length, one worker):",
             "  generation  test R2   CPU s   nodes"]
    for row in summary["checkpoints"]:
        lines.append(f"  {row['generation']:>10d}  {row['median_test_r2']:.4f}  "
                     f"{row['median_cpu_seconds']:6.2f}  {row['median_size']:5.0f}")
    if summary["reach"] is not None:
        hit = summary["reached"]
        lines.append(f"  median test R2 >= {summary['reach']:.4f} first at "
                     + (f"generation {hit['generation']} ({hit['median_cpu_seconds']:.2f} s CPU "
                        "per fit)" if hit else "no checkpoint"))
    return lines
