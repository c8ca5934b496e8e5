"""RBF-network NARX with centres chosen by orthogonal least squares (thesis §5.5.2, §8.2.5.2.2).

The network (Eqs. 5.7-5.8, 8.30-8.32) maps the NARX regressors of Eq. 8.23,
``x(k) = [y(k-1) .. y(k-ny), u(k-nk) .. u(k-nk-nu+1)]`` (here ``na = ny``, ``nb = nu``), to

    y_hat(k) = w_0 + sum_j w_j exp(-||x_s(k) - C_j||^2 / lambda^2)

with Gaussian units (Eq. 5.7; Eq. 8.31 as printed lacks the minus sign). ``x_s`` is the
regressor standardised *inside the model*: ``x_s = (x - scaler_mean) / scaler_scale`` with the
training regressors' mean and standard deviation (stored, and reported by
:meth:`RBFNARX.parameters_dict`), so that outputs and inputs of different units weigh alike in
the distance. The thesis normalised the data to (0, 1) instead; any fixed affine scaling of the
regressors serves the same purpose.

Training (§8.2.5.2.2, two stages):

1. Centres: forward selection from the training regressors by orthogonal least squares (Chen,
   Cowan and Grant 1991, IEEE Trans. Neural Networks 2(2)): every candidate column is
   orthogonalised (modified Gram-Schmidt) against the bias and the centres already chosen, and
   the candidate with the largest error-reduction ratio ``[err] = (w.d)^2 / ((w.w)(d.d))`` is
   added; near-dependent candidates (orthogonal norm below ``DEPENDENCE_TOL`` of their own) are
   skipped, and selection stops at ``hidden`` centres or when the target is explained.
2. Width: one width for all units, ``lambda = width_factor x`` the mean centre spacing (the mean
   distance from each centre to its nearest other centre), "about twice the average space
   between the basis function centers" for the default 2.0. Since the spacing depends on the
   centres and the centres on the width, the two are iterated: start from the spacing of
   ``hidden`` random training regressors, select, move the width half-way (geometric mean)
   to ``width_factor x`` the new spacing, reselect, until the width is consistent within 5 %
   or after ``WIDTH_ITERATIONS`` passes; the most self-consistent pass is kept (its ratio
   width / spacing is reported as ``width_over_mean_spacing``).
3. Output weights and bias by linear least squares (Eq. 8.33).

Limits: forward OLS is greedy, so with wide, strongly overlapping units it may not recover a
sparse generating set; a pure Gaussian net has no linear term and tends to the bias far from
its centres, so with few units (the thesis's 10 in an 8-D regressor space) its free run can
drift on a record whose simulated regressors leave the training cloud.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.spatial.distance import cdist

from baselines.common import check_int
from gepwb.data import DataError
from gepwb.dynamic import regressors
from gepwb.dynamic_model import DynamicModel
from gepwb.errors import ModelError

#: At most this many training regressors are candidate centres (a random subset beyond it).
MAX_CANDIDATES = 2000
#: A candidate whose orthogonalised norm^2 is below this fraction of its own is "dependent".
DEPENDENCE_TOL = 1e-10
#: Width / centre-selection passes.
WIDTH_ITERATIONS = 6


def gaussian_design(x: np.ndarray, centres: np.ndarray, width: float) -> np.ndarray:
    """Hidden-layer outputs exp(-||x - C_j||^2 / width^2), Eq. 5.7."""
    return np.exp(-cdist(x, centres, "sqeuclidean") / width**2)


def orthogonal_least_squares(
    candidates: np.ndarray,
    target: np.ndarray,
    max_terms: int,
    *,
    with_bias: bool = True,
    tolerance: float = 1e-12,
) -> tuple[list[int], list[float]]:
    """Forward OLS selection of candidate columns (Chen, Cowan and Grant 1991).

    ``candidates`` is the (N, M) matrix of candidate regressors (for an RBF net, the response
    of every candidate centre to every training input). With ``with_bias`` the constant column
    is taken first (its error-reduction ratio is not listed). Returns the selected column
    indices in order and their error-reduction ratios; stops at ``max_terms`` or when
    1 - sum(err) < ``tolerance``.
    """
    w = np.array(candidates, dtype=float, copy=True)
    d = np.asarray(target, dtype=float).ravel()
    if w.ndim != 2 or w.shape[0] != d.size:
        raise DataError(f"candidate matrix of shape {w.shape} does not match {d.size} targets")
    own_norm = np.einsum("ij,ij->j", w, w)
    if with_bias:
        w -= w.mean(axis=0)
        d = d - d.mean()
    dd = float(d @ d)
    selected: list[int] = []
    ratios: list[float] = []
    if dd == 0.0:
        return selected, ratios
    available = own_norm > 0
    explained = 0.0
    for _ in range(min(max_terms, w.shape[1])):
        norms = np.einsum("ij,ij->j", w, w)
        ok = available & (norms > DEPENDENCE_TOL * own_norm)
        if not np.any(ok):
            break
        err = np.zeros(w.shape[1])
        err[ok] = (d @ w[:, ok]) ** 2 / (norms[ok] * dd)
        j = int(np.argmax(err))
        selected.append(j)
        ratios.append(float(err[j]))
        available[j] = False
        explained += err[j]
        q = w[:, j] / np.sqrt(norms[j])
        w -= np.outer(q, q @ w)
        d = d - q * (q @ d)
        if 1.0 - explained < tolerance:
            break
    return selected, ratios


def mean_spacing(centres: np.ndarray) -> float:
    """Mean distance from each centre to its nearest other centre."""
    if centres.shape[0] < 2:
        return 1.0
    dist = cdist(centres, centres)
    np.fill_diagonal(dist, np.inf)
    nearest = dist.min(axis=1)
    spacing = float(np.mean(nearest[np.isfinite(nearest)]))
    return spacing if spacing > 0 else 1.0


class RBFNARX(DynamicModel):
    """Gaussian RBF network NARX, centres by OLS; nu = ny = 4 and ``hidden`` = 10 units (at
    most: selection may stop earlier) by default. The prediction modes are
    :class:`gepwb.dynamic_model.DynamicModel`'s.
    """

    _fitted_attribute = "weights_"

    def __init__(
        self,
        *,
        na: int = 4,
        nb: int = 4,
        nk: int = 1,
        hidden: int = 10,
        width_factor: float = 2.0,
        random_state: int = 0,
    ) -> None:
        self.na = na
        self.nb = nb
        self.nk = nk
        self.hidden = hidden
        self.width_factor = width_factor
        self.random_state = random_state

    def _select(self, xs: np.ndarray, cand: np.ndarray, target: np.ndarray,
                width: float) -> tuple[list[int], list[float]]:
        return orthogonal_least_squares(gaussian_design(xs, cand, width), target,
                                        int(self.hidden))

    def fit(self, u: np.ndarray, y: np.ndarray) -> RBFNARX:
        """Standardise the regressors, choose centres and width, then the output weights."""
        for name in ("na", "nb", "nk"):
            check_int(name, getattr(self, name), 0, error=DataError)
        check_int("hidden", self.hidden, 1, error=DataError)
        factor = float(self.width_factor)
        if not np.isfinite(factor) or factor <= 0:
            raise DataError(f"width_factor must be a positive number, got {self.width_factor!r}")
        lags, u, y = self._fit_lags(u, y)
        t0 = time.perf_counter()
        phi, target = regressors(u, y, lags)
        mean = phi.mean(axis=0)
        scale = phi.std(axis=0)
        scale[scale == 0] = 1.0
        xs = (phi - mean) / scale
        rng = np.random.default_rng(self.random_state)
        n = xs.shape[0]
        cand_rows = np.sort(rng.choice(n, MAX_CANDIDATES, replace=False)) if n > MAX_CANDIDATES \
            else np.arange(n)
        cand = xs[cand_rows]
        start = rng.choice(cand.shape[0], min(int(self.hidden), cand.shape[0]), replace=False)
        width = factor * mean_spacing(cand[start])
        history = []  # (width used, selection, its err, width that selection implies)
        for _ in range(WIDTH_ITERATIONS):
            sel, err = self._select(xs, cand, target, width)
            if not sel:
                raise ModelError("RBF centre selection found no usable centre (constant target?)")
            implied = factor * mean_spacing(cand[sel])
            history.append((width, sel, err, implied))
            if abs(implied - width) <= 0.05 * width:
                break
            width = float(np.sqrt(width * implied))  # damped: plain iteration oscillates
        # the most self-consistent pass: its width closest to width_factor x its own spacing
        width, sel, err, _ = min(history, key=lambda h: abs(np.log(h[0] / h[3])))
        centres = cand[sel]
        design = np.hstack([np.ones((n, 1)), gaussian_design(xs, centres, width)])
        coef = np.linalg.lstsq(design, target, rcond=None)[0]
        if not np.all(np.isfinite(coef)):
            raise ModelError("RBF output weights are not finite")
        self._set_record_state(lags, y)
        self.scaler_mean_ = mean
        self.scaler_scale_ = scale
        self.centres_ = centres
        self.centre_rows_ = cand_rows[sel] + lags.max_lag
        self.err_ = np.asarray(err)
        self.width_ = float(width)
        self.width_history_ = [h[0] for h in history]
        self.width_over_spacing_ = float(width / mean_spacing(centres))
        self.bias_ = float(coef[0])
        self.weights_ = coef[1:]
        self.train_mse_ = float(np.mean((design @ coef - target) ** 2))
        self.fit_seconds_ = time.perf_counter() - t0
        return self

    def _f(self, phi: np.ndarray) -> np.ndarray:
        xs = (np.atleast_2d(phi) - self.scaler_mean_) / self.scaler_scale_
        return self.bias_ + gaussian_design(xs, self.centres_, self.width_) @ self.weights_

    @classmethod
    def default_grid(cls) -> list[dict[str, Any]]:
        """Tables 8.11-8.12's structures: nu = ny in {2, 3, 4} x 7-10 units."""
        return [{"na": m, "nb": m, "hidden": h} for m in (2, 3, 4) for h in (7, 8, 9, 10)]

    def sweep_extras(self) -> dict[str, Any]:
        return {"n_centres": int(self.centres_.shape[0])}

    def parameters_dict(self) -> dict[str, Any]:
        """Centres (standardised and in regressor units), width, weights, bias and the scaler."""
        self._check_fitted()
        return {
            "model": "Gaussian RBF NARX, Eqs. 8.31-8.32, centres by OLS",
            "na": self.lags_.na, "nb": self.lags_.nb, "nk": self.lags_.nk,
            "regressors": self.lags_.names(),
            "scaler_mean": self.scaler_mean_.tolist(),
            "scaler_scale": self.scaler_scale_.tolist(),
            "centres_standardised": self.centres_.tolist(),
            "centres": (self.centres_ * self.scaler_scale_ + self.scaler_mean_).tolist(),
            "centre_rows": [int(i) for i in self.centre_rows_],
            "error_reduction_ratios": self.err_.tolist(),
            "width_standardised": self.width_,
            "width_history": [float(w) for w in self.width_history_],
            "width_over_mean_spacing": self.width_over_spacing_,
            "weights": self.weights_.tolist(),
            "bias": self.bias_,
            "train_one_step_mse": self.train_mse_,
        }
