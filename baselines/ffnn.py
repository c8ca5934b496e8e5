"""Feed-forward neural NARX model trained by Levenberg-Marquardt (thesis §5.5.1, §5.6.2, §8.2.5).

The thesis's FFNN (§8.2.5.2.1, Fig. 8.25) is an 8-10-1 network: the regressors
``y(t-1..ny), u(t-1..nu)`` with ``nu = ny = 4`` (Eq. 8.23), one hidden layer of ten tansig units
(Eq. 8.26, ``1 - 2 / (1 + exp(2v)) = tanh(v)``) and a linear output, trained by the
Levenberg-Marquardt update of Eq. 5.31 / 8.29 on the one-step (series-parallel, Fig. 8.24) error.

Here the LM iteration is :func:`gepwb.levmar.levenberg_marquardt` (Marquardt's scaling; it
repeats to the bit in any process, which scipy's MINPACK does not), fed an exact analytic
Jacobian (:func:`jacobian`). Regressors and output are standardised inside the
model (the thesis scaled to [-0.5, 0.5]; standardising is equivalent up to an affine map of the
first-layer weights). Weights start from a Nguyen-Widrow draw; several restarts keep the one with
the lowest *finite* training error.

Also here, shared with :mod:`baselines.elman`: the :class:`Standardiser`, the Nguyen-Widrow
initialisation and the order / hidden-size grid of Tables 8.11-8.12 (the sweep itself is
:meth:`gepwb.dynamic_model.DynamicModel.sweep`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.common import check_int
from baselines.simulation_fit import WARM_START_NFEV, fit_for_simulation
from gepwb.data import DataError
from gepwb.dynamic import Lags, regressors
from gepwb.dynamic_model import DynamicModel, check_focus
from gepwb.errors import GepwbError, ModelError
from gepwb.levmar import levenberg_marquardt


@dataclass(frozen=True)
class Standardiser:
    """``(x - mean) / scale`` per column; a constant column keeps scale 1."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> Standardiser:
        x = np.asarray(x, dtype=float)
        mean = x.mean(axis=0)
        scale = x.std(axis=0)
        scale = np.where(scale > 1e-12 * np.maximum(np.abs(mean), 1.0), scale, 1.0)
        return cls(np.atleast_1d(mean), np.atleast_1d(scale))

    def transform(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.scale

    def inverse(self, z: np.ndarray) -> np.ndarray:
        return z * self.scale + self.mean


def nguyen_widrow(
    rng: np.random.Generator, n_in: int, hidden: int, *, input_halfwidth: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Nguyen & Widrow (1990) first-layer weights ``(W1 (hidden, n_in), b1 (hidden,))``.

    Each unit's weight vector gets norm ``beta = 0.7 hidden**(1/n_in)`` (for inputs in [-1, 1]);
    standardised inputs span about +-``input_halfwidth``, so the weights are divided by it. The
    biases are uniform in [-beta, beta], spreading the units' active regions over the inputs.
    """
    beta = 0.7 * hidden ** (1.0 / n_in)
    w = rng.uniform(-0.5, 0.5, size=(hidden, n_in))
    norms = np.linalg.norm(w, axis=1, keepdims=True)
    w = beta * w / np.where(norms > 0, norms, 1.0)
    b = rng.uniform(-beta, beta, size=hidden)
    return w / input_halfwidth, b


def forward(theta: np.ndarray, x: np.ndarray, hidden: int) -> tuple[np.ndarray, np.ndarray]:
    """Network output and hidden activations for standardised regressors ``x`` (N, n)."""
    w1, b1, w2, b2 = unpack(theta, x.shape[1], hidden)
    a = np.tanh(x @ w1.T + b1)
    return a @ w2 + b2, a


def unpack(theta: np.ndarray, n_in: int, hidden: int):
    """Split the parameter vector ``[W1 (row-major), b1, w2, b2]``."""
    k = hidden * n_in
    w1 = theta[:k].reshape(hidden, n_in)
    b1 = theta[k : k + hidden]
    w2 = theta[k + hidden : k + 2 * hidden]
    return w1, b1, w2, float(theta[-1])


def jacobian(theta: np.ndarray, x: np.ndarray, hidden: int) -> np.ndarray:
    """Exact d(output)/d(theta), shape (N, n_params): the J of Eqs. 5.25 and 8.27.

    With ``a = tanh(W1 x + b1)`` and ``out = w2 . a + b2``: d out/d W1[j, i] =
    w2[j] (1 - a_j^2) x_i, d out/d b1[j] = w2[j] (1 - a_j^2), d out/d w2[j] = a_j, d out/d b2 = 1.
    """
    n_in = x.shape[1]
    _, _, w2, _ = unpack(theta, n_in, hidden)
    _, a = forward(theta, x, hidden)
    d = (1.0 - a * a) * w2
    dw1 = (d[:, :, None] * x[:, None, :]).reshape(x.shape[0], hidden * n_in)
    return np.hstack([dw1, d, a, np.ones((x.shape[0], 1))])


class FFNNNARX(DynamicModel):
    """NARX ``y(t) = f(y(t-1..na), u(t-nk..t-nk-nb+1))`` with a tansig-linear network.

    Defaults are the thesis's 8-10-1 model (``na = nb = 4``, ten hidden units, §8.2.5.2.1).
    ``focus="simulation"`` (default) trains each restart on the free-run error
    (:func:`baselines.simulation_fit.fit_for_simulation`, ``max_iter`` LM evaluations per stage)
    from a short one-step fit (at most ``WARM_START_NFEV`` evaluations), and keeps the restart
    with the lowest free-run error; ``focus="prediction"`` is the thesis's one-step fit, with
    ``max_nfev`` LM evaluations per restart (500 by default: on the rig's PRBS record the
    training error is flat after ~100). ``train_mse_scaled_`` is the kept restart's training
    cost: free-run MSE / var(y) under simulation focus, one-step MSE in standardised units
    under prediction focus.
    """

    _fitted_attribute = "theta_"

    def __init__(
        self,
        *,
        na: int = 4,
        nb: int = 4,
        nk: int = 1,
        hidden: int = 10,
        n_restarts: int = 3,
        max_nfev: int = 500,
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

    # -- fitting ---------------------------------------------------------------------------
    def fit(self, u: np.ndarray, y: np.ndarray) -> FFNNNARX:
        hidden = check_int("hidden", self.hidden)
        n_restarts = check_int("n_restarts", self.n_restarts)
        max_nfev = check_int("max_nfev", self.max_nfev)
        check_focus(self.focus)
        lags, u, y = self._fit_lags(u, y)
        phi, target = regressors(u, y, lags)
        n_params = hidden * (lags.n_regressors + 2) + 1
        if target.size < n_params:
            raise DataError(
                f"{target.size} training rows are fewer than the {n_params} network weights "
                f"(hidden={hidden}); use a longer record or fewer hidden units"
            )
        self.x_scaler_ = Standardiser.fit(phi)
        self.y_scaler_ = Standardiser.fit(target[:, None])
        xs = self.x_scaler_.transform(phi)
        ys = self.y_scaler_.transform(target[:, None]).ravel()

        self._set_record_state(lags, y)
        simulation = self.focus == "simulation"
        nfev = min(WARM_START_NFEV, max_nfev) if simulation else max_nfev
        rng = np.random.default_rng(self.random_state)
        best, costs = None, []
        for _ in range(n_restarts):
            w1, b1 = nguyen_widrow(rng, lags.n_regressors, hidden)
            w2 = rng.uniform(-0.5, 0.5, size=hidden)
            theta0 = np.concatenate([w1.ravel(), b1, w2, [0.0]])
            with np.errstate(over="ignore", invalid="ignore"):
                res = levenberg_marquardt(
                    lambda th: forward(th, xs, hidden)[0] - ys,
                    lambda th: jacobian(th, xs, hidden),
                    theta0,
                    max_nfev=nfev,
                )
            theta = res.x.copy()
            cost = float(np.mean(res.fun**2)) if np.all(np.isfinite(res.x)) else np.nan
            if simulation and np.isfinite(cost):
                theta, cost = fit_for_simulation(self._jacobian_map, theta, u, y, lags,
                                                 max_nfev=check_int("max_iter", self.max_iter))
            costs.append(cost)
            if np.isfinite(cost) and (best is None or cost < best[0]):
                best = (cost, theta, int(res.nfev))
        if best is None:
            raise ModelError("FFNN training gave no finite solution in any restart")
        self.theta_ = best[1]
        self.train_mse_scaled_ = best[0]
        self.nfev_ = best[2]
        self.restart_mse_scaled_ = costs
        return self

    # -- prediction (the modes: DynamicModel) -------------------------------------------
    def _f(self, phi: np.ndarray) -> np.ndarray:
        out, _ = forward(self.theta_, self.x_scaler_.transform(phi), int(self.hidden))
        return self.y_scaler_.inverse(out[:, None]).ravel()

    def _jacobian_map(self, theta: np.ndarray, phi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y(t), dy/dtheta and dy/d(y lags) on raw regressor rows (the simulation fit's map)."""
        h, na = int(self.hidden), self.lags_.na
        x = self.x_scaler_.transform(phi)
        out, a = forward(theta, x, h)
        ysc = float(self.y_scaler_.scale[0])
        w1, _, w2, _ = unpack(theta, x.shape[1], h)
        dy = ((1.0 - a * a) * w2) @ w1[:, :na] / self.x_scaler_.scale[:na] * ysc
        return out * ysc + float(self.y_scaler_.mean[0]), jacobian(theta, x, h) * ysc, dy

    @classmethod
    def default_grid(cls) -> list[dict[str, Any]]:
        """Table 8.11: nu = ny in {2, 3, 4} x hidden units 7-10."""
        return thesis_grid()

    # -- export ----------------------------------------------------------------------------
    def parameters_dict(self) -> dict[str, Any]:
        """JSON-able learned parameters (weights in standardised units, plus the scalers)."""
        self._check_fitted()
        w1, b1, w2, b2 = unpack(self.theta_, self.lags_.n_regressors, int(self.hidden))
        return {
            "model": "FFNNNARX",
            "structure": f"{self.lags_.n_regressors}-{self.hidden}-1 tansig/linear",
            **network_header(self),
            "W1": w1.tolist(), "b1": b1.tolist(), "w2": w2.tolist(), "b2": b2,
            "focus": self.focus, "nfev": self.nfev_,
        }

    @classmethod
    def from_parameters_dict(cls, params: dict[str, Any]) -> FFNNNARX:
        """Rebuild a fitted model from :meth:`parameters_dict` output (e.g. parameters.json)."""
        try:
            model = restore_network(cls, params)
            model.theta_ = np.concatenate([np.asarray(params["W1"], float).ravel(),
                                           np.asarray(params["b1"], float),
                                           np.asarray(params["w2"], float), [float(params["b2"])]])
            model.nfev_ = params.get("nfev")
        except (KeyError, TypeError, ValueError) as exc:
            raise GepwbError(f"bad FFNN parameters: {exc!r}") from None
        if model.theta_.size != model.hidden * (model.lags_.n_regressors + 2) + 1:
            raise GepwbError("bad FFNN parameters: weight shapes do not match na, nb, hidden")
        return model


def _orders(value: Any) -> int | tuple[int, ...]:
    return int(value) if np.ndim(value) == 0 else tuple(int(v) for v in value)


def network_header(model: Any) -> dict[str, Any]:
    """The parameters.json entries every standardised network shares (FFNN, Elman): orders,
    hidden size, regressor names, the scalers, training costs and the divergence bound."""
    lags = model.lags_
    return {
        "na": lags.na, "nb": lags.nb, "nk": lags.nk, "n_inputs": lags.n_inputs,
        "hidden": int(model.hidden), "regressors": lags.names(),
        "x_mean": model.x_scaler_.mean.tolist(), "x_scale": model.x_scaler_.scale.tolist(),
        "y_mean": float(model.y_scaler_.mean[0]), "y_scale": float(model.y_scaler_.scale[0]),
        "train_mse_scaled": model.train_mse_scaled_,
        "restart_mse_scaled": model.restart_mse_scaled_,
        "divergence_bound": model.bound_,
    }


def restore_network(cls: type, params: dict[str, Any], **extra: Any) -> Any:
    """A model of ``cls`` with the :func:`network_header` entries of ``params`` restored (the
    caller adds the weights); KeyError, TypeError or ValueError on bad entries."""
    model = cls(na=int(params["na"]), nb=_orders(params["nb"]), nk=_orders(params["nk"]),
                hidden=int(params["hidden"]), **extra)
    model.lags_ = Lags(model.na, model.nb, model.nk, int(params.get("n_inputs", 1)))
    model.max_lag_ = model.lags_.max_lag
    model.x_scaler_ = Standardiser(np.asarray(params["x_mean"], float),
                                   np.asarray(params["x_scale"], float))
    model.y_scaler_ = Standardiser(np.asarray([params["y_mean"]], float),
                                   np.asarray([params["y_scale"]], float))
    model.bound_ = float(params["divergence_bound"])
    model.train_mse_scaled_ = params.get("train_mse_scaled")
    model.restart_mse_scaled_ = params.get("restart_mse_scaled", [])
    return model


#: The grid of Tables 8.11 and 8.12: nu = ny in {2, 3, 4}, hidden units 7-10.
THESIS_ORDERS = ((2, 2), (3, 3), (4, 4))
THESIS_HIDDEN = (7, 8, 9, 10)


def thesis_grid() -> list[dict[str, int]]:
    """The (na, nb) x hidden grid of Tables 8.11 and 8.12, one dict of overrides per model."""
    return [{"na": na, "nb": nb, "hidden": h} for na, nb in THESIS_ORDERS for h in THESIS_HIDDEN]
