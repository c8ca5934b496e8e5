"""Elman recurrent neural NARX model (thesis §5.5.3.1, §8.2.5.2.3, Fig. 8.31, Table 8.12).

The network of Eqs. 5.10-5.14 / 8.34-8.36 with the thesis's 8-10-1 choice: the input layer
takes the lagged regressors ``x(t) = [y(t-1..na), u(t-nk..t-nk-nb+1)]``, the hidden layer is
tansig with a context layer that holds the previous hidden state (Eq. 5.11, zero at the start,
Eq. 5.12), and the output is linear ("purelin", §8.2.5.2.3)::

    h(t) = tanh(W1 x(t) + W3 h(t-1) + b1),    y(t) = w2 . h(t) + b2

Training (torch, CPU, float64, one thread) minimises the one-step error (Eq. 5.16) over the
whole teacher-forced training sequence: the y lags are the *measured* outputs and the context
runs through the record, with full back-propagation through time. The thesis used Matlab's LM;
here the optimiser is L-BFGS with a strong-Wolfe line search (default; ``epochs`` = its
iterations) or Adam (``optimizer="adam"``, ``epochs`` = full-sequence steps, ``lr`` 0.01 by
default). Weights start from a Nguyen-Widrow draw of ``numpy.random.default_rng(random_state)``;
torch's own RNG is seeded from ``random_state`` inside a forked RNG state, so the global RNG is
left untouched and the same ``random_state`` gives the same model.

One-step prediction runs the recurrence over the measured regressors; free-run simulation feeds
back the model's own outputs into the y lags while carrying the context.

Initial context: Eq. 5.12 starts it at zero (``context_init="zero"``). With a zero start a network
that leans on its context makes a large error at the first sample of every new record, so the
default ``context_init="steady"`` first settles the context on the first regressor row
(``CONTEXT_WARMUP`` repetitions, i.e. the fixed point of Eq. 5.13 for a constant input), in
training and prediction alike.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from baselines.common import FittedMixin, check_int, finite_input, sweep_rows
from baselines.ffnn import THESIS_HIDDEN, THESIS_ORDERS, Standardiser, nguyen_widrow
from baselines.lagged import Lags, check_record, divergence_bound, free_run, regressors
from gepwb.data import DataError
from gepwb.errors import GepwbError, ModelError
from gepwb.params import ParamsMixin

OPTIMIZERS = ("lbfgs", "adam")
CONTEXT_INITS = ("steady", "zero")
#: Repetitions of the first regressor row that settle the "steady" initial context.
CONTEXT_WARMUP = 50


class _ElmanNet(torch.nn.Module):
    """tanh Elman layer (torch.nn.RNN, whose recurrence is exactly Eq. 5.13) + linear output."""

    def __init__(self, n_in: int, hidden: int) -> None:
        super().__init__()
        self.rnn = torch.nn.RNN(n_in, hidden, nonlinearity="tanh", batch_first=True,
                                dtype=torch.float64)
        self.out = torch.nn.Linear(hidden, 1, dtype=torch.float64)

    def forward(self, x: torch.Tensor, warmup: int = 0) -> torch.Tensor:
        """Outputs for x (1, N, n); ``warmup`` copies of x[0] first settle the context."""
        if warmup:
            x = torch.cat([x[:, :1, :].expand(1, warmup, x.shape[2]), x], dim=1)
        h, _ = self.rnn(x)  # context starts at 0, Eq. 5.12
        return self.out(h[:, warmup:, :]).squeeze(-1)


def _train_once(
    x: np.ndarray, ys: np.ndarray, hidden: int, rng: np.random.Generator, *, optimizer: str,
    epochs: int, lr: float, warmup: int,
) -> tuple[float, dict[str, np.ndarray]]:
    """One training run from a fresh draw; returns (final MSE, numpy weights)."""
    n_in = x.shape[1]
    w1, b1 = nguyen_widrow(rng, n_in, hidden)
    w3 = rng.uniform(-0.5, 0.5, size=(hidden, hidden)) / hidden
    w2 = rng.uniform(-0.5, 0.5, size=hidden)
    net = _ElmanNet(n_in, hidden)
    with torch.no_grad():
        net.rnn.weight_ih_l0.copy_(torch.from_numpy(w1))
        net.rnn.weight_hh_l0.copy_(torch.from_numpy(w3))
        net.rnn.bias_ih_l0.copy_(torch.from_numpy(b1))
        net.rnn.bias_hh_l0.zero_()
        net.out.weight.copy_(torch.from_numpy(w2[None, :]))
        net.out.bias.zero_()
    xt = torch.from_numpy(np.ascontiguousarray(x))[None, :, :]
    yt = torch.from_numpy(np.ascontiguousarray(ys))[None, :]

    def loss_fn() -> torch.Tensor:
        return torch.mean((net(xt, warmup) - yt) ** 2)

    if optimizer == "lbfgs":
        opt = torch.optim.LBFGS(net.parameters(), lr=lr, max_iter=epochs,
                                max_eval=int(epochs * 1.25) + 1, tolerance_grad=1e-10,
                                tolerance_change=1e-14, history_size=20,
                                line_search_fn="strong_wolfe")

        def closure() -> torch.Tensor:
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            return loss

        opt.step(closure)
    else:
        opt = torch.optim.Adam(net.parameters(), lr=lr)
        for _ in range(epochs):
            opt.zero_grad()
            loss = loss_fn()
            if not torch.isfinite(loss):
                break
            loss.backward()
            opt.step()
    with torch.no_grad():
        final = float(loss_fn())
        weights = {
            "W1": net.rnn.weight_ih_l0.numpy().copy(),
            "W3": net.rnn.weight_hh_l0.numpy().copy(),
            "b1": (net.rnn.bias_ih_l0 + net.rnn.bias_hh_l0).numpy().copy(),
            "w2": net.out.weight.numpy()[0].copy(),
            "b2": float(net.out.bias[0]),
        }
    finite = math.isfinite(final) and all(np.all(np.isfinite(v)) for v in weights.values())
    return (final if finite else math.nan), weights


class ElmanNARX(FittedMixin, ParamsMixin):
    """Elman network on NARX regressors; defaults are the thesis's 8-10-1 (Table 8.12)."""

    _fitted_attribute = "weights_"

    def __init__(
        self,
        *,
        na: int = 4,
        nb: int = 4,
        nk: int = 1,
        hidden: int = 10,
        epochs: int = 200,
        lr: float | None = None,
        optimizer: str = "lbfgs",
        context_init: str = "steady",
        n_restarts: int = 1,
        random_state: int = 0,
    ) -> None:
        self.na = na
        self.nb = nb
        self.nk = nk
        self.hidden = hidden
        self.epochs = epochs
        self.lr = lr
        self.optimizer = optimizer
        self.context_init = context_init
        self.n_restarts = n_restarts
        self.random_state = random_state

    # -- fitting ---------------------------------------------------------------------------
    def fit(self, u: np.ndarray, y: np.ndarray) -> ElmanNARX:
        hidden = check_int("hidden", self.hidden)
        epochs = check_int("epochs", self.epochs)
        n_restarts = check_int("n_restarts", self.n_restarts)
        if self.optimizer not in OPTIMIZERS:
            raise GepwbError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, "
                             f"got {self.optimizer!r}")
        if self.context_init not in CONTEXT_INITS:
            raise GepwbError(f"context_init must be one of {', '.join(CONTEXT_INITS)}, "
                             f"got {self.context_init!r}")
        lr = self.lr if self.lr is not None else (1.0 if self.optimizer == "lbfgs" else 0.01)
        if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
            raise GepwbError(f"lr must be a positive number, got {self.lr!r}")
        lags = Lags(int(self.na), int(self.nb), int(self.nk))
        u, y = check_record(u, y, lags)
        phi, target = regressors(u, y, lags)
        n_params = hidden * (lags.n_regressors + hidden + 2) + 1
        if target.size < n_params:
            raise DataError(f"{target.size} training rows are fewer than the {n_params} "
                            f"network weights (hidden={hidden})")
        self.x_scaler_ = Standardiser.fit(phi)
        self.y_scaler_ = Standardiser.fit(target[:, None])
        xs = self.x_scaler_.transform(phi)
        ys = self.y_scaler_.transform(target[:, None]).ravel()

        rng = np.random.default_rng(self.random_state)
        threads = torch.get_num_threads()
        best, losses = None, []
        try:
            torch.set_num_threads(1)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(self.random_state))
                for _ in range(n_restarts):
                    loss, weights = _train_once(xs, ys, hidden, rng, optimizer=self.optimizer,
                                                epochs=epochs, lr=float(lr),
                                                warmup=self._warmup())
                    losses.append(loss)
                    if math.isfinite(loss) and (best is None or loss < best[0]):
                        best = (loss, weights)
        finally:
            torch.set_num_threads(threads)
        if best is None:
            raise ModelError("Elman training gave no finite solution in any restart")
        self.lags_ = lags
        self.max_lag_ = lags.max_lag
        self.weights_ = best[1]
        self.train_mse_scaled_ = best[0]
        self.restart_mse_scaled_ = losses
        self.bound_ = divergence_bound(y)
        return self

    # -- prediction ------------------------------------------------------------------------
    def _warmup(self) -> int:
        return CONTEXT_WARMUP if self.context_init == "steady" else 0

    def _step_fn(self):
        """A stateful f(row) -> y(t) carrying the context h (zero, then warmed up if steady)."""
        w = self.weights_
        h = np.zeros(int(self.hidden))
        xm, xsc = self.x_scaler_.mean, self.x_scaler_.scale
        ym, ysc = float(self.y_scaler_.mean[0]), float(self.y_scaler_.scale[0])
        first = True

        def step(row: np.ndarray) -> float:
            nonlocal h, first
            drive = w["W1"] @ ((row - xm) / xsc) + w["b1"]
            for _ in range(self._warmup() if first else 0):
                h = np.tanh(drive + w["W3"] @ h)
            first = False
            h = np.tanh(drive + w["W3"] @ h)
            return float(w["w2"] @ h + w["b2"]) * ysc + ym

        return step

    def predict(self, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step-ahead: the recurrence runs over the *measured* regressors."""
        self._check_fitted()
        u, y = check_record(u, y, self.lags_)
        phi, _ = regressors(u, y, self.lags_)
        step = self._step_fn()
        out = y.astype(float).copy()
        out[self.max_lag_:] = [step(row) for row in phi]
        return out

    def simulate(self, u: np.ndarray, y_init: np.ndarray) -> np.ndarray:
        """Free run: own outputs fed back into the y lags, context carried; NaN after divergence.

        Sets ``diverged_`` to whether |y| left ``bound_`` (1e3 x the training record's scale).
        """
        self._check_fitted()
        u = finite_input(u, self.lags_)
        ys, self.diverged_ = free_run(self._step_fn(), u, y_init, self.lags_, bound=self.bound_)
        return ys

    # -- export ----------------------------------------------------------------------------
    def parameters_dict(self) -> dict[str, Any]:
        """JSON-able weights (standardised units) and scalers; W3 is the context matrix."""
        self._check_fitted()
        w = self.weights_
        return {
            "model": "ElmanNARX",
            "structure": f"{self.lags_.n_regressors}-{self.hidden}-1 tansig (context)/linear",
            "na": self.lags_.na,
            "nb": self.lags_.nb,
            "nk": self.lags_.nk,
            "hidden": int(self.hidden),
            "regressors": self.lags_.names(),
            "x_mean": self.x_scaler_.mean.tolist(),
            "x_scale": self.x_scaler_.scale.tolist(),
            "y_mean": float(self.y_scaler_.mean[0]),
            "y_scale": float(self.y_scaler_.scale[0]),
            "W1": w["W1"].tolist(),
            "W3": w["W3"].tolist(),
            "b1": w["b1"].tolist(),
            "w2": w["w2"].tolist(),
            "b2": float(w["b2"]),
            "optimizer": self.optimizer,
            "context_init": self.context_init,
            "context_warmup": self._warmup(),
            "epochs": int(self.epochs),
            "train_mse_scaled": self.train_mse_scaled_,
            "restart_mse_scaled": self.restart_mse_scaled_,
            "divergence_bound": self.bound_,
        }

    @classmethod
    def from_parameters_dict(cls, params: dict[str, Any]) -> ElmanNARX:
        """Rebuild a fitted model from :meth:`parameters_dict` output (e.g. parameters.json)."""
        try:
            model = cls(na=int(params["na"]), nb=int(params["nb"]), nk=int(params["nk"]),
                        hidden=int(params["hidden"]),
                        context_init=str(params.get("context_init", "steady")))
            if model.context_init not in CONTEXT_INITS:
                raise ValueError(f"context_init {model.context_init!r}")
            model.lags_ = Lags(model.na, model.nb, model.nk)
            model.max_lag_ = model.lags_.max_lag
            model.x_scaler_ = Standardiser(np.asarray(params["x_mean"], float),
                                           np.asarray(params["x_scale"], float))
            model.y_scaler_ = Standardiser(np.asarray([params["y_mean"]], float),
                                           np.asarray([params["y_scale"]], float))
            model.weights_ = {k: np.asarray(params[k], float) for k in ("W1", "W3", "b1", "w2")}
            model.weights_["b2"] = float(params["b2"])
            model.bound_ = float(params["divergence_bound"])
            model.train_mse_scaled_ = params.get("train_mse_scaled")
            model.restart_mse_scaled_ = params.get("restart_mse_scaled", [])
        except (KeyError, TypeError, ValueError) as exc:
            raise GepwbError(f"bad Elman parameters: {exc!r}") from None
        h, n = model.hidden, model.lags_.n_regressors
        w = model.weights_
        if (w["W1"].shape != (h, n) or w["W3"].shape != (h, h) or w["b1"].shape != (h,)
                or w["w2"].shape != (h,)):
            raise GepwbError("bad Elman parameters: weight shapes do not match na, nb, hidden")
        return model


def sweep(
    u_train: np.ndarray,
    y_train: np.ndarray,
    u_val: np.ndarray | None = None,
    y_val: np.ndarray | None = None,
    *,
    orders=THESIS_ORDERS,
    hidden=THESIS_HIDDEN,
    nk: int = 1,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """Table 8.12: Elman one-step and free-run R/MSE/MAPE over (na, nb) x hidden sizes."""
    val = None if u_val is None else (u_val, y_val)
    return sweep_rows(
        lambda na, nb, h: ElmanNARX(na=na, nb=nb, nk=nk, hidden=h, **kwargs),
        (u_train, y_train), val, orders=orders, hidden=hidden,
    )
