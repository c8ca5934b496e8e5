"""Floor 1: dynamics, once for every dynamic model (GEP-NARX and each dynamic baseline).

A NARX-type model (thesis §4.2.1.4, §5.7.1, Eq. 8.17) predicts

    y(t) = f(y(t-1), ..., y(t-na), u_i(t-nk_i), ..., u_i(t-nk_i-nb_i+1) for each input i)

This module owns

- the lag orders (:class:`Lags`) and the one naming convention of lagged signals,
  ``<column>_lag<k>`` (:func:`lag_name`: ``y_lag1``, ``throttle_pct_lag2``);
- regressor tables from arrays (:func:`regressors`) and from a :class:`~gepwb.data.Dataset`
  (:func:`lagged`, also reachable as ``gepwb.data.lagged``);
- the three ways of running a model, always computed and scored apart (design.md):
  one-step-ahead (series-parallel, measured past outputs: :func:`one_step`), k-step-ahead
  (``y(t | t-k)``: measured outputs up to t-k, the model's own after: :func:`k_step`) and the
  free run (parallel simulation on its own outputs from the first ``max_lag`` measured
  samples: :func:`free_run`);
- divergence detection: a free run that leaves :func:`divergence_bound` or turns non-finite is
  NaN from that sample on, never a silent number, and :func:`divergence_error` names the sample.

By convention every prediction is an array as long as the record whose first ``max_lag``
entries are the measured initial conditions; scores use the samples from ``max_lag`` on
(:func:`scored_slice`). The shared protocol of the models, :class:`DynamicModel`, and its
scoring live in :mod:`gepwb.dynamic_model`.

Inputs ``u`` are 1-D (one input) or 2-D ``(samples, inputs)``; ``nb`` and ``nk`` are one
number for every input or one per input.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gepwb.data import DataError, Dataset
from gepwb.errors import ModelError

#: |y| beyond this many times the training record's scale counts as a diverging free run.
DIVERGENCE_FACTOR = 1e3


def lag_name(column: str, lag: int) -> str:
    """Name of a lagged copy of a column, ``<column>_lag<k>`` (``torque_nm_lag1`` for
    torque_nm(t-1)); lag 0 is the column itself. A Python identifier when the column is one,
    so every exporter can use it as an argument name."""
    return f"{column}_lag{int(lag)}" if lag else column


def _per_input(name: str, value: int | Sequence[int], n_inputs: int) -> tuple[int, ...]:
    values = (value,) * n_inputs if np.ndim(value) == 0 else tuple(value)  # type: ignore[arg-type]
    if len(values) != n_inputs:
        raise DataError(f"{name} gives {len(values)} values for {n_inputs} inputs")
    if any(isinstance(v, bool) or int(v) != v or v < 0 for v in values):
        raise DataError(f"lag orders must be non-negative integers, got {name}={value!r}")
    return tuple(int(v) for v in values)


@dataclass(frozen=True)
class Lags:
    """Orders of a NARX regressor: ``na`` past outputs; for input i, ``nb_i`` terms from delay
    ``nk_i``. ``nb`` and ``nk`` are one number (every input alike) or one per input."""

    na: int
    nb: int | tuple[int, ...]
    nk: int | tuple[int, ...] = 1
    n_inputs: int = 1

    def __post_init__(self) -> None:
        if isinstance(self.na, bool) or int(self.na) != self.na or self.na < 0:
            raise DataError(f"lag orders must be non-negative integers, got na={self.na!r}")
        if self.n_inputs < 1:
            raise DataError("a dynamic model needs at least one input")
        nbs = _per_input("nb", self.nb, self.n_inputs)
        _per_input("nk", self.nk, self.n_inputs)
        if self.na + sum(nbs) == 0:
            raise DataError("na + nb must be at least 1")

    @property
    def nbs(self) -> tuple[int, ...]:
        """Input terms per input."""
        return _per_input("nb", self.nb, self.n_inputs)

    @property
    def nks(self) -> tuple[int, ...]:
        """Input delay per input."""
        return _per_input("nk", self.nk, self.n_inputs)

    @property
    def input_lags(self) -> list[list[int]]:
        """For each input, the delays of its regressor columns (nk_i .. nk_i + nb_i - 1)."""
        return [list(range(k, k + b)) for b, k in zip(self.nbs, self.nks, strict=True)]

    @property
    def max_lag(self) -> int:
        """Samples needed before the first prediction (at least 1)."""
        deepest = [max(ks) for ks in self.input_lags if ks]
        return max(int(self.na), *deepest, 1)

    @property
    def n_regressors(self) -> int:
        return int(self.na) + sum(self.nbs)

    def names(self, inputs: Sequence[str] | str | None = None, output: str = "y") -> list[str]:
        """Regressor names in column order: ``y_lag1 .. y_lag<na>``, then each input's lags
        (inputs named ``u``, or ``u1``, ``u2``, ... for several, unless named here)."""
        if inputs is None:
            inputs = ["u"] if self.n_inputs == 1 else [f"u{i + 1}" for i in range(self.n_inputs)]
        inputs = [inputs] if isinstance(inputs, str) else list(inputs)
        if len(inputs) != self.n_inputs:
            raise DataError(f"{len(inputs)} input names for {self.n_inputs} inputs")
        names = [lag_name(output, i) for i in range(1, self.na + 1)]
        for name, ks in zip(inputs, self.input_lags, strict=True):
            names += [lag_name(name, k) for k in ks]
        return names


# -- records -----------------------------------------------------------------------------------
def as_inputs(u: object) -> np.ndarray:
    """The input signals as a float array of shape (samples, inputs)."""
    try:
        arr = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        raise DataError("the input signal must be numeric") from None
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] == 0:
        raise DataError(f"the input must be 1-D or (samples, inputs), got shape {arr.shape}")
    return arr


def _require_finite(name: str, v: np.ndarray) -> None:
    bad = np.flatnonzero(~np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1))
    if bad.size:
        raise DataError(f"{name} signal has non-finite values (first at sample {int(bad[0])})")


def check_record(u: object, y: object, lags: Lags) -> tuple[np.ndarray, np.ndarray]:
    """A validated record: inputs (samples, inputs) matching ``lags``, output 1-D of the same
    length, finite, longer than the lags need. One-line :class:`DataError` otherwise."""
    U = as_inputs(u)
    y = np.asarray(y, dtype=float).ravel()
    if U.shape[0] != y.size:
        raise DataError(f"input has {U.shape[0]} samples but output has {y.size}")
    if U.shape[1] != lags.n_inputs:
        raise DataError(f"the model has {lags.n_inputs} input(s), the record {U.shape[1]}")
    _require_finite("input", U)
    _require_finite("output", y)
    if y.size <= lags.max_lag + lags.n_regressors:
        raise DataError(
            f"record of {y.size} samples is too short for lags na={lags.na} nb={lags.nb} "
            f"nk={lags.nk} (need more than {lags.max_lag + lags.n_regressors})")
    return U, y


def check_simulation_input(u: object, y_init: object, lags: Lags) -> tuple[np.ndarray,
                                                                           np.ndarray]:
    """Inputs longer than ``max_lag`` and ``max_lag`` finite initial outputs, as arrays."""
    U = as_inputs(u)
    m = lags.max_lag
    if U.shape[1] != lags.n_inputs:
        raise DataError(f"the model has {lags.n_inputs} input(s), the record {U.shape[1]}")
    if U.shape[0] <= m:
        raise DataError(f"input of {U.shape[0]} samples is too short to simulate (need > {m})")
    _require_finite("input", U)
    y0 = np.asarray(y_init, dtype=float).ravel()[:m]
    if y0.size < m or not np.all(np.isfinite(y0)):
        raise DataError(f"free run needs {m} finite initial outputs")
    return U, y0


# -- regressor tables -----------------------------------------------------------------------------
def _delayed(signals: Sequence[np.ndarray], delays: Sequence[Sequence[int]],
             rows: np.ndarray) -> list[np.ndarray]:
    """Columns ``signal[rows - k]`` for each signal and each of its delays, in order."""
    return [np.asarray(s)[rows - int(k)] for s, ks in zip(signals, delays, strict=True)
            for k in ks]


def input_regressors(U: np.ndarray, lags: Lags) -> np.ndarray:
    """The input part of every regressor row, t = max_lag .. N-1 (it never depends on y)."""
    U = as_inputs(U)
    rows = np.arange(lags.max_lag, U.shape[0])
    cols = _delayed(list(U.T), lags.input_lags, rows)
    return np.column_stack(cols) if cols else np.empty((rows.size, 0))


def regressors(U: np.ndarray, y: np.ndarray, lags: Lags) -> tuple[np.ndarray, np.ndarray]:
    """The regressor matrix Phi (rows t = max_lag .. N-1, columns as :meth:`Lags.names`)
    and the targets y(t)."""
    U = as_inputs(U)
    rows = np.arange(lags.max_lag, y.size)
    cols = _delayed([y], [range(1, lags.na + 1)], rows)
    phi = np.column_stack([*cols, input_regressors(U, lags)]) if cols \
        else input_regressors(U, lags)
    return phi, y[rows]


def lagged(ds: Dataset, lags: dict[str, Sequence[int]], target: str | None = None) -> Dataset:
    """A NARX regressor table of a dataset: for each column, its copies delayed by the lags.

    ``lagged(ds, {"torque_nm": [1, 2], "throttle_pct": [1, 2, 3]}, target="torque_nm")`` has
    the columns ``torque_nm_lag1, torque_nm_lag2, throttle_pct_lag1, ..., torque_nm`` and starts
    at the first row where every lag is available (``first_row`` in the metadata maps back).
    These columns are ordinary terminals for the GEP engine (thesis Eq. 8.17).
    """
    if not lags:
        raise DataError("no lags given")
    if any(int(k) < 0 for v in lags.values() for k in v):
        raise DataError("lags must be non-negative")
    max_lag = max((max(int(k) for k in v) for v in lags.values() if len(v)), default=0)
    if ds.n_rows <= max_lag + 1:
        raise DataError(f"{ds.n_rows} rows are too few for a maximum lag of {max_lag}")
    rows = np.arange(max_lag, ds.n_rows)
    names = [lag_name(column, int(k)) for column, ks in lags.items() for k in ks]
    cols = _delayed([ds.column(c) for c in lags], list(lags.values()), rows)
    if target is not None:
        names.append(target)
        cols.append(ds.column(target)[rows])
    meta = dict(ds.meta)
    meta["lagged_from"] = {"source": ds.source, "lags": {k: list(v) for k, v in lags.items()},
                           "first_row": int(max_lag)}
    return Dataset(names, np.column_stack(cols), meta, ds.source)


# -- the three prediction modes --------------------------------------------------------------------
#: f(Phi) -> y(t) for every row of a regressor matrix.
RegressorMap = Callable[[np.ndarray], np.ndarray]
#: step(row) -> y(t) for one regressor row (may carry a state, e.g. an Elman context).
Stepper = Callable[[np.ndarray], float]


def one_step(f: RegressorMap, U: np.ndarray, y: np.ndarray, lags: Lags) -> np.ndarray:
    """Series-parallel prediction from the measured past outputs."""
    phi, _ = regressors(U, y, lags)
    out = np.asarray(y, dtype=float).copy()
    out[lags.max_lag:] = f(phi)
    return out


def k_step(f: RegressorMap, U: np.ndarray, y: np.ndarray, lags: Lags, k: int) -> np.ndarray:
    """k-step-ahead prediction y(t | t-k): measured outputs up to t-k, the model's own after.

    Horizon j's prediction uses, for lag i < j, horizon (j-i)'s prediction at t-i and the
    measurement otherwise, so k vectorised evaluations give it; k = 1 is :func:`one_step`, and
    k at least the record length is the free run. Samples before ``max_lag`` are the measured
    initial conditions throughout.
    """
    y = np.asarray(y, dtype=float)
    m, n = lags.max_lag, y.size
    u_part = input_regressors(U, lags)
    rows = np.arange(m, n)
    horizons = [y]  # horizons[j] = prediction of y(t | t-j); horizon 0 is the measurement
    for j in range(1, min(int(k), n) + 1):
        cols = [horizons[max(j - i, 0)][rows - i] for i in range(1, lags.na + 1)]
        phi = np.column_stack([*cols, u_part]) if cols else u_part
        pred = y.copy()
        with np.errstate(all="ignore"):
            pred[m:] = f(phi)
        horizons.append(pred)
    return horizons[-1]


def divergence_bound(y: np.ndarray) -> float:
    """A generous bound for free runs: DIVERGENCE_FACTOR times the record's scale."""
    y = np.asarray(y, dtype=float)
    scale = max(float(np.max(np.abs(y))), float(np.ptp(y)), 1.0)
    return DIVERGENCE_FACTOR * scale


def free_run(step: Stepper, U: np.ndarray, y_init: np.ndarray, lags: Lags, *,
             bound: float = np.inf) -> tuple[np.ndarray, int | None]:
    """Parallel simulation: feed back the model's own outputs from ``y_init[:max_lag]``.

    Returns the simulated output (as long as the input) and the sample where it diverged
    (non-finite, or |y| above ``bound``), or None; from that sample on the output is NaN.
    """
    U = as_inputs(U)
    m, na = lags.max_lag, int(lags.na)
    y_init = np.asarray(y_init, dtype=float).ravel()
    if y_init.size < m:
        raise DataError(f"free run needs {m} initial outputs, got {y_init.size}")
    ys = np.full(U.shape[0], np.nan)
    ys[:m] = y_init[:m]
    u_part = input_regressors(U, lags)
    row = np.empty(lags.n_regressors)
    for t in range(m, U.shape[0]):
        row[:na] = ys[t - 1::-1][:na] if na else row[:0]
        row[na:] = u_part[t - m]
        with np.errstate(all="ignore"):
            v = float(step(row.copy()))
        if not np.isfinite(v) or abs(v) > bound:
            return ys, t
        ys[t] = v
    return ys, None


def divergence_error(model: str, sample: int, bound: float) -> ModelError:
    """The one-line error of a free run that diverged at ``sample``."""
    return ModelError(f"free-run simulation of {model} diverged at sample {sample} "
                      f"(non-finite or |y| above {bound:.4g})")


def scored_slice(lags_or_max_lag: Lags | int) -> slice:
    """The samples that count in a score: from ``max_lag`` on."""
    m = lags_or_max_lag.max_lag if isinstance(lags_or_max_lag, Lags) else int(lags_or_max_lag)
    return slice(m, None)


def window_starts(n: int, m: int, windows: int) -> tuple[np.ndarray, int]:
    """Start samples of ``windows`` equal stretches of samples m .. n-1, and their length
    (multiple shooting: each stretch is simulated from its measured initial outputs)."""
    windows = max(1, min(int(windows), (n - m) // 2))
    length = (n - m) // windows
    return m + length * np.arange(windows), length
