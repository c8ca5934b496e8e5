"""The metrics of :mod:`gepwb.metrics` against values computed by hand.

The errors are asymmetric on purpose: their mean differs from their median, RMSE from
sqrt(MAE), and the relative errors differ from the absolute ones, so a metric that computes
one in place of another cannot pass.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from gepwb import metrics

# measurements d and outputs y; errors d - y = [1, 0, -3, 1]
D = np.array([2.0, 4.0, 5.0, 10.0])
Y = np.array([1.0, 4.0, 8.0, 9.0])


def test_mse_rmse_mae_by_hand():
    # squared errors 1, 0, 9, 1: MSE = 11 / 4 (Eq. 8.4)
    assert metrics.mse(D, Y) == pytest.approx(2.75, rel=1e-15)
    assert metrics.rmse(D, Y) == pytest.approx(math.sqrt(2.75), rel=1e-15)  # 1.6583, not
    # sqrt(MAE) = 1.118
    # absolute errors 1, 0, 3, 1: mean 5 / 4 = 1.25 (their median would be 1.0)
    assert metrics.mae(D, Y) == pytest.approx(1.25, rel=1e-15)


def test_thesis_mae_is_the_mean_relative_absolute_error_and_mape_is_it_in_percent():
    # Eq. 8.5: MAE = sum |(d_i - y_i) / d_i| / N = (1/2 + 0/4 + 3/5 + 1/10) / 4 = 1.2 / 4
    assert metrics.mrae(D, Y) == pytest.approx(0.3, rel=1e-14)
    assert metrics.mape(D, Y) == pytest.approx(30.0, rel=1e-14)
    # MAPE divides by the measurement, not by the output (which would give
    # (1/1 + 0 + 3/8 + 1/9) / 4 * 100 = 37.15)
    # the relative error uses |d|: a negative measurement does not cancel a positive one
    d, y = np.array([-2.0, 4.0]), np.array([-1.0, 2.0])
    assert metrics.mrae(d, y) == pytest.approx((1 / 2 + 2 / 4) / 2, rel=1e-15)
    assert metrics.mape(d, y) == pytest.approx(50.0, rel=1e-14)


def test_pearson_r_and_r2_by_hand():
    # means 21/4 and 22/4; deviations dd = [-3.25, -1.25, -0.25, 4.75],
    # yy = [-4.5, -1.5, 2.5, 3.5]; sum dd yy = 32.5, sum dd^2 = 34.75, sum yy^2 = 41 (Eq. 8.3)
    want_r = 32.5 / math.sqrt(34.75 * 41.0)
    assert metrics.r(D, Y) == pytest.approx(want_r, rel=1e-14)
    assert metrics.r(D, Y) == pytest.approx(stats.pearsonr(D, Y).statistic, rel=1e-12)
    # R^2 = 1 - SS_res / SS_tot = 1 - 11 / 34.75; it is not r^2 for a model that is not the
    # least-squares line
    assert metrics.r2(D, Y) == pytest.approx(1.0 - 11.0 / 34.75, rel=1e-14)
    assert metrics.r2(D, Y) != pytest.approx(want_r**2, rel=1e-3)
    # symmetric in its arguments; invariant to affine maps of the output
    assert metrics.r(Y, D) == pytest.approx(want_r, rel=1e-14)
    assert metrics.r(D, 1e6 + 3.0 * Y) == pytest.approx(want_r, rel=1e-9)
    assert metrics.r(D, -Y) == pytest.approx(-want_r, rel=1e-14)
    # a model worse than the mean has negative R^2
    assert metrics.r2(D, D[::-1]) < 0


def test_scores_block_carries_the_same_values():
    s = metrics.scores(D, Y)
    assert s["MSE"] == metrics.mse(D, Y)
    assert s["RMSE"] == metrics.rmse(D, Y)
    assert s["MAE"] == metrics.mae(D, Y)
    assert s["MAPE"] == metrics.mape(D, Y)
    assert s["R"] == metrics.r(D, Y)
    assert s["R2"] == metrics.r2(D, Y)
    assert set(metrics.SCORE_KEYS) <= set(s)


def test_perfect_model():
    s = metrics.scores(D, D.copy())
    assert s["MSE"] == 0 and s["RMSE"] == 0 and s["MAE"] == 0 and s["MAPE"] == 0
    assert s["R"] == pytest.approx(1.0) and s["R2"] == 1.0


def test_constant_target_or_constant_output():
    d = np.full(5, 3.0)
    y = np.array([2.0, 3.0, 4.0, 3.0, 5.0])
    # no variation: correlation and R^2 are undefined (NaN), never a made-up number
    assert math.isnan(metrics.r(d, y))
    assert math.isnan(metrics.r2(d, y))
    assert math.isnan(metrics.r(y, d))
    # the error measures are still defined: errors 1, 0, -1, 0, -2
    assert metrics.mse(d, y) == pytest.approx(6.0 / 5)
    assert metrics.mae(d, y) == pytest.approx(4.0 / 5)
    assert metrics.mrae(d, y) == pytest.approx(4.0 / 15)


def test_non_finite_input_never_gives_a_finite_score():
    d = np.array([1.0, 2.0, 3.0, 4.0])
    for bad in (math.inf, -math.inf, math.nan):
        y = np.array([1.0, bad, 3.0, 4.0])
        s = metrics.scores(d, y)
        for key in ("R", "MSE", "RMSE", "MAE", "MAPE", "R2"):
            assert not math.isfinite(s[key]), (key, bad)
    # a zero measurement makes the relative errors infinite (or NaN), not silently finite
    assert not math.isfinite(metrics.mrae([0.0, 1.0], [1.0, 1.0]))
    assert not math.isfinite(metrics.mape([0.0, 1.0], [1.0, 1.0]))


def test_shape_errors():
    with pytest.raises(ValueError):
        metrics.mse([1.0, 2.0], [1.0])
    with pytest.raises(ValueError):
        metrics.r([], [])
    # column and row vectors of the same values are the same data
    assert metrics.mse(D[:, None], Y) == pytest.approx(2.75)


def test_r_has_the_same_bits_on_one_blas_thread_and_several():
    """A joblib worker runs BLAS on fewer threads than the main process; R (history.csv,
    metrics.json) must not depend on that. OpenBLAS splits a dot product of more than 10,000
    values over its threads, so R is summed by numpy itself."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(1)
    a = rng.normal(size=50_000)
    b = a + rng.normal(size=50_000)
    with threadpool_limits(limits=1, user_api="blas"):
        one = metrics.r(a, b)
    with threadpool_limits(limits=4, user_api="blas"):
        several = metrics.r(a, b)
    assert one == several
    assert one == pytest.approx(np.corrcoef(a, b)[0, 1], rel=1e-12)
