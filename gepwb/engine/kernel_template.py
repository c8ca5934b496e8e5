"""The body of the generated numba evaluator (never imported by itself).

:func:`gepwb.engine.kernel_codegen.build` writes a module that starts with the dispatch functions
generated from the registries (``_apply`` from the primitive records, ``_term``, ``_loss`` and
``_select`` from the fitness records, ``_interval`` from the records' compiled interval
functions, and the flag ``CACHE``), followed by the text of this file. Here is what uses them:
the Karva evaluation of distinct genes, the scorer, the fused keys -> de-duplication ->
evaluation -> linking -> scoring pipeline of one generation, and the interval bounds of a
population (the envelope gate).

Same semantics as :func:`gepwb.engine.evaluate.eval_genes_numpy` and
:func:`gepwb.engine.fitness.score_population`; only the expressed part (ORF) of each gene is
evaluated, and every sum runs left to right over all rows, as the numpy side's ``cumsum``.

Rows are independent until scoring, so evaluation and linking take a row range ``[r0, r1)``
(handled in blocks of ``BLOCK`` rows, whose working set stays in cache) and scoring an
individual range ``[i0, i1)``; every kernel releases the GIL (``nogil``), so
:func:`gepwb.engine.kernel_numba.evaluator` runs row chunks, then individual chunks, on
threads. No sum is ever split: each individual's sums still run over its rows in order, so the
result is the same bits for any number of threads.
"""

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit, prange

from gepwb.engine.kernel_numba import _dedupe, _keys
from gepwb.engine.primitives import EPS

if TYPE_CHECKING:  # defined by the generated text placed before this file's
    from gepwb.engine.kernel_numba import CACHE, _apply, _interval, _loss, _select, _term

BLOCK = 512  # rows evaluated together: (coding length x BLOCK) values stay in cache


@njit(cache=CACHE, inline="always", nogil=True)
def _layout(genes, g, arity, first_child):
    """ORF length of gene ``g``; ``first_child[p]``: where the arguments of position p start
    (Karva's breadth-first layout)."""
    need = 1
    i = 0
    while i < need:
        first_child[i] = need
        need += arity[genes[g, i]]
        i += 1
    return need


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _eval_block(genes, consts, XT, r0, r1, arity, opcode, n_func, n_feat, const_sym,
                coding_len, values, first_child, out, o0):
    """Genes (n, L) on rows [r0, r1) into out[g, o0 : o0 + r1 - r0]; ``values`` is scratch."""
    n = genes.shape[0]
    rows = r1 - r0
    for g in range(n):
        length = _layout(genes, g, arity, first_child)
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
                b = values[c0 + 1, :rows] if arity[s] == 2 else values[c0, :rows]
                _apply(opcode[s], values[c0, :rows], b, values[p, :rows])
            elif s < n_func + n_feat:
                k = s - n_func
                for r in range(rows):
                    values[p, r] = XT[k, r0 + r]
        for r in range(rows):
            out[g, o0 + r] = values[0, r]


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _eval(genes, consts, XT, r0, r1, arity, opcode, n_func, n_feat, const_sym, coding_len,
          out):
    """Outputs of genes (n, L) on the rows [r0, r1) of XT, into out[:, r0:r1]."""
    values = np.empty((coding_len, min(BLOCK, max(r1 - r0, 1))))
    first_child = np.empty(coding_len, dtype=np.int64)
    for b0 in range(r0, r1, BLOCK):
        b1 = min(b0 + BLOCK, r1)
        _eval_block(genes, consts, XT, b0, b1, arity, opcode, n_func, n_feat, const_sym,
                    coding_len, values, first_child, out, b0)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _link_rows(gene_out, index, mul, out, r0, r1):
    """Chromosome outputs out[:, r0:r1]: their genes' rows linked left to right."""
    P, G = index.shape
    for i in range(P):
        for r in range(r0, r1):
            out[i, r] = gene_out[index[i, 0], r - r0]
        for g in range(1, G):
            k = index[i, g]
            if mul:
                for r in range(r0, r1):
                    out[i, r] *= gene_out[k, r - r0]
            else:
                for r in range(r0, r1):
                    out[i, r] += gene_out[k, r - r0]


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _eval_link(ug, uc, XT, r0, r1, arity, opcode, n_func, n_feat, const_sym, coding_len,
               index, mul, out):
    """Distinct genes evaluated and linked into chromosome outputs out[:, r0:r1], a block of
    rows at a time (a block's gene outputs are all that is kept)."""
    width = min(BLOCK, max(r1 - r0, 1))
    _eval_link_into(ug, uc, XT, r0, r1, arity, opcode, n_func, n_feat, const_sym, coding_len,
                    index, mul, out, np.empty((coding_len, width)),
                    np.empty(coding_len, dtype=np.int64), np.empty((ug.shape[0], width)))


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _eval_link_into(ug, uc, XT, r0, r1, arity, opcode, n_func, n_feat, const_sym, coding_len,
                    index, mul, out, values, first_child, gene_out):
    """:func:`_eval_link` with the caller's scratch: ``values`` (coding length, >= BLOCK),
    ``first_child`` (coding length) and ``gene_out`` (>= distinct genes, >= BLOCK)."""
    for b0 in range(r0, r1, BLOCK):
        b1 = min(b0 + BLOCK, r1)
        _eval_block(ug, uc, XT, b0, b1, arity, opcode, n_func, n_feat, const_sym, coding_len,
                    values, first_child, gene_out, 0)
        _link_rows(gene_out, index, mul, out, b0, b1)


@njit(cache=CACHE, inline="always", nogil=True)
def _target_moments(y, n):
    """The mean of the first n targets and their sum of squared deviations, in row order."""
    ym = 0.0
    for r in range(n):
        ym += y[r]
    ym /= n
    ss_tot = 0.0
    for r in range(n):
        d = y[r] - ym
        ss_tot += d * d
    return ym, ss_tot


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _score(outputs, y, i0, i1, kind, linear, M, precision, fit, loss, a_out, b_out):
    """Scores of individuals [i0, i1); kind: the measure's index in the fitness registry."""
    n = outputs.shape[1]
    ym, ss_tot = _target_moments(y, n)
    for i in range(i0, i1):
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
            e = (a + b * outputs[i, r]) - y[r] if linear else outputs[i, r] - y[r]
            if not math.isfinite(e):
                ok = False
                break
            acc += _term(kind, e, M, precision)
        lo = _loss(kind, acc, n, ss_tot, M) if ok else math.inf
        if not math.isfinite(lo):
            fit[i], loss[i], a_out[i], b_out[i] = 0.0, math.inf, a, b
            continue
        f = _select(kind, lo, n, M)
        fit[i] = f if (math.isfinite(f) and f > 0) else 0.0
        loss[i], a_out[i], b_out[i] = lo, a, b


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _distinct(genes, consts, arity, const_sym, coding_len, dc_len):
    """keys -> de-duplication: the distinct genes, their constants and the (P, G) index."""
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
    return ug, uc, inverse.reshape(P, G)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _evaluate_and_score(genes, consts, XT, y, arity, opcode, n_func, n_feat, const_sym,
                        coding_len, dc_len, mul, kind, linear, M, precision,
                        fit, loss, a_out, b_out):
    """keys -> de-duplication -> distinct genes evaluated once -> linking -> scoring."""
    ug, uc, index = _distinct(genes, consts, arity, const_sym, coding_len, dc_len)
    P = genes.shape[0]
    rows = XT.shape[1]
    out = np.empty((P, rows))
    _eval_link(ug, uc, XT, 0, rows, arity, opcode, n_func, n_feat, const_sym, coding_len,
               index, mul, out)
    _score(out, y, 0, P, kind, linear, M, precision, fit, loss, a_out, b_out)


@njit(cache=CACHE, error_model="numpy", nogil=True, parallel=True)
def _evaluate_and_score_chunks(genes, consts, XT, y, arity, opcode, n_func, n_feat, const_sym,
                               coding_len, dc_len, mul, kind, linear, M, precision,
                               row_edges, ind_edges, out, values, first_child, gene_out,
                               fit, loss, a_out, b_out):
    """:func:`_evaluate_and_score` on numba's threads: the row chunks ``row_edges`` evaluated
    and linked in parallel, then the individual chunks ``ind_edges`` scored in parallel. Each
    chunk's work is fixed by the edges alone (no sum spans two chunks, none is reordered), so
    the bits do not depend on which thread runs which chunk, nor on how many threads there
    are. The outputs ``out`` (P, rows) and each chunk's scratch (``values[j]``,
    ``first_child[j]``, ``gene_out[j]``: see :func:`_eval_link_into`) are the caller's, kept
    between generations: memory allocated and freed here, on both threads at once, costs page
    faults and cross-core TLB flushes each generation (about 1 ms at 10,000 rows)."""
    ug, uc, index = _distinct(genes, consts, arity, const_sym, coding_len, dc_len)
    for j in prange(row_edges.shape[0] - 1):
        _eval_link_into(ug, uc, XT, row_edges[j], row_edges[j + 1], arity, opcode, n_func,
                        n_feat, const_sym, coding_len, index, mul, out, values[j],
                        first_child[j], gene_out[j])
    for j in prange(ind_edges.shape[0] - 1):
        _score(out, y, ind_edges[j], ind_edges[j + 1], kind, linear, M, precision, fit, loss,
               a_out, b_out)


@njit(cache=CACHE, error_model="numpy", nogil=True, parallel=True)
def _eval_chunks(genes, consts, XT, row_edges, arity, opcode, n_func, n_feat, const_sym,
                 coding_len, out):
    """:func:`_eval` on numba's threads, one row chunk of ``row_edges`` each (no sums: the
    same bits as one call over all rows)."""
    for j in prange(row_edges.shape[0] - 1):
        _eval(genes, consts, XT, row_edges[j], row_edges[j + 1], arity, opcode, n_func, n_feat,
              const_sym, coding_len, out)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_moments_of(uout, index, i, fm, norm2):
    """Means and centred sums of squares of individual i's gene outputs ``uout[index[i, g]]``,
    sums left to right (``multigene.fit_weights``'s numpy lines); all 0 for an individual with
    a non-finite output, as there. Returns whether every output is finite."""
    G, n = index.shape[1], uout.shape[1]
    ok = True
    for g in range(G):
        r = index[i, g]
        for k in range(n):
            if not np.isfinite(uout[r, k]):
                ok = False
    for g in range(G):
        r = index[i, g]
        if not ok:
            fm[i, g], norm2[i, g] = 0.0, 0.0
            continue
        s = 0.0
        for k in range(n):
            s += uout[r, k]
        m = (s + 0.0) / n
        q = 0.0
        for k in range(n):
            d = uout[r, k] - m
            q += d * d
        fm[i, g], norm2[i, g] = m, q + 0.0
    return ok


#: rows of the unit columns held at once by :func:`_weighted_normal_of`: with 12 genes 13 KB,
#: so two threads' blocks stay in one L1 (256 rows ran at 1.15x on two threads, 128 at 1.66x)
NORMAL_BLOCK = 128


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_normal_of(uout, index, i, fm, scale, live, yc, gram, rhs, ub, acc):
    """Individual i's unit-column Gram matrix and right-hand side. Every entry is its own sum
    over the rows in order, so how the entries are interleaved changes no bit: the unit columns
    of a block of rows (and ``yc`` as column G) go into ``ub`` (G + 1, block), then four
    entries at a time run over the block in registers (``acc`` (G, G + 1) carries the sums from
    block to block). Four chains at once hide the addition's latency; the running sums stay out
    of memory, which is what let the previous one-row-at-a-time loop (156 memory operations a
    row) gain only 1.3x on two threads."""
    G, n = index.shape[1], uout.shape[1]
    B = ub.shape[1]
    for g in range(G):
        for h in range(G + 1):
            acc[g, h] = 0.0
    for k0 in range(0, n, B):
        m = min(B, n - k0)
        for g in range(G):
            row = index[i, g]
            if live[i, g]:
                f, sc = fm[i, g], scale[i, g]
                for k in range(m):
                    ub[g, k] = (uout[row, k0 + k] - f) / sc
            else:
                for k in range(m):
                    ub[g, k] = 0.0
        for k in range(m):
            ub[G, k] = yc[k0 + k]
        for g in range(G):
            h = g
            while h + 3 <= G:
                s0, s1, s2, s3 = acc[g, h], acc[g, h + 1], acc[g, h + 2], acc[g, h + 3]
                for k in range(m):
                    a = ub[g, k]
                    s0 += a * ub[h, k]
                    s1 += a * ub[h + 1, k]
                    s2 += a * ub[h + 2, k]
                    s3 += a * ub[h + 3, k]
                acc[g, h], acc[g, h + 1], acc[g, h + 2], acc[g, h + 3] = s0, s1, s2, s3
                h += 4
            while h <= G:
                s0 = acc[g, h]
                for k in range(m):
                    s0 += ub[g, k] * ub[h, k]
                acc[g, h] = s0
                h += 1
    for g in range(G):
        for h in range(g, G):
            gram[i, g, h] = acc[g, h] + 0.0
            gram[i, h, g] = acc[g, h] + 0.0
        rhs[i, g] = acc[g, G] + 0.0


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_predict_of(uout, index, i, a, w, out):
    """``a + (((w_1 g_1) + w_2 g_2) + ...)`` for individual i, a gene of weight 0 adding 0
    (``multigene.combine``)."""
    G, n = index.shape[1], uout.shape[1]
    for k in range(n):
        o = w[i, 0] * uout[index[i, 0], k] if w[i, 0] != 0.0 else 0.0
        for g in range(1, G):
            o = o + (w[i, g] * uout[index[i, g], k] if w[i, g] != 0.0 else 0.0)
        out[i, k] = a[i] + o


@njit(cache=CACHE, error_model="numpy", nogil=True, parallel=True)
def _weighted_moments(uout, index, ind_edges, finite, fm, norm2):
    for j in prange(ind_edges.shape[0] - 1):
        for i in range(ind_edges[j], ind_edges[j + 1]):
            finite[i] = _weighted_moments_of(uout, index, i, fm, norm2)


@njit(cache=CACHE, error_model="numpy", nogil=True, parallel=True)
def _weighted_normal(uout, index, ind_edges, fm, scale, live, yc, gram, rhs, ub, acc):
    """The chunks of individuals ``ind_edges`` on numba's threads; chunk j's scratch is
    ``ub[j]``, ``acc[j]`` (the caller's, kept between generations, padded apart: allocating it
    here on both threads at once costs page faults and TLB flushes)."""
    for j in prange(ind_edges.shape[0] - 1):
        for i in range(ind_edges[j], ind_edges[j + 1]):
            _weighted_normal_of(uout, index, i, fm, scale, live, yc, gram, rhs, ub[j], acc[j])


@njit(cache=CACHE, error_model="numpy", nogil=True, parallel=True)
def _weighted_predict(uout, index, ind_edges, a, w, out):
    for j in prange(ind_edges.shape[0] - 1):
        for i in range(ind_edges[j], ind_edges[j + 1]):
            _weighted_predict_of(uout, index, i, a, w, out)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_moments_serial(uout, index, finite, fm, norm2):
    for i in range(index.shape[0]):
        finite[i] = _weighted_moments_of(uout, index, i, fm, norm2)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_normal_serial(uout, index, fm, scale, live, yc, gram, rhs):
    G = index.shape[1]
    ub = np.empty((G + 1, NORMAL_BLOCK))
    acc = np.empty((G, G + 1))
    for i in range(index.shape[0]):
        _weighted_normal_of(uout, index, i, fm, scale, live, yc, gram, rhs, ub, acc)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_predict_serial(uout, index, a, w, out):
    for i in range(index.shape[0]):
        _weighted_predict_of(uout, index, i, a, w, out)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _weighted_score_range(uout, index, i0, i1, a, w, y, kind, M, precision, out, fit, loss,
                          spare):
    """Predictions (:func:`_weighted_predict_of`) and then scores (:func:`_score` without
    scaling: the weighted sum is already fitted) of individuals [i0, i1): the fitness and loss
    of ``multigene.score_indexed``'s numpy lines, to the bit. ``spare`` (2, P) takes
    ``_score``'s unused intercept and slope."""
    for i in range(i0, i1):
        _weighted_predict_of(uout, index, i, a, w, out)
    _score(out, y, i0, i1, kind, False, M, precision, fit, loss, spare[0], spare[1])


@njit(cache=CACHE, error_model="numpy", nogil=True, parallel=True)
def _weighted_scores(uout, index, ind_edges, a, w, y, kind, M, precision, out, fit, loss,
                     spare):
    """:func:`_weighted_score_range` of the individual chunks ``ind_edges`` on numba's
    threads: the predictions and the loss sums of one individual stay on one thread, in
    order, so the bits do not depend on the thread count."""
    for j in prange(ind_edges.shape[0] - 1):
        _weighted_score_range(uout, index, ind_edges[j], ind_edges[j + 1], a, w, y, kind, M,
                              precision, out, fit, loss, spare)


# ----------------------------------------------------------------------------- intervals


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _pole_free(op, guarded, alo, ahi, blo, bhi, two):
    """A node's interval under the pole rule of :func:`gepwb.engine.envelope.apply_interval`:
    unbounded where an argument interval is not finite or the guarded argument (``guarded``:
    its index, -1 for none) reaches ``|x| <= EPS``; else the record's compiled interval."""
    if not (math.isfinite(alo) and math.isfinite(ahi)):
        return -math.inf, math.inf
    if two and not (math.isfinite(blo) and math.isfinite(bhi)):
        return -math.inf, math.inf
    if guarded >= 0:
        xlo, xhi = (alo, ahi) if guarded == 0 else (blo, bhi)
        m = 0.0 if (xlo <= 0 and xhi >= 0) else min(abs(xlo), abs(xhi))
        if m <= EPS:
            return -math.inf, math.inf
    return _interval(op, alo, ahi, blo, bhi)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _gene_bounds(ug, uc, lo, hi, arity, opcode, guarded, n_func, n_feat, const_sym,
                 coding_len, glo, ghi):
    """Root intervals of genes (n, L) over the box [lo, hi]: expressed positions only, from
    the end of the ORF back to the root (the Karva layout of ``_eval``)."""
    vlo = np.empty(coding_len)
    vhi = np.empty(coding_len)
    first_child = np.empty(coding_len, dtype=np.int64)
    for g in range(ug.shape[0]):
        need = _layout(ug, g, arity, first_child)
        rank = 0
        for p in range(need):
            s = ug[g, p]
            if s == const_sym:
                c = uc[g, ug[g, coding_len + rank]]
                rank += 1
                vlo[p], vhi[p] = c, c
            elif n_func <= s < n_func + n_feat:
                vlo[p], vhi[p] = lo[s - n_func], hi[s - n_func]
        for p in range(need - 1, -1, -1):
            s = ug[g, p]
            if s < n_func:
                c0 = first_child[p]
                two = arity[s] == 2
                b = c0 + 1 if two else c0
                vlo[p], vhi[p] = _pole_free(opcode[s], guarded[s], vlo[c0], vhi[c0], vlo[b],
                                            vhi[b], two)
        glo[g], ghi[g] = vlo[0], vhi[0]


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _distinct_bounds(genes, consts, lo, hi, arity, opcode, guarded, n_func, n_feat, const_sym,
                     coding_len, dc_len):
    """Bounds of the distinct genes of chromosomes (P, G, L) over the box and the (P, G)
    index of each chromosome's genes among them."""
    ug, uc, index = _distinct(genes, consts, arity, const_sym, coding_len, dc_len)
    glo = np.empty(ug.shape[0])
    ghi = np.empty(ug.shape[0])
    _gene_bounds(ug, uc, lo, hi, arity, opcode, guarded, n_func, n_feat, const_sym,
                 coding_len, glo, ghi)
    return glo, ghi, index


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _population_bounds(genes, consts, lo, hi, intercept, slope, arity, opcode, guarded,
                       n_func, n_feat, const_sym, coding_len, dc_len, link_op, add_op, mul_op,
                       plo, phi):
    """Output intervals of chromosomes (P, G, L) over a box: distinct genes bounded once,
    linked left to right, then ``intercept + slope *`` (as ``envelope._link_and_scale``)."""
    glo, ghi, index = _distinct_bounds(genes, consts, lo, hi, arity, opcode, guarded, n_func,
                                       n_feat, const_sym, coding_len, dc_len)
    P, G = index.shape
    for i in range(P):
        olo, ohi = glo[index[i, 0]], ghi[index[i, 0]]
        for g in range(1, G):
            k = index[i, g]
            olo, ohi = _pole_free(link_op, -1, olo, ohi, glo[k], ghi[k], True)
        olo, ohi = _pole_free(mul_op, -1, slope[i], slope[i], olo, ohi, True)
        plo[i], phi[i] = _pole_free(add_op, -1, intercept[i], intercept[i], olo, ohi, True)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _population_weighted_bounds(genes, consts, lo, hi, intercept, weights, arity, opcode,
                                guarded, n_func, n_feat, const_sym, coding_len, dc_len,
                                add_op, mul_op, plo, phi):
    """Output intervals of weighted chromosomes (P, G, L): ``intercept + sum_g w_g gene_g``
    from the distinct genes' bounds, genes of weight 0 left out (as
    ``multigene.weighted_bounds``)."""
    glo, ghi, index = _distinct_bounds(genes, consts, lo, hi, arity, opcode, guarded, n_func,
                                       n_feat, const_sym, coding_len, dc_len)
    P, G = index.shape
    for i in range(P):
        olo, ohi = 0.0, 0.0
        for g in range(G):
            w = weights[i, g]
            if w != 0.0:
                k = index[i, g]
                tlo, thi = _pole_free(mul_op, -1, w, w, glo[k], ghi[k], True)
                olo, ohi = _pole_free(add_op, -1, olo, ohi, tlo, thi, True)
        plo[i], phi[i] = _pole_free(add_op, -1, intercept[i], intercept[i], olo, ohi, True)


# ----------------------------------------------------------------------------- large data
# The weighted linker's fit and scores by row blocks (:mod:`gepwb.engine.rowblocks`): the same
# sums as ``_weighted_moments_of``, ``_weighted_normal_of`` and ``_weighted_score_range``, each
# carried from block to block in row order, so the same bits, without a (genes, rows) or
# (individuals, rows) array.

#: rows of unit columns that the pair sums take at once (the working set stays in L2)
PAIR_BLOCK = 256


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _eval_rows(ug, uc, XT, r0, r1, arity, opcode, n_func, n_feat, const_sym, coding_len,
               values, first_child, out):
    """Genes (n, L) on the rows [r0, r1) of XT into out[:, :r1 - r0], BLOCK rows at a time."""
    for s0 in range(r0, r1, BLOCK):
        s1 = min(s0 + BLOCK, r1)
        _eval_block(ug, uc, XT, s0, s1, arity, opcode, n_func, n_feat, const_sym, coding_len,
                    values, first_child, out, s0 - r0)


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _gene_phase(code, src, c0, m, u0, u1, mean, scale, on, acc, finite, units):
    """Genes [u0, u1) on the block's m rows ``src[u, c0:c0 + m]``: code 0 adds the values to
    ``acc[u]`` (and clears ``finite[u]`` at a non-finite one), code 1 adds the squares of
    their deviations from ``mean[u]``, code 2 writes the unit columns
    ``(x - mean[u]) / scale[u]`` of the genes ``on`` into ``units[u, :m]``."""
    for u in range(u0, u1):
        if code == 0:
            s = acc[u]
            ok = finite[u]
            for k in range(m):
                v = src[u, c0 + k]
                if not np.isfinite(v):
                    ok = False
                s += v
            acc[u], finite[u] = s, ok
        elif code == 1:
            f = mean[u]
            q = acc[u]
            for k in range(m):
                d = src[u, c0 + k] - f
                q += d * d
            acc[u] = q
        elif code == 2 and on[u]:
            f, sc = mean[u], scale[u]
            for k in range(m):
                units[u, k] = (src[u, c0 + k] - f) / sc


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _pair_phase(units, m, pa, pb, p0, p1, acc):
    """``acc[p] += sum_k units[pa[p], k] * units[pb[p], k]`` over the block's m rows for the
    pairs [p0, p1): each sum in row order, PAIR_BLOCK rows at a time, four pairs at once (four
    chains hide the addition's latency, as in ``_weighted_normal_of``)."""
    for k0 in range(0, m, PAIR_BLOCK):
        k1 = min(k0 + PAIR_BLOCK, m)
        p = p0
        while p + 4 <= p1:
            a0, a1, a2, a3 = pa[p], pa[p + 1], pa[p + 2], pa[p + 3]
            b0, b1, b2, b3 = pb[p], pb[p + 1], pb[p + 2], pb[p + 3]
            s0, s1, s2, s3 = acc[p], acc[p + 1], acc[p + 2], acc[p + 3]
            for k in range(k0, k1):
                s0 += units[a0, k] * units[b0, k]
                s1 += units[a1, k] * units[b1, k]
                s2 += units[a2, k] * units[b2, k]
                s3 += units[a3, k] * units[b3, k]
            acc[p], acc[p + 1], acc[p + 2], acc[p + 3] = s0, s1, s2, s3
            p += 4
        while p < p1:
            s0 = acc[p]
            a0, b0 = pa[p], pb[p]
            for k in range(k0, k1):
                s0 += units[a0, k] * units[b0, k]
            acc[p] = s0
            p += 1


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _score_phase(src, c0, m, y, r0, index, i0, i1, a, w, kind, M, precision, bad, acc):
    """Individuals [i0, i1) on the block's m rows (data rows r0...): the prediction of
    ``_weighted_predict_of`` and the term of ``_score`` (unscaled) added to ``acc[i]`` in row
    order; ``bad[i]`` set at the first non-finite prediction or error (``_score`` then gives
    fitness 0 and loss inf whichever it was)."""
    G = index.shape[1]
    for i in range(i0, i1):
        if bad[i]:
            continue
        s = acc[i]
        for k in range(m):
            o = w[i, 0] * src[index[i, 0], c0 + k] if w[i, 0] != 0.0 else 0.0
            for g in range(1, G):
                o = o + (w[i, g] * src[index[i, g], c0 + k] if w[i, g] != 0.0 else 0.0)
            v = a[i] + o
            if not math.isfinite(v):
                bad[i] = True
                break
            e = v - y[r0 + k]
            if not math.isfinite(e):
                bad[i] = True
                break
            s += _term(kind, e, M, precision)
        acc[i] = s


@njit(cache=CACHE, error_model="numpy", nogil=True)
def _score_finish(y, kind, M, bad, acc, fit, loss):
    """Fitness and loss from ``_score_phase``'s sums (``_score``'s last lines, its target
    mean and spread summed as there)."""
    n = y.shape[0]
    ss_tot = _target_moments(y, n)[1]
    for i in range(bad.shape[0]):
        lo = math.inf if bad[i] else _loss(kind, acc[i], n, ss_tot, M)
        if not math.isfinite(lo):
            fit[i], loss[i] = 0.0, math.inf
            continue
        f = _select(kind, lo, n, M)
        fit[i] = f if (math.isfinite(f) and f > 0) else 0.0
        loss[i] = lo
