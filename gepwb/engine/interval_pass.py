"""Interval arithmetic over a box, one node at a time and for a whole population at once.

The primitives' interval functions (``Primitive.interval``, :mod:`gepwb.engine.intervals`) are
applied under the *pole rule* (:func:`apply_interval`): a divisor interval, or a logarithm's
argument, that reaches ``|x| <= 1e-10``, or any argument interval that is not finite, make the
output unbounded; a primitive without an interval function is unbounded too (unknown: the
gate leaves such individuals to sampling). :func:`population_intervals` bounds every
chromosome of a population (each distinct expressed gene once), compiled into the numba kernel
where the records have compiled forms (:func:`population_bounds`), and
:func:`gated_evaluator` gives no fitness to an individual whose bound is unbounded or outside
the target band (Keijzer 2003). :mod:`gepwb.engine.envelope` builds the verdicts on these.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from gepwb.engine.evaluate import expressed_lengths, gene_keys, unique_rows
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.primitives import EPS, PRIMITIVES, guarded_args

Interval = tuple[np.ndarray, np.ndarray]
IntervalFn = Callable[..., Interval]


def _abs(a: Interval) -> Interval:
    lo, hi = a
    m = np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))
    return m, np.maximum(np.abs(lo), np.abs(hi))


def _can_trigger(a: Interval) -> np.ndarray:
    """True where the protection ``|a| <= 1e-10`` can hold somewhere in the interval."""
    return _abs(a)[0] <= EPS


def _elementwise(fn: Callable[..., tuple[float, float]]) -> IntervalFn:
    """A record's interval function (one ``(lo, hi)`` pair of floats per argument) applied to
    arrays of intervals, element by element."""

    def run(*args: Interval) -> Interval:
        k = len(args)
        parts = np.broadcast_arrays(*(np.asarray(a[0], dtype=float) for a in args),
                                    *(np.asarray(a[1], dtype=float) for a in args))
        cols = [p.ravel().tolist() for p in parts]
        pairs = [list(zip(cols[j], cols[k + j], strict=True)) for j in range(k)]
        out = [fn(*row) for row in zip(*pairs, strict=True)]
        arr = np.array(out, dtype=float).reshape(-1, 2)
        return arr[:, 0].reshape(parts[0].shape), arr[:, 1].reshape(parts[0].shape)

    return run


def interval_function(name: str) -> IntervalFn | None:
    """The interval function of a primitive's record (``Primitive.interval``) on arrays, or
    None for a primitive without one (a user's, say)."""
    prim = PRIMITIVES.get(name)
    fn = getattr(prim, "interval", None) if prim is not None else None
    if fn is None:
        return None
    return fn if getattr(fn, "vectorised", False) else _elementwise(fn)


def apply_interval(name: str, args: Sequence[Interval]) -> Interval:
    """A primitive's output intervals for argument intervals (arrays), under the pole rule.

    The result is the whole line where an argument interval is not finite (an intermediate
    overflow), where a protection can trigger (a divisor, or the argument of a logarithm,
    reaching ``|x| <= 1e-10``: the formula has a pole or is undefined there), or where the
    primitive has no interval function.
    """
    args = [(np.asarray(a[0], dtype=float), np.asarray(a[1], dtype=float)) for a in args]
    shape = args[0][0].shape
    if any(x.shape != shape for a in args for x in a):
        shape = np.broadcast_shapes(*(x.shape for a in args for x in a))
        args = [(np.broadcast_to(a[0], shape), np.broadcast_to(a[1], shape)) for a in args]
    fn = interval_function(name)
    if fn is None:
        return np.full(shape, -np.inf), np.full(shape, np.inf)
    good = np.isfinite(args[0][0]) & np.isfinite(args[0][1])
    for a in args[1:]:
        good &= np.isfinite(a[0]) & np.isfinite(a[1])
    k = guarded_args().get(name)  # the record's guarded_arg
    if k is not None:
        good &= ~_can_trigger(args[k])
    if good.all() and shape:  # nothing for the pole rule to decide
        with np.errstate(all="ignore"):
            return fn(*args)
    lo, hi = np.full(shape, -np.inf), np.full(shape, np.inf)
    if good.any():  # the pole rule decides the rest without calling the record
        with np.errstate(all="ignore"):
            glo, ghi = fn(*((a[0][good], a[1][good]) for a in args))
        lo[good], hi[good] = glo, ghi
    return lo, hi



def _link_and_scale(genes: list[Interval], linker: str, intercept: np.ndarray,
                    slope: np.ndarray) -> Interval:
    """``intercept + slope * link(genes)`` on intervals, by the add and mul records."""
    out = genes[0]
    for g in genes[1:]:
        out = apply_interval(linker, [out, g])
    scaled = apply_interval("mul", [(slope, slope), out])
    return apply_interval("add", [(intercept, intercept), scaled])



def inside_band(lo: np.ndarray, hi: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    """True where the interval ``[lo, hi]`` is finite and inside ``band``."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    return np.isfinite(lo) & np.isfinite(hi) & (lo >= band[0]) & (hi <= band[1])


# ----------------------------------------------------------------------------- a population


def gene_intervals(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, lo: Sequence[float],
    hi: Sequence[float], cache: dict[bytes, tuple[float, float]] | None = None,
) -> Interval:
    """Output intervals of genes (..., L) with their constants (..., C) over a box.

    Each distinct expressed gene (:func:`gepwb.engine.evaluate.gene_keys`) is bounded once; a
    ``cache`` (a dict kept for one box) remembers genes bounded in earlier calls, so that in
    evolution only new genes cost anything.
    """
    lead = genes.shape[:-1]
    allg = genes.reshape(-1, spec.gene_length)
    allc = consts.reshape(allg.shape[0], spec.n_constants)
    keys = gene_keys(spec, allg, allc)
    first, inverse = unique_rows(keys)
    if cache is None:
        ulo, uhi = _bound_genes(spec, allg[first], allc[first], lo, hi)
    else:
        kb = [keys[i].tobytes() for i in first]
        miss = np.array([j for j, k in enumerate(kb) if k not in cache], dtype=np.int64)
        if miss.size:
            if len(cache) > 200_000:
                cache.clear()
            mlo, mhi = _bound_genes(spec, allg[first[miss]], allc[first[miss]], lo, hi)
            for j, a, b in zip(miss, mlo, mhi, strict=True):
                cache[kb[j]] = (float(a), float(b))
        ulo = np.array([cache[k][0] for k in kb])
        uhi = np.array([cache[k][1] for k in kb])
    return ulo[inverse].reshape(lead), uhi[inverse].reshape(lead)


def _bound_genes(spec: GenomeSpec, flat: np.ndarray, cflat: np.ndarray, lo: Sequence[float],
                 hi: Sequence[float]) -> Interval:
    """Root intervals of genes (n, L): only expressed positions are visited, filled from the
    head's end back to the root (the Karva layout of :func:`gepwb.engine.evaluate.
    eval_genes_numpy`)."""
    n = flat.shape[0]
    coding = flat[:, : spec.coding_length]
    length = expressed_lengths(spec, coding)
    arity = spec.arity_table()[coding]
    first_child = 1 + np.cumsum(arity, axis=1) - arity
    vlo = np.zeros((n, spec.coding_length))
    vhi = np.zeros((n, spec.coding_length))
    F = spec.n_functions
    blo, bhi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    gi, pi = np.nonzero((coding >= F) & (coding < F + spec.n_features))
    vlo[gi, pi] = blo[coding[gi, pi] - F]
    vhi[gi, pi] = bhi[coding[gi, pi] - F]
    if spec.uses_constants:
        is_q = coding == spec.const_symbol
        rank = np.minimum(np.cumsum(is_q, axis=1) - 1, spec.dc - 1)
        dc = flat[:, spec.coding_length :]
        gi, pi = np.nonzero(is_q)
        vlo[gi, pi] = vhi[gi, pi] = cflat[gi, dc[gi, rank[gi, pi]]]
    with np.errstate(all="ignore"):
        for p in range(spec.head - 1, -1, -1):
            sym, c = coding[:, p], first_child[:, p]
            live = p < length
            for s, prim in enumerate(spec.functions):
                idx = np.flatnonzero(live & (sym == s))
                if idx.size == 0:
                    continue
                args = [(vlo[idx, c[idx] + k], vhi[idx, c[idx] + k]) for k in range(prim.arity)]
                vlo[idx, p], vhi[idx, p] = apply_interval(prim.name, args)
    return vlo[:, 0], vhi[:, 0]


def population_intervals(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, lo: Sequence[float],
    hi: Sequence[float], linker: str, intercept: np.ndarray | float = 0.0,
    slope: np.ndarray | float = 1.0, cache: dict[bytes, tuple[float, float]] | None = None,
    backend: str = "auto",
) -> Interval:
    """Output intervals of chromosomes ``genes`` (P, G, L) over a box: arrays ``(P,)``, ``(P,)``
    (gene intervals of :func:`gene_intervals`, linked, then ``intercept + slope *``).

    ``backend`` "auto" takes the compiled bounds (:func:`population_bounds`) when every
    primitive has a compiled interval form, "numpy" the per-position numpy pass here (its
    ``cache`` remembers genes bounded in earlier calls)."""
    compiled = population_bounds(spec, linker, lo, hi, backend)
    if compiled is not None:
        return compiled(genes, consts, intercept, slope)
    if linker == "weighted":  # slope: the (P, G) gene weights
        from gepwb.engine.multigene import weighted_bounds

        return weighted_bounds(spec, genes, consts, lo, hi, intercept, slope, cache)
    P = genes.shape[0]
    glo, ghi = gene_intervals(spec, genes, consts, lo, hi, cache)
    a = np.broadcast_to(np.asarray(intercept, dtype=float), (P,))
    b = np.broadcast_to(np.asarray(slope, dtype=float), (P,))
    return _link_and_scale([(glo[:, g], ghi[:, g]) for g in range(spec.n_genes)], linker, a, b)


def population_bounds(spec: GenomeSpec, linker: str, lo: Sequence[float], hi: Sequence[float],
                      backend: str = "auto") -> Callable[..., Interval] | None:
    """``bounds(genes, consts, intercept, slope)``: the compiled form of
    :func:`population_intervals` (numba, one call per population: the records' ``.scalar``
    interval forms under the same pole rule), or None where it does not apply (``backend``
    "numpy", numba absent, or a primitive without a compiled interval form). On add, sub,
    mul, div, inv, sq, cube and sqrt it gives the numpy pass's bits; elsewhere the C
    library's elementary functions may move a bound by an ulp (each bound is still widened
    outward by one)."""
    from gepwb.engine.evaluate import HAVE_NUMBA

    if backend not in ("auto", "numba", "numpy"):
        raise ValueError(f"unknown evaluation backend {backend!r}")
    if backend == "numpy" or not HAVE_NUMBA:
        return None
    from gepwb.engine import kernel_numba

    return kernel_numba.interval_evaluator(spec, linker, lo, hi)


def gated_evaluator(
    evaluate: Callable[[np.ndarray, np.ndarray], tuple], spec: GenomeSpec, linker: str,
    lo: Sequence[float], hi: Sequence[float], band: tuple[float, float] | None = None,
    backend: str = "auto",
) -> Callable[[np.ndarray, np.ndarray], tuple]:
    """Wrap a toolbox's ``evaluate(genes, consts) -> (fitness, loss, intercept, slope)`` so an
    individual whose output interval over the box is unbounded (or, with ``band``, not inside
    it) gets no fitness: fitness 0 and loss inf, as the fitness module scores NaN outputs.
    An individual that expresses a primitive without an interval function is unknown to the
    intervals and passes (the sampling checks of the archive and of the final choice decide).
    The bounds are compiled where they can be (:func:`population_bounds`)."""

    cache: dict[bytes, tuple[float, float]] = {}
    compiled = population_bounds(spec, linker, lo, hi, backend)
    limits = band if band is not None else (-np.inf, np.inf)
    unknown = np.array([s for s, p in enumerate(spec.functions)
                        if interval_function(p.name) is None], dtype=np.int64)

    def gated(genes: np.ndarray, consts: np.ndarray) -> tuple:
        fit, loss, a, b = evaluate(genes, consts)
        if compiled is not None:
            ilo, ihi = compiled(genes, consts, a, b)
        else:
            ilo, ihi = population_intervals(spec, genes, consts, lo, hi, linker, a, b, cache,
                                            "numpy")
        ok = inside_band(ilo, ihi, limits)
        if unknown.size:
            ok |= expresses(spec, genes, unknown)
        return np.where(ok, fit, 0.0), np.where(ok, loss, np.inf), a, b

    return gated


def expresses(spec: GenomeSpec, genes: np.ndarray, symbols: np.ndarray) -> np.ndarray:
    """True for each chromosome (P, G, L) that expresses one of ``symbols`` in some gene."""
    coding = genes[..., : spec.coding_length]
    expressed = np.arange(spec.coding_length) < expressed_lengths(spec, coding)[..., None]
    return np.any(np.isin(coding, symbols) & expressed, axis=(-2, -1))
