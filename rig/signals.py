"""Test-signal generators for the rig's throttle input (thesis §7.4 and §9.1 item 4).

Every generator returns a 1-D ``float`` array of exactly ``n_samples`` values and is
deterministic for a given ``seed`` (``numpy.random.default_rng(seed)``; no global RNG).

- :func:`prbs`: a two-level pseudo-random binary signal from a maximum-length sequence
  (``scipy.signal.max_len_seq``), the identification input of §7.4.
- :func:`square_wave`: the validation input of §8.2.3.5.
- :func:`random_amplitude` (RAS) and :func:`random_gaussian` (RGS): the multi-level signals §9.1
  item 4 proposes. A two-level signal cannot identify a polynomial input nonlinearity: with only
  two levels ``u**2`` is an affine function of ``u`` (the Hammerstein regressors of Appendix 1,
  Eq. A.3, become collinear), whereas RAS/RGS have many levels.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import max_len_seq

from gepwb.errors import GepwbError

#: Orders for which ``scipy.signal.max_len_seq`` knows primitive-polynomial taps.
MIN_PRBS_ORDER = 2
MAX_PRBS_ORDER = 32


def _check_count(name: str, value: int, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise GepwbError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise GepwbError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_levels(low: float, high: float) -> tuple[float, float]:
    try:
        lo, hi = float(low), float(high)
    except (TypeError, ValueError):
        raise GepwbError(f"low and high must be numbers, got {low!r} and {high!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise GepwbError(f"low and high must be finite, got {low!r} and {high!r}")
    if not lo < hi:
        raise GepwbError(f"low must be below high, got low={lo} and high={hi}")
    return lo, hi


def _hold(values: np.ndarray, durations: np.ndarray, n_samples: int) -> np.ndarray:
    """Repeat ``values[i]`` ``durations[i]`` times, truncated to ``n_samples``."""
    return np.repeat(values.astype(float), durations)[:n_samples]


def prbs_order_for(n_bits: int) -> int:
    """Smallest m-sequence order whose period ``2**order - 1`` covers ``n_bits`` bits."""
    n_bits = _check_count("n_bits", n_bits)
    order = max(MIN_PRBS_ORDER, math.ceil(math.log2(n_bits + 1)))
    if order > MAX_PRBS_ORDER:
        raise GepwbError(f"a PRBS of {n_bits} bits needs order {order} > {MAX_PRBS_ORDER}")
    return order


def prbs(
    n_samples: int,
    *,
    low: float,
    high: float,
    bit_samples: int = 1,
    order: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Two-level PRBS of ``n_samples`` samples from a maximum-length sequence (§7.4).

    Each bit of the m-sequence (order ``order``, period ``2**order - 1`` bits) is held for
    ``bit_samples`` samples; bit 0 -> ``low``, bit 1 -> ``high``. Without ``order`` the smallest
    order whose period covers the record's ``ceil(n_samples / bit_samples)`` bits is used, so no
    part of the record repeats (a smaller given ``order`` repeats the period). ``seed`` picks the
    nonzero initial shift-register state.
    """
    n_samples = _check_count("n_samples", n_samples)
    bit_samples = _check_count("bit_samples", bit_samples)
    lo, hi = _check_levels(low, high)
    n_bits = math.ceil(n_samples / bit_samples)
    if order is None:
        order = prbs_order_for(n_bits)
    order = _check_count("order", order, MIN_PRBS_ORDER)
    if order > MAX_PRBS_ORDER:
        raise GepwbError(f"PRBS order must be <= {MAX_PRBS_ORDER}, got {order}")
    rng = np.random.default_rng(seed)
    state = rng.integers(0, 2, size=order, dtype=np.int8)
    if not state.any():
        state[rng.integers(0, order)] = 1  # the all-zero state is the one m-sequences never visit
    bits, _ = max_len_seq(order, state=state, length=n_bits)
    values = np.where(bits.astype(bool), hi, lo)
    return _hold(values, np.full(n_bits, bit_samples), n_samples)


def square_wave(
    n_samples: int,
    *,
    low: float,
    high: float,
    period_samples: int,
    phase_samples: int = 0,
) -> np.ndarray:
    """Square wave: ``high`` in the first half of each period, ``low`` in the second.

    Sample ``k`` is high when ``(k + phase_samples) % period_samples < period_samples / 2``
    (the convention of ``scipy.signal.square`` at 50 % duty). Used for validation (§8.2.3.5).
    """
    n_samples = _check_count("n_samples", n_samples)
    period_samples = _check_count("period_samples", period_samples, 2)
    if isinstance(phase_samples, bool) or not isinstance(phase_samples, (int, np.integer)):
        raise GepwbError(f"phase_samples must be an integer, got {phase_samples!r}")
    lo, hi = _check_levels(low, high)
    k = (np.arange(n_samples) + int(phase_samples)) % period_samples
    return np.where(k < period_samples / 2.0, hi, lo).astype(float)


def random_amplitude(
    n_samples: int,
    *,
    low: float,
    high: float,
    hold_min: int = 1,
    hold_max: int = 10,
    seed: int = 0,
) -> np.ndarray:
    """Random-amplitude signal (RAS, §9.1 item 4).

    Levels drawn uniformly from ``[low, high]``, each held for a random whole number of
    samples drawn uniformly from ``hold_min..hold_max`` (inclusive).
    """
    n_samples = _check_count("n_samples", n_samples)
    hold_min = _check_count("hold_min", hold_min)
    hold_max = _check_count("hold_max", hold_max)
    if hold_max < hold_min:
        raise GepwbError(f"hold_max must be >= hold_min, got {hold_max} < {hold_min}")
    lo, hi = _check_levels(low, high)
    rng = np.random.default_rng(seed)
    n_holds = math.ceil(n_samples / hold_min)  # enough holds even if every one is the shortest
    durations = rng.integers(hold_min, hold_max + 1, size=n_holds)
    values = rng.uniform(lo, hi, size=n_holds)
    return _hold(values, durations, n_samples)


def random_gaussian(
    n_samples: int,
    *,
    mean: float,
    std: float,
    low: float,
    high: float,
    hold_samples: int = 1,
    seed: int = 0,
) -> np.ndarray:
    """Random Gaussian signal (RGS, §9.1 item 4): N(mean, std) levels clipped to [low, high].

    Each level is held ``hold_samples`` samples (a zero-order hold sets the signal bandwidth).
    """
    n_samples = _check_count("n_samples", n_samples)
    hold_samples = _check_count("hold_samples", hold_samples)
    lo, hi = _check_levels(low, high)
    try:
        mu, sigma = float(mean), float(std)
    except (TypeError, ValueError):
        raise GepwbError(f"mean and std must be numbers, got {mean!r} and {std!r}") from None
    if not (math.isfinite(sigma) and sigma > 0):
        raise GepwbError(f"std must be a positive finite number, got {std!r}")
    if not (math.isfinite(mu) and lo <= mu <= hi):
        raise GepwbError(f"mean must lie in [low, high] = [{lo}, {hi}], got {mean!r}")
    rng = np.random.default_rng(seed)
    n_holds = math.ceil(n_samples / hold_samples)
    values = np.clip(rng.normal(mu, sigma, size=n_holds), lo, hi)
    return _hold(values, np.full(n_holds, hold_samples), n_samples)


def n_levels(signal: np.ndarray, tol: float = 1e-9) -> int:
    """Number of distinct levels in ``signal``: sorted values that differ by more than ``tol``.

    A two-level result means the signal cannot excite a polynomial input nonlinearity.
    """
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise GepwbError(f"signal must be a non-empty 1-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise GepwbError("signal contains NaN or inf")
    if not (math.isfinite(tol) and tol >= 0):
        raise GepwbError(f"tol must be a non-negative finite number, got {tol!r}")
    return int(1 + np.count_nonzero(np.diff(np.sort(x)) > tol))
