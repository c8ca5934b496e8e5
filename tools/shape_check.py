"""Shape-constraint check of run folders (issue 25): the certificate's verdicts and a dense grid.

Prints figures, asserts nothing. For each ``gepwb evolve --shape ...`` run folder given:

- the verdict of every constraint in its envelope.json, judged again by this checkout's
  :func:`gepwb.engine.shape.check_shape` on the run's formula.json over the run's envelope box
  (so a folder written before a sharper certificate shows what the certificate says now), with
  the seconds it took;
- the smallest step between neighbours of a 201 x 201 (2 features) or 41^d grid over the box,
  along each constrained feature, of the predictions of ``gepwb predict`` on the grid (an
  independent check through the installed command: a monotone increasing model has no negative
  step).

    python tools/shape_check.py RUN [RUN ...]
    python tools/shape_check.py --json RUN ...     # one JSON object a line
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gepwb.engine import shape as sh
from gepwb.load import read_formula


def verdicts(run: Path) -> list[dict]:
    """Every constraint of the run judged again over its envelope box."""
    env = json.loads((run / "envelope.json").read_text())
    formula = read_formula(run / "formula.json")
    names = list(env["box"])
    lo = np.array([env["box"][k][0] for k in names], dtype=float)
    hi = np.array([env["box"][k][1] for k in names], dtype=float)
    band = env["target_band"]
    y_range = (band[1] - band[0]) / 3.0  # as GEPRegressor's final check (guards._y_range)
    out = []
    for c in sh.parse_shapes([s["constraint"] for s in env.get("shape", [])],
                             list(formula.feature_names)):
        t0 = time.perf_counter()
        r = sh.check_shape(formula, c, lo, hi, y_range)
        out.append({**r.record(), "seconds": round(time.perf_counter() - t0, 2),
                    "recorded": next(s["verdict"] for s in env["shape"]
                                     if s["constraint"] == c.text)})
    return out


def grid_steps(run: Path, gepwb: str) -> dict[str, float]:
    """The smallest neighbour step of ``gepwb predict`` on a dense grid, per feature."""
    box = json.loads((run / "envelope.json").read_text())["box"]
    names = list(box)
    n = 201 if len(names) <= 2 else 41
    axes = [np.linspace(*box[k], n) for k in names]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(names))
    with tempfile.TemporaryDirectory() as tmp:
        data, pred = Path(tmp) / "grid.csv", Path(tmp) / "pred.csv"
        with data.open("w") as fh:
            fh.write(",".join(names) + "\n")
            fh.writelines(",".join(repr(float(v)) for v in row) + "\n" for row in G)
        subprocess.run([gepwb, "predict", str(run), "--data", str(data), "--out", str(pred)],
                       check=True, capture_output=True)
        with pred.open() as fh:
            V = np.array([float(r["y_pred"]) for r in csv.DictReader(fh)])
    V = V.reshape([n] * len(names))
    return {name: float(np.diff(V, axis=k).min()) for k, name in enumerate(names)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="gepwb evolve run folders")
    p.add_argument("--json", action="store_true", help="one JSON object a line")
    p.add_argument("--gepwb", default=str(Path(sys.executable).with_name("gepwb")),
                   help="the gepwb command for the grid (default: beside this Python)")
    args = p.parse_args(argv)
    for run in args.runs:
        rec = {"run": str(run), "shape": verdicts(run), "grid_min_step": grid_steps(run,
                                                                                 args.gepwb)}
        if args.json:
            print(json.dumps(rec))
            continue
        for v in rec["shape"]:
            lo, hi = v["bounds"]
            print(f"{run.name}: {v['constraint']} {v['verdict']} (recorded {v['recorded']}) "
                  f"by {v['method']}, bounds [{lo}, {hi}], {v['seconds']} s")
        steps = ", ".join(f"{k} {s:+.4g}" for k, s in rec["grid_min_step"].items())
        print(f"{run.name}: smallest grid step {steps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
