"""The numba-compiled evaluator (optional extra ``gepwb[fast]``), generated from the records.

The fixed kernels below (gene keys, exact de-duplication, linking) know nothing of primitives
or fitness. The kernels that do (Karva evaluation, scoring and the fused per-generation
pipeline, in :mod:`gepwb.engine.kernel_template`) are compiled inside a module that
:func:`build` generates from the registries: ``_apply`` with one branch per compilable record
of :data:`gepwb.engine.primitives.PRIMITIVES` (its op code is its position there), and
``_term`` / ``_loss`` / ``_select`` with one branch per record of
:data:`gepwb.engine.fitness.MEASURES`; each branch calls the record's own scalar function, and
an unknown code raises. The module is written to a cache folder (``GEPWB_CACHE_DIR``, default
``~/.cache/gepwb``) under a name hashed from its text and the sources of the functions it
calls, so numba's ``cache=True`` lets a second process start at once. (A user's function that
changes behaviour without changing its source text, through a global or closure variable, is
not seen by the hash; a function without retrievable source turns caching off for the module.)

A registered primitive or fitness that numba cannot compile is left out of the dispatch (one
warning); runs that use it go to the numpy evaluator (:func:`supports`).

The elementary functions come from the C library here and from numpy's own (vectorised) loops
in the numpy kernel and the exports; they agree to an ulp or so, except sin and cos of huge
arguments (|x| beyond about 1e15), whose argument reduction differs between implementations.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import ModuleType

import numpy as np
from numba import njit, types

from gepwb.engine import fitness as _fit
from gepwb.engine import primitives as _prims
from gepwb.engine.genome import GenomeSpec


@njit(cache=True)
def _keys(genes, consts, arity, const_sym, coding_len, dc_len, sym_out, const_out):
    n = genes.shape[0]
    for g in range(n):
        need = 1
        i = 0
        while i < need:
            need += arity[genes[g, i]]
            i += 1
        n_q = 0
        for p in range(coding_len):
            if p < need:
                s = genes[g, p]
                sym_out[g, p] = s
                if s == const_sym:
                    n_q += 1
            else:
                sym_out[g, p] = -1
        for k in range(dc_len):
            if k < n_q:
                const_out[g, k] = consts[g, genes[g, coding_len + k]]
            else:
                const_out[g, k] = 0.0


@njit(cache=True)
def _dedupe(keys, first, inverse):
    """Exact row de-duplication with an open-addressing hash table; returns the count."""
    n, w = keys.shape
    size = 1
    while size < 2 * n + 1:
        size *= 2
    table = np.full(size, -1, dtype=np.int64)
    count = 0
    for i in range(n):
        h = np.uint64(1469598103934665603)
        for j in range(w):
            h = (h ^ np.uint64(keys[i, j])) * np.uint64(1099511628211)
        slot = np.int64(h & np.uint64(size - 1))
        while True:
            rep = table[slot]
            if rep < 0:
                table[slot] = count
                first[count] = i
                inverse[i] = count
                count += 1
                break
            r = first[rep]
            same = True
            for j in range(w):
                if keys[i, j] != keys[r, j]:
                    same = False
                    break
            if same:
                inverse[i] = rep
                break
            slot = (slot + 1) & (size - 1)
    return count


@njit(cache=True)
def _link(gene_out, index, mul, out):
    P, G = index.shape
    rows = gene_out.shape[1]
    for i in range(P):
        for r in range(rows):
            out[i, r] = gene_out[index[i, 0], r]
        for g in range(1, G):
            k = index[i, g]
            if mul:
                for r in range(rows):
                    out[i, r] *= gene_out[k, r]
            else:
                for r in range(rows):
                    out[i, r] += gene_out[k, r]



def gene_keys(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray) -> np.ndarray:
    """The same keys as :func:`gepwb.engine.evaluate.gene_keys`, compiled."""
    flat = np.ascontiguousarray(genes.reshape(-1, spec.gene_length), dtype=np.int64)
    n = flat.shape[0]
    sym = np.empty((n, spec.coding_length), dtype=np.int64)
    cv = np.empty((n, spec.dc))
    c = consts.reshape(n, spec.n_constants) if spec.uses_constants else np.zeros((n, 1))
    _keys(flat, np.ascontiguousarray(c, dtype=np.float64), spec.arity_table(),
          spec.const_symbol, spec.coding_length, spec.dc, sym, cv)
    if not spec.uses_constants:
        return sym
    return np.concatenate([sym, cv.view(np.int64)], axis=1)



def dedupe(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse) of the distinct rows of ``keys``, in order of first appearance."""
    n = keys.shape[0]
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    count = _dedupe(np.ascontiguousarray(keys), first, inverse)
    return first[:count], inverse



def link(gene_out: np.ndarray, index: np.ndarray, linker: str) -> np.ndarray:
    out = np.empty((index.shape[0], gene_out.shape[1]))
    _link(gene_out, np.ascontiguousarray(index, dtype=np.int64), linker == "mul", out)
    return out


# ----------------------------------------------------------------------------- generation


def _source_of(fn) -> str | None:
    if isinstance(fn, np.ufunc):
        return f"numpy ufunc {fn.__name__}"
    try:
        return inspect.getsource(getattr(fn, "py_func", fn))
    except (OSError, TypeError):
        return None


def _python_function(fn):
    """A plain Python function for numba to compile (a numpy ufunc is called from one)."""
    if isinstance(fn, np.ufunc):
        uf = fn
        if uf.nin == 1:
            return lambda x: uf(x)
        return lambda a, b: uf(a, b)
    return getattr(fn, "py_func", fn)


def _jitted(fn):
    """An inlinable numba dispatcher of a scalar function (a dispatcher is kept as it is)."""
    if hasattr(fn, "py_func"):
        return fn
    return njit(inline="always", error_model="numpy")(_python_function(fn))


_WARNED: set[str] = set()


def _compiles(kind: str, name: str, fn, n_args: int) -> bool:
    """True when numba compiles ``fn`` on ``n_args`` floats (warned once otherwise)."""
    try:
        njit(error_model="numpy")(_python_function(fn)).compile((types.float64,) * n_args)
        return True
    except Exception as exc:  # noqa: BLE001 - numba raises many kinds of typing errors
        if (kind, name) not in _WARNED:
            _WARNED.add((kind, name))
            warnings.warn(f"{kind} {name!r} cannot be compiled by numba "
                          f"({type(exc).__name__}); runs that use it take the numpy evaluator",
                          RuntimeWarning, stacklevel=3)
        return False


def _compilable_primitives() -> list[_prims.Primitive]:
    out = []
    for p in _prims.PRIMITIVES.values():
        if p.scalar is None:
            continue
        if p.name in _prims.BUILTIN_NAMES or _compiles("primitive", p.name, p.scalar, p.arity):
            out.append(p)
    return out


def _compilable_measures() -> list[_fit.Measure]:
    out = []
    for m in _fit.MEASURES.values():
        n = (1, 2, 1) if m.short else (3, 4, 3)
        if not m.short or all(_compiles("fitness", m.name, f, k)
                              for f, k in zip((m.term, m.loss, m.select), n, strict=True)):
            out.append(m)
    return out


def _branches(var: str, calls: list[str], indent: str = "    ") -> list[str]:
    lines = []
    for k, call in enumerate(calls):
        lines.append(f"{indent}{'if' if k == 0 else 'elif'} {var} == {k}:")
        lines.append(f"{indent}    {call}")
    return lines


def interval_scalar(p: _prims.Primitive):
    """The compiled form of a record's interval function (``interval.scalar``), or None."""
    return getattr(p.interval, "scalar", None) if p.interval is not None else None


def dispatch_source(prims: list[_prims.Primitive], measures: list[_fit.Measure],
                    cache: bool) -> str:
    """The generated head of the kernel module: the dispatch functions."""
    deco = f'@njit(cache={cache}, inline="always", error_model="numpy")'
    lines = ['"""Generated by gepwb.engine.kernel_numba from the records; do not edit."""', "",
             "from numba import njit", "", "from gepwb.engine.kernel_numba import _STAGED", "",
             "_INF = float('inf')",
             f"CACHE = {cache}"]
    lines += [f"_p{k} = _STAGED['p'][{k}]  # {p.name}" for k, p in enumerate(prims)]
    lines += [f"_i{k} = _STAGED['i'][{k}]  # {p.name}'s interval" for k, p in enumerate(prims)
              if interval_scalar(p) is not None]
    for k, m in enumerate(measures):
        lines += [f"_t{k}, _l{k}, _s{k} = _STAGED['f'][{k}]  # {m.name}"]
    lines += ["", "", deco, "def _apply(op, a, b, out):", "    n = out.shape[0]"]
    calls = [f"for r in range(n):\n            out[r] = _p{k}(a[r]{', b[r]' * (p.arity == 2)})"
             for k, p in enumerate(prims)]
    lines += _branches("op", calls)
    lines += ["    else:", '        raise ValueError("unknown op code")']
    for fn, args, short_args, prefix in (
            ("_term", "kind, e, m, p", "e", "_t"),
            ("_loss", "kind, total, n, ss_tot, m", "total, n", "_l"),
            ("_select", "kind, loss, n, m", "loss", "_s")):
        full = args.split(", ", 1)[1]
        calls = [f"return {prefix}{k}({short_args if m.short else full})"
                 for k, m in enumerate(measures)]
        lines += ["", "", deco, f"def {fn}({args}):"] + _branches("kind", calls)
        lines += ['    raise ValueError("unknown fitness code")']
    lines += ["", "", deco, "def _interval(op, alo, ahi, blo, bhi):"]
    for k, p in enumerate(prims):  # op codes as _apply's; a record without one: unbounded
        if interval_scalar(p) is not None:
            lines += [f"    if op == {k}:",
                      f"        return _i{k}((alo, ahi){', (blo, bhi)' * (p.arity == 2)})"]
    lines += ["    return -_INF, _INF  # no interval function: unbounded"]
    return "\n".join(lines) + "\n"


def cache_dir() -> Path:
    """Where generated kernel modules (and numba's caches of them) live."""
    root = os.environ.get("GEPWB_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "gepwb")
    path = Path(root) / "kernels"
    try:
        path.mkdir(parents=True, exist_ok=True)
        if os.access(path, os.W_OK):
            return path
    except OSError:
        pass
    path = Path(tempfile.gettempdir()) / f"gepwb-kernels-{os.getuid()}"
    path.mkdir(parents=True, exist_ok=True)
    return path


_STAGED: dict[str, list] = {}
_BUILT: dict[tuple[int, int], tuple[ModuleType, dict[str, int], dict[str, int]]] = {}


def generated_source() -> tuple[str, list, list, list]:
    """The text of the kernel module for the current registries (nothing compiled), the
    records it dispatches to and the sources of their functions."""
    prims, measures = _compilable_primitives(), _compilable_measures()
    fns = [p.scalar for p in prims] + [f for m in measures for f in (m.term, m.loss, m.select)]
    ivs = [f for f in map(interval_scalar, prims) if f is not None]
    sources = [_source_of(f) for f in fns + ivs]
    # the interval forms call helpers of their own module, which numba does not track
    sources += sorted({inspect.getsource(inspect.getmodule(getattr(f, "py_func", f)))
                       for f in ivs})
    cache = all(s is not None for s in sources)
    return (dispatch_source(prims, measures, cache) + "\n\n" + template_text(), prims,
            measures, sources)


def template_text() -> str:
    """The text of :mod:`gepwb.engine.kernel_template` (the generated module's body)."""
    return Path(__file__).with_name("kernel_template.py").read_text()


def module_name(text: str, sources: list[str | None]) -> str:
    """The generated module's name: a hash of its text (template included), of the sources of
    the functions it calls and of the fixed kernels here. numba's on-disk cache is keyed by
    the module file, and does not look into the functions that file calls, so any change to
    any of them must give another file."""
    fixed = [_source_of(f) or "" for f in (_keys, _dedupe, _link)]
    digest = hashlib.sha256("\0".join([text, *[s or "" for s in sources], *fixed]).encode())
    return f"gepwb_kernel_{digest.hexdigest()[:20]}"


def build() -> tuple[ModuleType, dict[str, int], dict[str, int]]:
    """The kernel module for the current registries, with the op and fitness codes."""
    key = (_prims.registry_version(), _fit.fitness_version())
    if key in _BUILT:
        return _BUILT[key]
    text, prims, measures, sources = generated_source()
    name = module_name(text, sources)
    path = cache_dir() / f"{name}.py"
    if not path.exists():
        tmp = path.with_name(f".{name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)
    _STAGED["p"] = [_jitted(p.scalar) for p in prims]
    _STAGED["f"] = [tuple(_jitted(f) for f in (m.term, m.loss, m.select)) for m in measures]
    _STAGED["i"] = [None if interval_scalar(p) is None else _jitted(interval_scalar(p))
                    for p in prims]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    codes = {p.name: k for k, p in enumerate(prims)}
    kinds = {m.name: k for k, m in enumerate(measures)}
    _BUILT[key] = (module, codes, kinds)
    return _BUILT[key]


def supports(functions, fitness: str | None = None) -> bool:
    """True when the compiled kernel holds every primitive given (and the fitness)."""
    _, codes, kinds = build()
    return all(p.name in codes for p in functions) and (fitness is None or fitness in kinds)


def op_codes(spec: GenomeSpec) -> np.ndarray:
    _, codes, _ = build()
    return np.array([codes[p.name] for p in spec.functions], dtype=np.int64)


# ----------------------------------------------------------------------------- threads

def _chunks(n: int, k: int) -> list[tuple[int, int]]:
    """``k`` contiguous ranges covering [0, n), as equal as integers allow (empty ones
    dropped)."""
    edges = [n * j // k for j in range(k + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


_POOLS: dict[tuple[int, int], ThreadPoolExecutor] = {}
_POOL_LOCK = threading.Lock()


def _pool(n: int) -> ThreadPoolExecutor:
    """A pool of ``n`` threads kept for the process (a forked child makes its own: the
    parent's threads do not exist there)."""
    key = (os.getpid(), n)
    with _POOL_LOCK:
        if key not in _POOLS:
            _POOLS[key] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="gepwb-rows")
        return _POOLS[key]


def _on_threads(n: int, tasks: list[tuple]) -> None:
    """Run ``fn(*args)`` for each task: the first here, the others on a pool of ``n - 1``
    threads (the kernels release the GIL); waits for all, re-raises the first error."""
    if len(tasks) == 1:
        tasks[0][0](*tasks[0][1])
        return
    futures = [_pool(n - 1).submit(fn, *args) for fn, args in tasks[1:]]
    try:
        tasks[0][0](*tasks[0][1])
    finally:
        for f in futures:
            f.result()


# ----------------------------------------------------------------------------- entry points


def eval_genes(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray
) -> np.ndarray:
    """Outputs (n, rows) of n genes (n, L) with constants (n, C) on data (features, rows)."""
    module = build()[0]
    out = np.empty((genes.shape[0], XT.shape[1]))
    c = consts if consts.shape[1] else np.zeros((genes.shape[0], 1))
    module._eval(np.ascontiguousarray(genes, dtype=np.int64),
                 np.ascontiguousarray(c, dtype=np.float64),
                 np.ascontiguousarray(XT, dtype=np.float64), 0, XT.shape[1],
                 spec.arity_table(), op_codes(spec), spec.n_functions, spec.n_features,
                 spec.const_symbol, spec.coding_length, out)
    return out


def score(spec: _fit.FitnessSpec, outputs: np.ndarray,
          y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fitness, loss, intercept, slope): :func:`gepwb.engine.fitness.score_population`."""
    module, _, kinds = build()
    P = outputs.shape[0]
    fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
    module._score(np.ascontiguousarray(outputs, dtype=np.float64),
                  np.ascontiguousarray(y, dtype=np.float64), 0, P, kinds[spec.name],
                  spec.linear_scaling, float(spec.selection_range), float(spec.precision),
                  fit, loss, a, b)
    return fit, loss, a, b


def evaluator(spec: GenomeSpec, fz: _fit.FitnessSpec, XT: np.ndarray, y: np.ndarray,
              linker: str, threads: int = 0):
    """evaluate(genes, consts) -> (fitness, loss, intercept, slope) of chromosomes (P, G, L);
    everything but the population is bound once here.

    ``threads`` (0: automatic, :func:`gepwb.engine.evaluate.row_threads`) above 1 splits the
    rows into chunks evaluated and linked on that many threads, then the individuals into
    chunks scored on them; every sum still runs over one individual's rows in order, so the
    result is the same bits as one thread's (and the numpy evaluator's)."""
    module, codes, kinds = build()
    XT = np.ascontiguousarray(XT, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    rows = XT.shape[1]
    from gepwb.engine.evaluate import row_threads  # the policy lives with the dispatcher

    n = row_threads(rows, threads)
    arity, ops = spec.arity_table(), op_codes(spec)
    head = (arity, ops, spec.n_functions, spec.n_features, spec.const_symbol, spec.coding_length)
    scoring = (kinds[fz.name], fz.linear_scaling, float(fz.selection_range), float(fz.precision))
    mul = linker == "mul"

    def _inputs(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = consts if consts.shape[2] else np.zeros(genes.shape[:2] + (1,))
        return (np.ascontiguousarray(genes, dtype=np.int64),
                np.ascontiguousarray(c, dtype=np.float64))

    if n == 1:
        run = module._evaluate_and_score

        def evaluate(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, ...]:
            P = genes.shape[0]
            fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
            run(*_inputs(genes, consts), XT, y, *head, spec.dc, mul, *scoring, fit, loss, a, b)
            return fit, loss, a, b

        return evaluate

    row_chunks = _chunks(rows, n)

    def evaluate_threads(genes: np.ndarray, consts: np.ndarray) -> tuple[np.ndarray, ...]:
        g, c = _inputs(genes, consts)
        P = g.shape[0]
        ug, uc, index = module._distinct(g, c, arity, spec.const_symbol, spec.coding_length,
                                         spec.dc)
        out = np.empty((P, rows))
        _on_threads(n, [(module._eval_link, (ug, uc, XT, r0, r1, *head, index, mul, out))
                        for r0, r1 in row_chunks])
        fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
        _on_threads(n, [(module._score, (out, y, i0, i1, *scoring, fit, loss, a, b))
                        for i0, i1 in _chunks(P, n)])
        return fit, loss, a, b

    return evaluate_threads


def evaluate_and_score(spec: GenomeSpec, fz: _fit.FitnessSpec, genes: np.ndarray,
                       consts: np.ndarray, XT: np.ndarray, y: np.ndarray,
                       linker: str) -> tuple[np.ndarray, ...]:
    """(fitness, loss, intercept, slope) of chromosomes (P, G, L) in one compiled call."""
    return evaluator(spec, fz, XT, y, linker)(genes, consts)


def interval_evaluator(spec: GenomeSpec, linker: str, lo, hi):
    """bounds(genes, consts, intercept, slope) -> (lo, hi) of chromosomes (P, G, L) over the box
    ``[lo, hi]`` in one compiled call (the semantics of
    :func:`gepwb.engine.envelope.population_intervals`), or None when a primitive of ``spec``
    (or the add and mul records the linking and scaling use) has no compiled interval form."""
    module, codes, _ = build()
    needed = [p.name for p in spec.functions] + ["add", "mul"]
    if not all(n in codes and interval_scalar(_prims.PRIMITIVES[n]) is not None
               for n in needed):
        return None
    guarded = _prims.guarded_args()
    fixed = (spec.arity_table(), op_codes(spec),
             np.array([guarded.get(p.name, -1) for p in spec.functions], dtype=np.int64),
             spec.n_functions, spec.n_features, spec.const_symbol, spec.coding_length, spec.dc,
             codes[linker], codes["add"], codes["mul"])
    box = (np.ascontiguousarray(lo, dtype=np.float64), np.ascontiguousarray(hi, dtype=np.float64))

    def bounds(genes: np.ndarray, consts: np.ndarray, intercept, slope) -> tuple:
        P = genes.shape[0]
        c = consts if consts.shape[2] else np.zeros(genes.shape[:2] + (1,))
        a = np.ascontiguousarray(np.broadcast_to(np.asarray(intercept, dtype=float), (P,)))
        b = np.ascontiguousarray(np.broadcast_to(np.asarray(slope, dtype=float), (P,)))
        plo, phi = np.empty(P), np.empty(P)
        module._population_bounds(np.ascontiguousarray(genes, dtype=np.int64),
                                  np.ascontiguousarray(c, dtype=np.float64), *box, a, b,
                                  *fixed, plo, phi)
        return plo, phi

    return bounds
