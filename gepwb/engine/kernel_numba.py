"""The numba-compiled Karva evaluator (optional extra ``gepwb[fast]``).

Same semantics as :func:`gepwb.engine.evaluate.eval_genes_numpy` and the numpy forms of
:mod:`gepwb.engine.primitives`; only the expressed part (ORF) of each gene is evaluated. The
compiled code is cached on disk by numba (``cache=True``), so only the first run pays for it.

The elementary functions come from the C library here and from numpy's own (vectorised) loops
in the numpy kernel and the exports; they agree to an ulp or so, except sin and cos of huge
arguments (|x| beyond about 1e15), whose argument reduction differs between implementations.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gepwb.engine.genome import GenomeSpec
from gepwb.engine.primitives import EPS


@njit(cache=True, inline="always")
def _apply(op: int, a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    n = out.shape[0]
    if op == 0:
        for r in range(n):
            out[r] = a[r] + b[r]
    elif op == 1:
        for r in range(n):
            out[r] = a[r] - b[r]
    elif op == 2:
        for r in range(n):
            out[r] = a[r] * b[r]
    elif op == 3:
        for r in range(n):
            out[r] = a[r] / b[r] if abs(b[r]) > EPS else 1.0
    elif op == 4:
        for r in range(n):
            out[r] = np.power(abs(a[r]), b[r])
    elif op == 5:
        for r in range(n):
            out[r] = math.exp(a[r])
    elif op == 6:
        for r in range(n):
            out[r] = math.log(abs(a[r])) if abs(a[r]) > EPS else 0.0
    elif op == 7:
        for r in range(n):
            out[r] = math.log10(abs(a[r])) if abs(a[r]) > EPS else 0.0
    elif op == 8:
        for r in range(n):
            out[r] = math.sqrt(abs(a[r]))
    elif op == 9:
        for r in range(n):
            out[r] = a[r] * a[r]
    elif op == 10:
        for r in range(n):
            out[r] = a[r] * a[r] * a[r]
    elif op == 11:
        for r in range(n):
            out[r] = 1.0 / a[r] if abs(a[r]) > EPS else 1.0
    elif op == 12:
        for r in range(n):
            out[r] = math.sin(a[r])
    elif op == 13:
        for r in range(n):
            out[r] = math.cos(a[r])
    else:
        for r in range(n):
            out[r] = math.tanh(a[r])


@njit(cache=True)
def _eval(
    genes: np.ndarray,
    consts: np.ndarray,
    XT: np.ndarray,
    arity: np.ndarray,
    opcode: np.ndarray,
    n_func: int,
    n_feat: int,
    const_sym: int,
    coding_len: int,
    out: np.ndarray,
) -> None:
    n = genes.shape[0]
    rows = XT.shape[1]
    values = np.empty((coding_len, rows))
    first_child = np.empty(coding_len, dtype=np.int64)
    for g in range(n):
        need = 1
        i = 0
        while i < need:
            first_child[i] = need
            need += arity[genes[g, i]]
            i += 1
        length = need
        rank = 0
        for p in range(length):
            s = genes[g, p]
            if s == const_sym:
                c = consts[g, genes[g, coding_len + rank]]
                rank += 1
                for r in range(rows):
                    values[p, r] = c
        for p in range(length - 1, -1, -1):
            s = genes[g, p]
            if s < n_func:
                c0 = first_child[p]
                b = values[c0 + 1] if arity[s] == 2 else values[c0]
                _apply(opcode[s], values[c0], b, values[p])
            elif s < n_func + n_feat:
                k = s - n_func
                for r in range(rows):
                    values[p, r] = XT[k, r]
        for r in range(rows):
            out[g, r] = values[0, r]


def eval_genes(
    spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray, XT: np.ndarray
) -> np.ndarray:
    """Outputs (n, rows) of n genes (n, L) with constants (n, C) on data (features, rows)."""
    out = np.empty((genes.shape[0], XT.shape[1]))
    c = consts if consts.shape[1] else np.zeros((genes.shape[0], 1))
    _eval(
        np.ascontiguousarray(genes, dtype=np.int64),
        np.ascontiguousarray(c, dtype=np.float64),
        np.ascontiguousarray(XT, dtype=np.float64),
        spec.arity_table(),
        spec.op_codes(),
        spec.n_functions,
        spec.n_features,
        spec.const_symbol,
        spec.coding_length,
        out,
    )
    return out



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


@njit(cache=True)
def _score(outputs, y, kind, linear, M, precision, fit, loss, a_out, b_out):
    """kind: 0 mse, 1 rmse, 2 mae, 3 r2, 4 selection-range (see gepwb.engine.fitness)."""
    P, n = outputs.shape
    ym = 0.0
    for r in range(n):
        ym += y[r]
    ym /= n
    ss_tot = 0.0
    for r in range(n):
        ss_tot += (y[r] - ym) ** 2
    for i in range(P):
        finite = True
        fm = 0.0
        for r in range(n):
            v = outputs[i, r]
            if not math.isfinite(v):
                finite = False
                break
            fm += v
        if not finite:
            fit[i], loss[i], a_out[i], b_out[i] = 0.0, math.inf, 0.0, 1.0
            continue
        a, b = 0.0, 1.0
        if linear:
            fm /= n
            var = 0.0
            cov = 0.0
            for r in range(n):
                d = outputs[i, r] - fm
                var += d * d
                cov += d * (y[r] - ym)
            b = cov / var if (var > 1e-300 and math.isfinite(var)) else 0.0
            a = ym - b * fm
        acc = 0.0
        ok = True
        for r in range(n):
            e = a + b * outputs[i, r] - y[r]
            if not math.isfinite(e):
                ok = False
                break
            if kind == 2:
                acc += abs(e)
            elif kind == 4:
                e = abs(e)
                if e <= precision:
                    e = 0.0
                acc += max(0.0, M - e)
            else:
                acc += e * e
        if not ok:
            fit[i], loss[i], a_out[i], b_out[i] = 0.0, math.inf, a, b
            continue
        if kind == 0 or kind == 2:
            lo = acc / n
        elif kind == 1:
            lo = math.sqrt(acc / n)
        elif kind == 3:
            lo = acc / ss_tot if ss_tot > 0 else acc
        else:
            lo = M * n - acc
        if not math.isfinite(lo):
            fit[i], loss[i], a_out[i], b_out[i] = 0.0, math.inf, a, b
            continue
        f = M * n - lo if kind == 4 else 1000.0 / (1.0 + lo)
        fit[i] = f if (math.isfinite(f) and f > 0) else 0.0
        loss[i], a_out[i], b_out[i] = lo, a, b


def score(kind: int, linear: bool, M: float, precision: float, outputs: np.ndarray,
          y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    P = outputs.shape[0]
    fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
    _score(np.ascontiguousarray(outputs), np.ascontiguousarray(y, dtype=np.float64), kind,
           linear, M, precision, fit, loss, a, b)
    return fit, loss, a, b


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


def dedupe(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse) of the distinct rows of ``keys``, in order of first appearance."""
    n = keys.shape[0]
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    count = _dedupe(np.ascontiguousarray(keys), first, inverse)
    return first[:count], inverse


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


def link(gene_out: np.ndarray, index: np.ndarray, linker: str) -> np.ndarray:
    out = np.empty((index.shape[0], gene_out.shape[1]))
    _link(gene_out, np.ascontiguousarray(index, dtype=np.int64), linker == "mul", out)
    return out


@njit(cache=True)
def _evaluate_and_score(genes, consts, XT, y, arity, opcode, n_func, n_feat, const_sym,
                        coding_len, dc_len, mul, kind, linear, M, precision,
                        fit, loss, a_out, b_out):
    """keys -> de-duplication -> distinct genes evaluated once -> linking -> scoring."""
    P, G, L = genes.shape
    flat = genes.reshape(P * G, L)
    cflat = consts.reshape(P * G, consts.shape[2])
    n = P * G
    sym = np.empty((n, coding_len), dtype=np.int64)
    cv = np.empty((n, dc_len))
    _keys(flat, cflat, arity, const_sym, coding_len, dc_len, sym, cv)
    keys = np.empty((n, coding_len + dc_len), dtype=np.int64)
    keys[:, :coding_len] = sym
    if dc_len:
        keys[:, coding_len:] = cv.view(np.int64)
    first = np.empty(n, dtype=np.int64)
    inverse = np.empty(n, dtype=np.int64)
    count = _dedupe(keys, first, inverse)
    ug = np.empty((count, L), dtype=np.int64)
    uc = np.empty((count, cflat.shape[1]))
    for k in range(count):
        ug[k] = flat[first[k]]
        uc[k] = cflat[first[k]]
    gene_out = np.empty((count, XT.shape[1]))
    _eval(ug, uc, XT, arity, opcode, n_func, n_feat, const_sym, coding_len, gene_out)
    out = np.empty((P, XT.shape[1]))
    _link(gene_out, inverse.reshape(P, G), mul, out)
    _score(out, y, kind, linear, M, precision, fit, loss, a_out, b_out)


def evaluate_and_score(spec: GenomeSpec, genes: np.ndarray, consts: np.ndarray,
                       XT: np.ndarray, y: np.ndarray, linker: str, kind: int, linear: bool,
                       M: float, precision: float) -> tuple[np.ndarray, ...]:
    """(fitness, loss, intercept, slope) of chromosomes (P, G, L) in one compiled call."""
    P = genes.shape[0]
    fit, loss, a, b = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
    c = consts if consts.shape[2] else np.zeros(genes.shape[:2] + (1,))
    _evaluate_and_score(np.ascontiguousarray(genes, dtype=np.int64),
                        np.ascontiguousarray(c, dtype=np.float64), XT, y, spec.arity_table(),
                        spec.op_codes(), spec.n_functions, spec.n_features, spec.const_symbol,
                        spec.coding_length, spec.dc, linker == "mul", kind, linear, M,
                        precision, fit, loss, a, b)
    return fit, loss, a, b
