"""NARX model with a sigmoidnet nonlinearity (thesis §8.2.4, Eqs. 8.17-8.20, Tables 8.9-8.10).

The regressors of Eq. 8.17 are ``x(t) = [y(t-1) .. y(t-na), u(t-nk) .. u(t-nk-nb+1)]`` and the
predictor is the sigmoidnet of Eq. 8.19 (the form of MATLAB's ``sigmoidnet``)::

    F(x) = (x - r) P L + sum_k a_k kappa((x - r) Q b_k + c_k) + d,    kappa(z) = 1/(1 + e^-z)

with ``r`` the regressor mean, ``P`` and ``Q`` projection matrices, ``L`` the linear
coefficients, ``b_k`` the dilations, ``c_k`` the translations, ``a_k`` the output coefficients
and ``d`` the output offset (Eq. 8.20 is the sigmoid ``kappa``).

Projections. As in MATLAB, ``P`` and ``Q`` come from a principal component analysis of the
estimation regressors: here ``P = Q = D^-1 V``, i.e. each regressor is standardised by its
standard deviation (``D``) and the result rotated onto its principal axes (``V``); axes whose
singular value is below ``RANK_TOL`` times the largest (linearly dependent regressors) are
dropped, which is why Table 8.9 prints a 9 x 8 ``P``. The directions are not whitened, so a
near-dependent direction keeps its small scale instead of being blown up to unit variance.

Estimation (prediction-error minimisation, Ljung; the thesis used MATLAB's ``nlarx``): the
linear part ``L, d`` is first fitted by least squares; the units get random dilations and
translations that put each sigmoid's transition inside the data, their ``a_k`` by least squares
on the linear residual; then all parameters are refined together by Levenberg-Marquardt
(:func:`gepwb.levmar.levenberg_marquardt`, which repeats to the bit in any process) with the
analytic Jacobian of the one-step residuals. ``n_restarts`` random starts are made and the lowest
finite training cost is kept.
That is ``focus="prediction"``, the thesis's fit. With ``focus="simulation"`` (default) each
start is fitted one-step briefly (at most ``WARM_START_NFEV`` evaluations) and then on the
free-run error (:func:`baselines.simulation_fit.fit_for_simulation`, ``max_iter`` evaluations
per stage), and the start with the lowest training free-run error is kept.
``hidden=0`` (no sigmoid units) gives a plain ARX model fitted by least squares.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from scipy.special import expit

from baselines.common import check_int
from baselines.simulation_fit import WARM_START_NFEV, fit_for_simulation
from gepwb.data import DataError
from gepwb.dynamic import regressors
from gepwb.dynamic_model import DynamicModel, check_focus
from gepwb.errors import ModelError
from gepwb.levmar import levenberg_marquardt

#: Principal axes with singular value below this fraction of the largest are dropped.
RANK_TOL = 1e-9


def principal_projection(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Regressor mean ``r`` and projection ``P = Q`` (standardise, rotate, drop dependent axes)."""
    r = phi.mean(axis=0)
    std = phi.std(axis=0)
    std[std == 0] = 1.0
    xs = (phi - r) / std
    _, s, vt = np.linalg.svd(xs, full_matrices=False)
    keep = s > RANK_TOL * s[0] if s.size and s[0] > 0 else np.zeros(s.size, dtype=bool)
    if not np.any(keep):
        raise DataError("all regressors are constant in the training record")
    return r, vt[keep].T / std[:, None]


class SigmoidNARX(DynamicModel):
    """Sigmoidnet NARX (Eq. 8.19) fitted by prediction-error minimisation.

    Defaults are the thesis's model: na = 5, nb = 4, nk = 1 (§8.2.4.3) and ``hidden`` = 10
    sigmoid units. The prediction modes are :class:`gepwb.dynamic_model.DynamicModel`'s.
    """

    _fitted_attribute = "theta_"

    def __init__(
        self,
        *,
        na: int = 5,
        nb: int = 4,
        nk: int = 1,
        hidden: int = 10,
        n_restarts: int = 3,
        max_nfev: int = 200,
        focus: str = "simulation",
        max_iter: int = 50,
        random_state: int = 0,
    ) -> None:
        self.na = na
        self.nb = nb
        self.nk = nk
        self.hidden = hidden
        self.n_restarts = n_restarts
        self.max_nfev = max_nfev
        self.focus = focus
        self.max_iter = max_iter
        self.random_state = random_state

    # ------------------------------------------------------------------ model
    def _unpack(self, theta: np.ndarray, p: int, q: int) -> tuple[np.ndarray, ...]:
        n = int(self.hidden)
        i = 0
        lin = theta[i:i + p]
        i += p
        a = theta[i:i + n]
        i += n
        b = theta[i:i + n * q].reshape(n, q)
        i += n * q
        c = theta[i:i + n]
        i += n
        return lin, a, b, c, theta[i]

    @staticmethod
    def _pack(lin: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float) -> np.ndarray:
        return np.concatenate([lin, a, b.ravel(), c, [d]])

    def _eval(self, z: np.ndarray, theta: np.ndarray, p: int, q: int) -> np.ndarray:
        lin, a, b, c, d = self._unpack(theta, p, q)
        return z @ lin + expit(z @ b.T + c) @ a + d

    def _jacobian(self, z: np.ndarray, theta: np.ndarray, p: int, q: int) -> np.ndarray:
        lin, a, b, c, _ = self._unpack(theta, p, q)
        s = expit(z @ b.T + c)
        g = s * (1.0 - s) * a  # d/dc_k of a_k kappa(.)
        jb = (g[:, :, None] * z[:, None, :]).reshape(z.shape[0], -1)
        return np.hstack([z, s, jb, g, np.ones((z.shape[0], 1))])

    def _start(self, z: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Linear part by least squares, random units, their ``a_k`` on the residual."""
        n, q = int(self.hidden), z.shape[1]
        design = np.hstack([z, np.ones((z.shape[0], 1))])
        coef = np.linalg.lstsq(design, y, rcond=None)[0]
        if n == 0:
            return self._pack(coef[:-1], np.empty(0), np.empty((0, q)), np.empty(0), coef[-1])
        resid = y - design @ coef
        b = rng.normal(0.0, 1.0 / math.sqrt(q), size=(n, q))
        anchors = z[rng.integers(0, z.shape[0], size=n)]
        c = -np.einsum("kq,kq->k", b, anchors)
        s = expit(z @ b.T + c)
        s_c = s - s.mean(axis=0)
        a = np.linalg.lstsq(s_c, resid, rcond=None)[0]
        d = coef[-1] - float(s.mean(axis=0) @ a)
        return self._pack(coef[:-1], a, b, c, d)

    # ------------------------------------------------------------------ API
    def fit(self, u: np.ndarray, y: np.ndarray) -> SigmoidNARX:
        """Estimate Eq. 8.19 from one training record (input ``u``, output ``y``)."""
        for name in ("na", "nb", "nk"):
            check_int(name, getattr(self, name), 0, error=DataError)
        n_units = check_int("hidden", self.hidden, 0, error=DataError)
        check_int("n_restarts", self.n_restarts, 1, error=DataError)
        check_int("max_nfev", self.max_nfev, 1, error=DataError)
        lags, u, y = self._fit_lags(u, y)
        phi, target = regressors(u, y, lags)
        r, proj = principal_projection(phi)
        z = (phi - r) @ proj
        p = proj.shape[1]
        n_par = p + n_units * (p + 2) + 1
        if target.size < n_par:
            raise DataError(
                f"record gives {target.size} training rows but the model has {n_par} parameters"
            )
        t0 = time.perf_counter()
        simulation = check_focus(self.focus) == "simulation"
        nfev = min(WARM_START_NFEV, self.max_nfev) if simulation else self.max_nfev
        self._set_record_state(lags, y)
        self.r_, self.P_, self.Q_ = r, proj, proj
        rng = np.random.default_rng(self.random_state)
        best: tuple[float, np.ndarray, int, str] | None = None
        for _ in range(self.n_restarts if n_units or simulation else 1):
            theta0 = self._start(z, target, rng)
            if n_units:
                sol = levenberg_marquardt(
                    lambda th: self._eval(z, th, p, p) - target,
                    lambda th: self._jacobian(z, th, p, p),
                    theta0,
                    max_nfev=nfev,
                )
                theta, nfev_used, msg = sol.x, int(sol.nfev), str(sol.message)
            else:
                theta, nfev_used, msg = theta0, 0, "linear least squares"
            cost = float(np.sum((self._eval(z, theta, p, p) - target) ** 2))
            if simulation and math.isfinite(cost):
                theta, cost = fit_for_simulation(self._jacobian_map, theta, u, y, lags,
                                                 max_nfev=check_int("max_iter", self.max_iter))
                msg = f"{msg}; then LM on the free-run error"
            if math.isfinite(cost) and (best is None or cost < best[0]):
                best = (cost, theta, nfev_used, msg)
        if best is None:
            raise ModelError("sigmoidnet fit failed: every restart gave a non-finite cost")
        self.theta_ = best[1]
        self.train_mse_ = float(np.mean((self._eval(z, best[1], p, p) - target) ** 2))
        self.nfev_ = best[2]
        self.optimizer_message_ = best[3]
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    def _jacobian_map(self, theta: np.ndarray, phi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y(t), dy/dtheta and dy/d(y lags) on raw regressor rows (the simulation fit's map)."""
        p = self.P_.shape[1]
        z = (phi - self.r_) @ self.P_
        lin, a, b, c, _ = self._unpack(theta, p, p)
        s = expit(z @ b.T + c)
        dz = lin + (s * (1.0 - s) * a) @ b
        dy = dz @ self.P_[: self.lags_.na].T
        return self._eval(z, theta, p, p), self._jacobian(z, theta, p, p), dy

    def _f(self, phi: np.ndarray) -> np.ndarray:
        p = self.P_.shape[1]
        return self._eval((np.atleast_2d(phi) - self.r_) @ self.P_, self.theta_, p, p)

    @classmethod
    def default_grid(cls) -> list[dict[str, Any]]:
        """Table 8.10's orders: m = 1..7 with na = m, nb = max(m - 1, 1) (order 5 is the
        thesis's na = 5, nb = 4)."""
        return [{"na": m, "nb": max(m - 1, 1)} for m in range(1, 8)]

    def parameters_dict(self) -> dict[str, Any]:
        """Eq. 8.19's learned quantities (r, P, Q, L, b_k, a_k, c_k, d), JSON-able."""
        self._check_fitted()
        p = self.P_.shape[1]
        lin, a, b, c, d = self._unpack(self.theta_, p, p)
        return {
            "model": "sigmoidnet NARX, Eq. 8.19",
            "na": self.lags_.na, "nb": self.lags_.nb, "nk": self.lags_.nk,
            "regressors": self.lags_.names(),
            "hidden": int(self.hidden),
            "r": self.r_.tolist(),
            "P": self.P_.tolist(),
            "Q": self.Q_.tolist(),
            "L": lin.tolist(),
            "b": b.tolist(),
            "a": a.tolist(),
            "c": c.tolist(),
            "d": float(d),
            "train_one_step_mse": float(self.train_mse_),
            "nfev": self.nfev_,
            "optimizer_message": self.optimizer_message_,
        }
