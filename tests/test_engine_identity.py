"""The same seed gives the same run with and without numba, on every function set.

Both evaluators compute genes, linking and scores with the same operations in the same order
(sequential sums, the same linear-scaling formulas), and +, -, *, / are correctly rounded in
IEEE arithmetic, so every run must agree to the bit: the champion's formula.json, genes and
constants, and the best loss of every generation. exp, ln, log10, pow, sin, cos and tanh are
:mod:`gepwb.portable`'s on both paths (compiled on one, vectorised on the other, the same
operations), so the whole function set must agree too. The numpy side runs in a subprocess with
``GEPWB_DISABLE_NUMBA=1`` (which also runs the operators as plain Python).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from gepwb.engine.evaluate import HAVE_NUMBA

SCRIPT = r"""
import json, sys
import numpy as np
from gepwb import GEPRegressor
from gepwb.engine.evaluate import HAVE_NUMBA
from gepwb.export import formula_to_json

rng = np.random.default_rng(0)
X = rng.uniform(-3, 3, (40, 2))
y = X[:, 0] ** 2 + 3 * X[:, 1] - X[:, 0] * X[:, 1] / 2
variants = [{}, {"fitness": "mae", "linker": "mul", "linear_scaling": False},
            {"fitness": "r2", "selection": "roulette"},
            {"fitness": "selection-range", "n_constants": 0}]
out = {"numba": HAVE_NUMBA, "runs": {}}
for seed in range(int(sys.argv[1])):
    m = GEPRegressor(functions=sys.argv[2], generations=150, random_state=seed,
                     **variants[seed % len(variants)]).fit(X, y)
    out["runs"][seed] = {
        "formula": formula_to_json(m.best_), "genes": m.best_genes_.tolist(),
        "consts": [v.hex() for v in m.best_constants_.ravel().tolist()],
        "history": [float(h["train_loss"]).hex() for h in m.history_]}
print(json.dumps(out))
"""


def _runs(disable_numba: bool, n_seeds: int, functions: str = "+,-,*,/") -> dict:
    env = {k: v for k, v in os.environ.items() if k != "GEPWB_DISABLE_NUMBA"}
    if disable_numba:
        env["GEPWB_DISABLE_NUMBA"] = "1"
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(n_seeds), functions], env=env,
                          capture_output=True, text=True, timeout=600, check=True)
    return json.loads(proc.stdout)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed (nothing to compare)")
def test_numpy_and_numba_runs_are_identical_for_every_seed():
    compiled, plain = _runs(False, 12), _runs(True, 12)
    assert compiled["numba"] and not plain["numba"]
    for seed, run in compiled["runs"].items():
        assert run == plain["runs"][seed], f"seed {seed} differs"


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed (nothing to compare)")
def test_numpy_and_numba_runs_are_identical_with_every_builtin_function():
    every = "+,-,*,/,pow,exp,ln,log10,sqrt,sq,cube,inv,sin,cos,tanh"
    compiled, plain = _runs(False, 4, every), _runs(True, 4, every)
    for seed, run in compiled["runs"].items():
        assert run == plain["runs"][seed], f"seed {seed} differs"
