"""GEP in NARX form recovers a known ARX system and is scored in both modes."""

from __future__ import annotations

import numpy as np
import pytest

from gepwb import metrics
from gepwb.data import DataError
from gepwb.engine.narx import GEPNARX


def arx_record(n, seed):
    """y(t) = 1.5 y(t-1) - 0.7 y(t-2) + 0.5 u(t-1) + 0.2 u(t-2): stable (|poles| = 0.84)."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1, 1, n // 10 + 1), 10)[:n]
    y = np.zeros(n)
    for t in range(2, n):
        y[t] = 1.5 * y[t - 1] - 0.7 * y[t - 2] + 0.5 * u[t - 1] + 0.2 * u[t - 2]
    return u, y


def test_gep_narx_finds_a_known_arx_system():
    u, y = arx_record(400, 0)
    uv, yv = arx_record(300, 1)
    m = GEPNARX(na=2, nb=2, generations=300, functions="+,-,*", random_state=0).fit(u, y)
    one = m.predict(uv, yv)
    free = m.simulate(uv, yv[:2])
    assert metrics.r(yv[2:], one[2:]) > 0.999
    assert metrics.r(yv[2:], free[2:]) > 0.99
    assert np.array_equal(free[:2], yv[:2]) and np.all(np.isfinite(free))
    assert set(m.parameters_dict()["regressors"]) == {"y_lag1", "y_lag2", "u_lag1", "u_lag2"}


def test_gep_narx_flags_divergence_with_nan():
    u, y = arx_record(200, 2)
    m = GEPNARX(na=2, nb=2, generations=5, functions="+,-,*", random_state=0).fit(u, y)
    m.bound_ = 1e-6  # any output now counts as diverged
    sim = m.simulate(u, y[:2])
    assert np.all(np.isnan(sim[2:]))


def test_gep_narx_rejects_bad_records():
    with pytest.raises(DataError, match="too short"):
        GEPNARX(na=2, nb=2, generations=2).fit(np.zeros(4), np.zeros(4))
    with pytest.raises(DataError, match="non-finite"):
        GEPNARX(generations=2).fit(np.array([1.0, np.nan] * 10), np.ones(20))
