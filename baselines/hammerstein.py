"""Hammerstein model: polynomial input nonlinearity followed by an ARX model (thesis §4.2.1.3,
§4.3, §8.2.3).

Model (Eqs. 8.6-8.8, with the thesis's normalisation gamma_1 = 1 of Eq. 8.10)::

    x(t) = u(t) + gamma_2 u(t)^2 + ... + gamma_n u(t)^n
    A(q^-1) y(t) = B(q^-1) x(t - nk) [+ d] + e(t)
    A(q^-1) = 1 + a_1 q^-1 + ... + a_na q^-na        (sign convention of Eq. 8.14: -y(t-i))
    B(q^-1) = b_1 + b_2 q^-1 + ... + b_nb q^-(nb-1)   (nb coefficients from delay nk)

``nb`` counts input coefficients as in :class:`gepwb.dynamic.Lags`: the thesis's nb = 3 with
b_0..b_3 on u(t)..u(t-3) (Table 8.6) is ``nb=4, nk=0`` here. ``d`` (``intercept=True``; by
default only under ``focus="simulation"``) is an optional constant not in the thesis.

Identification (§8.2.3.3): the over-parameterised regression of Eqs. 8.12-8.15, with
s_jk = gamma_j b_k, is solved by recursive least squares (step iii: forgetting factor
``forgetting``, initial covariance ``p0 * I``, theta(0) = 0); then step (iv) gives
gamma_j = sum_k b_k s_jk / sum_k b_k^2, with b_k = s_1k. Step (iv) as printed sums k = 1..nb and
skips b_0; here the sum runs over all B coefficients. A batch least-squares solution of the same
regression (scipy.linalg.lstsq) is computed beside it as a check. Internally the input is scaled
by max|u| for conditioning; the transform back to the original units is exact. That is
``focus="prediction"``, the thesis's fit. ``focus="simulation"`` (default) then refines a, b,
gamma_2.. and d on the simulated output (output error, the prediction-error method applied to
the free run), by Levenberg-Marquardt started from the RLS estimate
(:func:`baselines.simulation_fit.fit_for_simulation`, ``max_iter`` evaluations, residuals scaled
by the output's spread); the parameters stay in the data's units with gamma_1 = 1.

Stability is decided by the roots of z^na A(1/z) (``roots_``, ``stable_``). ``simulate`` of an
unstable model raises :class:`ModelError` unless ``allow_unstable=True``; then a diverging free run
returns NaN from the sample where it diverged (:func:`gepwb.dynamic.free_run`). Prediction modes
and sweeps are those of :class:`gepwb.dynamic_model.DynamicModel`, the static nonlinearity its
``_input_map``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import scipy.linalg

from baselines.common import check_int
from baselines.simulation_fit import fit_for_simulation
from gepwb.dynamic import Lags, divergence_bound, regressors
from gepwb.dynamic_model import DynamicModel, check_focus
from gepwb.errors import ModelError
from gepwb.thesis import TABLE_8_6


def count_levels(u: np.ndarray, rel_tol: float = 1e-9) -> int:
    """Distinct values of ``u`` (sorted neighbours further apart than rel_tol * scale)."""
    u = np.sort(np.asarray(u, dtype=float).ravel())
    scale = max(float(np.max(np.abs(u))), 1e-300)
    return int(1 + np.count_nonzero(np.diff(u) > rel_tol * scale))


def rls(phi: np.ndarray, y: np.ndarray, *, forgetting: float, p0: float) -> tuple[np.ndarray,
                                                                                 np.ndarray]:
    """Recursive least squares, step (iii) of §8.2.3.3; returns theta and the a-priori estimates.

    eps(t) = y(t) - phi(t)^T theta(t-1);  P(t) = P(t-1)/lambda [I - phi phi^T P(t-1) /
    (lambda + phi^T P(t-1) phi)];  theta(t) = theta(t-1) + P(t) phi(t) eps(t).
    """
    n, p = phi.shape
    theta = np.zeros(p)
    P = np.eye(p) * p0
    y_prior = np.empty(n)
    for t in range(n):
        f = phi[t]
        Pf = P @ f
        y_prior[t] = f @ theta
        gain = Pf / (forgetting + f @ Pf)  # equals P(t) phi(t)
        theta = theta + gain * (y[t] - y_prior[t])
        P = (P - np.outer(gain, Pf)) / forgetting
        P = 0.5 * (P + P.T)
    return theta, y_prior


class HammersteinModel(DynamicModel):
    """Polynomial-ARX Hammerstein model identified by two-step RLS (Eqs. 8.7-8.15, step iv)."""

    _fitted_attribute = "a_"

    def __init__(
        self,
        *,
        order: int = 2,
        na: int = 4,
        nb: int = 3,
        nk: int = 1,
        forgetting: float = 1.0,
        p0: float = 1e4,
        intercept: bool | None = None,
        allow_unstable: bool = False,
        focus: str = "simulation",
        max_iter: int = 200,
        random_state: int = 0,
    ) -> None:
        self.order = order
        self.na = na
        self.nb = nb
        self.nk = nk
        self.forgetting = forgetting
        self.p0 = p0
        self.intercept = intercept
        self.allow_unstable = allow_unstable
        self.focus = focus
        self.max_iter = max_iter
        self.random_state = random_state

    # ------------------------------------------------------------------ set-up
    def _with_offset(self) -> bool:
        """Whether d is estimated: ``intercept``, or by default under simulation focus only."""
        return self.focus == "simulation" if self.intercept is None else bool(self.intercept)

    def _lags(self) -> Lags:
        check_int("order", self.order, 1, error=ModelError)
        check_int("na", self.na, 0, error=ModelError)
        check_int("nb", self.nb, 1, error=ModelError)
        check_int("nk", self.nk, 0, error=ModelError)
        return Lags(int(self.na), int(self.nb), int(self.nk))

    def _design(self, u: np.ndarray, y: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """Phi of Eq. 8.14 (y columns with + sign, powers of u/scale) and the targets."""
        lags = self.lags_
        phi_y, target = regressors(u, y, lags)
        blocks = [phi_y[:, : lags.na]]
        for j in range(1, self.order + 1):
            blocks.append(regressors((u / scale) ** j, y, lags)[0][:, lags.na:])
        if self._with_offset():
            blocks.append(np.ones((target.size, 1)))
        return np.hstack(blocks), target

    def _unscale(self, coef: np.ndarray) -> np.ndarray:
        """Regression coefficients -> theta of Eq. 8.15 in original units (a with thesis sign)."""
        na, nb, s = self.lags_.na, self.lags_.nb, self.input_scale_
        theta = coef.astype(float).copy()
        theta[:na] = -coef[:na]
        for j in range(1, self.order + 1):
            sl = slice(na + (j - 1) * nb, na + j * nb)
            theta[sl] = coef[sl] / s**j
        return theta

    def _split(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """theta -> (a, b, gamma, d) by step (iv): gamma_j = <b, s_j> / <b, b>."""
        na, nb = self.lags_.na, self.lags_.nb
        a = theta[:na]
        b = theta[na: na + nb]
        bb = float(b @ b)
        if bb == 0.0:
            raise ModelError("identified B polynomial is zero: the input does not excite y")
        gamma = [1.0]
        for j in range(2, self.order + 1):
            s_j = theta[na + (j - 1) * nb: na + j * nb]
            gamma.append(float(b @ s_j) / bb)
        d = float(theta[-1]) if self._with_offset() else 0.0
        return a.copy(), b.copy(), np.asarray(gamma), d

    def theta_names(self) -> list[str]:
        """Names of theta's entries in the order of Eq. 8.15."""
        lags = self.lags_
        names = [f"a{i}" for i in range(1, lags.na + 1)]
        for j in range(1, self.order + 1):
            stem = "b" if j == 1 else f"s{j}_"
            names += [f"{stem}{lags.nk + k}" for k in range(lags.nb)]
        return names + (["d"] if self._with_offset() else [])

    # ------------------------------------------------------------------ fit
    def fit(self, u: np.ndarray, y: np.ndarray) -> HammersteinModel:
        self._lags()
        if not (0.0 < float(self.forgetting) <= 1.0):
            raise ModelError(f"forgetting factor must be in (0, 1], got {self.forgetting!r}")
        if not (np.isfinite(self.p0) and float(self.p0) > 0.0):
            raise ModelError(f"initial covariance p0 must be positive, got {self.p0!r}")
        lags, U, y = self._fit_lags(u, y)
        if lags.n_inputs != 1:
            raise ModelError("the Hammerstein model takes one input")
        self.lags_, u = lags, U[:, 0]
        self.n_input_levels_ = count_levels(u)
        if self.order > 1 and self.n_input_levels_ <= self.order:
            raise ModelError(
                f"input has only {self.n_input_levels_} distinct levels, so a polynomial "
                f"nonlinearity of order {self.order} is unidentifiable (u^k is affine in lower "
                f"powers); use order 1 or a multi-level input such as a random-amplitude signal"
            )
        self.input_scale_ = float(np.max(np.abs(u)))
        if self.input_scale_ == 0.0:
            raise ModelError("input is identically zero; nothing to identify")
        phi, target = self._design(u, y, self.input_scale_)
        if phi.shape[0] <= phi.shape[1]:
            raise ModelError(f"record too short: {phi.shape[0]} regression rows for "
                             f"{phi.shape[1]} parameters")
        col_norm = np.linalg.norm(phi, axis=0)
        rank = int(np.linalg.matrix_rank(phi / np.where(col_norm > 0, col_norm, 1.0)))
        if rank < phi.shape[1]:
            raise ModelError(
                f"regression matrix is rank deficient ({rank} of {phi.shape[1]} columns): the "
                f"input does not excite order {self.order}, na={self.na}, nb={self.nb}"
            )
        coef_rls, y_prior = rls(phi, target, forgetting=float(self.forgetting), p0=float(self.p0))
        coef_batch = scipy.linalg.lstsq(phi, target)[0]
        self.theta_rls_ = self._unscale(coef_rls)
        self.theta_batch_ = self._unscale(coef_batch)
        self.a_, self.b_, self.gamma_, self.offset_ = self._split(self.theta_rls_)
        self.a_batch_, self.b_batch_, self.gamma_batch_, _ = self._split(self.theta_batch_)
        self._set_record_state(self.lags_, y)
        self.rls_prediction_ = y.copy()
        self.rls_prediction_[self.max_lag_:] = y_prior
        self._set_roots()
        if check_focus(self.focus) == "simulation":
            self._output_error(U, y)
        return self

    def _theta_oe(self) -> np.ndarray:
        extra = [self.offset_] if self._with_offset() else []
        return np.concatenate([self.a_, self.b_, self.gamma_[1:], extra])

    def _jacobian_map(self, theta: np.ndarray, phi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """y(t), dy/dtheta and dy/d(y lags) for theta = [a, b, gamma_2.., d] on raw rows."""
        na, nb, n = self.lags_.na, self.lags_.nb, int(self.order)
        a, b, g = theta[:na], theta[na:na + nb], theta[na + nb:na + nb + n - 1]
        d = theta[-1] if self._with_offset() else 0.0
        py, pu = phi[:, :na], phi[:, na:]
        powers = [pu ** (j + 2) for j in range(n - 1)]
        x = pu + sum((gj * pw for gj, pw in zip(g, powers, strict=True)), np.zeros_like(pu))
        cols = [-py, x, *[(pw @ b)[:, None] for pw in powers]]
        if self._with_offset():
            cols.append(np.ones((phi.shape[0], 1)))
        f = -py @ a + x @ b + d
        return f, np.hstack(cols), np.broadcast_to(-a, py.shape)

    def _output_error(self, U: np.ndarray, y: np.ndarray) -> None:
        """Refine a, b, gamma (and d) on the simulated output, from the RLS estimate (the
        prediction-error method on the free run, an output-error model)."""
        theta, cost = fit_for_simulation(self._jacobian_map, self._theta_oe(), U, y, self.lags_,
                                         max_nfev=check_int("max_iter", self.max_iter),
                                         plan=(1,))
        na, nb, n = self.lags_.na, self.lags_.nb, int(self.order)
        self.a_, self.b_ = theta[:na].copy(), theta[na:na + nb].copy()
        self.gamma_ = np.concatenate([[1.0], theta[na + nb:na + nb + n - 1]])
        self.offset_ = float(theta[-1]) if self._with_offset() else 0.0
        self.train_free_run_cost_ = cost
        self._set_roots()

    def _set_roots(self) -> None:
        self.roots_ = np.roots(np.concatenate([[1.0], self.a_])) if self.a_.size else np.empty(0)
        self.stable_ = bool(np.all(np.abs(self.roots_) < 1.0))

    # ------------------------------------------------------------------ use
    def nonlinearity(self, u: np.ndarray) -> np.ndarray:
        """x = sum_j gamma_j u^j (Eq. 8.8, gamma_1 = 1)."""
        self._check_fitted()
        u = np.asarray(u, dtype=float)
        return sum(g * u ** (j + 1) for j, g in enumerate(self.gamma_))

    def _coef(self) -> np.ndarray:
        return np.concatenate([-self.a_, self.b_])

    def _input_map(self, U: np.ndarray) -> np.ndarray:
        return self.nonlinearity(U)

    def _f(self, phi: np.ndarray) -> np.ndarray:
        return phi @ self._coef() + self.offset_

    def _stepper(self):
        coef, d = self._coef(), self.offset_
        return lambda row: float(row @ coef) + d

    def simulate(self, u: np.ndarray, y_init: np.ndarray, *, allow_unstable: bool | None = None,
                 strict: bool = False) -> np.ndarray:
        """Free-run simulation from y_init[:max_lag_]; NaN from the sample where it diverged.

        An unstable model (a root of A on or outside the unit circle) is refused unless
        ``allow_unstable`` (default: the parameter of that name)."""
        self._check_fitted()
        allow = self.allow_unstable if allow_unstable is None else allow_unstable
        if not self.stable_ and not allow:
            worst = float(np.max(np.abs(self.roots_)))
            raise ModelError(
                f"identified model is unstable: A(q^-1) has a root of magnitude {worst:.4g} >= 1; "
                f"free-run simulation diverges (pass allow_unstable=True to simulate anyway)"
            )
        return super().simulate(u, y_init, strict=strict)

    # ------------------------------------------------------------------ sweeps
    @classmethod
    def default_grid(cls) -> list[dict[str, Any]]:
        """Table 8.7 (na = nb = 1..7) then Table 8.8 (polynomial order 1..4), §8.2.3.6."""
        return _grid("linear", None) + _grid("poly", None)

    @classmethod
    def sweep(cls, u: Any, y: Any, u_val: Any = None, y_val: Any = None, *,
              grid: Iterable[dict[str, Any]] | None = None, **params: Any
              ) -> list[dict[str, Any]]:
        """:meth:`DynamicModel.sweep` with unstable orders simulated (their free run flagged
        as diverged, not refused); a row that varies na = nb (Table 8.7) or the polynomial
        order alone (Table 8.8) says so in ``table``, ``vary`` and ``value``."""
        params.setdefault("allow_unstable", True)
        grid = cls.default_grid() if grid is None else list(grid)
        rows = super().sweep(u, y, u_val, y_val, grid=grid, **params)
        for g, row in zip(grid, rows, strict=True):
            if set(g) == {"na", "nb"} and g["na"] == g["nb"]:
                row.update({"table": "8.7", "vary": "linear", "value": g["na"]})
            elif set(g) == {"order"}:
                row.update({"table": "8.8", "vary": "poly", "value": g["order"]})
        return rows

    def sweep_extras(self) -> dict[str, Any]:
        extras: dict[str, Any] = {"order": int(self.order), "na": self.lags_.na,
                                  "nb": self.lags_.nb, "nk": self.lags_.nk,
                                  "stable": self.stable_,
                                  "max_abs_root": float(np.max(np.abs(self.roots_), initial=0.0))}
        extras.update({f"gamma_{j + 1}": g for j, g in enumerate(self.gamma_)})
        return extras

    def parameters_dict(self) -> dict[str, Any]:
        """JSON-able learned parameters (parameters.json)."""
        self._check_fitted()
        out: dict[str, Any] = {
            "model": "hammerstein",
            "convention": "A(q^-1) y(t) = B(q^-1) x(t-nk) + d; A = 1 + a1 q^-1 + ...; "
            "x = u + gamma_2 u^2 + ... (gamma_1 = 1, Eq. 8.10)",
            "order": int(self.order), "na": self.lags_.na, "nb": self.lags_.nb,
            "nk": self.lags_.nk,
            "a": self.a_.tolist(), "b": self.b_.tolist(), "gamma": self.gamma_.tolist(),
            "offset": self.offset_,
            "roots": [{"re": float(z.real), "im": float(z.imag), "abs": float(abs(z))}
                      for z in self.roots_],
            "stable": self.stable_,
        }
        if hasattr(self, "theta_rls_"):
            gap = np.abs(self.theta_rls_ - self.theta_batch_)
            out.update({
                "theta_names": self.theta_names(),
                "theta_rls": self.theta_rls_.tolist(),
                "theta_batch": self.theta_batch_.tolist(),
                "gamma_batch": self.gamma_batch_.tolist(),
                "rls_batch_max_abs_diff": float(gap.max()),
                "n_input_levels": self.n_input_levels_,
                "forgetting": float(self.forgetting), "p0": float(self.p0),
            })
        return out

    @classmethod
    def from_parameters(
        cls, a: Sequence[float], b: Sequence[float], gamma: Sequence[float], *, nk: int = 1,
        offset: float = 0.0, bound: float = np.inf, **params: Any,
    ) -> HammersteinModel:
        """A model with given a, b and gamma (gamma[0] is gamma_1 and must be 1)."""
        gamma = np.asarray(gamma, dtype=float)
        if gamma.size == 0 or gamma[0] != 1.0:
            raise ModelError("gamma must start with gamma_1 = 1 (the thesis's normalisation)")
        model = cls(order=int(gamma.size), na=len(a), nb=len(b), nk=nk,
                    intercept=bool(offset), **params)
        model.lags_ = model._lags()
        model.a_ = np.asarray(a, dtype=float)
        model.b_ = np.asarray(b, dtype=float)
        model.gamma_, model.offset_ = gamma, float(offset)
        model.max_lag_, model.bound_ = model.lags_.max_lag, float(bound)
        model._set_roots()
        return model


def from_published_table_8_6(sign: str = "thesis", *, bound: float | None = None,
                             **params: Any) -> HammersteinModel:
    """The thesis's Table 8.6 model (n = 2, na = 4, b_0..b_3 on u(t)..u(t-3): nb=4, nk=0).

    ``sign="thesis"`` reads the a_i with Eq. 8.14's regressor -y(t-i), A = 1 + sum a_i q^-i
    (a real root near 1.097); ``sign="flipped"`` reads y(t) = sum a_i y(t-i) + ..., i.e.
    A = 1 - sum a_i q^-i (a real root near -1.198). Both are unstable. The free-run divergence
    bound defaults to divergence_bound of Table 8.1's largest torque, 92.8 Nm.
    """
    if bound is None:
        bound = divergence_bound(np.array([92.8]))
    a = np.asarray(TABLE_8_6["a"])
    if sign == "flipped":
        a = -a
    elif sign != "thesis":
        raise ModelError(f"sign must be 'thesis' or 'flipped', got {sign!r}")
    return HammersteinModel.from_parameters(a, TABLE_8_6["b"], [1.0, TABLE_8_6["gamma_2"]],
                                            nk=0, bound=bound, **params)


#: Table 8.7 (na = nb = m, polynomial order fixed) and Table 8.8 (polynomial order m).
TABLE_ORDERS = {"linear": ("8.7", range(1, 8)), "poly": ("8.8", range(1, 5))}


def _grid(vary: str, orders: Iterable[int] | None) -> list[dict[str, int]]:
    if vary not in TABLE_ORDERS:
        raise ModelError(f"vary must be 'linear' or 'poly', got {vary!r}")
    orders = TABLE_ORDERS[vary][1] if orders is None else orders
    return [{"na": int(m), "nb": int(m)} if vary == "linear" else {"order": int(m)}
            for m in orders]


def order_sweep(
    u: np.ndarray, y: np.ndarray, u_val: np.ndarray | None = None, y_val: np.ndarray | None = None,
    *, vary: str = "linear", orders: Iterable[int] | None = None, **params: Any,
) -> list[dict[str, Any]]:
    """Order sweep in the shape of Table 8.7 (``vary="linear"``: na = nb = m, polynomial order
    fixed, default m = 1..7) or Table 8.8 (``vary="poly"``: polynomial order m, default 1..4)."""
    return HammersteinModel.sweep(u, y, u_val, y_val, grid=_grid(vary, orders), **params)
