"""Twelve noise-free ground-truth equations (up to 3 variables) solved as a user would.

Each equation (engine-like formulas and textbook physics in the style of the Feynman
symbolic-regression set, Udrescu & Tegmark 2020) is sampled on 200 uniform random training
rows of its box and written to a CSV; ``gepwb evolve`` then runs on it with the CLI's defaults
plus ``--constants`` (only ``--data --target --features --seed --out --constants``, no test
split), exactly as a user would type it. The run folder's model (:func:`gepwb.load_run`) is
scored on 2000 further random rows of the same box: **solved** = test R^2 > 0.999.

Usage (from the repository root; about 12 CLI fits)::

    .venv/bin/python tools/ground_truth_check.py [--seed 0] [--only 1,5] [--json FILE]
        [--extra "--generations 500"] [--keep DIR]

It prints one line per equation (test R^2, formula size, wall and CPU time of the fit) and a
last line ``ground truth: solved N/12``. The exit code is 0 whatever the count (a measurement,
not a test). ``--pyoperon`` fits ``pyoperon.sklearn.SymbolicRegressor(random_state=SEED,
n_threads=1, max_evaluations=100000)`` on the same samples instead (run it from a scratch venv
with pyoperon, ``PYTHONPATH=.``), so the peer is measured the same way.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Equation:
    name: str
    variables: tuple[str, ...]
    box: tuple[tuple[float, float], ...]
    f: Callable[..., np.ndarray]
    text: str


EQUATIONS = (
    Equation("ideal-gas pressure", ("n", "T", "V"), ((1, 5), (250, 400), (1, 5)),
             lambda n, T, V: 8.314 * n * T / V, "p = 8.314 n T / V"),
    Equation("kinetic energy", ("m", "v"), ((1, 5), (1, 10)),
             lambda m, v: 0.5 * m * v**2, "E = m v^2 / 2"),
    Equation("brake power", ("torque", "speed"), ((20, 200), (1000, 6000)),
             lambda t, n: 2 * np.pi / 60 * t * n / 1000, "P = 2 pi T n / 60000 kW"),
    Equation("Gaussian (Feynman I.6.20a)", ("theta",), ((1, 3),),
             lambda th: np.exp(-th**2 / 2) / np.sqrt(2 * np.pi), "exp(-theta^2/2)/sqrt(2 pi)"),
    Equation("Coulomb (Feynman I.12.2 form)", ("q1", "q2", "r"), ((1, 5), (1, 5), (1, 5)),
             lambda a, b, r: a * b / r**2, "q1 q2 / r^2"),
    Equation("Willans-line fuel flow", ("speed", "torque"), ((800, 6000), (0, 150)),
             lambda n, t: 0.2 + 1e-4 * n + 2e-5 * t * n, "0.2 + 1e-4 n + 2e-5 T n"),
    Equation("air mass flow", ("rho", "vd", "speed"), ((1.0, 1.3), (1.5, 3.0), (800, 6000)),
             lambda rho, vd, n: 0.85 * rho * vd * n / 120, "0.85 rho Vd n / 120"),
    Equation("Lorentz force (Feynman I.12.11 form)", ("q", "E", "vB"),
             ((1, 5), (1, 5), (1, 5)), lambda q, e, vb: q * (e + vb), "q (E + v B)"),
    Equation("relativistic mass (Feynman I.10.7)", ("m0", "v"), ((1, 5), (0.0, 0.8)),
             lambda m0, v: m0 / np.sqrt(1 - v**2), "m0 / sqrt(1 - v^2)"),
    Equation("orifice flow", ("area", "rho", "dp"), ((1, 5), (1.0, 1.3), (100, 1000)),
             lambda a, rho, dp: 0.6 * a * np.sqrt(2 * rho * dp), "0.6 A sqrt(2 rho dp)"),
    Equation("thin lens (Feynman I.27.6)", ("d1", "d2", "n"), ((1, 5), (1, 5), (1, 5)),
             lambda d1, d2, n: 1 / (1 / d1 + n / d2), "1 / (1/d1 + n/d2)"),
    Equation("Arrhenius rate", ("A", "E", "T"), ((1, 5), (5000, 20000), (300, 1000)),
             lambda a, e, t: a * np.exp(-e / (8.314 * t)), "A exp(-E / (8.314 T))"),
)

N_TRAIN, N_TEST = 200, 2000


def sample(eq: Equation, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    lo = np.array([b[0] for b in eq.box], dtype=float)
    hi = np.array([b[1] for b in eq.box], dtype=float)
    X = lo + rng.random((n, lo.size)) * (hi - lo)
    return X, np.asarray(eq.f(*X.T), dtype=float)


def r2(y: np.ndarray, p: np.ndarray) -> float:
    with np.errstate(all="ignore"):
        ss = float(np.sum((y - p) ** 2))
    return 1.0 - ss / float(np.sum((y - y.mean()) ** 2)) if np.isfinite(ss) else -np.inf


def run_one(eq: Equation, k: int, seed: int, work: Path, extra: list[str]) -> dict:
    from gepwb import load_run

    X, y = sample(eq, N_TRAIN, 1000 * k + seed)
    Xt, yt = sample(eq, N_TEST, 1000 * k + seed + 500)
    csv = work / f"eq{k}.csv"
    header = ",".join([*eq.variables, "y"])
    np.savetxt(csv, np.column_stack([X, y]), delimiter=",", header=header, comments="",
               fmt="%.17g")
    out = work / f"run{k}"
    cmd = [sys.executable, "-m", "gepwb.cli.main", "evolve", "--data", str(csv), "--target", "y",
           "--features", ",".join(eq.variables), "--constants", "--seed", str(seed),
           "--out", str(out), "--json", "--quiet", "--overwrite", *extra]
    t0 = time.perf_counter()
    c0 = os.times()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    c1 = os.times()
    wall = time.perf_counter() - t0
    cpu = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    if proc.returncode != 0:
        return {"equation": eq.name, "error": proc.stderr.strip().splitlines()[-1:],
                "test_r2": -np.inf, "solved": False, "wall_s": wall, "cpu_s": cpu}
    summary = json.loads(proc.stdout)
    score = r2(yt, np.asarray(load_run(out).predict(Xt), dtype=float).ravel())
    return {"equation": eq.name, "truth": eq.text, "test_r2": score,
            "solved": bool(np.isfinite(score) and score > 0.999),
            "formula": summary.get("formula"), "size": summary.get("size"),
            "wall_s": wall, "cpu_s": cpu, "command": shlex.join(cmd)}


def run_pyoperon(eq: Equation, k: int, seed: int) -> dict:
    """pyoperon on the same samples (a peer, measured the same way)."""
    from pyoperon.sklearn import SymbolicRegressor

    X, y = sample(eq, N_TRAIN, 1000 * k + seed)
    Xt, yt = sample(eq, N_TEST, 1000 * k + seed + 500)
    t0, c0 = time.perf_counter(), time.process_time()
    est = SymbolicRegressor(random_state=seed, n_threads=1, max_evaluations=100_000).fit(X, y)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    score = r2(yt, np.asarray(est.predict(Xt), dtype=float).ravel())
    return {"equation": eq.name, "truth": eq.text, "test_r2": score,
            "solved": bool(np.isfinite(score) and score > 0.999), "size": None,
            "wall_s": wall, "cpu_s": cpu}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=0, help="evolution seed (and sample offset)")
    p.add_argument("--only", default=None, help="comma-separated equation numbers (1-12)")
    p.add_argument("--extra", default="", help="further gepwb evolve flags, quoted")
    p.add_argument("--json", default=None, help="write the per-equation results here")
    p.add_argument("--keep", default=None, help="keep the CSVs and run folders in this folder")
    p.add_argument("--pyoperon", action="store_true",
                   help="fit pyoperon on the same samples instead of gepwb evolve")
    args = p.parse_args(argv)
    picked = range(1, len(EQUATIONS) + 1) if not args.only else \
        [int(v) for v in args.only.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.keep or tmp)
        work.mkdir(parents=True, exist_ok=True)
        for k in picked:
            eq = EQUATIONS[k - 1]
            res = run_pyoperon(eq, k, args.seed) if args.pyoperon else \
                run_one(eq, k, args.seed, work, shlex.split(args.extra))
            rows.append(res)
            print(f"{k:2d} {res['equation']:38s} test R2 {res['test_r2']:.6f} "
                  f"{'solved' if res['solved'] else 'NOT solved'} size {res.get('size')} "
                  f"wall {res['wall_s']:.1f} s cpu {res['cpu_s']:.1f} s", flush=True)
    solved = sum(r["solved"] for r in rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float))
    who = "pyoperon " if args.pyoperon else ""
    print(f"{who}ground truth: solved {solved}/{len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
