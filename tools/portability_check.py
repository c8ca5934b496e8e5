"""Check that the same seed gives the same result whatever the CPU, by emulating other CPUs.

    python tools/portability_check.py [--quick] [--keep DIR] [--only NAME ...]

Runs a set of fits once natively and once under each emulated configuration below, then
compares the results byte for byte: ``formula.json`` and ``predictions.csv`` of every run
folder, and for the report's steady fits the scores JSON. Each configuration changes what the
libraries choose at run time on this machine:

- ``OPENBLAS_CORETYPE``: OpenBLAS's kernels (BLAS and LAPACK), e.g. Sandybridge (AVX, no FMA),
  Prescott (SSE3 only) instead of the host's Haswell or SkylakeX ones;
- ``NPY_DISABLE_CPU_FEATURES``: numpy's dispatched loops (its AVX2/FMA3 ``X86_V3`` and
  AVX-512 ``X86_V4`` groups: sums, ``exp``/``log``/``sin``/``tanh`` kernels, SVML);
- ``NUMBA_CPU_NAME``: numba's code generation (``generic`` x86-64, ``sandybridge``, ...);
- ``GLIBC_TUNABLES=glibc.cpu.hwcaps=...``: glibc's choice of its FMA/AVX2 ``libm`` variants
  (``exp``, ``log``, ``pow``, ``sin``, ... that numba and scipy's ufuncs call).

Fits (``--quick`` gives smaller budgets, for CI): the README's main job (rig torque map, GEP),
a dynamic fit of the README (``evolve-narx`` on the PRBS record, validated on the square wave),
the two steady torque fits (GEP, ANN) whose scores the committed report holds
(``results/replication``), and the report's Hammerstein table, which stays on BLAS/LAPACK: for
it the largest relative difference across configurations is printed (the spread the committed
report's tests allow for, 1e-6: Sandybridge's OpenBLAS kernels give 1.5e-7 on the
ill-conditioned high orders). Exit 0 when every configuration gives the bytes of the native
run (the Hammerstein table: within 1e-6), 1 with the differing files otherwise, 2 when a
command fails.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the emulated configurations, by name: environment variables set for the run
CONFIGS: dict[str, dict[str, str]] = {
    "native": {},
    "sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge", "NPY_DISABLE_CPU_FEATURES": "X86_V3",
                    "NUMBA_CPU_NAME": "generic"},
    "prescott": {"OPENBLAS_CORETYPE": "Prescott", "NPY_DISABLE_CPU_FEATURES": "X86_V3",
                 "NUMBA_CPU_NAME": "generic",
                 "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX,-AVX_Usable,-AVX2_Usable,"
                                   "-FMA_Usable"},
    "haswell": {"OPENBLAS_CORETYPE": "Haswell", "NUMBA_CPU_NAME": "haswell"},
}

GEPWB = [sys.executable, "-m", "gepwb.cli.main"]


def fits(quick: bool) -> dict[str, list[str]]:
    """The commands, by name (``{out}`` is replaced by the run folder)."""
    gens, runs = ("300", "2") if quick else ("2000", "4")
    return {
        "readme-main": [*GEPWB, "evolve", "--data", "steady_state_81", "--target", "torque_nm",
                        "--features", "spark_advance_deg,throttle_pct,speed_rpm",
                        "--test-size", "18", "--seed", "0", "--generations", gens,
                        "--runs", runs, "--jobs", "2", "--functions",
                        "+,-,*,/,sqrt,exp,ln,sq", "--no-progress", "--out", "{out}"],
        "readme-narx": [*GEPWB, "evolve-narx", "--data", "prbs_2000", "--validate",
                        "square_wave", "--input", "throttle_pct", "--output", "torque_nm",
                        "--seed", "0", "--no-progress", "--out", "{out}"],
        "report-steady": [sys.executable, str(ROOT / "tools" / "portability_check.py"),
                          "--report-fits", "{out}"],
        "report-hammerstein": [sys.executable, str(ROOT / "tools" / "portability_check.py"),
                               "--report-sweeps", "{out}"],
    }


#: fits whose numbers may differ across CPUs (BLAS/LAPACK kept), within this relative spread
TOLERANT = {"report-hammerstein": 1e-6}


def report_fits(out: Path) -> None:
    """The committed report's steady torque fits (GEP and ANN), scores into ``out``."""
    from gepwb.workflows import report_steady

    rep = json.loads((ROOT / "results" / "replication" / "report.json").read_text())
    data = str(ROOT / rep["data"]["steady"]["path"])
    out.mkdir(parents=True, exist_ok=True)
    for kind in ("GEP", "ANN"):
        params = rep["budget"]["ann" if kind == "ANN" else "gep"]
        res = report_steady.fit_steady(data, "torque_nm", kind, params, rep["seed"],
                                       rep["test_size"])
        scores = {"train": res["train"], "test": res["test"]}
        (out / f"{kind}.json").write_text(json.dumps(scores, sort_keys=True, default=float))


def report_sweeps(out: Path) -> None:
    """The committed report's Hammerstein table (orders 1-7, as tests/test_report_committed.py
    recomputes it) into ``out``: its RLS and least squares stay on BLAS/LAPACK."""
    from gepwb.workflows import report_dynamic

    rep = json.loads((ROOT / "results" / "replication" / "report.json").read_text())
    args = {"train_csv": str(ROOT / rep["data"]["train"]["path"]),
            "val_csv": str(ROOT / rep["data"]["validation"]["path"]),
            "samples": rep["budget"]["samples"], "seed": rep["seed"]}
    rows = [report_dynamic.sweep_entry("hammerstein", {"na": m, "nb": m}, {"order": 1},
                                       **args)[0] for m in range(1, 8)]
    rows = [{k: v for k, v in r.items() if k != "fit_seconds"} for r in rows]
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(rows, sort_keys=True, default=float))


def numbers(obj) -> list[float]:
    if isinstance(obj, dict):
        return [v for k in sorted(obj) for v in numbers(obj[k])]
    if isinstance(obj, list):
        return [v for x in obj for v in numbers(x)]
    return [float(obj)] if isinstance(obj, (int, float)) and not isinstance(obj, bool) else []


def spread(a: Path, b: Path) -> float:
    """The largest relative difference between the numbers of two JSON files."""
    x, y = numbers(json.loads(a.read_text())), numbers(json.loads(b.read_text()))
    if len(x) != len(y):
        return float("inf")
    return max((abs(u - v) / max(abs(u), abs(v)) for u, v in zip(x, y, strict=True)
                if u != v), default=0.0)


def run_one(name: str, argv: list[str], config: str, root: Path) -> tuple[Path, float]:
    out = root / config / name
    env = {**os.environ, **CONFIGS[config]}
    t0 = time.perf_counter()
    proc = subprocess.run([a.replace("{out}", str(out)) for a in argv], env=env, cwd=ROOT,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        print(f"portability_check: {name} under {config} failed (exit {proc.returncode}): "
              f"{' | '.join(tail)}", file=sys.stderr)
        raise SystemExit(2)
    return out, time.perf_counter() - t0


def compared_files(folder: Path) -> list[Path]:
    names = ("formula.json", "predictions.csv", "GEP.json", "ANN.json", "sweep.json")
    return sorted(p for p in folder.rglob("*") if p.name in names)


def differences(base: Path, other: Path, rel: float = 0.0) -> list[str]:
    found = []
    for f in compared_files(base):
        g = other / f.relative_to(base)
        if not g.is_file():
            found.append(f"{g}: missing")
        elif rel and f.suffix == ".json":
            worst = spread(f, g)
            print(f"    {g.relative_to(other.parent.parent)}: largest relative difference "
                  f"{worst:.3g} (allowed {rel:g})")
            if worst > rel:
                found.append(f"{g}: relative difference {worst:.3g} above {rel:g}")
        elif f.read_bytes() != g.read_bytes():
            diff = difflib.unified_diff(f.read_text().splitlines(), g.read_text().splitlines(),
                                        lineterm="", n=0)
            found.append(f"{g}: differs\n    " + "\n    ".join(list(diff)[2:8]))
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller budgets (CI)")
    ap.add_argument("--only", nargs="*", help="fit names to run (default: all)")
    ap.add_argument("--configs", nargs="*", default=list(CONFIGS), help="configurations")
    ap.add_argument("--keep", type=Path, help="keep the run folders here")
    ap.add_argument("--report-fits", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--report-sweeps", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.report_fits:
        report_fits(args.report_fits)
        return 0
    if args.report_sweeps:
        report_sweeps(args.report_sweeps)
        return 0
    root = Path(tempfile.mkdtemp(prefix="gepwb-portability-"))
    bad = []
    try:
        for name, cmd in fits(args.quick).items():
            if args.only and name not in args.only:
                continue
            base = None
            for config in args.configs:
                out, secs = run_one(name, cmd, config, root)
                status = "reference"
                if base is None:
                    base = out
                else:
                    diff = differences(base, out, TOLERANT.get(name, 0.0))
                    bad += diff
                    status = "identical" if not diff else f"{len(diff)} file(s) differ"
                print(f"{name:14s} {config:12s} {secs:7.1f} s  {status}", flush=True)
    finally:
        if args.keep:
            shutil.copytree(root, args.keep, dirs_exist_ok=True)
        shutil.rmtree(root, ignore_errors=True)
    for line in bad:
        print(line)
    print("portability check: " + ("every configuration gives the same bytes" if not bad
                                    else f"{len(bad)} difference(s)"))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
