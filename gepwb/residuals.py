"""Floor 1: residual tests of a dynamic model, as in the field (MATLAB ``resid``, SysIdentPy).

A model that captured the dynamics leaves residuals ``e(t) = y(t) - y_hat(t)`` that are

- white: their normalised autocorrelation r_ee(k) / r_ee(0), k = 1..K, stays inside the 95 %
  band +-1.96 / sqrt(N) (the band of a white sequence of N samples);
- independent of the input: the normalised cross-correlation r_ue(k) / sqrt(r_uu(0) r_ee(0)),
  k = -K..K (k > 0: the input leads the residual), stays inside the same band.

:func:`residual_tests` computes both for one residual sequence (one-step or free-run) and each
input, with K = 25 lags by default (MATLAB's). The band is the large-sample one for a white
residual; for an input that is itself strongly coloured it is approximate (MATLAB widens it by
the input's own autocorrelation), so read a few values just outside as a hint, not a verdict.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gepwb.dynamic import as_inputs

#: Lags of the tests (MATLAB resid's default).
MAX_LAG = 25
#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054


def _xcorr(a: np.ndarray, b: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """sum_t a(t) b(t+k) / N for each k (a, b zero-mean); k < 0 shifts the other way."""
    n = a.size
    out = np.empty(lags.size)
    for i, k in enumerate(lags):
        out[i] = float(a[: n - k] @ b[k:]) / n if k >= 0 else float(a[-k:] @ b[: n + k]) / n
    return out


def residual_tests(u: Any, e: Any, *, max_lag: int = MAX_LAG) -> dict[str, Any]:
    """Autocorrelation of ``e`` and input-residual cross-correlation with their 95 % band.

    Returns ``{"n", "band", "autocorrelation": {"lags", "values", "outside"},
    "cross_correlation": [{"input", "lags", "values", "outside"} per input]}`` where
    ``outside`` counts the lags whose value leaves +-band.
    """
    U = as_inputs(u)
    e = np.asarray(e, dtype=float).ravel()
    if U.shape[0] != e.size:
        raise ValueError(f"{U.shape[0]} input samples for {e.size} residuals")
    n = e.size
    k = int(min(max_lag, n - 2))
    band = Z95 / np.sqrt(n)
    ec = e - e.mean()
    ree0 = float(ec @ ec) / n
    pos = np.arange(1, k + 1)
    acf = _xcorr(ec, ec, pos) / ree0 if ree0 > 0 else np.zeros(k)
    out: dict[str, Any] = {
        "n": n, "band": band,
        "autocorrelation": {"lags": pos.tolist(), "values": acf.tolist(),
                            "outside": int(np.sum(np.abs(acf) > band))},
        "cross_correlation": [],
    }
    both = np.arange(-k, k + 1)
    for j in range(U.shape[1]):
        uc = U[:, j] - U[:, j].mean()
        den = np.sqrt(float(uc @ uc) / n * ree0)
        ccf = _xcorr(uc, ec, both) / den if den > 0 else np.zeros(both.size)
        out["cross_correlation"].append({"input": j, "lags": both.tolist(),
                                         "values": ccf.tolist(),
                                         "outside": int(np.sum(np.abs(ccf) > band))})
    return out
