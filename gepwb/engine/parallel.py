"""Independent GEP runs in parallel with joblib.

Each run gets its own seed, spawned from the user's ``random_state`` by
``numpy.random.SeedSequence``; a run's result depends only on its seed, so the set of results,
and the champion chosen from them, is the same for any number of workers. The joblib backend is
configurable ("loky", "threading", "multiprocessing", or "dask" with a ``distributed.Client``
connected, from the ``gepwb[dask]`` extra).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from joblib import Parallel, delayed, parallel_config

from gepwb.engine.algorithm import Data, GenerationHook, GEPConfig, RunResult, run_gep
from gepwb.engine.genome import GenomeSpec


def run_seeds(random_state: int | None, n_runs: int) -> list[np.random.SeedSequence]:
    """One independent seed per run, derived from ``random_state`` only."""
    return np.random.SeedSequence(random_state).spawn(n_runs)


def best_run(results: list[RunResult]) -> int:
    """Index of the run with the lowest loss (finite first; ties to the lowest index)."""
    losses = np.array([r.loss for r in results], dtype=float)
    losses = np.where(np.isfinite(losses), losses, np.inf)
    return int(np.argmin(losses))


def user_records(spec: GenomeSpec, config: GEPConfig) -> list:
    """The user-registered primitives and fitness of a run, to carry to workers by value
    (built-ins travel by name)."""
    from gepwb.engine import fitness, primitives

    out: list = [primitives.ByValue(p) for p in spec.functions
                 if p.name not in primitives.BUILTIN_NAMES]
    if config.fitness.measure.short:
        out.append(fitness.ByValue(config.fitness.measure))
    return out


def effective_jobs(n_jobs: int, total: int, backend: str | None = None) -> int:
    """Workers to start: joblib's negative counts resolved on the cores (-1: every core; not for
    dask, whose cluster decides), and never more than the ``total`` runs."""
    if n_jobs < 0 and backend != "dask":
        n_jobs = max((os.cpu_count() or 1) + 1 + n_jobs, 1)
    return min(n_jobs, total) if n_jobs > 0 else n_jobs


_WATCHED: set[int] = set()


def end_with_parent(parent: int, every: float = 0.5) -> None:
    """In a worker process started by ``parent``: a daemon thread that ends this process as
    soon as ``parent`` is gone (killed with SIGKILL included: the worker is then re-parented,
    so ``os.getppid()`` changes), so no worker outlives the command as an orphan. Nothing is
    done in ``parent`` itself (the threading backend) or in a process it did not start (a dask
    worker, whose nanny is its parent)."""
    if os.getpid() == parent or os.getppid() != parent or parent in _WATCHED:
        return
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    _WATCHED.add(parent)
    threading.Thread(target=watch, name="gepwb-parent-watch", daemon=True).start()


def _worker_run(carried: list, spec: GenomeSpec, config: GEPConfig, data: Data,
                seed: np.random.SeedSequence, parent: int = 0) -> RunResult:
    """run_gep in a worker; ``carried`` comes first so its records are registered before the
    genome that names them is unpickled; ``parent`` is the PID of the process that started
    the workers (:func:`end_with_parent`)."""
    if parent:
        end_with_parent(parent)
    return run_gep(spec, config, data, seed)


def run_many(
    spec: GenomeSpec,
    config: GEPConfig,
    data: Data,
    random_state: int | None,
    n_runs: int = 1,
    n_jobs: int = 1,
    backend: str | None = None,
    progress: Callable[[int], None] | None = None,
    on_generation: GenerationHook | None = None,
    compact: Sequence[GenomeSpec] = (),
) -> list[RunResult]:
    """``n_runs`` independent runs on ``n_jobs`` workers, returned in run order.

    With one run, ``progress(gen)`` is called each generation; with several, ``progress(k)``
    once per finished run. ``on_generation(run_index, generation, best_loss)`` is called in
    this process after every generation of every run when the runs are here (``n_jobs`` 1),
    and once per finished run, with its last generation, when they run on workers. Neither
    hook changes any result.

    ``compact`` adds one run after the ``n_runs`` runs for each genome spec it holds (the
    compact runs of :class:`gepwb.engine.regressor.GEPRegressor`): their seeds continue the
    same spawn (so the first ``n_runs`` results do not depend on them) and their checkpoint
    files are ``FILE.compact0``, ``FILE.compact1``, ...; they are returned after the others.
    """
    if n_runs < 1:
        raise ValueError("n_runs must be at least 1")
    total = n_runs + len(compact)
    seeds = run_seeds(random_state, total)
    specs = [spec] * n_runs + list(compact)
    configs = [config] * total
    if config.checkpoint:  # one checkpoint file per run
        names = ([config.checkpoint] if n_runs == 1 else
                 [f"{config.checkpoint}.run{k}" for k in range(n_runs)])
        names += [f"{config.checkpoint}.compact{j}" for j in range(len(compact))]
        configs = [replace(config, checkpoint=name) for name in names]
    n_jobs = effective_jobs(n_jobs, total, backend)
    if total == 1 or n_jobs == 1:
        out = []
        for k, s in enumerate(seeds):
            out.append(run_gep(specs[k], configs[k], data, s, progress if total == 1 else None,
                               on_generation, k))
            if progress is not None and total > 1:
                progress(k + 1)
        return out
    if config.threads == 0:  # automatic: the cores shared out between the runs at once
        from gepwb.engine.evaluate import worker_threads

        share = worker_threads(n_jobs, total, data.XT.shape[1])
        configs = [replace(c, threads=share) for c in configs]
    kwargs = {"backend": backend} if backend else {}
    carried = user_records(spec, config)
    with parallel_config(**kwargs):
        jobs = Parallel(n_jobs=n_jobs, return_as="generator")(
            delayed(_worker_run)(carried, sp, c, data, s, os.getpid())
            for sp, c, s in zip(specs, configs, seeds, strict=True)
        )
        out = []
        for k, res in enumerate(jobs):
            out.append(res)
            if on_generation is not None:
                on_generation(k, res.generations, res.loss)
            if progress is not None:
                progress(k + 1)
    return out
