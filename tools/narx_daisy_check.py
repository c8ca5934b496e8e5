"""GEP-NARX on the DaISy records (KU Leuven ESAT-SISTA's database for the identification of
systems): free-run test RMSE against SysIdentPy FROLS's figures.

    python tools/narx_daisy_check.py --daisy PATH [--method multigene|evolve] [--only NAME]

PATH is a folder you give holding ``exchanger.csv`` (columns ``q``, ``th``: liquid-saturated
steam heat exchanger, DaISy 97-002), ``dryer.csv`` and ``ballbeam.csv`` (columns ``u``, ``y``:
DaISy 96-006 and 96-004). Splits: the exchanger's first 2000 samples to fit and the next 2000
to validate; the dryer's and the ball and beam's first 500 to fit and last 500 to validate.
The orders are chosen on the training record (``GEPNARX.select_orders``), never on the
validation half; everything else is GEPNARX's default. Prints one line per record: the
orders, the free-run validation RMSE, the output's std, the fit's seconds, and FROLS's best
(degree 1-3 and several lags, chosen on the validation half itself).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

from gepwb.engine.narx import GEPNARX

#: record -> (input column, output column, training samples, validation slice, FROLS's best)
RECORDS = {
    "exchanger": ("q", "th", 2000, slice(2000, 4000), 0.725),
    "dryer": ("u", "y", 500, slice(-500, None), 0.1083),
    "ballbeam": ("u", "y", 500, slice(-500, None), 0.0529),
}


def read(path: Path, u_col: str, y_col: str) -> tuple[np.ndarray, np.ndarray]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    return (np.array([float(r[u_col]) for r in rows]), np.array([float(r[y_col]) for r in rows]))


def check(folder: Path, name: str, method: str) -> str:
    u_col, y_col, n_fit, val, peer = RECORDS[name]
    u, y = read(folder / f"{name}.csv", u_col, y_col)
    t0, w0 = time.process_time(), time.perf_counter()
    orders, _ = GEPNARX.select_orders(u[:n_fit], y[:n_fit], method=method)
    model = GEPNARX(**orders, method=method).fit(u[:n_fit], y[:n_fit])
    seconds, wall = time.process_time() - t0, time.perf_counter() - w0
    uv, yv = u[val], y[val]
    sim = model.simulate(uv, yv)
    m = model.max_lag_
    rmse = math.sqrt(float(np.mean((sim[m:] - yv[m:]) ** 2)))
    return (f"{name}: orders {orders}, free-run validation RMSE {rmse:.4f} (std {np.std(yv):.4f}),"
            f" {seconds:.1f} s CPU, {wall:.1f} s wall; SysIdentPy FROLS {peer}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--daisy", required=True, type=Path, help="folder holding the records")
    p.add_argument("--method", default="multigene", choices=("multigene", "evolve"))
    p.add_argument("--only", choices=sorted(RECORDS), default=None)
    args = p.parse_args(argv)
    for name in [args.only] if args.only else list(RECORDS):
        if not (args.daisy / f"{name}.csv").is_file():
            print(f"narx_daisy_check: no {name}.csv in {args.daisy}", file=sys.stderr)
            return 2
        print(check(args.daisy, name, args.method), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
