"""Deliberate-bug check: does the test suite notice a broken engine or metric?

Each mutation is one small bug, written as (file, exact old text, new text). For every mutation
the script makes a private copy of the repository (``git worktree add --detach`` of a commit,
HEAD by default, or a copy of the working tree with ``--working-tree``), applies that one bug
there, runs only the relevant test files in the copy (``python -m pytest -x``, slow tests
included) and records whether a test failed ("killed") or all passed ("SURVIVED"). The live
checkout is never modified. A mutation whose old text is no longer in the file (code moved)
is reported as "not applicable: text not found", never silently skipped.

Before the mutants, each group of test files is run once on an unmutated copy: a group that
fails there cannot judge its mutants, which are then reported as "baseline fails".

    .venv/bin/python tools/mutation_check.py                 # every mutation, against HEAD
    .venv/bin/python tools/mutation_check.py --only ris_root,mae_median
    .venv/bin/python tools/mutation_check.py --list
    .venv/bin/python tools/mutation_check.py --working-tree --json report.json

Exit code 0 when no mutation of issue 8's table survived or went unapplied, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

OPS = "gepwb/engine/operators.py"
METRICS = "gepwb/metrics.py"
SELECTION = "gepwb/engine/selection.py"
KARVA = "gepwb/engine/karva.py"
EVALUATE = "gepwb/engine/evaluate.py"

OP_TESTS = ("tests/test_operators_scripted.py", "tests/test_operator_distributions.py",
            "tests/test_engine_operators.py")
METRIC_TESTS = ("tests/test_metrics_values.py", "tests/test_data_metrics.py")
SELECTION_TESTS = ("tests/test_selection_vs_deap.py",)
KARVA_TESTS = ("tests/test_engine_evaluate.py", "tests/test_export.py")


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    in_table: bool = False  # one of the bugs of issue 8's table: must never survive


MUTATIONS: tuple[Mutation, ...] = (
    # ------------------------------------------------------------------ issue 8's table
    Mutation("ris_root", "RIS transposition inserts at position 1 instead of the root", OPS,
             "_insert(genes[i, g], 0, head, 0, element, k)",
             "_insert(genes[i, g], 0, head, 1, element, k)", OP_TESTS, True),
    Mutation("gene_swap", "gene transposition swaps two genes instead of shifting to the front",
             OPS,
             "            for h in range(g, 0, -1):\n"
             "                genes[i, h] = genes[i, h - 1]\n"
             "                consts[i, h] = consts[i, h - 1]\n",
             "            genes[i, g] = genes[i, 0]\n"
             "            consts[i, g] = consts[i, 0]\n", OP_TESTS, True),
    Mutation("head_terminals", "point mutation in the head draws only terminals", OPS,
             "            genes[i, g, p] = _int(u, pos, n_sym)\n",
             "            genes[i, g, p] = n_func + _int(u, pos, n_sym - n_func)\n", OP_TESTS,
             True),
    Mutation("inversion_noop", "inversion does nothing", OPS,
             "            while a < b:\n                t = genes[i, g, a]",
             "            while a > b:\n                t = genes[i, g, a]", OP_TESTS, True),
    Mutation("mae_median", "mae uses the median instead of the mean", METRICS,
             "return float(np.mean(np.abs(d - y)))", "return float(np.median(np.abs(d - y)))",
             METRIC_TESTS, True),
    Mutation("rmse_sqrt_mae", "rmse = sqrt(mae)", METRICS,
             "return math.sqrt(mse(y_true, y_pred))", "return math.sqrt(mae(y_true, y_pred))",
             METRIC_TESTS, True),
    Mutation("deap_selection_ignored", "a DEAP selection function passed by the user is ignored",
             SELECTION, "    if callable(name):\n        return deap_selector(name)",
             "    if callable(name):\n        return roulette", SELECTION_TESTS, True),
    Mutation("karva_ignores_dc", "the Karva decoder ignores the Dc domain", KARVA,
             "leaf_const[pos] = float(consts[int(dc[const_rank])])",
             "leaf_const[pos] = float(consts[0])", KARVA_TESTS, True),
    Mutation("karva_reversed_children", "the Karva decoder reverses a function's children",
             KARVA, "tuple(build(c0 + k) for k in range(prim.arity))",
             "tuple(build(c0 + k) for k in reversed(range(prim.arity)))", KARVA_TESTS, True),
    # the same two bugs in the numpy evaluator's own Karva reading (the tests run on it by
    # default, see --numba)
    Mutation("numpy_eval_ignores_dc", "the numpy evaluator ignores the Dc domain", EVALUATE,
             "values[gi, pi] = consts[gi, dc[gi, r]][:, None]",
             "values[gi, pi] = consts[gi, 0][:, None]", KARVA_TESTS),
    Mutation("numpy_eval_reversed_children", "the numpy evaluator reverses a function's children",
             EVALUATE, "args = [values[idx, c[idx] + k] for k in range(prim.arity)]",
             "args = [values[idx, c[idx] + k] for k in reversed(range(prim.arity))]",
             KARVA_TESTS),
    # ------------------------------------------------------------------ more operators
    Mutation("tail_any_symbol", "point mutation in the tail may draw a function", OPS,
             "            genes[i, g, p] = n_func + _int(u, pos, n_sym - n_func)\n",
             "            genes[i, g, p] = _int(u, pos, n_sym)\n", OP_TESTS),
    Mutation("gap_off_by_one", "geometric gap skips one position too many (rate too low)", OPS,
             "return int(g) if g < 4.0e18", "return int(g) + 1 if g < 4.0e18", OP_TESTS),
    Mutation("is_hits_root", "IS transposition may insert at the root", OPS,
             "at = 1 + _int(u, pos, head - 1)", "at = _int(u, pos, head)", OP_TESTS),
    Mutation("is_spills_into_tail", "IS insertion shifts the tail instead of the head's end",
             OPS, "_insert(genes[i, dst], 0, head, at, element, k)",
             "_insert(genes[i, dst], 0, coding, at, element, k)", OP_TESTS),
    Mutation("ris_no_function_scan", "RIS starts at the random point, function or not", OPS,
             "                if genes[i, g, p] < n_func:\n",
             "                if genes[i, g, p] >= 0:\n", OP_TESTS),
    Mutation("recombination_keeps_constants",
             "recombination never exchanges the constants of swapped genes", OPS,
             "    for g in range(g_lo, g_hi):", "    for g in range(g_lo, g_lo):", OP_TESTS),
    Mutation("two_point_to_end", "two-point recombination exchanges up to the end", OPS,
             "_swap(genes, consts, i, i + 1, lo, hi, gene_length)",
             "_swap(genes, consts, i, i + 1, lo, total, gene_length)", OP_TESTS),
    Mutation("gene_recombination_first_gene", "gene recombination always exchanges gene 0", OPS,
             "                g = _int(u, pos, G)\n                _swap(",
             "                g = 0 * _int(u, pos, G)\n                _swap(", OP_TESTS),
    Mutation("two_points_may_coincide", "the two random points may coincide", OPS,
             "    if b >= a:\n        b += 1", "    if b > a:\n        b += 1", OP_TESTS),
    Mutation("constant_range", "constant mutation ignores the range's low end", OPS,
             "lo + (hi - lo) * _u(u, pos)", "lo + hi * _u(u, pos)", OP_TESTS),
    Mutation("dc_last_constant_never", "Dc mutation never draws the last constant", OPS,
             "genes[i, g, coding + p] = _int(u, pos, n_const)",
             "genes[i, g, coding + p] = _int(u, pos, max(n_const - 1, 1))", OP_TESTS),
    Mutation("dc_inversion_in_head", "Dc inversion works on the head", OPS,
             "_inversion(genes, changed, stream.u, stream.pos, rate, spec.coding_length, "
             "spec.dc)",
             "_inversion(genes, changed, stream.u, stream.pos, rate, 0, spec.dc)", OP_TESTS),
    Mutation("dc_transposition_fixed_site", "Dc transposition always inserts at the Dc start",
             OPS, "at = _int(u, pos, dc)", "at = 0 * _int(u, pos, dc)", OP_TESTS),
    # ------------------------------------------------------------------ more metrics
    Mutation("r2_is_r_squared", "R2 computed as Pearson r squared", METRICS,
             "return 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan",
             "return r(y_true, y_pred) ** 2 if ss_tot > 0 else math.nan", METRIC_TESTS),
    Mutation("mape_divides_by_output", "MAPE / MRAE divide by the output, not the measurement",
             METRICS, "np.abs(d - y) / np.abs(d)", "np.abs(d - y) / np.abs(y)", METRIC_TESTS),
    Mutation("r_not_centred", "Pearson r without subtracting the means", METRICS,
             "dd, yy = d - d.mean(), y - y.mean()", "dd, yy = d, y", METRIC_TESTS),
    # ------------------------------------------------------------------ more selection
    Mutation("tournament_worst", "tournament picks the worst entrant", SELECTION,
             "winner = np.argmax(fitness[entrants], axis=1)",
             "winner = np.argmin(fitness[entrants], axis=1)", SELECTION_TESTS),
    Mutation("roulette_uniform", "roulette ignores fitness", SELECTION,
             'picks = cum.searchsorted(rng.random(k) * total, side="right")',
             "picks = rng.integers(0, fitness.size, k)", SELECTION_TESTS),
    Mutation("tournament_size_ignored", "tournament size fixed at 3", SELECTION,
             "return lambda f, k, rng: tournament(f, k, rng, tournament_size)",
             "return lambda f, k, rng: tournament(f, k, rng, 3)", SELECTION_TESTS),
)


@dataclass
class Outcome:
    name: str
    in_table: bool
    status: str  # killed | SURVIVED | not applicable: ... | baseline fails | error
    detail: str
    seconds: float


# ----------------------------------------------------------------------------- copies


def make_copy(dest: Path, ref: str | None) -> None:
    """A private copy of the repository at ``dest``: a detached worktree of ``ref``, or (ref
    None) the working tree's tracked and untracked-but-not-ignored files."""
    if ref is not None:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet",
                        str(dest), ref], check=True, capture_output=True)
        return
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard",
                             "-z"], check=True, capture_output=True).stdout.split(b"\0")
    for raw in listed:
        if not raw:
            continue
        rel = raw.decode()
        src = ROOT / rel
        if not src.is_file():  # deleted in the working tree
            continue
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dest / rel)


def drop_copy(dest: Path, ref: str | None) -> None:
    if ref is not None:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(dest)],
                       capture_output=True)
    shutil.rmtree(dest, ignore_errors=True)


def apply(copy: Path, m: Mutation) -> str | None:
    """Apply ``m`` in ``copy``; the reason it cannot be applied, or None."""
    path = copy / m.file
    if not path.is_file():
        return f"not applicable: {m.file} not found"
    text = path.read_text()
    n = text.count(m.old)
    if n == 0:
        return "not applicable: text not found"
    if n > 1:
        return f"not applicable: text found {n} times (ambiguous)"
    path.write_text(text.replace(m.old, m.new))
    return None


def run_tests(copy: Path, tests: tuple[str, ...], numba: bool, timeout: float) -> tuple[int, str]:
    present = [t for t in tests if (copy / t).is_file()]
    if not present:
        return 5, "no test files"
    env = dict(os.environ, PYTHONPATH=str(copy), MPLBACKEND="Agg",
               PYTHONDONTWRITEBYTECODE="1")
    if not numba:
        env["GEPWB_DISABLE_NUMBA"] = "1"
    # -m "" (after the ini file's -m 'not slow') runs the slow tests too
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-m", "",
           *present]
    try:
        proc = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return 124, "timed out"
    failed = [ln for ln in proc.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
    tail = proc.stdout.strip().splitlines()[-1:] or [""]
    return proc.returncode, (failed[0] if failed else tail[0])[:200]


# ----------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="HEAD", help="commit to mutate (default HEAD)")
    ap.add_argument("--working-tree", action="store_true",
                    help="mutate a copy of the working tree instead of a commit")
    ap.add_argument("--only", default="", help="comma-separated mutation names")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--numba", action="store_true",
                    help="run the tests with numba (default: GEPWB_DISABLE_NUMBA=1, which runs "
                    "the same operator source as plain Python and needs no compilation)")
    ap.add_argument("--timeout", type=float, default=900, help="seconds per test run")
    ap.add_argument("--json", default=None, help="write the outcomes as JSON to this file")
    args = ap.parse_args(argv)

    chosen = list(MUTATIONS)
    if args.only:
        names = set(args.only.split(","))
        unknown = names - {m.name for m in MUTATIONS}
        if unknown:
            ap.error(f"unknown mutations: {', '.join(sorted(unknown))}")
        chosen = [m for m in MUTATIONS if m.name in names]
    if args.list:
        for m in chosen:
            print(f"{m.name:32s} {'table' if m.in_table else '     '} {m.file}: {m.what}")
        return 0

    ref = None if args.working_tree else args.ref
    base = Path(tempfile.mkdtemp(prefix="gepwb-mut-"))
    outcomes: list[Outcome] = []
    try:
        baseline_ok: dict[tuple[str, ...], tuple[bool, str]] = {}
        for group in dict.fromkeys(m.tests for m in chosen):
            copy = base / f"baseline-{len(baseline_ok)}"
            make_copy(copy, ref)
            t0 = time.perf_counter()
            rc, detail = run_tests(copy, group, args.numba, args.timeout)
            drop_copy(copy, ref)
            baseline_ok[group] = (rc == 0, detail)
            print(f"baseline {' '.join(group)}: {'passes' if rc == 0 else 'FAILS: ' + detail}"
                  f" ({time.perf_counter() - t0:.0f} s)", flush=True)
        for k, m in enumerate(chosen):
            t0 = time.perf_counter()
            copy = base / f"mut-{k}-{m.name}"
            make_copy(copy, ref)
            try:
                reason = apply(copy, m)
                if reason:
                    status, detail = reason, ""
                elif not baseline_ok[m.tests][0]:
                    status, detail = "baseline fails", baseline_ok[m.tests][1]
                else:
                    rc, detail = run_tests(copy, m.tests, args.numba, args.timeout)
                    status = {0: "SURVIVED", 1: "killed", 124: "killed (timeout)"}.get(
                        rc, f"error (pytest exit {rc})")
            finally:
                drop_copy(copy, ref)
            out = Outcome(m.name, m.in_table, status, detail, time.perf_counter() - t0)
            outcomes.append(out)
            print(f"{m.name:32s} {'table' if m.in_table else '     '} {status:12s} "
                  f"{out.seconds:5.0f} s  {detail}", flush=True)
    finally:
        shutil.rmtree(base, ignore_errors=True)
        if ref is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], capture_output=True)

    survivors = [o.name for o in outcomes if o.status == "SURVIVED"]
    bad_table = [o.name for o in outcomes if o.in_table and not o.status.startswith("killed")]
    killed = sum(o.status.startswith("killed") for o in outcomes)
    print(f"\n{len(outcomes)} mutations: {killed} killed, "
          f"{len(survivors)} survived{': ' + ', '.join(survivors) if survivors else ''}; "
          f"table bugs not killed: {', '.join(bad_table) or 'none'}")
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(o) for o in outcomes], indent=1) + "\n")
    return 1 if bad_table else 0


if __name__ == "__main__":
    sys.exit(main())
