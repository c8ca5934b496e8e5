"""Checkpoints of a GEP run: a fingerprint of names and numbers, an ``.npz`` without pickle.

A checkpoint holds the population arrays, the uniform-number block and its cursor, the run's
archive of non-dominated models (GEP+; without it a resumed run could choose another final
model than the uninterrupted run), and one
JSON document (format, version, fingerprint, generation, evaluation count, the generator's
state, the Logbook's rows), stored as bytes inside the same ``.npz``. It is read with
``numpy.load(allow_pickle=False)`` and every field is checked against the run (shapes, dtypes,
symbol ranges, the fingerprint) before any of it is used: a corrupt, truncated, foreign or
crafted file gives one :class:`~gepwb.errors.GepwbError` line and executes nothing.

The fingerprint is a SHA-256 over the genome's alphabet and sizes, every configuration value
that changes the path of a run, the seed's entropy and spawn key, and the training data's
bytes; callables count by module, qualified name and keyword values, never by ``repr`` (which
holds memory addresses). The budget (``generations``) and the checkpoint settings are left
out, so a finished run can be extended.

Writes are atomic (a temporary name, then ``os.replace``): a run killed while saving leaves
the previous checkpoint intact.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.engine.population import Population, RunState
from gepwb.errors import GepwbError

FORMAT = "gepwb.checkpoint"
VERSION = 1


def callable_name(fn: Any) -> Any:
    """A stable description of a callable: module.qualname, plus a partial's bound values."""
    if isinstance(fn, functools.partial):
        return {"partial": callable_name(fn.func), "args": [_plain(a) for a in fn.args],
                "keywords": {k: _plain(v) for k, v in sorted(fn.keywords.items())}}
    if callable(fn):
        return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', type(fn).__name__)}"
    return fn


def _plain(v: Any) -> Any:
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in sorted(v.items())}
    return callable_name(v)


def seed_numbers(seed: Any) -> Any:
    """The numbers that define a seed (a SeedSequence by its entropy and spawn key)."""
    if isinstance(seed, np.random.SeedSequence):
        return {"entropy": _plain(seed.entropy), "spawn_key": list(seed.spawn_key),
                "pool_size": seed.pool_size}
    return _plain(seed)


def fingerprint(spec: Any, config: Any, XT: np.ndarray, y: np.ndarray, seed: Any) -> str:
    kept = {k: v for k, v in asdict(config).items()
            if k not in ("checkpoint", "generations", "checkpoint_every", "threads")}
    if isinstance(kept.get("guards"), dict) and not kept["guards"].get("shape"):
        del kept["guards"]["shape"]  # no shape constraints: the fingerprint as before them
    doc = {
        "genome": {"head": spec.head, "n_genes": spec.n_genes, "n_features": spec.n_features,
                   "functions": [p.name for p in spec.functions],
                   "n_constants": spec.n_constants,
                   "constant_range": [float(v) for v in spec.constant_range],
                   "feature_names": list(spec.feature_names)},
        "config": _plain(kept),
        "seed": seed_numbers(seed),
    }
    h = hashlib.sha256(json.dumps(doc, sort_keys=True).encode())
    for a in (XT, y):
        arr = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def save(path: str | os.PathLike, state: RunState, fp: str, rows: list[dict],
         archive: Any = None) -> None:
    """Write ``state`` (and the run's archive of non-dominated models, a
    :class:`gepwb.engine.pareto.Archive`, when given) atomically to ``path``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": FORMAT, "version": VERSION, "fingerprint": fp, "gen": int(state.gen),
            "n_evals": int(state.n_evals), "rng": state.rng.bit_generator.state,
            "rows": rows}
    pop = state.pop
    arrays = {"genes": pop.genes, "consts": pop.consts, "fit": pop.fit, "loss": pop.loss,
              "a": pop.a, "b": pop.b, "stream_u": state.stream.u,
              "stream_pos": state.stream.pos,
              "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)}
    if archive is not None:
        arrays.update(_archive_arrays(archive, pop))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(buf.getvalue())
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, p)


def _archive_arrays(archive: Any, pop: Population) -> dict[str, np.ndarray]:
    """The archive's models as arrays (items are (genes, consts, intercept, slope) copies)."""
    k = len(archive)
    items = archive.items
    b_shape = pop.b.shape[1:]
    return {
        "arch_complexity": np.asarray(archive.complexity, dtype=np.int64).reshape(k),
        "arch_loss": np.asarray(archive.loss, dtype=np.float64).reshape(k),
        "arch_genes": np.array([it[0] for it in items], dtype=np.int64).reshape(
            (k, *pop.genes.shape[1:])),
        "arch_consts": np.array([it[1] for it in items], dtype=np.float64).reshape(
            (k, *pop.consts.shape[1:])),
        "arch_a": np.array([it[2] for it in items], dtype=np.float64).reshape(k),
        "arch_b": np.array([it[3] for it in items], dtype=np.float64).reshape((k, *b_shape)),
    }


def _load_archive(arrays: dict[str, np.ndarray], path: Any, spec: Any, b_shape: tuple
                  ) -> Any:
    """The archive saved by :func:`save`, validated (None when the file has none)."""
    from gepwb.engine.pareto import Archive

    if "arch_complexity" not in arrays:
        return None
    G, L, C = spec.n_genes, spec.gene_length, spec.n_constants
    comp = arrays["arch_complexity"]
    _expect(comp.ndim == 1 and comp.dtype == np.int64, path, "bad archive")
    k = comp.size
    shapes = {"arch_loss": ((k,), np.float64), "arch_genes": ((k, G, L), np.int64),
              "arch_consts": ((k, G, C), np.float64), "arch_a": ((k,), np.float64),
              "arch_b": ((k, *b_shape), np.float64)}
    for name, (shape, dtype) in shapes.items():
        arr = arrays.get(name)
        _expect(arr is not None and arr.shape == shape and arr.dtype == dtype, path,
                f"archive array {name!r} is missing or has the wrong shape or type")
    _expect(k == 0 or bool(spec.is_legal(arrays["arch_genes"])), path,
            "illegal archived chromosomes")
    b = arrays["arch_b"]
    items = tuple((arrays["arch_genes"][i].copy(), arrays["arch_consts"][i].copy(),
                   float(arrays["arch_a"][i]), b[i].copy() if b.ndim > 1 else float(b[i]))
                  for i in range(k))
    return Archive(comp.copy(), arrays["arch_loss"].copy(), items)


def _expect(cond: bool, path: Any, what: str) -> None:
    if not cond:
        raise GepwbError(f"checkpoint {path} is not usable: {what}")


def load(path: str | os.PathLike, fp: str, spec: Any, population: int,
         new_stream: Any) -> tuple[RunState, list[dict]]:
    """Read and validate a checkpoint; ``new_stream(rng)`` makes an empty UniformStream. The
    saved archive (or None) is in the state's ``extra["archive"]``."""
    from gepwb.data import open_regular

    fd = open_regular(path, "checkpoint")  # a FIFO or device is refused, never read
    try:
        with os.fdopen(fd, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
            UnicodeDecodeError) as exc:
        raise GepwbError(f"checkpoint {path} is not a readable gepwb checkpoint "
                         f"({type(exc).__name__})") from None
    _expect(isinstance(meta, dict) and meta.get("format") == FORMAT, path, "not a gepwb file")
    _expect(meta.get("version") == VERSION, path, f"unsupported version {meta.get('version')!r}")
    if meta.get("fingerprint") != fp:
        raise GepwbError(f"checkpoint {path} belongs to another run (parameters, data or seed "
                         "differ)")
    P, G, L, C = population, spec.n_genes, spec.gene_length, spec.n_constants
    shapes = {"genes": ((P, G, L), np.int64), "consts": ((P, G, C), np.float64),
              "fit": ((P,), np.float64), "loss": ((P,), np.float64), "a": ((P,), np.float64),
              "b": ((P,), np.float64), "stream_pos": ((1,), np.int64)}
    if arrays.get("b") is not None and arrays["b"].shape == (P, G):  # the weighted linker
        shapes["b"] = ((P, G), np.float64)
    for name, (shape, dtype) in shapes.items():
        arr = arrays.get(name)
        _expect(arr is not None and arr.shape == shape and arr.dtype == dtype, path,
                f"array {name!r} is missing or has the wrong shape or type")
    u = arrays.get("stream_u")
    _expect(u is not None and u.ndim == 1 and u.dtype == np.float64 and u.size > 0, path,
            "bad random-number block")
    _expect(bool(np.all((u >= 0) & (u < 1))), path, "random numbers outside [0, 1)")
    _expect(0 <= int(arrays["stream_pos"][0]) <= u.size, path, "bad stream position")
    _expect(spec.is_legal(arrays["genes"]), path, "illegal chromosomes")
    gen, n_evals, rows = meta.get("gen"), meta.get("n_evals"), meta.get("rows")
    _expect(isinstance(gen, int) and gen >= 0 and isinstance(n_evals, int) and n_evals >= 0,
            path, "bad generation or evaluation count")
    _expect(isinstance(rows, list) and len(rows) == gen + 1
            and all(isinstance(r, dict) for r in rows), path, "bad history")
    rng = np.random.default_rng()
    try:
        rng.bit_generator.state = meta.get("rng")
    except (TypeError, ValueError, KeyError) as exc:
        raise GepwbError(f"checkpoint {path} is not usable: bad generator state "
                         f"({type(exc).__name__})") from None
    stream = new_stream(rng)
    stream.u, stream.pos = u, arrays["stream_pos"].copy()
    pop = Population(arrays["genes"], arrays["consts"], arrays["fit"], arrays["loss"],
                     arrays["a"], arrays["b"])
    archive = _load_archive(arrays, path, spec, arrays["b"].shape[1:])
    state = RunState(pop, rng, stream, gen=gen, n_evals=n_evals)
    state.extra["archive"] = archive
    return state, rows


def saved_generation(path: str | os.PathLike) -> int | None:
    """The generation a checkpoint file holds (its metadata only, nothing validated), or None
    when there is none or it cannot be read: for the note "resumed from checkpoint"."""
    from gepwb.data import open_regular

    if not os.path.lexists(path):
        return None
    try:
        with os.fdopen(open_regular(path, "checkpoint"), "rb") as fh, \
                np.load(fh, allow_pickle=False) as z:
            gen = json.loads(z["meta"].tobytes().decode()).get("gen")
    except (GepwbError, OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
            UnicodeDecodeError, AttributeError):
        return None
    return gen if isinstance(gen, int) and not isinstance(gen, bool) and gen >= 0 else None
