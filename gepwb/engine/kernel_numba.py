"""The numba-compiled Karva evaluator (optional extra ``gepwb[fast]``).

Same semantics as :func:`gepwb.engine.evaluate.eval_genes_numpy` and the numpy forms of
:mod:`gepwb.engine.primitives`; only the expressed part (ORF) of each gene is evaluated. The
compiled code is cached on disk by numba (``cache=True``), so only the first run pays for it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gepwb.engine.genome import GenomeSpec
from gepwb.engine.primitives import EPS


@njit(cache=True)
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
