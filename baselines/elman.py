"""Elman recurrent neural NARX model (thesis §5.5.3.1, §8.2.5.2.3, Fig. 8.31, Table 8.12).

The network of Eqs. 5.10-5.14 / 8.34-8.36 with the thesis's 8-10-1 choice: the input layer
takes the lagged regressors ``x(t) = [y(t-1..na), u(t-nk..t-nk-nb+1)]``, the hidden layer is
tansig with a context layer that holds the previous hidden state (Eq. 5.11, zero at the start,
Eq. 5.12), and the output is linear ("purelin", §8.2.5.2.3)::

    h(t) = tanh(W1 x(t) + W3 h(t-1) + b1),    y(t) = w2 . h(t) + b2

Training (torch, CPU, float64, one thread) minimises the one-step error (Eq. 5.16) over the
whole teacher-forced training sequence: the y lags are the *measured* outputs and the context
runs through the record, with full back-propagation through time. The thesis used Matlab's LM;
here the optimiser is L-BFGS with a strong-Wolfe line search (default; ``max_iter`` = its
iterations) or Adam (``optimizer="adam"``, ``max_iter`` = full-sequence steps, ``lr`` 0.01 by
default). Weights start from a Nguyen-Widrow draw of ``numpy.random.default_rng(random_state)``;
torch's own RNG is seeded from ``random_state`` inside a forked RNG state, so the global RNG is
left untouched and the same ``random_state`` gives the same model.

One-step prediction runs the recurrence over the measured regressors; free-run simulation feeds
back the model's own outputs into the y lags while carrying the context; the k-step prediction
y(t | t-k) starts from the context of the one-step run at t-k and runs k steps on its own outputs.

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

from baselines.common import check_int
from baselines.ffnn import (
    Standardiser,
    network_header,
    nguyen_widrow,
    restore_network,
    thesis_grid,
)
from gepwb.data import DataError
from gepwb.dynamic import input_regressors, regressors
from gepwb.dynamic_model import DynamicModel
from gepwb.errors import GepwbError, ModelError, check_choice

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
    max_iter: int, lr: float, warmup: int,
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
        opt = torch.optim.LBFGS(net.parameters(), lr=lr, max_iter=max_iter,
                                max_eval=int(max_iter * 1.25) + 1, tolerance_grad=1e-10,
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
        for _ in range(max_iter):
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


class ElmanNARX(DynamicModel):
    """Elman network on NARX regressors; defaults are the thesis's 8-10-1 (Table 8.12)."""

    _fitted_attribute = "weights_"

    def __init__(
        self,
        *,
        na: int = 4,
        nb: int = 4,
        nk: int = 1,
        hidden: int = 10,
        max_iter: int = 200,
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
        self.max_iter = max_iter
        self.lr = lr
        self.optimizer = optimizer
        self.context_init = context_init
        self.n_restarts = n_restarts
        self.random_state = random_state

    # -- fitting ---------------------------------------------------------------------------
    def fit(self, u: np.ndarray, y: np.ndarray) -> ElmanNARX:
        hidden = check_int("hidden", self.hidden)
        max_iter = check_int("max_iter", self.max_iter)
        n_restarts = check_int("n_restarts", self.n_restarts)
        check_choice("optimizer", self.optimizer, OPTIMIZERS)
        check_choice("context_init", self.context_init, CONTEXT_INITS)
        lr = self.lr if self.lr is not None else (1.0 if self.optimizer == "lbfgs" else 0.01)
        if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
            raise GepwbError(f"lr must be a positive number, got {self.lr!r}")
        lags, u, y = self._fit_lags(u, y)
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
                                                max_iter=max_iter, lr=float(lr),
                                                warmup=self._warmup())
                    losses.append(loss)
                    if math.isfinite(loss) and (best is None or loss < best[0]):
                        best = (loss, weights)
        finally:
            torch.set_num_threads(threads)
        if best is None:
            raise ModelError("Elman training gave no finite solution in any restart")
        self._set_record_state(lags, y)
        self.weights_ = best[1]
        self.train_mse_scaled_ = best[0]
        self.restart_mse_scaled_ = losses
        return self

    # -- prediction ------------------------------------------------------------------------
    def _warmup(self) -> int:
        return CONTEXT_WARMUP if self.context_init == "steady" else 0

    def _cell(self, row: np.ndarray, h: np.ndarray, first: bool) -> tuple[float, np.ndarray]:
        """One step of Eq. 5.13: y(t) and the new context from a regressor row and the old one
        (the first step of a run first settles a "steady" context)."""
        w = self.weights_
        drive = w["W1"] @ ((row - self.x_scaler_.mean) / self.x_scaler_.scale) + w["b1"]
        for _ in range(self._warmup() if first else 0):
            h = np.tanh(drive + w["W3"] @ h)
        h = np.tanh(drive + w["W3"] @ h)
        out = float(w["w2"] @ h + w["b2"]) * float(self.y_scaler_.scale[0])
        return out + float(self.y_scaler_.mean[0]), h

    def _stepper(self):
        """A stateful f(row) -> y(t) carrying the context (zero, then warmed up if steady)."""
        state = {"h": np.zeros(int(self.hidden)), "first": True}

        def step(row: np.ndarray) -> float:
            out, state["h"] = self._cell(row, state["h"], state["first"])
            state["first"] = False
            return out

        return step

    def _one_step(self, U: np.ndarray, y: np.ndarray) -> np.ndarray:
        """One-step-ahead: the recurrence runs over the *measured* regressors."""
        phi, _ = regressors(U, y, self.lags_)
        step = self._stepper()
        out = y.astype(float).copy()
        out[self.max_lag_:] = [step(row) for row in phi]
        return out

    def _k_step(self, U: np.ndarray, y: np.ndarray, k: int) -> np.ndarray:
        """y(t | t-k): the one-step run's context after sample t-k, then k steps on the
        model's own outputs (from the start of the record when t-k < max_lag_)."""
        m, na = self.max_lag_, self.lags_.na
        phi, _ = regressors(U, y, self.lags_)
        u_part = input_regressors(U, self.lags_)
        contexts, h = [], np.zeros(int(self.hidden))
        for i, row in enumerate(phi):
            _, h = self._cell(row, h, i == 0)
            contexts.append(h)
        out = y.astype(float).copy()
        for t in range(m, y.size):
            s = max(t - k + 1, m)
            h = contexts[s - 1 - m] if s > m else np.zeros(int(self.hidden))
            hist = y[:t].astype(float).copy()
            for j in range(s, t + 1):
                row = np.concatenate([hist[j - 1::-1][:na], u_part[j - m]])
                v, h = self._cell(row, h, j == m)
                if j < t:
                    hist[j] = v
            out[t] = v
        return out

    @classmethod
    def default_grid(cls) -> list[dict[str, Any]]:
        """Table 8.12: nu = ny in {2, 3, 4} x hidden units 7-10."""
        return thesis_grid()

    # -- export ----------------------------------------------------------------------------
    def parameters_dict(self) -> dict[str, Any]:
        """JSON-able weights (standardised units) and scalers; W3 is the context matrix."""
        self._check_fitted()
        w = self.weights_
        return {
            "model": "ElmanNARX",
            "structure": f"{self.lags_.n_regressors}-{self.hidden}-1 tansig (context)/linear",
            **network_header(self),
            "W1": w["W1"].tolist(),
            "W3": w["W3"].tolist(),
            "b1": w["b1"].tolist(),
            "w2": w["w2"].tolist(),
            "b2": float(w["b2"]),
            "optimizer": self.optimizer,
            "context_init": self.context_init,
            "context_warmup": self._warmup(),
            "max_iter": int(self.max_iter),
        }

    @classmethod
    def from_parameters_dict(cls, params: dict[str, Any]) -> ElmanNARX:
        """Rebuild a fitted model from :meth:`parameters_dict` output (e.g. parameters.json)."""
        try:
            model = restore_network(cls, params,
                                    context_init=str(params.get("context_init", "steady")))
            if model.context_init not in CONTEXT_INITS:
                raise ValueError(f"context_init {model.context_init!r}")
            model.weights_ = {k: np.asarray(params[k], float) for k in ("W1", "W3", "b1", "w2")}
            model.weights_["b2"] = float(params["b2"])
        except (KeyError, TypeError, ValueError) as exc:
            raise GepwbError(f"bad Elman parameters: {exc!r}") from None
        h, n = model.hidden, model.lags_.n_regressors
        w = model.weights_
        if (w["W1"].shape != (h, n) or w["W3"].shape != (h, h) or w["b1"].shape != (h,)
                or w["w2"].shape != (h,)):
            raise GepwbError("bad Elman parameters: weight shapes do not match na, nb, hidden")
        return model
