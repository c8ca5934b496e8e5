"""Check that the committed report (results/replication/) is what its command produces.

    python tools/check_replication.py [--committed results/replication] [--rel 0] [--keep DIR]

Runs the command recorded in the committed ``report.json`` (``gepwb report ... --jobs 2``) from
the repository root, into a temporary folder instead of the committed one, and compares the
two ``report.json`` files value by value: every number, string, flag and list length, at every
path. Left out, because they are not results: wall and fit times (``seconds``,
``fit_seconds``, and the timing columns of the tables), the package versions (``versions``
and the Versions table) and the output folder in the recorded command. Exit 0 when they agree,
1 with the differing paths (the first 30) otherwise, 2 when the command fails.

Numbers are compared exactly by default (``--rel 0``): the same seed on the same data must give
the same bits. ``--rel`` allows a relative tolerance, for instance to compare a report made on
another machine, whose BLAS may round the last digits differently. The largest relative
difference found is printed either way. Takes as long as the report (minutes).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: keys whose values are timings or versions, not results
SKIP_KEYS = {"seconds", "fit_seconds", "versions"}
#: table columns that are timings
TIMING_COLUMNS = {"fit seconds", "fit s"}


def regenerate_command(command: str, out: Path) -> list[str]:
    """The recorded ``gepwb report ...`` command as argv writing to ``out`` (``--out`` replaced,
    ``--overwrite`` dropped: the temporary folder is new)."""
    argv = shlex.split(command)
    if argv[:2] != ["gepwb", "report"]:
        raise SystemExit(f"check_replication: not a gepwb report command: {command}")
    args, skip = [], False
    for a in argv[1:]:
        if skip:
            skip = False
            continue
        if a == "--out":
            skip = True
            continue
        if a.startswith("--out=") or a == "--overwrite":
            continue
        args.append(a)
    return [*args, "--out", str(out)]


def _without_timings(rep: dict[str, Any]) -> dict[str, Any]:
    """``report.json`` with the timing columns of its tables and the Versions table removed."""
    rep = dict(rep)
    tables = {}
    for key, t in rep.get("tables", {}).items():
        if key == "versions":
            continue
        keep = [i for i, c in enumerate(t["columns"]) if c not in TIMING_COLUMNS]
        tables[key] = {**t, "columns": [t["columns"][i] for i in keep],
                       "rows": [[row[i] for i in keep] for row in t["rows"]]}
    rep["tables"] = tables
    return rep


def differences(committed: Any, new: Any, rel: float = 0.0, path: str = ""
                ) -> Iterator[tuple[str, Any, Any, float]]:
    """``(path, committed, new, relative difference)`` for every value that differs.

    Dicts must have the same keys (those in :data:`SKIP_KEYS` are not compared), lists the same
    length; numbers agree when ``|a - b| <= rel * max(|a|, |b|)`` (exactly with ``rel = 0``);
    everything else must be equal. The relative difference is reported for numbers that agree
    too (as the fourth item, with committed and new both None), so the caller can show the
    largest.
    """
    if isinstance(committed, dict) and isinstance(new, dict):
        for k in sorted(set(committed) | set(new)):
            if k in SKIP_KEYS:
                continue
            if k not in committed or k not in new:
                yield (f"{path}/{k}", committed.get(k, "<missing>"), new.get(k, "<missing>"),
                       math.inf)
                continue
            yield from differences(committed[k], new[k], rel, f"{path}/{k}")
    elif isinstance(committed, list) and isinstance(new, list):
        if len(committed) != len(new):
            yield (f"{path} (length)", len(committed), len(new), math.inf)
            return
        for i, (a, b) in enumerate(zip(committed, new, strict=True)):
            yield from differences(a, b, rel, f"{path}[{i}]")
    elif (isinstance(committed, (int, float)) and isinstance(new, (int, float))
          and not isinstance(committed, bool) and not isinstance(new, bool)):
        scale = max(abs(committed), abs(new))
        d = abs(committed - new) / scale if scale else 0.0
        if abs(committed - new) > rel * scale:
            yield path, committed, new, d
        elif d:
            yield path, None, None, d
    elif committed != new:
        yield path, committed, new, math.inf


def compare(committed: dict[str, Any], new: dict[str, Any], rel: float = 0.0
            ) -> tuple[list[tuple[str, Any, Any, float]], tuple[str, float]]:
    """The differing values of two report.json objects (see :func:`differences`), with the
    recorded commands made equal, and the largest relative difference among the numbers."""
    new = json.loads(json.dumps(new).replace(json.dumps(new["command"])[1:-1],
                                             json.dumps(committed["command"])[1:-1]))
    found, largest = [], ("", 0.0)
    for path, a, b, d in differences(_without_timings(committed), _without_timings(new), rel):
        if a is None and b is None:
            largest = max(largest, (path, d), key=lambda x: x[1])
        else:
            found.append((path, a, b, d))
            if math.isfinite(d):
                largest = max(largest, (path, d), key=lambda x: x[1])
    return found, largest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--committed", default=str(ROOT / "results" / "replication"),
                   help="the committed report folder")
    p.add_argument("--rel", type=float, default=0.0,
                   help="relative tolerance on numbers (default 0: exact)")
    p.add_argument("--keep", default=None, metavar="DIR",
                   help="write the regenerated report to DIR (new) instead of a temporary one")
    args = p.parse_args(argv)
    committed = json.loads((Path(args.committed) / "report.json").read_text(encoding="utf-8"))
    with tempfile.TemporaryDirectory(prefix="gepwb-check-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp) / "report"
        cmd = [sys.executable, "-m", "gepwb.cli.main", *regenerate_command(
            committed["command"], out.resolve())]
        print("running:", shlex.join(cmd[2:]), flush=True)
        proc = subprocess.run(cmd, cwd=ROOT)
        if proc.returncode != 0:
            print(f"check_replication: the command failed (exit {proc.returncode})")
            return 2
        new = json.loads((out / "report.json").read_text(encoding="utf-8"))
    found, (where, largest) = compare(committed, new, args.rel)
    print(f"largest relative difference between numbers: {largest:.3g}"
          + (f" at {where}" if where else ""))
    if found:
        print(f"{len(found)} value(s) differ (tolerance rel {args.rel:g}):")
        for path, a, b, _ in found[:30]:
            print(f"  {path}: committed {a!r}, now {b!r}")
        return 1
    print(f"results/replication matches: every value of report.json agrees "
          f"({'exactly' if args.rel == 0 else f'within rel {args.rel:g}'}; timings and "
          "versions left out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
