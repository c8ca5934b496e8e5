"""The weighted linker's large-data path (issue 22): sums once per distinct gene and per
distinct pair of genes, a block of rows at a time (multigene.PAIR_ROWS, BLOCK_ROWS,
LARGE_BYTES), gives the bits of the per-chromosome compiled kernels and of the numpy lines."""

from __future__ import annotations

import numpy as np
import pytest

from gepwb.engine import multigene as mg
from gepwb.engine.evaluate import HAVE_NUMBA
from gepwb.engine.fitness import FitnessSpec
from gepwb.engine.genome import GenomeSpec

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")

FUNCS = "+,-,*,/,sqrt,sq,exp,ln"


def _gene_outputs(rng: np.random.Generator, G: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Distinct gene outputs with a NaN, an inf, a flat gene, a tiny gene and two collinear
    ones, and an index of chromosomes that share genes (as a population's do)."""
    U = 5 * G + 6
    uout = rng.normal(size=(U, n)) * 10.0 ** rng.uniform(-4, 4, size=(U, 1))
    uout[0, n // 2], uout[1, n - 1], uout[2] = np.nan, np.inf, 3.0
    uout[3] = uout[4] * -2.5 + 1.0  # exactly collinear with gene 4 (up to rounding)
    uout[5] = 1e-200 * rng.normal(size=n)
    index = rng.integers(0, U, size=(9, G))
    index[1] = index[0]
    index[2, :] = index[0, :]
    index[2, -1] = 3
    index[3, 0], index[3, -1] = 4, 3
    return uout, index


def _both_ways(monkeypatch, call, block: int, threads=(1, 2, 3)) -> None:
    """call(compiled, threads) on the per-chromosome kernels, on numpy, and on the pair sums by
    blocks of ``block`` rows (each thread count): the same bits."""
    monkeypatch.setattr(mg, "PAIR_ROWS", 10**12)
    want, ref = call(True, 1), call(False, 1)
    monkeypatch.setattr(mg, "PAIR_ROWS", 0)
    monkeypatch.setattr(mg, "BLOCK_ROWS", block)
    for t in threads:
        for g, w, r in zip(call(True, t), want, ref, strict=True):
            assert np.array_equal(g, w) and np.array_equal(g, r)


@pytest.mark.parametrize("block", [257, 1000, 16384])
def test_pair_sums_give_the_per_chromosome_weights_to_the_bit(monkeypatch, block):
    rng = np.random.default_rng(11)
    for _ in range(6):
        G, n = int(rng.integers(1, 13)), int(rng.integers(600, 3000))
        uout, index = _gene_outputs(rng, G, n)
        y = rng.normal(size=n) * 40.0
        _both_ways(monkeypatch, lambda c, t, u=uout, i=index, y=y: mg.fit_indexed(u, i, y, c, t),
                   block)


@pytest.mark.parametrize("measure", ["rmse", "mae", "r2", "selection-range"])
def test_block_scores_are_the_one_pass_scores_to_the_bit(monkeypatch, measure):
    fz = FitnessSpec(measure)
    rng = np.random.default_rng(12)
    for _ in range(4):
        G, n = int(rng.integers(1, 13)), int(rng.integers(600, 3000))
        uout, index = _gene_outputs(rng, G, n)
        y = rng.normal(size=n) * 40.0
        _both_ways(monkeypatch,
                   lambda c, t, u=uout, i=index, y=y: mg.score_indexed(fz, u, i, y, c, t),
                   333, (1, 2))


def test_the_block_evaluator_scores_a_population_to_the_same_bits(monkeypatch):
    """Generations in a row through one block evaluator (its cache of per-gene and per-pair
    sums filled by the earlier ones: genes met again, genes new, a population met again)
    give the per-chromosome evaluator's bits each time."""
    spec = GenomeSpec.build(head=3, n_genes=12, feature_names=["x", "z", "v"],
                            functions=FUNCS, n_constants=5)
    genes, consts = spec.random_population(np.random.default_rng(4), 50)
    other_g, other_c = spec.random_population(np.random.default_rng(6), 50)
    mixed_g, mixed_c = genes.copy(), consts.copy()
    mixed_g[::2, ::3], mixed_c[::2, ::3] = other_g[::2, ::3], other_c[::2, ::3]
    rng = np.random.default_rng(5)
    XT = np.ascontiguousarray(rng.uniform(-3.0, 3.0, size=(3, 2500)))
    y = XT[0] ** 2 + np.exp(0.3 * XT[1]) - XT[2]
    monkeypatch.setattr(mg, "PAIR_ROWS", 10**12)
    plain = mg.evaluator(spec, FitnessSpec(), XT, y, "numba", threads=1)
    pops = [(genes, consts), (mixed_g, mixed_c), (genes[:7], consts[:7]), (genes, consts)]
    want = [plain(g, c) for g, c in pops]
    monkeypatch.setattr(mg, "PAIR_ROWS", 0)
    monkeypatch.setattr(mg, "LARGE_BYTES", 0)
    monkeypatch.setattr(mg, "BLOCK_ROWS", 700)
    for threads in (1, 2):
        blocked = mg.evaluator(spec, FitnessSpec(), XT, y, "numba", threads=threads)
        for (g, c), w in zip(pops, want, strict=True):
            for got, ref in zip(blocked(g, c), w, strict=True):
                assert np.array_equal(got, ref)
