"""Floor 2: the steady-state ANN of thesis §8.2.1 (a 3-h-1 logsig network trained by LM).

The network (Eqs. 5.3 and 5.5 with one hidden layer, logsig units of Table 5.1 in the hidden
and the output layer) maps normalised inputs to a normalised output::

    h = logsig(W1 @ x_n + b1),   y_n = logsig(W2 @ h + b2)

It is trained by Levenberg-Marquardt (Eq. 5.31), here :func:`gepwb.levmar.levenberg_marquardt`
(Marquardt's scaling; it repeats to the bit in any process, which scipy's MINPACK does not) fed an
exact analytic Jacobian (Eq. 5.25), from several random starts; the start with the lowest training
cost is kept.

Normalisation (Table 8.1, "a simple normalization method"): every variable is divided by a
normalisation value. The thesis's input values are the ranges' maxima (SA 10, TP 100,
N 3500); its BSFC value is the maximum rounded up (458.49 -> 500), which keeps the target
inside the open range (0, 1) of the logsig output unit. ``normalisation="thesis"`` therefore
divides inputs by max |x| and the output by max |y| rounded up to its leading digit
(92.8 -> 100). The printed torque value 30 cannot be right: 40.7-92.8 Nm / 30 lies outside
(0, 1), out of reach of a logsig output (see :mod:`baselines.ann_export`). ``scales`` overrides
the rule with explicit values (e.g. Table 8.1's). ``normalisation="minmax"`` maps each input's
training range to [0, 1] and the output's to [0.1, 0.9].

With 63 training rows a 3-13-1 network has 66 weights, more than residuals, which leaves the
weights undetermined (and is refused); a small weight decay (``weight_decay`` * sum w^2, as
extra residuals) makes the problem well posed in that case and in general keeps the weights
modest.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np

from gepwb.errors import GepwbError, ModelError, check_choice, check_is_fitted
from gepwb.levmar import levenberg_marquardt
from gepwb.metrics import r, r2
from gepwb.params import ParamsMixin
from gepwb.portable import expit, matmul

NORMALISATIONS = ("thesis", "minmax")
MINMAX_OUTPUT_RANGE = (0.1, 0.9)


def round_up_leading(value: float) -> float:
    """Round a positive value up at its leading digit: 458.49 -> 500, 92.8 -> 100, 10 -> 10."""
    if not value > 0 or not math.isfinite(value):
        raise GepwbError(f"cannot round up {value}: need a positive finite value")
    step = 10.0 ** math.floor(math.log10(value))
    up = math.ceil(value / step - 1e-12) * step
    return float(up)


def output_normalisation_value(ymax: float) -> float:
    """Table 8.1's rule for the output: max |y| rounded up at its leading digit, strictly above
    it so that the largest target stays below the logsig's supremum 1 (458.49 -> 500, 3 -> 4).
    """
    if not ymax > 0:
        return 1.0
    up = round_up_leading(ymax)
    if up <= ymax:
        up += 10.0 ** math.floor(math.log10(ymax))
    return up


class SteadyANN(ParamsMixin):
    """An n-h-1 logsig/logsig network (thesis §8.2.1) trained by Levenberg-Marquardt.

    Learned attributes: ``W1_`` (h, n), ``b1_`` (h,), ``W2_`` (h,), ``b2_`` (float); the
    scalers ``x_shift_``, ``x_scale_``, ``y_shift_``, ``y_scale_`` (x_n = (x - shift) / scale,
    y = shift + scale * y_n); ``hidden_`` (the size used), ``trial_scores_`` (hidden size ->
    mean validation R when ``hidden_trial`` is given), ``cost_`` (training cost, normalised),
    ``nfev_`` and ``restart_costs_``.
    """

    def __init__(
        self,
        *,
        hidden: int = 13,
        normalisation: str = "thesis",
        n_restarts: int = 5,
        max_nfev: int = 3000,
        hidden_trial: Iterable[int] | None = None,
        trial_folds: int = 3,
        weight_decay: float = 1e-6,
        scales: Sequence[float] | None = None,
        random_state: int = 0,
    ) -> None:
        self.hidden = hidden
        self.normalisation = normalisation
        self.n_restarts = n_restarts
        self.max_nfev = max_nfev
        self.hidden_trial = hidden_trial
        self.trial_folds = trial_folds
        self.weight_decay = weight_decay
        self.scales = scales
        self.random_state = random_state

    # ------------------------------------------------------------------ validation / scaling

    def _check_params(self) -> None:
        check_choice("normalisation", self.normalisation, NORMALISATIONS)
        if int(self.hidden) < 1:
            raise GepwbError(f"hidden must be a positive integer, got {self.hidden}")
        if int(self.n_restarts) < 1:
            raise GepwbError(f"n_restarts must be at least 1, got {self.n_restarts}")
        if int(self.max_nfev) < 1:
            raise GepwbError(f"max_nfev must be at least 1, got {self.max_nfev}")
        if not (self.weight_decay >= 0 and math.isfinite(self.weight_decay)):
            raise GepwbError(f"weight_decay must be >= 0, got {self.weight_decay}")

    @staticmethod
    def _check_xy(X: np.ndarray, y: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[:, None]
        if X.ndim != 2 or X.shape[1] < 1:
            raise GepwbError(f"X must be a 2-D array of features, got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise GepwbError("X holds NaN or inf")
        if y is None:
            return X, np.empty(0)
        y = np.asarray(y, dtype=float).ravel()
        if y.size != X.shape[0]:
            raise GepwbError(f"X has {X.shape[0]} rows but y has {y.size} values")
        if not np.all(np.isfinite(y)):
            raise GepwbError("y holds NaN or inf")
        if y.size < 3:
            raise GepwbError(f"too few rows to train a network: {y.size}")
        return X, y

    def _fit_scalers(self, X: np.ndarray, y: np.ndarray) -> None:
        n = X.shape[1]
        if self.scales is not None:
            s = np.asarray(self.scales, dtype=float).ravel()
            if s.size != n + 1 or not np.all(np.isfinite(s)) or np.any(s == 0):
                raise GepwbError(
                    f"scales needs {n + 1} finite non-zero values (inputs then output), got {s}"
                )
            self.x_shift_, self.x_scale_ = np.zeros(n), s[:n].copy()
            self.y_shift_, self.y_scale_ = 0.0, float(s[n])
        elif self.normalisation == "thesis":
            xmax = np.max(np.abs(X), axis=0)
            if np.any(xmax == 0):
                raise GepwbError("an input column is all zero; it cannot be normalised")
            self.x_shift_, self.x_scale_ = np.zeros(n), xmax
            ymax = float(np.max(np.abs(y)))
            self.y_shift_, self.y_scale_ = 0.0, output_normalisation_value(ymax)
        else:
            lo, hi = X.min(axis=0), X.max(axis=0)
            span = np.where(hi > lo, hi - lo, 1.0)
            self.x_shift_, self.x_scale_ = lo, span
            a, b = MINMAX_OUTPUT_RANGE
            ylo, yhi = float(y.min()), float(y.max())
            yspan = (yhi - ylo) or 1.0
            self.y_scale_ = yspan / (b - a)
            self.y_shift_ = ylo - a * self.y_scale_
        t = (y - self.y_shift_) / self.y_scale_
        if np.any(t <= 0) or np.any(t >= 1):
            raise ModelError(
                f"normalised target spans {t.min():.4g}..{t.max():.4g}, outside (0, 1) that a "
                f"logsig output unit can reach (output normalisation value {self.y_scale_:g})"
            )

    def _xn(self, X: np.ndarray) -> np.ndarray:
        return (X - self.x_shift_) / self.x_scale_

    # ------------------------------------------------------------------ network and Jacobian

    @staticmethod
    def n_weights(n_inputs: int, hidden: int) -> int:
        return hidden * (n_inputs + 2) + 1

    @staticmethod
    def unpack(w: np.ndarray, n_inputs: int, hidden: int):
        """Parameter vector -> (W1 (h, n), b1 (h,), W2 (h,), b2)."""
        k = hidden * n_inputs
        W1 = w[:k].reshape(hidden, n_inputs)
        b1 = w[k : k + hidden]
        W2 = w[k + hidden : k + 2 * hidden]
        return W1, b1, W2, w[-1]

    @staticmethod
    def forward(w: np.ndarray, Xn: np.ndarray, hidden: int) -> tuple[np.ndarray, np.ndarray]:
        """Hidden activations H (m, h) and normalised outputs o (m,): products and logsig of
        :mod:`gepwb.portable` (the same bits on every CPU; BLAS's and libm's are not)."""
        W1, b1, W2, b2 = SteadyANN.unpack(w, Xn.shape[1], hidden)
        H = expit(matmul(Xn, W1.T) + b1)
        return H, expit(matmul(H, W2) + b2)

    @staticmethod
    def residuals(w: np.ndarray, Xn: np.ndarray, t: np.ndarray, hidden: int, decay: float):
        """Output errors o - t, followed by sqrt(decay) * w when decay > 0."""
        _, o = SteadyANN.forward(w, Xn, hidden)
        e = o - t
        return np.concatenate([e, math.sqrt(decay) * w]) if decay > 0 else e

    @staticmethod
    def jacobian(w: np.ndarray, Xn: np.ndarray, t: np.ndarray, hidden: int, decay: float):
        """Exact d(residuals)/dw (Eq. 5.25), by the chain rule through both logsig layers."""
        m, n = Xn.shape
        _, _, W2, _ = SteadyANN.unpack(w, n, hidden)
        H, o = SteadyANN.forward(w, Xn, hidden)
        do = o * (1.0 - o)  # d o / d z2
        dz1 = do[:, None] * W2[None, :] * H * (1.0 - H)  # d o / d z1_j, (m, h)
        J = np.empty((m, w.size))
        k = hidden * n
        J[:, :k] = (dz1[:, :, None] * Xn[:, None, :]).reshape(m, k)
        J[:, k : k + hidden] = dz1
        J[:, k + hidden : k + 2 * hidden] = do[:, None] * H
        J[:, -1] = do
        if decay > 0:
            J = np.vstack([J, math.sqrt(decay) * np.eye(w.size)])
        return J

    def _initial_weights(self, rng: np.random.Generator, n: int, hidden: int) -> np.ndarray:
        """Random start: hidden units spread over the unit input box (Nguyen-Widrow-like)."""
        W1 = rng.uniform(-1.0, 1.0, (hidden, n))
        W1 *= 0.7 * hidden ** (1.0 / n) / np.linalg.norm(W1, axis=1, keepdims=True) * 2.0
        centres = rng.uniform(0.0, 1.0, (hidden, n))
        b1 = -np.sum(W1 * centres, axis=1)
        W2 = rng.uniform(-0.5, 0.5, hidden)
        b2 = rng.uniform(-0.5, 0.5)
        return np.concatenate([W1.ravel(), b1, W2, [b2]])

    def _train(self, Xn: np.ndarray, t: np.ndarray, hidden: int, rng: np.random.Generator):
        n = Xn.shape[1]
        p = self.n_weights(n, hidden)
        decay = float(self.weight_decay)
        if decay == 0 and t.size < p:
            raise ModelError(
                f"{t.size} training rows for {p} weights: Levenberg-Marquardt needs at least as "
                "many residuals as weights; use a positive weight_decay or fewer units"
            )
        best, costs = None, []
        args = (Xn, t, hidden, decay)
        for _ in range(int(self.n_restarts)):
            w0 = self._initial_weights(rng, n, hidden)
            with np.errstate(over="ignore"):
                res = levenberg_marquardt(
                    lambda w: self.residuals(w, *args),
                    lambda w: self.jacobian(w, *args),
                    w0,
                    max_nfev=int(self.max_nfev),
                )
            cost = float(res.cost) if np.all(np.isfinite(res.x)) else math.nan
            costs.append(cost)
            if math.isfinite(cost) and (best is None or cost < best.cost):
                best = res
        if best is None:
            raise ModelError("every Levenberg-Marquardt restart ended with non-finite weights")
        return best, costs

    # ------------------------------------------------------------------ public API

    def _choose_hidden(self, Xn: np.ndarray, t: np.ndarray, y: np.ndarray) -> int:
        """Trial and error over hidden sizes (§8.2.1.2), judged by mean validation R."""
        sizes = sorted({int(h) for h in self.hidden_trial})
        if not sizes or sizes[0] < 1:
            raise GepwbError(f"hidden_trial needs positive sizes, got {sizes}")
        k = int(self.trial_folds)
        if k < 2 or k > t.size // 2:
            raise GepwbError(f"trial_folds must be in 2..{t.size // 2}, got {k}")
        rng = np.random.default_rng([int(self.random_state), 1])
        folds = np.array_split(rng.permutation(t.size), k)
        self.trial_scores_ = {}
        for h in sizes:
            rs = []
            for f in range(k):
                val = folds[f]
                tr = np.concatenate([folds[g] for g in range(k) if g != f])
                res, _ = self._train(
                    Xn[tr], t[tr], h, np.random.default_rng([self.random_state, h, f])
                )
                _, o = self.forward(res.x, Xn[val], h)
                rs.append(r(y[val], self.y_shift_ + self.y_scale_ * o))
            self.trial_scores_[h] = float(np.mean(rs)) if np.all(np.isfinite(rs)) else math.nan
        finite = {h: s for h, s in self.trial_scores_.items() if math.isfinite(s)}
        if not finite:
            raise ModelError("no hidden size in the trial gave a finite validation R")
        return max(finite, key=lambda h: (finite[h], -h))

    def fit(self, X: np.ndarray, y: np.ndarray) -> SteadyANN:
        self._check_params()
        X, y = self._check_xy(X, y)
        self.n_features_in_ = X.shape[1]
        self._fit_scalers(X, y)
        Xn = self._xn(X)
        t = (y - self.y_shift_) / self.y_scale_
        self.trial_scores_ = {}
        self.hidden_ = (
            self._choose_hidden(Xn, t, y) if self.hidden_trial is not None else int(self.hidden)
        )
        best, costs = self._train(Xn, t, self.hidden_, np.random.default_rng(self.random_state))
        self.W1_, self.b1_, self.W2_, b2 = (
            np.array(a) for a in self.unpack(best.x, self.n_features_in_, self.hidden_)
        )
        self.b2_ = float(b2)
        self.weights_ = best.x.copy()
        self.cost_ = float(best.cost)
        self.nfev_ = int(best.nfev)
        self.restart_costs_ = costs
        return self

    def _require_fitted(self) -> None:
        check_is_fitted(self, "weights_")

    def predict(self, X: np.ndarray) -> np.ndarray:
        self._require_fitted()
        X, _ = self._check_xy(X)
        if X.shape[1] != self.n_features_in_:
            raise GepwbError(f"X has {X.shape[1]} features, the network {self.n_features_in_}")
        _, o = self.forward(self.weights_, self._xn(X), self.hidden_)
        return self.y_shift_ + self.y_scale_ * o

    def score(self, X: np.ndarray, y: np.ndarray) -> float:
        """Coefficient of determination R^2 on (X, y)."""
        return r2(y, self.predict(X))

    def parameters_dict(self) -> dict:
        """JSON-able weights and scalers."""
        self._require_fitted()
        return {
            "architecture": f"{self.n_features_in_}-{self.hidden_}-1",
            "activation": "logsig (hidden and output)",
            "normalisation": "scales" if self.scales is not None else self.normalisation,
            "W1": self.W1_.tolist(),
            "b1": self.b1_.tolist(),
            "W2": self.W2_.tolist(),
            "b2": self.b2_,
            "x_shift": np.asarray(self.x_shift_).tolist(),
            "x_scale": np.asarray(self.x_scale_).tolist(),
            "y_shift": float(self.y_shift_),
            "y_scale": float(self.y_scale_),
            "training_cost": self.cost_,
            "restart_costs": self.restart_costs_,
            "trial_scores_R": {str(h): s for h, s in self.trial_scores_.items()},
        }
