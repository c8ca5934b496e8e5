"""Lagged regressors and the two prediction modes shared by every dynamic model.

A NARX-type model (thesis §4.2.1.4, §5.7.1, Eq. 8.17) predicts

    y(t) = f(y(t-1), ..., y(t-na), u(t-nk), ..., u(t-nk-nb+1))

- one-step-ahead (series-parallel) prediction feeds the *measured* past outputs to f;
- free-run simulation (parallel) feeds back the model's *own* past outputs, starting from the
  first ``max_lag`` measured samples as initial conditions.

The two are always computed and scored apart. By convention both return arrays as long as the
record, whose first ``max_lag`` entries are the measured initial conditions; scores use only the
samples from ``max_lag`` on (see :func:`scored_slice`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gepwb.data import DataError

#: |y| beyond this many times the record's range counts as a diverging free run.
DIVERGENCE_FACTOR = 1e3


@dataclass(frozen=True)
class Lags:
    """Orders of a SISO NARX regressor: ``na`` past outputs, ``nb`` inputs from delay ``nk``."""

    na: int
    nb: int
    nk: int = 1

    def __post_init__(self) -> None:
        if self.na < 0 or self.nb < 0 or self.nk < 0:
            raise DataError(
                f"lag orders must be non-negative, got na={self.na} nb={self.nb} nk={self.nk}"
            )
        if self.na + self.nb == 0:
            raise DataError("na + nb must be at least 1")

    @property
    def max_lag(self) -> int:
        """Samples needed before the first prediction."""
        return max(self.na, self.nk + self.nb - 1 if self.nb else 0, 1)

    @property
    def n_regressors(self) -> int:
        return self.na + self.nb

    def names(self, u: str = "u", y: str = "y") -> list[str]:
        """Regressor names in column order, e.g. ``y(t-1), ..., u(t-1), ...``."""
        return [f"{y}(t-{i})" for i in range(1, self.na + 1)] + [
            f"{u}(t-{self.nk + j})" if self.nk + j else f"{u}(t)" for j in range(self.nb)
        ]


def check_record(u: np.ndarray, y: np.ndarray, lags: Lags) -> tuple[np.ndarray, np.ndarray]:
    """Validate a SISO record: same length, finite, longer than the lags need."""
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.shape != y.shape:
        raise DataError(f"input has {u.size} samples but output has {y.size}")
    for name, v in (("input", u), ("output", y)):
        if not np.all(np.isfinite(v)):
            raise DataError(f"{name} signal has non-finite values (first at sample "
                            f"{int(np.flatnonzero(~np.isfinite(v))[0])})")
    if u.size <= lags.max_lag + lags.n_regressors:
        raise DataError(
            f"record of {u.size} samples is too short for lags na={lags.na} nb={lags.nb} "
            f"nk={lags.nk} (need more than {lags.max_lag + lags.n_regressors})"
        )
    return u, y


def regressors(u: np.ndarray, y: np.ndarray, lags: Lags) -> tuple[np.ndarray, np.ndarray]:
    """The regressor matrix Phi (rows t = max_lag .. N-1) and the targets y(t)."""
    n = u.size
    t = np.arange(lags.max_lag, n)
    cols = [y[t - i] for i in range(1, lags.na + 1)]
    cols += [u[t - lags.nk - j] for j in range(lags.nb)]
    return np.column_stack(cols), y[t]


def regressor_row(u: np.ndarray, y: np.ndarray, t: int, lags: Lags) -> np.ndarray:
    """One regressor row at time ``t`` from (possibly simulated) histories."""
    row = np.empty(lags.n_regressors)
    for i in range(lags.na):
        row[i] = y[t - 1 - i]
    for j in range(lags.nb):
        row[lags.na + j] = u[t - lags.nk - j]
    return row


def one_step(
    f: Callable[[np.ndarray], np.ndarray], u: np.ndarray, y: np.ndarray, lags: Lags
) -> np.ndarray:
    """Series-parallel prediction: ``f`` maps a regressor matrix to predictions."""
    phi, _ = regressors(u, y, lags)
    out = y.astype(float).copy()
    out[lags.max_lag:] = f(phi)
    return out


def free_run(
    f_row: Callable[[np.ndarray], float],
    u: np.ndarray,
    y_init: np.ndarray,
    lags: Lags,
    *,
    bound: float = np.inf,
) -> tuple[np.ndarray, bool]:
    """Parallel simulation: feed back the model's own outputs.

    ``y_init`` holds at least ``max_lag`` initial outputs. Returns the simulated output (as long
    as ``u``) and a flag that is True when the run diverged (non-finite, or |y| above ``bound``);
    after divergence the rest of the output is NaN, never a silent number.
    """
    u = np.asarray(u, dtype=float).ravel()
    y_init = np.asarray(y_init, dtype=float).ravel()
    if y_init.size < lags.max_lag:
        raise DataError(f"free run needs {lags.max_lag} initial outputs, got {y_init.size}")
    ys = np.full(u.size, np.nan)
    ys[: lags.max_lag] = y_init[: lags.max_lag]
    for t in range(lags.max_lag, u.size):
        v = float(f_row(regressor_row(u, ys, t, lags)))
        if not np.isfinite(v) or abs(v) > bound:
            return ys, True
        ys[t] = v
    return ys, False


def divergence_bound(y: np.ndarray) -> float:
    """A generous bound for free runs: DIVERGENCE_FACTOR times the record's scale."""
    y = np.asarray(y, dtype=float)
    scale = max(float(np.max(np.abs(y))), float(np.ptp(y)), 1.0)
    return DIVERGENCE_FACTOR * scale


def scored_slice(lags_or_max_lag: Lags | int) -> slice:
    """The samples that count in a score: from ``max_lag`` on."""
    m = lags_or_max_lag.max_lag if isinstance(lags_or_max_lag, Lags) else int(lags_or_max_lag)
    return slice(m, None)
