"""One run on several cores: rows evaluated on threads give the same bits as one thread.

The compiled evaluator splits the rows into chunks (evaluation, linking) and the individuals
into chunks (scoring, every sum still over one individual's rows in order); the results are
compared bit for bit with one thread and with the pure-numpy evaluator.
"""

from __future__ import annotations

import os
import signal
from dataclasses import replace

import numpy as np
import pytest

from gepwb.engine import checkpoint, parallel
from gepwb.engine import evaluate as ev
from gepwb.engine.algorithm import Data, GEPConfig, make_evaluator, run_gep
from gepwb.engine.fitness import FitnessSpec, score_population
from gepwb.engine.genome import GenomeSpec

needs_numba = pytest.mark.skipif(not ev.HAVE_NUMBA, reason="numba not installed")


def _problem(rows: int, seed: int = 0, functions: str = "+,-,*,/,sqrt,sq"):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2.0, 2.0, (rows, 3))
    y = X[:, 0] * X[:, 1] - np.sqrt(np.abs(X[:, 2])) + 0.5 * X[:, 1] ** 2
    spec = GenomeSpec.build(head=7, n_genes=3, feature_names=["a", "b", "c"],
                            functions=functions, n_constants=5)
    return spec, Data(np.ascontiguousarray(X.T), y)


@needs_numba
@pytest.mark.parametrize("fitness,linker", [(FitnessSpec("rmse"), "add"),
                                            (FitnessSpec("mae", linear_scaling=False), "mul"),
                                            (FitnessSpec("r2"), "add")])
def test_threads_score_a_population_to_the_bit(fitness, linker):
    spec, data = _problem(1537)  # not a multiple of the kernel's row block nor of the threads
    genes, consts = spec.random_population(np.random.default_rng(3), 64)
    cfg = GEPConfig(population=64, fitness=fitness, linker=linker)
    want = make_evaluator(spec, replace(cfg, threads=1), data)(genes, consts)
    numpy_out = score_population(fitness, ev.population_outputs(
        spec, genes, consts, data.XT, linker, "numpy"), data.y)
    assert np.isfinite(want[1]).sum() > 10
    for k in (2, 3, 7):
        got = make_evaluator(spec, replace(cfg, threads=k), data)(genes, consts)
        for w, g, n in zip(want, got, numpy_out, strict=True):
            np.testing.assert_array_equal(g, w)
            np.testing.assert_array_equal(g, n)


@needs_numba
def test_a_run_on_two_threads_is_the_run_on_one():
    spec, data = _problem(900, seed=1)
    base = GEPConfig(population=30, generations=25)
    runs = {k: run_gep(spec, replace(base, threads=k), data, np.random.SeedSequence(5))
            for k in (1, 2)}
    runs["numpy"] = run_gep(spec, replace(base, backend="numpy"), data,
                            np.random.SeedSequence(5))
    one = runs[1]
    for r in (runs[2], runs["numpy"]):
        np.testing.assert_array_equal(r.genes, one.genes)
        assert r.consts.tobytes() == one.consts.tobytes()
        assert repr(r.history) == repr(one.history)  # exact floats; NaN test columns
        assert (r.loss, r.intercept, r.slope) == (one.loss, one.intercept, one.slope)
        assert r.n_evaluations == one.n_evaluations


def test_automatic_threads_follow_the_row_threshold(monkeypatch):
    monkeypatch.setattr(ev, "available_cores", lambda: 2)
    assert ev.row_threads(10) == 1  # Ferreira's ten cases stay serial
    assert ev.row_threads(ev.ROW_THRESHOLD - 1) == 1
    assert ev.row_threads(ev.ROW_THRESHOLD) == 2
    assert ev.row_threads(10_000, 3) == 3  # explicit counts are taken as given
    assert ev.row_threads(2, 5) == 2  # but never more threads than rows
    with pytest.raises(ValueError, match="threads"):
        ev.row_threads(100, -1)
    with pytest.raises(ValueError, match="threads"):
        GEPConfig(threads=-2)
    # joblib workers share the cores out: two runs at once on two cores, one thread each
    assert ev.worker_threads(2, 4, 10_000) == 1
    assert ev.worker_threads(2, 1, 10_000) == 2
    assert ev.worker_threads(1, 4, 10) == 1
    monkeypatch.setattr(ev, "available_cores", lambda: 16)
    assert ev.row_threads(10_000) == 5  # at least ROWS_PER_THREAD rows each
    assert ev.row_threads(100_000) == 16
    assert ev.worker_threads(2, 4, 100_000) == 8
    assert ev.worker_threads(4, 4, 10_000) == 4
    assert ev.worker_threads(4, 4, 100) == 1


def test_workers_get_their_share_of_the_cores(monkeypatch):
    monkeypatch.setattr(ev, "available_cores", lambda: 2)
    seen = []

    def fake_run(spec, config, data, seed, *args, **kwargs):
        seen.append(config.threads)
        return parallel.RunResult(np.zeros((1, 1)), np.zeros((1, 1)), 0.0, 1.0, 0.0, 1.0, [],
                                  0, 0)

    monkeypatch.setattr(parallel, "run_gep", fake_run)
    spec, data = _problem(5000)
    parallel.run_many(spec, GEPConfig(), data, 0, n_runs=2, n_jobs=2, backend="threading")
    assert seen == [1, 1]
    seen.clear()
    parallel.run_many(spec, GEPConfig(threads=2), data, 0, n_runs=2, n_jobs=2,
                      backend="threading")
    assert seen == [2, 2]  # an explicit count is the user's


def test_the_thread_count_is_not_part_of_a_checkpoints_identity():
    spec, data = _problem(50)
    fps = {checkpoint.fingerprint(spec, GEPConfig(threads=k), data.XT, data.y, 1)
           for k in (0, 1, 2)}
    assert len(fps) == 1


@needs_numba
def test_a_changed_template_gets_another_cached_module(monkeypatch):
    from gepwb.engine import kernel_codegen as nb

    text, _, _, sources = nb.generated_source()
    assert nb.template_text() in text
    name = nb.module_name(text, sources)
    assert name == nb.module_name(text, sources)
    original = nb.template_text
    monkeypatch.setattr(nb, "template_text", lambda: original() + "\n# changed")
    assert nb.module_name(nb.generated_source()[0], sources) != name


@needs_numba
def test_runs_on_worker_threads_with_row_threads_repeat_the_sequential_runs():
    spec, data = _problem(600, seed=2)
    config = GEPConfig(population=20, generations=8, threads=2)
    want = parallel.run_many(spec, replace(config, threads=1), data, 11, n_runs=2)
    # two runs at once share the process's row pool
    got = parallel.run_many(spec, config, data, 11, n_runs=2, n_jobs=2, backend="threading")
    for w, g in zip(want, got, strict=True):
        np.testing.assert_array_equal(g.genes, w.genes)
        assert (g.loss, g.n_evaluations) == (w.loss, w.n_evaluations)


@needs_numba
@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_a_forked_child_makes_its_own_row_pool():
    spec, data = _problem(600, seed=4)
    evaluate = make_evaluator(spec, GEPConfig(threads=2), data)
    genes, consts = spec.random_population(np.random.default_rng(1), 30)
    want = evaluate(genes, consts)  # the parent's pool threads exist now
    pid = os.fork()
    if pid == 0:  # the child: the parent's threads are gone; a hang is ended by the alarm
        signal.alarm(60)
        try:
            got = evaluate(genes, consts)
            os._exit(0 if all(np.array_equal(g, w) for g, w in zip(got, want, strict=True))
                     else 1)
        except BaseException:  # noqa: BLE001 - any failure is the child's exit status
            os._exit(2)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, status


@needs_numba
def test_the_python_pool_gives_the_bits_of_numbas_threads(monkeypatch):
    from gepwb.engine import kernel_numba

    spec, data = _problem(1537, seed=5)
    genes, consts = spec.random_population(np.random.default_rng(7), 64)
    cfg = GEPConfig(population=64, threads=3)
    want = make_evaluator(spec, replace(cfg, threads=1), data)(genes, consts)
    on_numba = make_evaluator(spec, cfg, data)(genes, consts)  # from the main thread
    assert kernel_numba._PARALLEL["pid"] == os.getpid()
    monkeypatch.setitem(kernel_numba._PARALLEL, "disabled", True)
    on_pool = make_evaluator(spec, cfg, data)(genes, consts)
    for w, a, b in zip(want, on_numba, on_pool, strict=True):
        np.testing.assert_array_equal(a, w)
        np.testing.assert_array_equal(b, w)


@needs_numba
def test_two_threads_evaluating_at_once_each_get_their_own_bits():
    import threading

    spec, data = _problem(4100, seed=6)
    pops = [spec.random_population(np.random.default_rng(k), 40) for k in (1, 2)]
    serial = make_evaluator(spec, GEPConfig(population=40, threads=1), data)
    want = [serial(g, c) for g, c in pops]
    evaluate = make_evaluator(spec, GEPConfig(population=40, threads=2), data)
    evaluate(*pops[0])  # the parallel layer starts from the main thread
    failures = []

    def work(k: int) -> None:
        for _ in range(15):
            got = evaluate(*pops[k])
            if not all(np.array_equal(g, w) for g, w in zip(got, want[k], strict=True)):
                failures.append(k)

    threads = [threading.Thread(target=work, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []
