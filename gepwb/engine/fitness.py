"""Fitness measures for GEP, computed for a whole population at once.

Every measure returns a *loss* (lower is better, ``inf`` for any individual whose output holds
NaN or inf) and a *selection fitness* (higher is better, finite and non-negative), which is
what roulette or tournament selection sees. NaN and inf therefore never decide a selection.

- ``rmse``, ``mse``, ``mae``, ``r2`` (the loss is 1 - R^2): selection fitness
  ``1000 / (1 + loss)`` (Ferreira's form for error-based fitness).
- ``selection-range``: Ferreira (2001), Eq. (4.1a): f = sum_j (M - |C_j - T_j|), where an error
  within the ``precision`` counts as 0 and a case whose error exceeds M contributes 0; the
  maximum is M times the number of cases. Its loss is ``M n - f``.

Linear scaling (Keijzer 2003), optional: each individual's output ``f`` is replaced by the least
squares fit ``a + b f`` to the target before scoring, so evolution looks for shape, not scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FITNESS_NAMES = ("rmse", "mse", "mae", "r2", "selection-range")


@dataclass(frozen=True)
class FitnessSpec:
    name: str = "rmse"
    linear_scaling: bool = True
    selection_range: float = 100.0
    precision: float = 0.01

    def __post_init__(self) -> None:
        if self.name not in FITNESS_NAMES:
            raise ValueError(
                f"unknown fitness {self.name!r}; choose from {', '.join(FITNESS_NAMES)}"
            )
        if self.selection_range <= 0:
            raise ValueError("selection range must be positive")

    def max_fitness(self, n_cases: int) -> float:
        return self.selection_range * n_cases if self.name == "selection-range" else 1000.0


def linear_scale(outputs: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares intercept a and slope b of y ~ a + b * output, per row of ``outputs``.

    A constant output gets b = 0 and a = mean(y). Non-finite rows get a = 0, b = 1.
    """
    finite = np.all(np.isfinite(outputs), axis=1)
    f = np.where(finite[:, None], outputs, 0.0)
    fm = f.mean(axis=1)
    ym = y.mean()
    fc = f - fm[:, None]
    with np.errstate(all="ignore"):
        var = np.einsum("ij,ij->i", fc, fc)
        cov = fc @ (y - ym)
        ok = finite & (var > 1e-300) & np.isfinite(var)
        b = np.where(ok, cov / np.where(ok, var, 1.0), 0.0)
    a = ym - b * fm
    a = np.where(finite, a, 0.0)
    b = np.where(finite, b, 1.0)
    return a, b


def losses(spec: FitnessSpec, outputs: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Loss of each row of (already scaled) ``outputs`` against ``y``; inf where non-finite."""
    with np.errstate(all="ignore"):
        err = outputs - y[None, :]
        finite = np.all(np.isfinite(err), axis=1)
        err = np.where(finite[:, None], err, 0.0)
        if spec.name == "mse":
            loss = np.mean(err * err, axis=1)
        elif spec.name == "rmse":
            loss = np.sqrt(np.mean(err * err, axis=1))
        elif spec.name == "mae":
            loss = np.mean(np.abs(err), axis=1)
        elif spec.name == "r2":
            ss_tot = float(np.sum((y - y.mean()) ** 2))
            loss = np.sum(err * err, axis=1) / ss_tot if ss_tot > 0 else np.sum(err * err, axis=1)
        else:
            e = np.abs(err)
            e = np.where(e <= spec.precision, 0.0, e)
            score = np.sum(np.maximum(0.0, spec.selection_range - e), axis=1)
            loss = spec.selection_range * y.size - score
    loss = np.where(finite & np.isfinite(loss), loss, np.inf)
    return loss


def selection_fitness(spec: FitnessSpec, loss: np.ndarray, n_cases: int) -> np.ndarray:
    """Higher-is-better fitness for selection; 0 for non-finite losses."""
    with np.errstate(all="ignore"):
        if spec.name == "selection-range":
            fit = spec.selection_range * n_cases - loss
        else:
            fit = 1000.0 / (1.0 + loss)
    return np.where(np.isfinite(fit) & (fit > 0), fit, 0.0)


KIND_CODES = {"mse": 0, "rmse": 1, "mae": 2, "r2": 3, "selection-range": 4}


def score_population(
    spec: FitnessSpec, outputs: np.ndarray, y: np.ndarray, compiled: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(fitness, loss, intercept, slope) of every individual's raw ``outputs``.

    ``compiled`` uses the fused numba kernel (same definitions, one pass per individual).
    """
    if compiled:
        from gepwb.engine import kernel_numba

        return kernel_numba.score(KIND_CODES[spec.name], spec.linear_scaling,
                                  float(spec.selection_range), float(spec.precision), outputs, y)
    if spec.linear_scaling:
        a, b = linear_scale(outputs, y)
        with np.errstate(all="ignore"):
            scaled = a[:, None] + b[:, None] * outputs
    else:
        a = np.zeros(outputs.shape[0])
        b = np.ones(outputs.shape[0])
        scaled = outputs
    loss = losses(spec, scaled, y)
    return selection_fitness(spec, loss, y.size), loss, a, b
