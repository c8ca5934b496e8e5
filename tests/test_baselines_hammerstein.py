"""Hammerstein baseline (thesis §4.3, §8.2.3): identification, stability, identifiability.

Expectations are independent of the code under test: the data come from this file's own
generator (scipy.signal.lfilter on a known polynomial-ARX system), the RLS is checked against
the closed-form weighted ridge solution it must equal, and Table 8.6's instability is shown by the
intermediate value theorem on the published coefficients.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from scipy.signal import lfilter

from baselines.hammerstein import (
    TABLE_8_6,
    HammersteinModel,
    count_levels,
    from_published_table_8_6,
    order_sweep,
    rls,
)
from gepwb.errors import GepwbError, ModelError

A_TRUE = np.array([-1.2, 0.5, -0.1, 0.02])  # A(q^-1) = 1 - 1.2 q^-1 + 0.5 q^-2 - ...
B_TRUE = np.array([0.3, 0.2, 0.1])  # on u(t-1), u(t-2), u(t-3)
G2_TRUE = -0.004  # x = u - 0.004 u^2


def hammerstein_record(n=2000, *, seed=1, noise=0.0, a=A_TRUE, b=B_TRUE, g2=G2_TRUE, nk=1,
                       offset=0.0, low=10.0, high=90.0):
    """u uniform random amplitude in [low, high]; A y = B x(t-nk) + offset + e."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(low, high, n)
    x = u + g2 * u**2
    num = np.concatenate([np.zeros(nk), b])
    den = np.concatenate([[1.0], a])
    y = lfilter(num, den, x) + lfilter([1.0], den, offset + noise * rng.standard_normal(n))
    return u, y


def rel_err(est, true):
    return np.max(np.abs(np.asarray(est) / np.asarray(true) - 1.0))


def test_rls_and_batch_recover_known_system_within_one_percent():
    u, y = hammerstein_record(noise=0.01)
    m = HammersteinModel(focus="prediction", order=2, na=4, nb=3, nk=1).fit(u, y)
    for a, b, g in ((m.a_, m.b_, m.gamma_), (m.a_batch_, m.b_batch_, m.gamma_batch_)):
        assert rel_err(a, A_TRUE) < 0.01
        assert rel_err(b, B_TRUE) < 0.01
        assert g[0] == 1.0
        assert abs(g[1] / G2_TRUE - 1.0) < 0.01
    assert m.stable_ and m.max_lag_ == 4


def test_batch_is_exact_on_noise_free_data_with_direct_feedthrough_and_offset():
    b = np.array([0.07, 0.06, 0.05, 0.04])  # b_0..b_3 as in Table 8.6's layout (nk = 0)
    u, y = hammerstein_record(b=b, nk=0, offset=3.0)
    m = HammersteinModel(focus="prediction", order=2, na=4, nb=4, nk=0, intercept=True).fit(u, y)
    np.testing.assert_allclose(m.a_batch_, A_TRUE, rtol=1e-7)
    np.testing.assert_allclose(m.b_batch_, b, rtol=1e-7)
    np.testing.assert_allclose(m.gamma_batch_, [1.0, G2_TRUE], rtol=1e-7)
    np.testing.assert_allclose(m.theta_batch_[-1], 3.0, rtol=1e-6)
    # the structured model then predicts and simulates the generator's output
    np.testing.assert_allclose(m.simulate(u, y)[4:], y[4:], rtol=1e-3, atol=1e-3)


def test_rls_equals_exponentially_weighted_ridge_solution():
    rng = np.random.default_rng(3)
    phi = rng.normal(size=(300, 5))
    target = phi @ np.array([1.0, -2.0, 0.5, 0.0, 3.0]) + 0.1 * rng.normal(size=300)
    for lam, p0 in ((1.0, 10.0), (0.98, 100.0)):
        theta, prior = rls(phi, target, forgetting=lam, p0=p0)
        n = phi.shape[0]
        w = lam ** (n - 1 - np.arange(n))
        lhs = (phi * w[:, None]).T @ phi + lam**n / p0 * np.eye(5)
        expect = np.linalg.solve(lhs, (phi * w[:, None]).T @ target)
        np.testing.assert_allclose(theta, expect, rtol=1e-8, atol=1e-10)
        assert prior[0] == 0.0  # a-priori estimate with theta(0) = 0


def test_forgetting_factor_still_identifies_noise_free_system():
    u, y = hammerstein_record()
    m = HammersteinModel(focus="prediction", forgetting=0.99, p0=1e6).fit(u, y)
    assert rel_err(m.a_, A_TRUE) < 0.01 and abs(m.gamma_[1] / G2_TRUE - 1) < 0.01


def test_simulation_and_prediction_match_the_generator():
    u, y = hammerstein_record(n=400)
    m = HammersteinModel.from_parameters(A_TRUE, B_TRUE, [1.0, G2_TRUE], nk=1)
    np.testing.assert_allclose(m.simulate(u, y[:4]), y, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(m.predict(u, y), y, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("sign", ["thesis", "flipped"])
def test_table_8_6_model_is_reported_unstable(sign):
    a = np.asarray(TABLE_8_6["a"]) * (1.0 if sign == "thesis" else -1.0)
    # characteristic polynomial p(z) = z^4 + a1 z^3 + ... + a4 of A(q^-1) = 1 + sum a_i q^-i;
    # p -> +inf at |z| -> inf, so a sign change beyond |z| = 1 proves a root outside the circle.
    z = 1.0 if sign == "thesis" else -1.0
    assert np.polyval(np.concatenate([[1.0], a]), z) < 0
    m = from_published_table_8_6(sign)
    assert not m.stable_
    outside = [abs(root) for root in m.roots_ if abs(root) > 1]
    assert len(outside) == 1
    assert outside[0] == pytest.approx(1.097 if sign == "thesis" else 1.198, abs=1e-3)
    assert m.parameters_dict()["stable"] is False
    u = np.where(np.arange(400) % 40 < 20, 60.0, 30.0)
    with pytest.raises(ModelError, match="unstable"):
        m.simulate(u, np.zeros(4))
    ys = m.simulate(u, np.full(4, 50.0), allow_unstable=True)
    assert np.isnan(ys[-1])  # diverged: NaN from the sample where it left the bound, not numbers


def test_table_8_6_free_run_follows_the_printed_difference_equation():
    m = from_published_table_8_6("thesis", allow_unstable=True)
    rng = np.random.default_rng(0)
    u = rng.uniform(20, 80, 60)
    a, b, g2 = TABLE_8_6["a"], TABLE_8_6["b"], TABLE_8_6["gamma_2"]
    y = np.zeros(60)
    y[:4] = 40.0
    for t in range(4, 60):
        y[t] = -sum(a[i] * y[t - 1 - i] for i in range(4)) + sum(
            b[k] * (u[t - k] + g2 * u[t - k] ** 2) for k in range(4))
    np.testing.assert_allclose(m.simulate(u, y[:4]), y, rtol=1e-12)


def test_two_level_input_is_detected_as_unidentifiable():
    u = np.where(np.random.default_rng(0).random(1000) < 0.5, 30.0, 70.0)
    y = lfilter([0, 0.3, 0.2, 0.1], np.concatenate([[1.0], A_TRUE]), u - 0.004 * u**2)
    assert count_levels(u) == 2
    with pytest.raises(ModelError, match="2 distinct levels"):
        HammersteinModel(focus="prediction", order=2).fit(u, y)
    with pytest.raises(ModelError, match="unidentifiable"):
        HammersteinModel(focus="prediction", order=3).fit(u, y)
    m = HammersteinModel(focus="prediction", order=1).fit(u, y)  # order 1 stays allowed
    assert m.gamma_.tolist() == [1.0] and m.stable_


def test_three_level_input_needs_order_below_three():
    u = np.random.default_rng(1).choice([20.0, 50.0, 80.0], size=1500)
    y = lfilter([0, 0.3, 0.2, 0.1], np.concatenate([[1.0], A_TRUE]), u - 0.004 * u**2)
    with pytest.raises(ModelError, match="3 distinct levels"):
        HammersteinModel(focus="prediction", order=3).fit(u, y)
    m = HammersteinModel(focus="prediction", order=2).fit(u, y)
    assert abs(m.gamma_batch_[1] / G2_TRUE - 1) < 1e-6


@pytest.mark.parametrize("params, match", [
    ({"forgetting": 0.0}, "forgetting"), ({"forgetting": 1.5}, "forgetting"),
    ({"p0": -1.0}, "p0"), ({"order": 0}, "order"), ({"nb": 0}, "nb"), ({"na": -1}, "na"),
])
def test_bad_parameters_raise_model_error(params, match):
    u, y = hammerstein_record(n=200)
    with pytest.raises(ModelError, match=match):
        HammersteinModel(focus="prediction", **params).fit(u, y)


def test_unfitted_and_bad_records():
    with pytest.raises(ModelError, match="not fitted"):
        HammersteinModel(focus="prediction").predict(np.ones(50), np.ones(50))
    with pytest.raises(GepwbError, match="too short"):
        HammersteinModel(focus="prediction").fit(np.arange(8.0), np.arange(8.0))
    u, y = hammerstein_record(n=200)
    y[10] = np.nan
    with pytest.raises(GepwbError, match="non-finite"):
        HammersteinModel(focus="prediction").fit(u, y)


def test_parameters_dict_is_json_and_holds_a_b_gamma_roots():
    u, y = hammerstein_record(n=600, noise=0.01)
    m = HammersteinModel(focus="prediction").fit(u, y)
    d = json.loads(json.dumps(m.parameters_dict()))
    assert len(d["a"]) == 4 and len(d["b"]) == 3 and d["gamma"][0] == 1.0
    assert len(d["roots"]) == 4 and all(r["abs"] < 1 for r in d["roots"])
    assert d["theta_names"][:5] == ["a1", "a2", "a3", "a4", "b1"]
    assert m.get_params()["order"] == 2 and m.clone().get_params() == m.get_params()


def test_fit_2000_samples_is_fast():
    u, y = hammerstein_record(noise=0.01)
    t0 = time.perf_counter()
    HammersteinModel(focus="prediction", order=7, na=7, nb=7).fit(u, y)
    assert time.perf_counter() - t0 < 10.0


def test_order_sweeps_have_the_shape_of_tables_8_7_and_8_8():
    u, y = hammerstein_record(n=1200, noise=0.05)
    uv, yv = hammerstein_record(n=600, noise=0.05, seed=7)
    rows = order_sweep(u, y, uv, yv, vary="linear")
    assert [r["value"] for r in rows] == list(range(1, 8))
    mse = {r["value"]: r["validation_free_run_MSE"] for r in rows}
    assert mse[4] < 0.01 * mse[1]  # the true structure (na = 4) beats a first-order one
    both = HammersteinModel.sweep(u, y, order=2, na=4, nb=3)
    assert [r["table"] for r in both] == ["8.7"] * 7 + ["8.8"] * 4
    assert [r["order"] for r in both[7:]] == [1, 2, 3, 4]
    u2 = np.where(np.arange(800) % 30 < 15, 30.0, 70.0)
    y2 = lfilter([0, 0.3, 0.2, 0.1], np.concatenate([[1.0], A_TRUE]), u2)
    poly = order_sweep(u2, y2, vary="poly")
    assert [r["status"] for r in poly] == ["ok", "not_fitted", "not_fitted", "not_fitted"]
    assert "distinct levels" in poly[1]["message"]
