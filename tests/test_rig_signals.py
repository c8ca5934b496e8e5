"""Test-signal generators (thesis §7.4, §9.1 item 4) against m-sequence theory and definitions."""

from __future__ import annotations

import numpy as np
import pytest

from gepwb.errors import GepwbError
from rig.signals import (
    n_levels,
    prbs,
    prbs_order_for,
    random_amplitude,
    random_gaussian,
    square_wave,
)


def _affine_residual(u: np.ndarray) -> float:
    """RMS residual of the least-squares fit u**2 ~ a + b*u (0 when u has two levels)."""
    phi = np.column_stack([np.ones_like(u), u])
    coef, *_ = np.linalg.lstsq(phi, u**2, rcond=None)
    return float(np.sqrt(np.mean((phi @ coef - u**2) ** 2)))


def _run_lengths(x: np.ndarray) -> np.ndarray:
    edges = np.flatnonzero(np.diff(x) != 0) + 1
    return np.diff(np.concatenate([[0], edges, [x.size]]))


def test_prbs_has_exactly_two_levels_and_length():
    u = prbs(2000, low=20.0, high=80.0, bit_samples=3, seed=4)
    assert u.shape == (2000,) and u.dtype == float
    assert set(np.unique(u)) == {20.0, 80.0}
    assert n_levels(u) == 2


@pytest.mark.parametrize("order", [5, 7, 10])
def test_prbs_full_period_has_m_sequence_autocorrelation(order):
    period = 2**order - 1
    u = prbs(period, low=-1.0, high=1.0, order=order, seed=11)
    # m-sequence theory: circular autocorrelation of the +-1 sequence is N at lag 0, -1 elsewhere
    acf = np.array([np.dot(u, np.roll(u, k)) for k in range(period)])
    assert acf[0] == period
    assert np.all(acf[1:] == -1)
    # and a full period holds 2**(order-1) ones and one fewer zeros
    assert np.count_nonzero(u > 0) == 2 ** (order - 1)


def test_prbs_default_order_covers_the_record_without_repeating():
    assert prbs_order_for(2000) == 11  # 2**11 - 1 = 2047 >= 2000 > 1023
    bits = (prbs(2000, low=0.0, high=1.0, seed=3) > 0.5).astype(int)
    windows = {tuple(bits[i : i + 11]) for i in range(2000 - 11 + 1)}
    assert len(windows) == 2000 - 11 + 1  # every 11-bit state appears at most once per period


def test_prbs_with_short_order_repeats_its_period():
    u = prbs(50, low=0.0, high=1.0, order=3, seed=2)
    assert np.array_equal(u[:43], u[7:50])
    assert not np.array_equal(u[:46], u[4:50])


def test_prbs_bits_are_held_bit_samples():
    u = prbs(1000, low=0.0, high=1.0, bit_samples=4, seed=1)
    runs = _run_lengths(u)
    assert np.all(runs[:-1] % 4 == 0)
    assert np.all(u.reshape(-1, 4) == u.reshape(-1, 4)[:, :1])


def test_prbs_seed_reproducible_and_distinct():
    a = prbs(500, low=0.0, high=1.0, seed=7)
    assert np.array_equal(a, prbs(500, low=0.0, high=1.0, seed=7))
    assert not np.array_equal(a, prbs(500, low=0.0, high=1.0, seed=8))


def test_square_wave_levels_period_and_phase():
    s = square_wave(40, low=1.0, high=3.0, period_samples=10)
    assert np.array_equal(s[:10], [3.0] * 5 + [1.0] * 5)
    assert np.array_equal(s[:30], s[10:40])
    shifted = square_wave(40, low=1.0, high=3.0, period_samples=10, phase_samples=3)
    assert np.array_equal(shifted[:30], s[3:33])


def test_ras_levels_holds_and_range():
    u = random_amplitude(3000, low=10.0, high=90.0, hold_min=2, hold_max=6, seed=5)
    assert u.shape == (3000,)
    assert u.min() >= 10.0 and u.max() <= 90.0
    runs = _run_lengths(u)
    assert np.all((runs[:-1] >= 2) & (runs[:-1] <= 6)) and runs[-1] <= 6
    assert n_levels(u) > 100
    assert np.array_equal(
        u, random_amplitude(3000, low=10.0, high=90.0, hold_min=2, hold_max=6, seed=5)
    )


def test_rgs_is_clipped_gaussian():
    u = random_gaussian(20000, mean=50.0, std=10.0, low=0.0, high=100.0, seed=2)
    assert u.min() >= 0.0 and u.max() <= 100.0
    assert abs(u.mean() - 50.0) < 4 * 10.0 / np.sqrt(u.size)
    assert abs(u.std() - 10.0) < 0.3
    clipped = random_gaussian(
        5000, mean=50.0, std=30.0, low=20.0, high=80.0, hold_samples=5, seed=2
    )
    assert clipped.min() == 20.0 and clipped.max() == 80.0
    assert np.all(clipped.reshape(-1, 5) == clipped.reshape(-1, 5)[:, :1])


def test_u_squared_is_affine_in_u_only_for_two_levels():
    n = 2000
    two = prbs(n, low=20.0, high=80.0, bit_samples=2, seed=0)
    ras = random_amplitude(n, low=20.0, high=80.0, seed=0)
    rgs = random_gaussian(n, mean=50.0, std=15.0, low=20.0, high=80.0, seed=0)
    assert _affine_residual(two) < 1e-9 * 80.0**2
    assert _affine_residual(ras) > 50.0  # uniform on [20, 80]: rms residual (b-a)^2/sqrt(180) = 268
    assert _affine_residual(rgs) > 50.0
    assert n_levels(ras) > 2 and n_levels(rgs) > 2


def test_n_levels_counts_within_tolerance():
    assert n_levels(np.array([1.0, 1.0, 2.0, 3.0])) == 3
    assert n_levels(np.array([1.0, 1.0 + 1e-12, 2.0])) == 2
    assert n_levels(np.array([5.0])) == 1


@pytest.mark.parametrize(
    "call",
    [
        lambda: prbs(0, low=0.0, high=1.0),
        lambda: prbs(10, low=1.0, high=1.0),
        lambda: prbs(10, low=0.0, high=1.0, bit_samples=0),
        lambda: prbs(10, low=0.0, high=1.0, order=1),
        lambda: prbs(10, low=0.0, high=1.0, order=33),
        lambda: prbs(10.5, low=0.0, high=1.0),
        lambda: prbs(10, low=float("nan"), high=1.0),
        lambda: square_wave(10, low=0.0, high=1.0, period_samples=1),
        lambda: random_amplitude(10, low=0.0, high=1.0, hold_min=5, hold_max=2),
        lambda: random_gaussian(10, mean=0.5, std=0.0, low=0.0, high=1.0),
        lambda: random_gaussian(10, mean=2.0, std=1.0, low=0.0, high=1.0),
        lambda: n_levels(np.array([1.0, np.nan])),
        lambda: n_levels(np.zeros((2, 2))),
    ],
)
def test_bad_arguments_raise(call):
    with pytest.raises(GepwbError):
        call()
