"""Calibrate the bench profile's one free term, the test-to-test repeatability (rig/bench.py).

Run from the repository root (about 3 minutes on one core)::

    python datasets/bench/calibrate_bench.py

For each repeatability on a grid it makes the bench steady-state table for noise seeds 0..7,
fits the §8.2.1 ANN exactly as ``gepwb baseline ann`` does by default (3-13-1 SteadyANN,
Levenberg-Marquardt, 5 restarts, 3000 evaluations, weight decay 1e-6, seed 0, the 63/18 split
of ``split_indices(81, test_size=18, seed=0)``) and records the torque test MAPE. The
repeatability whose seed-mean MAPE is Table 8.2's 1.74 % is found by linear interpolation on
the grid and rounded to 0.0005; the result goes to ``datasets/bench/calibration.json``, and
``rig.bench.REPEATABILITY_REL_STD`` is set to it by hand (the script says whether it matches).
This script lives outside ``rig/`` because ``rig`` and ``baselines`` do not import each other.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from baselines.ann import SteadyANN
from gepwb import metrics
from gepwb.data import split_indices, write_json
from rig import bench

FEATURES = ["spark_advance_deg", "throttle_pct", "speed_rpm"]
GRID = [0.0, 0.0025, 0.005, 0.0075, 0.01, 0.0125]
SEEDS = range(8)
TARGET_MAPE = 1.74  # Table 8.2: ANN torque test MAPE
OUT = Path(__file__).resolve().parent / "calibration.json"


def ann_scores(ds, target: str) -> dict[str, float]:
    """Train/test R and MAPE of the CLI's default ANN on the 63/18 split."""
    X, y = ds.matrix(FEATURES), ds.column(target)
    train, test = split_indices(ds.n_rows, test_size=18, seed=0)
    hidden = 15 if "bsfc" in target else 13
    model = SteadyANN(hidden=hidden, n_restarts=5, max_nfev=3000, weight_decay=1e-6,
                      random_state=0).fit(X[train], y[train])
    pred = model.predict(X)
    return {"train_R": metrics.r(y[train], pred[train]),
            "train_MAPE": metrics.mape(y[train], pred[train]),
            "test_R": metrics.r(y[test], pred[test]),
            "test_MAPE": metrics.mape(y[test], pred[test])}


def main() -> int:
    t0 = time.perf_counter()
    base = bench.BenchProfile()
    rows = []
    for rel in GRID:
        prof = replace(base, repeatability_rel_std=rel)
        mapes = [ann_scores(bench.steady_state(s, profile=prof), "torque_nm")["test_MAPE"]
                 for s in SEEDS]
        rows.append({"repeatability_rel_std": rel, "torque_test_mape": mapes,
                     "mean": float(np.mean(mapes))})
        print(f"repeatability {rel:.4f}: torque test MAPE mean {np.mean(mapes):.3f} % "
              f"(seeds {', '.join(f'{m:.2f}' for m in mapes)})", flush=True)
    means = np.array([r["mean"] for r in rows])
    if not np.all(np.diff(means) > 0):
        print("the seed-mean MAPE is not increasing on the grid; widen SEEDS", file=sys.stderr)
        return 1
    fitted = float(np.interp(TARGET_MAPE, means, GRID))
    chosen = round(fitted / 0.0005) * 0.0005
    write_json(OUT, {
        "target": "Table 8.2: ANN torque test MAPE 1.74 %",
        "ann": "SteadyANN hidden 13, n_restarts 5, max_nfev 3000, weight_decay 1e-6, "
               "random_state 0; split_indices(81, test_size=18, seed=0)",
        "noise_seeds": list(SEEDS), "grid": rows,
        "interpolated": fitted, "chosen": chosen,
        "command": "python datasets/bench/calibrate_bench.py",
    })
    same = abs(chosen - bench.REPEATABILITY_REL_STD) < 1e-12
    print(f"interpolated {fitted:.5f}, rounded {chosen:.4f}; rig.bench.REPEATABILITY_REL_STD = "
          f"{bench.REPEATABILITY_REL_STD} ({'matches' if same else 'UPDATE IT'}); "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
