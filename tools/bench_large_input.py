"""Large-input benchmark (issue 22): how long a million-row CSV takes to load, and to evolve on.

Prints figures, asserts nothing (speed and memory goals are checked by benchmark commands, never
by timed tests). It writes a seeded ``ROWS`` x 4 CSV (``a, b, c, y`` uniform on [-3, 3], ``%.9g``)
into a temporary folder of its own, then, each in a fresh Python process:

- ``load``: ``gepwb.data.read_csv`` on it; prints the seconds, the peak resident memory
  (``ru_maxrss`` of that process, the figure ``/usr/bin/time -v`` calls "Maximum resident set
  size") and which reader took the file (numpy's C reader, or the general one);
- ``evolve`` (with ``--evolve``): ``gepwb evolve --target y --features a,b,c --runs 1
  --compact-runs 0 --jobs 1 --generations G --no-progress``; prints its wall
  seconds, CPU seconds and peak memory.

    python tools/bench_large_input.py                 # load only (a few seconds)
    python tools/bench_large_input.py --evolve        # and the 100-generation evolve (minutes)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LOAD_CODE = """
import json, resource, time
t = time.perf_counter()
import gepwb.data as gd
raw = gd.read_regular(gd.Path({path!r}))
fast = gd._fast_values(raw, None) is not None
del raw
ds = gd.read_csv({path!r}, require=['a', 'b', 'c', 'y'])
print(json.dumps({{"rows": ds.values.shape[0], "columns": ds.values.shape[1],
                  "seconds": time.perf_counter() - t, "fast_reader": fast,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def write_csv(folder: Path, rows: int) -> Path:
    """The seeded benchmark CSV (47 MB for a million rows)."""
    path = folder / "big.csv"
    values = np.random.default_rng(0).uniform(-3, 3, (rows, 4))
    np.savetxt(path, values, delimiter=",", fmt="%.9g", header="a,b,c,y", comments="")
    return path


def bench_load(path: Path) -> dict:
    """Load the CSV in a fresh process; its seconds, peak memory and reader."""
    res = subprocess.run([sys.executable, "-c", LOAD_CODE.format(path=str(path))],
                         capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_evolve(path: Path, folder: Path, generations: int) -> dict:
    """The evolve command on the CSV in a child process; wall, CPU (user+sys) and peak memory."""
    gepwb = Path(sys.executable).with_name("gepwb")
    cmd = [str(gepwb), "evolve", "--data", str(path), "--target", "y", "--features", "a,b,c",
           "--runs", "1", "--compact-runs", "0", "--jobs", "1", "--generations", str(generations),
           "--no-progress", "--out", str(folder / "run")]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode:
        raise SystemExit(f"evolve failed ({res.returncode}): {res.stderr.strip()[-400:]}")
    return {"seconds": wall,
            "cpu_seconds": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "peak_mb": after.ru_maxrss / 1024}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--evolve", action="store_true", help="also time the evolve command")
    ap.add_argument("--generations", type=int, default=100)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="gepwb-bench-") as tmp:
        folder = Path(tmp)
        path = write_csv(folder, args.rows)
        load = bench_load(path)
        size = os.path.getsize(path) / 1e6
        reader = "numpy's C reader" if load["fast_reader"] else "the general reader"
        print(f"load: {load['rows']} x {load['columns']} ({size:.0f} MB) in "
              f"{load['seconds']:.2f} s, peak {load['peak_mb']:.0f} MB, {reader}", flush=True)
        if args.evolve:
            ev = bench_evolve(path, folder, args.generations)
            print(f"evolve ({args.generations} generations, --jobs 1): {ev['seconds']:.0f} s wall,"
                  f" {ev['cpu_seconds']:.0f} s CPU, peak {ev['peak_mb']:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
