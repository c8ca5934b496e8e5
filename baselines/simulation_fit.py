"""Training on the free-run (simulation) error: ``focus="simulation"`` of the dynamic baselines.

MATLAB's ``nlarx`` offers ``Focus', 'simulation'``: the parameters minimise the error of the
model run on its *own* past outputs (the thesis's parallel model, §5.7), not the one-step error.
:func:`refine_on_free_run` does this for any NARX map ``y(t) = f(theta, phi(t))`` by
Levenberg-Marquardt (:data:`METHODS`: ours first, then scipy's trust-region reflective one) on
the simulation residuals, started from a one-step fit (:func:`fit_for_simulation`: short
stretches first, then the whole record). Its Jacobian is exact, by forward sensitivities: with
``S(t) = dy_sim(t)/dtheta``,

    S(t) = df/dtheta (phi(t)) + sum_i df/dy(t-i) (phi(t)) S(t-i),

so one pass through the record gives the residuals and the Jacobian together. The record may be
cut into ``windows`` consecutive stretches, each simulated from its measured initial outputs
(multiple shooting, all stretches side by side); one window is the plain free run of the whole
record, the default. Residuals are divided by the output's standard deviation, so the tolerances
do not depend on its unit; simulated outputs are clipped to ``CLIP`` standard deviations around
the mean (with a zero gradient there), so a candidate that diverges has a large, finite cost and
never wins.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import least_squares

from gepwb.dynamic import Lags, input_regressors, window_starts
from gepwb.levmar import levenberg_marquardt, one_blas_thread

#: Methods tried in turn until one lowers the cost: Levenberg-Marquardt
#: (:func:`gepwb.levmar.levenberg_marquardt`, fast; scipy's MINPACK "lm" is not used because its
#: result depends on heap memory it reads past the Jacobian), then scipy's trust-region
#: reflective ``least_squares(method="trf")``, whose radius copes better with the sharp free-run
#: cost of a model near its stability limit (where LM can stop at its start). Both run with BLAS
#: on one thread, so the fit is the same in any process.
METHODS = ("lm", "trf")
#: Simulated outputs are clipped to mean +- CLIP standard deviations while fitting.
CLIP = 20.0

#: (theta, phi (rows, n_regressors)) -> (f (rows,), df/dtheta (rows, P), df/dy-lags (rows, na)).
JacobianMap = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def simulate_sensitivities(fj: JacobianMap, theta: np.ndarray, u_part: np.ndarray,
                           y: np.ndarray, lags: Lags, starts: np.ndarray, length: int,
                           clip: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Free runs of ``length`` samples from each start and their exact Jacobians:
    ``(windows, length)`` outputs and ``(windows, length, P)`` d output / d theta."""
    m, na, p = lags.max_lag, int(lags.na), theta.size
    b = starts.size
    hist = np.stack([y[starts - i] for i in range(1, na + 1)], axis=1) if na else np.empty((b, 0))
    sens = np.zeros((b, na, p))
    out = np.empty((b, length))
    jac = np.empty((b, length, p))
    for j in range(length):
        phi = np.hstack([hist, u_part[starts - m + j]])
        f, dth, dy = fj(theta, phi)
        g = dth + np.einsum("bi,bip->bp", dy, sens) if na else dth
        low, high = f < clip[0], f > clip[1]
        if low.any() or high.any():
            f = np.clip(f, *clip)
            g[low | high] = 0.0
        out[:, j], jac[:, j] = f, g
        if na:
            hist = np.hstack([f[:, None], hist[:, :-1]])
            sens = np.concatenate([g[:, None, :], sens[:, :-1, :]], axis=1)
    return out, jac


def refine_on_free_run(fj: JacobianMap, theta0: np.ndarray, U: np.ndarray, y: np.ndarray,
                       lags: Lags, *, max_nfev: int = 100, windows: int = 1
                       ) -> tuple[np.ndarray, float, float]:
    """Parameters minimising the simulation error of ``fj``, from ``theta0``.

    Returns ``(theta, start_cost, final_cost)`` (costs: simulation MSE / var(y)); when the fit
    ends non-finite or no better than its start, ``theta0`` comes back.
    """
    y = np.asarray(y, dtype=float)
    theta0 = np.asarray(theta0, dtype=float)
    starts, length = window_starts(y.size, lags.max_lag, windows)
    u_part = input_regressors(U, lags)
    target = np.stack([y[s:s + length] for s in starts])
    mean, std = float(np.mean(y)), float(np.std(y)) or 1.0
    clip = (mean - CLIP * std, mean + CLIP * std)
    cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def run(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = theta.tobytes()
        if key not in cache:
            cache.clear()
            with np.errstate(all="ignore"):
                out, jac = simulate_sensitivities(fj, theta, u_part, y, lags, starts, length,
                                                  clip)
            cache[key] = ((out - target).ravel() / std, jac.reshape(-1, theta.size) / std)
        return cache[key]

    r0 = run(theta0)[0]
    start = float(np.mean(r0**2))
    if not np.isfinite(start):
        return theta0.copy(), start, start
    for method in METHODS:
        if method == "lm":
            sol = levenberg_marquardt(lambda th: run(th)[0], lambda th: run(th)[1], theta0,
                                      max_nfev=int(max_nfev))
        else:
            with one_blas_thread():
                sol = least_squares(lambda th: run(th)[0], theta0, jac=lambda th: run(th)[1],
                                    method=method, max_nfev=int(max_nfev), x_scale="jac")
        final = float(np.mean(sol.fun**2))
        if np.isfinite(final) and np.all(np.isfinite(sol.x)) and final < start * (1 - 1e-6):
            return sol.x.copy(), start, final
    return theta0.copy(), start, start


#: One-step LM evaluations of the warm start that a simulation fit starts from (a full one-step
#: fit leads the free run into poor minima on real data: heat exchanger 4.1 against 0.48).
WARM_START_NFEV = 100
#: Multiple-shooting plan of :func:`fit_for_simulation`: windows per stage.
SHOOTING = (20, 5)


def free_run_cost(fj: JacobianMap, theta: np.ndarray, U: np.ndarray, y: np.ndarray,
                  lags: Lags) -> float:
    """The free-run MSE / var(y) of the whole record (clipped as in the fit)."""
    y = np.asarray(y, dtype=float)
    starts, length = window_starts(y.size, lags.max_lag, 1)
    mean, std = float(np.mean(y)), float(np.std(y)) or 1.0
    with np.errstate(all="ignore"):
        out, _ = simulate_sensitivities(fj, np.asarray(theta, dtype=float),
                                        input_regressors(U, lags), y, lags, starts, length,
                                        (mean - CLIP * std, mean + CLIP * std))
    return float(np.mean((out[0] - y[starts[0]:starts[0] + length]) ** 2)) / std**2


def fit_for_simulation(fj: JacobianMap, theta0: np.ndarray, U: np.ndarray, y: np.ndarray,
                       lags: Lags, *, max_nfev: int = 100,
                       plan: tuple[int, ...] = SHOOTING) -> tuple[np.ndarray, float]:
    """:func:`refine_on_free_run` over the stages of ``plan`` (many short stretches first,
    which keeps the fit away from the poor local minima of the long free run, then fewer,
    longer ones); returns the parameters and their free-run cost on the whole record
    (:func:`free_run_cost`)."""
    theta = np.asarray(theta0, dtype=float)
    for windows in plan:
        theta, _, _ = refine_on_free_run(fj, theta, U, y, lags, max_nfev=max_nfev,
                                         windows=windows)
    return theta, free_run_cost(fj, theta, U, y, lags)
