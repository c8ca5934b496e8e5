"""Interval bounds of the built-in primitives hold every output of the protected numpy form,
and are tight where the answer is known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gepwb.engine import intervals as iv
from gepwb.engine.primitives import EPS, PRIMITIVES, primitive

BOXES = [(-3.0, 2.0), (0.5, 4.0), (-1e-11, 1e-11), (-7.0, -0.2), (0.0, 0.0), (1e-12, 3.0),
         (-40.0, 40.0), (-0.5, 0.5), (2.0, 2.0), (-1e3, 1e3)]


def test_the_protection_threshold_is_the_primitives():
    assert iv.EPS == EPS


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_every_sampled_output_lies_in_the_interval(name):
    prim = primitive(name)
    rng = np.random.default_rng(11)
    for k in range(60):
        boxes = [BOXES[(k + 3 * j) % len(BOXES)] for j in range(prim.arity)]
        samples = [np.concatenate([[lo, hi], rng.uniform(lo, hi, 400)]) for lo, hi in boxes]
        if prim.arity == 2:  # every pair of the two samples
            samples = [np.repeat(samples[0], 402), np.tile(samples[1], 402)]
        with np.errstate(all="ignore"):
            out = prim.numpy(*samples)
        lo, hi = prim.interval(*boxes)
        assert lo <= hi
        finite = np.isfinite(out)
        assert np.all((out[finite] >= lo) & (out[finite] <= hi)), (name, boxes, lo, hi)
        if not finite.all():  # an inf output needs an unbounded side
            assert not (math.isfinite(lo) and math.isfinite(hi)), (name, boxes)


def test_hand_worked_bounds():
    def near(got, want):
        return got[0] == pytest.approx(want[0], abs=1e-12) and got[1] == pytest.approx(
            want[1], abs=1e-12)

    assert near(iv.mul((-2, 3), (-1, 4)), (-8, 12))
    assert near(iv.sub((1, 2), (0, 5)), (-4, 2))
    assert iv.div((1, 2), (-1, 1)) == iv.UNBOUNDED  # the divisor reaches 0
    assert near(iv.div((1, 2), (4, 8)), (0.125, 0.5))
    assert near(iv.sq((-3, 2)), (0, 9)) and near(iv.cube((-2, 1)), (-8, 1))
    assert near(iv.sqrt((-4, 1)), (0, 2))
    assert near(iv.sin((0, math.pi)), (0, 1)) and near(iv.cos((0, math.pi)), (-1, 1))
    assert near(iv.sin((0.1, 0.2)), (math.sin(0.1), math.sin(0.2)))
    assert iv.exp((0, 1000))[1] == math.inf  # overflow: no finite upper bound
    assert iv.ln((-math.e, 1)) == iv.UNBOUNDED  # reaches |x| <= EPS: undefined there
    assert near(iv.ln((0.5, math.e)), (math.log(0.5), 1))
    assert iv.sin((0.0, math.inf)) == iv.UNBOUNDED  # sin(inf) is NaN
    lo, hi = iv.mul((np.array([-2.0, 1.0]), np.array([3.0, 2.0])), (-1.0, 4.0))
    assert near((lo[0], hi[0]), (-8, 12)) and near((lo[1], hi[1]), (-2, 8))  # arrays
    assert iv.pow_((0, 2), (-1, 1)) == iv.UNBOUNDED
    assert near(iv.pow_((2, 4), (0.5, 2)), (math.sqrt(2), 16))
    assert iv.add((math.nan, 1), (0, 1)) == iv.UNBOUNDED


#: correctly rounded in IEEE arithmetic: the compiled and the numpy form agree to the bit


def _random_intervals(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Ordinary, tiny (around the 1e-10 threshold), huge and special intervals, some of them
    degenerate, some reversed (lo > hi)."""
    kind = rng.integers(0, 4, n)
    special = rng.choice([0.0, -0.0, EPS, -EPS, math.inf, -math.inf, math.nan, 1.0, 700.0], n)
    a = np.select([kind == 0, kind == 1, kind == 2],
                  [rng.normal(0, 3, n), rng.normal(0, 1e-9, n), rng.normal(0, 400, n)], special)
    w = np.where(rng.random(n) < 0.2, 0.0, np.abs(rng.normal(0, 2, n)))
    w = np.where(rng.random(n) < 0.05, -1.0, w)
    with np.errstate(invalid="ignore"):
        return np.ascontiguousarray(a), np.ascontiguousarray(a + w)


@pytest.mark.parametrize("name", sorted(PRIMITIVES))
def test_compiled_forms_agree_with_the_vectorised_ones(name):
    prim = primitive(name)
    scalar = prim.interval.scalar
    rng = np.random.default_rng(5)
    args = [_random_intervals(rng, 3000) for _ in range(prim.arity)]
    lo, hi = prim.interval(*args)
    with np.errstate(all="ignore"):
        got = np.array([scalar(*((a[0][i], a[1][i]) for a in args)) for i in range(3000)])
    # every form, the elementary functions included, gives the same bits: both call
    # gepwb.portable's one implementation (numpy's and the C library's would differ by an ulp)
    assert np.array_equal(got[:, 0], lo, equal_nan=True), name
    assert np.array_equal(got[:, 1], hi, equal_nan=True), name
