"""Code rules checked on the source (issue 21): no function longer than 60 lines.

A function's length is ``end_lineno - lineno + 1`` of its ``def`` node (from the ``def`` line
to its last line, docstring included), in gepwb/, baselines/ and rig/.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("gepwb", "baselines", "rig")
MAX_LINES = 60

#: functions still over the limit, as "path:function"; files other developers were changing
#: when the rule came in. This set must only shrink: remove an entry when its function is
#: split, never add one.
NOT_YET = frozenset({
    "gepwb/engine/algorithm.py:run_gep",
    "gepwb/engine/narx.py:fit",
    "gepwb/engine/kernel_numba.py:evaluator",
    "gepwb/engine/parallel.py:run_many",
    "gepwb/engine/regressor.py:fit",
    "gepwb/engine/regressor.py:_choose",
    "gepwb/cli/evolve.py:print_summary",
    "gepwb/workflows/evolve.py:evolve_steady",
    "gepwb/workflows/steady_run.py:write_steady_run",
})


def long_functions() -> dict[str, int]:
    """``{"path:function": lines}`` of every function over :data:`MAX_LINES` lines."""
    out: dict[str, int] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_LINES:
                        out[f"{path.relative_to(ROOT).as_posix()}:{node.name}"] = lines
    return out


def test_no_function_longer_than_60_lines() -> None:
    too_long = {k: v for k, v in long_functions().items() if k not in NOT_YET}
    assert not too_long, "functions over 60 lines (split them into helpers):\n" + "\n".join(
        f"  {k} ({v} lines)" for k, v in sorted(too_long.items()))


def test_not_yet_only_names_long_functions() -> None:
    """An entry whose function is now short (or gone) must leave NOT_YET: the set only
    shrinks."""
    stale = sorted(NOT_YET - set(long_functions()))
    assert not stale, "no longer over 60 lines, remove from NOT_YET: " + ", ".join(stale)


def test_the_rule_sees_a_long_function(tmp_path: Path) -> None:
    """The measure is the ``def`` line to the last line: 61 lines fail, 60 pass."""
    body = "\n".join(f"    x{i} = {i}" for i in range(59))
    tree = ast.parse(f"def f():\n{body}\n\ndef g():\n{body}\n    return x0\n")
    lengths = {n.name: n.end_lineno - n.lineno + 1 for n in ast.walk(tree)
               if isinstance(n, ast.FunctionDef)}
    assert lengths == {"f": 60, "g": 61}
