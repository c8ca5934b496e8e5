"""Residual whiteness and input-residual independence tests (gepwb.residuals)."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from gepwb.residuals import residual_tests


def test_white_residuals_stay_inside_the_band_and_coloured_ones_leave_it():
    rng = np.random.default_rng(0)
    n = 4000
    u = rng.standard_normal(n)
    white = rng.standard_normal(n)
    t = residual_tests(u, white)
    assert abs(t["band"] - 1.959964 / np.sqrt(n)) < 1e-9
    # about 5 % of the 25 + 51 values of a white sequence fall outside the 95 % band
    assert t["autocorrelation"]["outside"] <= 4 and t["cross_correlation"][0]["outside"] <= 6
    coloured = lfilter([1.0], [1.0, -0.8], white)  # AR(1): r(k) = 0.8^k
    acf = np.array(residual_tests(u, coloured)["autocorrelation"]["values"])
    np.testing.assert_allclose(acf[:3], 0.8 ** np.arange(1, 4), atol=0.05)
    # a residual that still holds u(t-3) correlates with the input at lag +3 only
    leak = white + 0.5 * np.concatenate([np.zeros(3), u[:-3]])
    cc = residual_tests(u, leak)["cross_correlation"][0]
    k = cc["lags"].index(3)
    assert abs(cc["values"][k] - 0.5 / np.sqrt(1.25)) < 0.05
    assert max(abs(v) for i, v in enumerate(cc["values"]) if i != k) < 0.06


def test_one_cross_correlation_per_input():
    rng = np.random.default_rng(1)
    u = rng.standard_normal((500, 2))
    t = residual_tests(u, rng.standard_normal(500), max_lag=5)
    assert [c["input"] for c in t["cross_correlation"]] == [0, 1]
    assert t["autocorrelation"]["lags"] == [1, 2, 3, 4, 5]
