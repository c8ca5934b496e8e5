"""Checkpoints across processes (extend, resume after SIGKILL), without pickle, validated;
compiled kernels cached across processes; fitted models that pickle."""

from __future__ import annotations

import io
import json
import os
import pickle
import signal
import subprocess
import sys
import time
import zipfile

import joblib
import numpy as np
import pytest

from gepwb import GEPRegressor
from gepwb.engine.evaluate import HAVE_NUMBA
from gepwb.errors import GepwbError

# one small problem, fitted in a fresh interpreter: argv = generations, checkpoint, out, [stop]
SCRIPT = r"""
import json, sys, time
from pathlib import Path
import numpy as np
from gepwb import GEPRegressor
from gepwb.export import formula_to_json

generations, ckpt, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
stop = int(sys.argv[4]) if len(sys.argv) > 4 else None
rng = np.random.default_rng(0)
X = rng.uniform(1, 4, (30, 2))
y = X[:, 0] ** 2 + 3 * X[:, 1] / X[:, 0]

def slow_after(run, gen, loss):  # past ``stop`` generations, tell the parent and slow down
    if stop is not None and gen >= stop:
        Path(out + ".reached").touch()
        time.sleep(0.01)

m = GEPRegressor(population=20, generations=generations, random_state=7, n_runs=1,
                 checkpoint=ckpt if ckpt != "-" else None, on_generation=slow_after)
m.fit(X, y)
Path(out).write_text(json.dumps({"formula": formula_to_json(m.best_),
                                 "evals": m.n_evaluations_,
                                 "losses": [float(h["train_loss"]).hex() for h in m.history_]}))
"""


_CACHE: dict[str, str] = {}  # one kernel cache folder for the subprocesses of this module


def _fit(tmp_path, generations: int, ckpt: str, name: str, **popen) -> subprocess.Popen:
    out = str(tmp_path / name)
    env = {**os.environ, "GEPWB_CACHE_DIR": _CACHE.setdefault("dir", str(tmp_path / "cache"))}
    env.update(popen.pop("env", {}))
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(generations), ckpt, out,
                             *popen.pop("args", [])], env=env, **popen)


def _result(tmp_path, generations: int, ckpt: str, name: str) -> dict:
    assert _fit(tmp_path, generations, ckpt, name).wait(timeout=600) == 0
    return json.loads((tmp_path / name).read_text())


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    path = tmp_path_factory.mktemp("full")
    return _result(path, 3000, "-", "full.json")


def test_extending_1500_to_3000_in_a_new_process_is_the_uninterrupted_run(tmp_path,
                                                                         uninterrupted):
    ck = str(tmp_path / "run.ckpt")
    first = _result(tmp_path, 1500, ck, "first.json")
    assert len(first["losses"]) == 1501
    extended = _result(tmp_path, 3000, ck, "extended.json")
    assert extended == uninterrupted


def test_resuming_after_sigkill_is_the_uninterrupted_run(tmp_path, uninterrupted):
    ck = tmp_path / "run.ckpt"
    proc = _fit(tmp_path, 3000, str(ck), "killed.json", args=["1250"])
    reached = tmp_path / "killed.json.reached"
    deadline = time.monotonic() + 300
    while not reached.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert not (tmp_path / "killed.json").exists()
    with np.load(ck, allow_pickle=False) as z:  # a checkpoint at least every 100 generations
        gen = json.loads(z["meta"].tobytes())["gen"]
    assert gen % 100 == 0 and 1200 <= gen < 3000
    assert _result(tmp_path, 3000, str(ck), "resumed.json") == uninterrupted


def _problem():
    rng = np.random.default_rng(0)
    X = rng.uniform(1, 4, (30, 2))
    return X, X[:, 0] ** 2 + 3 * X[:, 1]


def _bad_checkpoint(path, kind: str, good: bytes) -> None:
    if kind == "truncated":
        path.write_bytes(good[: len(good) // 2])
    elif kind == "garbage":
        path.write_bytes(b"\x00not a checkpoint" * 50)
    elif kind == "pickle":  # a crafted pickle: would create a file if it were ever executed
        marker = path.with_name("executed")
        payload = pickle.dumps(type("Evil", (), {
            "__reduce__": lambda self: (open, (str(marker), "w"))})())
        path.write_bytes(payload)
    elif kind == "object-array":  # an npz whose array needs pickle to load
        buf = io.BytesIO()
        np.savez(buf, meta=np.array([{"a": 1}], dtype=object))
        path.write_bytes(buf.getvalue())
    elif kind in ("shape", "meta"):
        with zipfile.ZipFile(io.BytesIO(good)) as z:
            arrays = {n[:-4]: np.load(io.BytesIO(z.read(n))) for n in z.namelist()}
        if kind == "shape":
            arrays["genes"] = arrays["genes"][:, :1]
        else:
            arrays["meta"] = np.frombuffer(b'{"format": "gepwb.checkpoint", "version": 1, '
                                           b'"fingerprint": 3}', dtype=np.uint8)
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path.write_bytes(buf.getvalue())


@pytest.mark.parametrize("kind", ["truncated", "garbage", "pickle", "object-array", "shape",
                                  "meta"])
def test_corrupt_foreign_or_crafted_checkpoints_give_one_line(tmp_path, kind):
    X, y = _problem()
    ck = tmp_path / "run.ckpt"
    kw = dict(population=12, generations=6, random_state=1, checkpoint=str(ck), n_runs=1)
    GEPRegressor(**kw).fit(X, y)
    good = ck.read_bytes()
    _bad_checkpoint(ck, kind, good)
    with pytest.raises(GepwbError) as info:
        GEPRegressor(**kw).fit(X, y)
    assert "\n" not in str(info.value) and str(ck) in str(info.value)
    assert not (tmp_path / "executed").exists()


def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    X, y = _problem()
    ck = str(tmp_path / "run.ckpt")
    GEPRegressor(population=12, generations=6, random_state=1, checkpoint=ck).fit(X, y)
    for other in (dict(random_state=2), dict(head=5), dict(functions="+,-,*")):
        kw = {**dict(population=12, generations=6, random_state=1, checkpoint=ck), **other}
        with pytest.raises(GepwbError, match="another run"):
            GEPRegressor(**kw).fit(X, y)
    with pytest.raises(GepwbError, match="another run"):
        GEPRegressor(population=12, generations=6, random_state=1, checkpoint=ck).fit(X, y + 1)


def test_the_fingerprint_is_made_of_names_and_numbers():
    from functools import partial

    from deap import tools

    from gepwb.engine.algorithm import GEPConfig
    from gepwb.engine.checkpoint import fingerprint
    from gepwb.engine.genome import GenomeSpec

    spec = GenomeSpec.build(head=4, n_genes=2, feature_names=["a"], functions="+,*")
    XT, y = np.ones((1, 5)), np.arange(5.0)
    seed = np.random.SeedSequence(3).spawn(2)[1]
    fps = {fingerprint(spec, GEPConfig(selection=partial(tools.selTournament, tournsize=k)),
                       XT, y, seed) for k in (3, 3)}
    assert len(fps) == 1  # two partial objects, the same names and numbers
    other = fingerprint(spec, GEPConfig(selection=partial(tools.selTournament, tournsize=4)),
                        XT, y, seed)
    assert other not in fps


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compiled_kernels_are_cached_for_the_next_process(tmp_path):
    probe = ("import numpy as np; from gepwb import GEPRegressor;"
             "from gepwb.engine import kernel_numba as k;"
             "X, y = np.arange(20.0)[:, None], np.arange(20.0) ** 2;"
             "GEPRegressor(generations=2, population=8, random_state=0).fit(X, y);"
             "GEPRegressor(generations=2, population=8, random_state=0, linker='add').fit(X, y);"
             "m = k.build()[0];"
             "print(sum(m._evaluate_and_score.stats.cache_hits.values()),"
             "      sum(m._weighted_moments_serial.stats.cache_hits.values()))")
    env = {**os.environ, "GEPWB_CACHE_DIR": str(tmp_path)}
    hits = [subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                           text=True, check=True, timeout=600).stdout.split()[-2:]
            for _ in range(2)]
    # compiled once, then loaded from numba's cache (the add and the weighted linker's kernels)
    assert hits == [["0", "0"], ["1", "1"]]


def test_a_fitted_model_survives_pickle_and_joblib(tmp_path):
    X, y = _problem()
    model = GEPRegressor(generations=15, population=16, random_state=3,
                         functions="+,-,*,/,sqrt").fit(X, y)
    again = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(again.predict(X), model.predict(X))
    joblib.dump(model, tmp_path / "model.joblib")
    loaded = joblib.load(tmp_path / "model.joblib")
    np.testing.assert_array_equal(loaded.predict(X), model.predict(X))
    assert loaded.sympy() == model.sympy() and loaded.get_params() == model.get_params()
