"""Fitness measures for GEP: each defined once, as a record, for both evaluators.

A :class:`Measure` is three small formulas that work on numpy arrays and on floats alike, so
the numpy scorer below applies them to whole arrays and the compiled scorer
(:mod:`gepwb.engine.kernel_numba`, generated from the registry :data:`MEASURES`) inlines them
per case; there is no second copy:

- ``term(e, m, p)``: the contribution of one case whose error is e = prediction - target
  (``m``: the selection range, ``p``: the precision);
- ``loss(total, n, ss_tot, m)``: the loss (lower is better) from the sum of the terms over the
  n cases (``ss_tot``: sum of squared deviations of the target from its mean);
- ``select(loss, n, m)``: the selection fitness (higher is better), what roulette or tournament
  selection sees; it is set to 0 where not finite or negative, and the loss to ``inf`` for any
  individual whose output holds NaN or inf, so NaN and inf never decide a selection.

Built in: ``rmse``, ``mse``, ``mae``, ``r2`` (the loss is 1 - R^2) with selection fitness
``1000 / (1 + loss)`` (Ferreira's form for error-based fitness), and ``selection-range``
(Ferreira 2001, Eq. 4.1a: f = sum_j (M - |C_j - T_j|), an error within the precision counting
as 0 and a case whose error exceeds M contributing 0; its loss is ``M n - f``). Users add more
with :func:`register_fitness`.

Linear scaling (Keijzer 2003), optional: each output ``f`` is replaced by the least-squares fit
``a + b f`` to the target before scoring. Every sum here is sequential (``numpy.cumsum``, the
order of the compiled loops), so both evaluators give the same bits on the same outputs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measure:
    """One fitness measure (see the module docstring)."""

    name: str
    term: Callable
    loss: Callable
    select: Callable
    doc: str = ""
    short: bool = False  # a user's record: term(e), loss(total, n), select(loss)

    def term_of(self, e, m: float, p: float):
        return self.term(e) if self.short else self.term(e, m, p)

    def loss_of(self, total, n: int, ss_tot: float, m: float):
        return self.loss(total, n) if self.short else self.loss(total, n, ss_tot, m)

    def select_of(self, loss, n: int, m: float):
        return self.select(loss) if self.short else self.select(loss, n, m)

    def __reduce__(self):
        return (measure, (self.name,))


def _sq(e, m, p):
    return e * e


def _abs(e, m, p):
    return np.abs(e)


def _range_term(e, m, p):
    ae = np.abs(e)
    return np.maximum(0.0, m - ae * (ae > p))


def _mean(total, n, ss_tot, m):
    return total / n


def _root_mean(total, n, ss_tot, m):
    return np.sqrt(total / n)


def _unexplained(total, n, ss_tot, m):
    return total / ss_tot if ss_tot > 0 else total


def _range_loss(total, n, ss_tot, m):
    return m * n - total


def _ferreira(loss, n, m):
    return 1000.0 / (1.0 + loss)


def _range_fitness(loss, n, m):
    return m * n - loss


def _user_mean(total, n):
    return total / n


def _user_ferreira(loss):
    return 1000.0 / (1.0 + loss)


MEASURES: dict[str, Measure] = {f.name: f for f in (
    Measure("rmse", _sq, _root_mean, _ferreira, "root mean squared error"),
    Measure("mse", _sq, _mean, _ferreira, "mean squared error (Eq. 8.4)"),
    Measure("mae", _abs, _mean, _ferreira, "mean absolute error"),
    Measure("r2", _sq, _unexplained, _ferreira, "1 - R^2"),
    Measure("selection-range", _range_term, _range_loss, _range_fitness,
            "Ferreira's selection range with precision (2001, Eq. 4.1a)"),
)}
_VERSION = [0]


def measure(name: str) -> Measure:
    try:
        return MEASURES[name]
    except KeyError:
        raise ValueError(f"unknown fitness {name!r}; choose from {', '.join(MEASURES)}") from None


def fitness_version() -> int:
    return _VERSION[0]


def register_fitness(name: str, term: Callable, loss: Callable | None = None,
                     select: Callable | None = None, doc: str = "",
                     replace: bool = False) -> Measure:
    """Add a fitness measure (gplearn's ``make_fitness``, in per-case form).

    ``term(e)``: the contribution of a case with error e (prediction - target); ``loss(total,
    n)``: the loss from the sum of the terms (default: the mean, total / n); ``select(loss)``:
    the higher-is-better selection fitness (default ``1000 / (1 + loss)``). Each must work on
    numpy arrays and on floats (numpy ufuncs and arithmetic do); when numba can compile them
    the compiled evaluator uses them, otherwise runs fall back to the numpy evaluator.
    """
    if not name or not isinstance(name, str):
        raise ValueError("a fitness needs a name")
    if name in MEASURES and not replace:
        raise ValueError(f"a fitness named {name!r} is already registered")
    rec = Measure(name, term, loss if loss is not None else _user_mean,
                  select if select is not None else _user_ferreira, doc=doc, short=True)
    MEASURES[name] = rec
    _VERSION[0] += 1
    return rec


def unregister_fitness(name: str) -> None:
    measure(name)
    del MEASURES[name]
    _VERSION[0] += 1


class ByValue:
    """A user's measure carried to a worker by value (see ``primitives.ByValue``)."""

    def __init__(self, record: Measure) -> None:
        self.record = record

    def __reduce__(self):
        m = self.record
        return (_restore, (m.name, m.term, m.loss, m.select, m.doc, m.short))


def _restore(name, term, loss, select, doc, short) -> Measure:
    if name not in MEASURES:
        MEASURES[name] = Measure(name, term, loss, select, doc, short)
        _VERSION[0] += 1
    return MEASURES[name]


def fitness_names() -> tuple[str, ...]:
    return tuple(MEASURES)


@dataclass(frozen=True)
class FitnessSpec:
    name: str = "rmse"
    linear_scaling: bool = True
    selection_range: float = 100.0
    precision: float = 0.01

    def __post_init__(self) -> None:
        measure(self.name)
        if self.selection_range <= 0:
            raise ValueError("selection range must be positive")

    @property
    def measure(self) -> Measure:
        return measure(self.name)

    def max_fitness(self, n_cases: int) -> float:
        """The selection fitness of a perfect individual."""
        return float(self.measure.select_of(0.0, n_cases, self.selection_range))


def seq_sum(x: np.ndarray) -> np.ndarray:
    """Sum over the last axis, strictly left to right from 0.0 (the compiled loops' order)."""
    if x.shape[-1] == 0:
        return np.zeros(x.shape[:-1])
    return np.cumsum(x, axis=-1)[..., -1] + 0.0


def linear_scale(outputs: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares intercept a and slope b of y ~ a + b * output, per row of ``outputs``.

    A constant output gets b = 0 and a = mean(y). Non-finite rows get a = 0, b = 1.
    """
    n = y.size
    finite = np.all(np.isfinite(outputs), axis=1)
    f = np.where(finite[:, None], outputs, 0.0)
    fm = seq_sum(f) / n
    ym = seq_sum(y) / n
    with np.errstate(all="ignore"):
        fc = f - fm[:, None]
        var = seq_sum(fc * fc)
        cov = seq_sum(fc * (y - ym))
        ok = finite & (var > 1e-300) & np.isfinite(var)
        b = np.where(ok, cov / np.where(ok, var, 1.0), 0.0)
        a = ym - b * fm
    return np.where(finite, a, 0.0), np.where(finite, b, 1.0)


def losses(spec: FitnessSpec, outputs: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Loss of each row of (already scaled) ``outputs`` against ``y``; inf where non-finite."""
    m = spec.measure
    ym = seq_sum(y) / y.size
    ss_tot = float(seq_sum((y - ym) * (y - ym)))
    with np.errstate(all="ignore"):
        err = outputs - y[None, :]
        finite = np.all(np.isfinite(err), axis=1)
        err = np.where(finite[:, None], err, 0.0)
        terms = m.term_of(err, spec.selection_range, spec.precision) + np.zeros_like(err)
        loss = m.loss_of(seq_sum(terms), y.size, ss_tot, spec.selection_range)
    return np.where(finite & np.isfinite(loss), loss, np.inf)


def selection_fitness(spec: FitnessSpec, loss: np.ndarray, n_cases: int) -> np.ndarray:
    """Higher-is-better fitness for selection; 0 for non-finite or negative values."""
    with np.errstate(all="ignore"):
        fit = spec.measure.select_of(loss, n_cases, spec.selection_range) + np.zeros_like(loss)
    return np.where(np.isfinite(fit) & (fit > 0), fit, 0.0)


def score_population(
    spec: FitnessSpec, outputs: np.ndarray, y: np.ndarray, compiled: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fitness, loss, intercept, slope) of every individual's raw ``outputs``.

    ``compiled`` uses the generated numba scorer (the same records, one pass per individual).
    """
    if compiled:
        from gepwb.engine import kernel_numba

        return kernel_numba.score(spec, outputs, y)
    if spec.linear_scaling:
        a, b = linear_scale(outputs, y)
        with np.errstate(all="ignore"):
            scaled = a[:, None] + b[:, None] * outputs
    else:
        a, b = np.zeros(outputs.shape[0]), np.ones(outputs.shape[0])
        scaled = outputs
    loss = losses(spec, scaled, y)
    return selection_fitness(spec, loss, y.size), loss, a, b
