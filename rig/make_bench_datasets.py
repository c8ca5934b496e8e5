"""Write the bench-profile records of ``datasets/bench/`` (``python -m rig.make_bench_datasets``).

::

    python -m rig.make_bench_datasets --seed 0 --out datasets/bench

writes ``steady_state_81`` (seed S), ``prbs_2000`` (seed S) and ``square_wave`` (seed S + 1,
so that its noise is independent of the PRBS record's, as for the default datasets), each a CSV
and its ``.meta.json``, byte for byte the same for the same seed. All three are computed before
anything is written; a bad option is one ``gepwb: error: ...`` line and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from gepwb.data import Dataset, write_csv
from gepwb.errors import GepwbError
from rig import bench

#: file stem -> (protocol, seed offset)
FILES = {"steady_state_81": ("steady", 0), "prbs_2000": ("prbs", 0), "square_wave": ("square", 1)}


def make(seed: int = 0) -> dict[str, Dataset]:
    """The three bench records for ``seed`` (square wave: ``seed + 1``)."""
    return {stem: bench.PROTOCOLS[kind](seed + off) for stem, (kind, off) in FILES.items()}


def write(datasets: dict[str, Dataset], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [write_csv(out / f"{stem}.csv", ds.columns, ds.values, meta=ds.meta)
            for stem, ds in datasets.items()]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rig.make_bench_datasets",
                                description="write the bench-profile records (rig/bench.py)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (square wave: seed + 1)")
    p.add_argument("--out", default="datasets/bench", help="output folder (datasets/bench)")
    args = p.parse_args(argv)
    try:
        if args.seed < 0:
            raise GepwbError(f"seed must be >= 0, got {args.seed}")
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise GepwbError(f"--out {out} exists and is not a folder")
        t0 = time.perf_counter()
        paths = write(make(args.seed), out)
    except (GepwbError, OSError) as exc:
        print(f"gepwb: error: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    print(f"in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
