"""GEP-NARX on the multigene engine (issue 23): evolved genes as candidate NARX regressors.

``GEPNARX(method="multigene")`` fits

    y(t) = a + sum_j w_j T_j(phi(t)),     phi(t) = (y(t-1..na), u_i(t-nk_i..)),

where every term T_j is a candidate regressor over the lagged terminals (thesis Eq. 8.17):
the monomials of a polynomial library (:func:`gepwb.engine.narx_terms.monomials`) and the genes
of the chromosomes the steady multigene engine evolves on the one-step table (the weighted
linker, :mod:`gepwb.engine.multigene`; sqrt, division, tanh, products of lags: what no fixed
library has). The fit is

1. **Selection** (:func:`frols`): forward orthogonal least squares over the candidate columns
   by the error-reduction ratio (Billings, Chen and Korenberg 1989, FROLS), on the *estimation*
   part of the training record; the information criterion (BIC by default) along the path
   bounds the model size, and a candidate the selected terms already span is never taken, so a
   gene that adds nothing gets weight 0 and leaves the formula.
   Four paths are scored: FROLS over the linear terms, over the polynomial library, over the
   library with the evolved genes (those bounded over the widened training box,
   :func:`bounded_genes`), and a forward selection by the simulation error itself
   (:func:`semp_candidates`).
2. **Choice on a carve-out**: each prefix of a selection path (1, 2, ... terms) with its
   least-squares weights is simulated in free run over the whole training record; the last
   ``carve`` share of it (never the validation record) scores it. The best few are refined on
   the free-run error of the estimation part (:func:`refine`) and scored again; the smallest
   model within one standard error of the lowest carve-out error wins (:func:`choose`). A
   model that diverges on the training record never wins. Every scored model is a row of the
   accuracy/size archive (``pareto.csv`` in the run folder, its front marked).
3. **Fitted for simulation**: the chosen structure's weights, intercept and gene constants are
   refined on the free-run error of the whole training record by our Levenberg-Marquardt
   (:func:`gepwb.levmar.levenberg_marquardt`: the same bits in every process and on every CPU)
   with exact forward sensitivities, ``S(t) = df/dtheta + sum_i df/dy(t-i) S(t-i)``
   (``baselines/simulation_fit.py``'s recursion), by multiple shooting first (many short
   stretches, then fewer) and then the whole record (at most :data:`REFINE_SAMPLES` samples per
   evaluation: on a longer record, stretches spread over it); kept only where it lowers that
   error. :func:`stability` then bounds sum_k |df/dy(t-k)| over the training box
   (``envelope.json``).

Every sum that decides the result is :mod:`gepwb.portable`'s or numpy's own ordered loop
(``cumsum``/``einsum``); no LAPACK solve decides anything.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gepwb import dynamic
from gepwb.data import DataError
from gepwb.dynamic import Lags, window_starts
from gepwb.engine import narx_fitness as nf
from gepwb.engine.derivatives import (
    NoDerivative,
    diff,
    evaluate_tree,
    formula_tree,
    interval_tree,
)
from gepwb.engine.karva import Formula, Tree
from gepwb.engine.narx_terms import TermModel, compile_simulator, monomials
from gepwb.errors import ModelError
from gepwb.export import to_sympy_string
from gepwb.levmar import levenberg_marquardt
from gepwb.portable import lstsq, matmul, seq_sum

#: the intercept's candidate index in a selection path
CONSTANT = -1
#: a candidate whose orthogonal remainder is below this share of its own energy is spanned
SPAN_TOL = 1e-10
#: the selection stops when the unexplained energy falls below this share of the output's
FLOOR = 1e-22
#: the carve-out error within this share of the best counts as a tie (the smaller model wins)
TIE = 1e-3
#: simulated outputs are clipped to mean +- CLIP standard deviations; reaching it is divergence
CLIP = 20.0
#: a term contributing less than this share of the largest term is dropped at the end
NEGLIGIBLE = 1e-12
#: the share of the training record at its end that chooses the model (the carve-out)
CARVE = 0.25
#: evolved genes must stay bounded over the training box widened by this share of its width
MARGIN = 0.1
#: the free-run refinement simulates at most this many samples per evaluation (a longer
#: record: stretches spread over it), which bounds its time on long records
REFINE_SAMPLES = 8000
#: candidates tried at each step of the simulation-error selection
SHORTLIST = 8
#: multiple-shooting plan of the free-run refinement: windows per stage (1: the whole record)
PLAN = (20, 5, 1)


@dataclass
class Path:
    """A forward-orthogonal selection: the chosen candidates in order, the triangular
    coefficients ``A`` (k, k) and orthogonal weights ``g`` (k,), and after each step the
    unexplained energy and the information criterion."""

    order: list[int] = field(default_factory=list)
    A: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    g: np.ndarray = field(default_factory=lambda: np.zeros(0))
    energy: list[float] = field(default_factory=list)
    criterion: list[float] = field(default_factory=list)

    def weights(self, k: int) -> np.ndarray:
        """Least-squares weights of the first k chosen candidates (back substitution)."""
        theta = np.zeros(k)
        for i in range(k - 1, -1, -1):
            rest = seq_sum(self.A[i, i + 1:k] * theta[i + 1:k]) if i + 1 < k else 0.0
            theta[i] = self.g[i] - rest
        return theta

    def best_size(self) -> int:
        """The prefix length at the criterion's minimum (1 at least)."""
        if not self.criterion:
            return 0
        return 1 + min(range(len(self.criterion)), key=lambda i: (self.criterion[i], i))


def _dots(W: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v . W[:, m] for every column, each sum over the rows left to right."""
    return seq_sum(W.T * v)


def frols(P: np.ndarray, y: np.ndarray, max_terms: int, criterion: str = "bic") -> Path:
    """Forward orthogonal least squares by the error-reduction ratio over the columns of ``P``
    (rows, candidates), by modified Gram-Schmidt; stops after ``max_terms`` terms, when no
    candidate is left that the chosen ones do not span, or when the unexplained energy is below
    :data:`FLOOR` of ``y``'s. ``criterion`` "bic" (n log(e/n) + k log n) or "aic" (+ 2k)."""
    n, M = P.shape
    W = np.array(P, dtype=float, copy=True)
    pp = seq_sum(W.T * W.T)
    active = np.isfinite(pp) & (pp > 0.0)
    W[:, ~active] = 0.0
    r = np.array(y, dtype=float, copy=True)
    yy = float(seq_sum(r * r))
    penalty = math.log(n) if criterion == "bic" else 2.0
    path, coef, gs = Path(), [], []
    for _ in range(min(int(max_terms), M)):
        ww = seq_sum(W.T * W.T)
        wy = _dots(W, r)
        ok = active & (ww > SPAN_TOL * pp)
        with np.errstate(all="ignore"):
            score = np.where(ok, wy * wy / np.where(ok, ww, 1.0), -1.0)
        m = int(np.argmax(score))
        if not score[m] > 0.0:
            break
        q, qq = W[:, m].copy(), float(ww[m])
        gk = float(wy[m]) / qq
        r = r - gk * q
        c = _dots(W, q) / qq
        W -= q[:, None] * c[None, :]
        active[m] = False
        path.order.append(m)
        coef.append(c)
        gs.append(gk)
        e = float(seq_sum(r * r))
        path.energy.append(e)
        path.criterion.append(n * math.log(max(e, 1e-300) / n) + penalty * len(path.order))
        if e <= FLOOR * yy:
            break
    k = len(path.order)
    path.A = np.eye(k)
    for i in range(k):
        for j in range(i + 1, k):
            path.A[i, j] = coef[i][path.order[j]]
    path.g = np.array(gs)
    return path


# ------------------------------------------------------------------------ free-run simulation
@dataclass
class Record:
    """A training record prepared for simulation: inputs, output, orders and scales."""

    U: np.ndarray
    y: np.ndarray
    lags: Lags
    u_part: np.ndarray = field(init=False)
    std: float = field(init=False)
    clip: tuple[float, float] = field(init=False)

    def __post_init__(self) -> None:
        self.u_part = dynamic.input_regressors(self.U, self.lags)
        mean = float(seq_sum(self.y) / self.y.size)
        self.std = float(np.sqrt(seq_sum((self.y - mean) ** 2) / self.y.size)) or 1.0
        self.clip = (mean - CLIP * self.std, mean + CLIP * self.std)


@dataclass
class Simulators:
    """A model's compiled free runs: values only, and with the Jacobian."""

    model: TermModel
    max_lag: int
    values: Any = field(init=False)
    _jac: Any = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.values = compile_simulator(self.model, self.max_lag, sensitivities=False)

    @property
    def jacobian(self) -> Any:
        if self._jac is None:
            self._jac = compile_simulator(self.model, self.max_lag, sensitivities=True)
        return self._jac


def stretches(n: int, m: int, windows: int, budget: int | None = None
              ) -> tuple[np.ndarray, int]:
    """Start samples and length of ``windows`` stretches of samples m .. n-1: consecutive and
    covering them (``gepwb.dynamic.window_starts``), or, when ``budget`` is given
    and smaller than n - m, stretches of ``budget // windows`` samples spread evenly over the
    record (from its first sample to its last)."""
    if budget is None or n - m <= budget:
        return window_starts(n, m, windows)
    windows = max(1, min(int(windows), int(budget) // 2))
    length = int(budget) // windows
    room = n - m - length
    return m + (room * np.arange(windows)) // max(windows - 1, 1), length


def simulate(sims: Simulators, theta: np.ndarray, rec: Record, windows: int = 1,
             jacobian: bool = True, budget: int | None = None
             ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Free runs of ``windows`` stretches of the record (:func:`stretches`) and (with
    ``jacobian``) their Jacobians: outputs (windows, length), d outputs / d theta (windows,
    length, P), targets (windows, length)."""
    starts, length = stretches(rec.y.size, rec.lags.max_lag, windows, budget)
    run = sims.jacobian if jacobian else sims.values
    out, jac = run(np.asarray(theta, dtype=float), rec.u_part, rec.y, starts, length,
                   *rec.clip)
    target = np.stack([rec.y[s:s + length] for s in starts])
    return out, jac, target


def diverged(out: np.ndarray, rec: Record) -> bool:
    """True when a free run is non-finite or reached the clip (the divergence rule)."""
    return bool(not np.all(np.isfinite(out)) or np.any(out <= rec.clip[0])
                or np.any(out >= rec.clip[1]))


def free_run_errors(sims: Simulators, theta: np.ndarray, rec: Record, cut: int
                    ) -> tuple[float, float, float, float]:
    """Free-run MSE / var(y) of the whole record's simulation on samples max_lag .. cut-1,
    cut .. end and all of them (inf where it diverges), and the standard error of the second
    (the standard deviation of the squared errors over the root of their number)."""
    out, _, target = simulate(sims, theta, rec, 1, jacobian=False)
    if diverged(out, rec):
        return math.inf, math.inf, math.inf, math.inf
    m = rec.lags.max_lag
    r = (out[0] - target[0]) / rec.std
    head, tail = r[:cut - m], r[cut - m:]
    carve = float(seq_sum(tail * tail) / tail.size) if tail.size else math.inf
    spread = float(np.sqrt(seq_sum((tail * tail - carve) ** 2) / tail.size)) if tail.size \
        else math.inf
    return (float(seq_sum(head * head) / max(head.size, 1)), carve,
            float(seq_sum(r * r) / r.size), spread / math.sqrt(max(tail.size, 1)))


def refine(sims: Simulators, theta0: np.ndarray, rec: Record, *, plan: Sequence[int] = PLAN,
           max_nfev: int = 40, budget: int | None = REFINE_SAMPLES) -> np.ndarray:
    """theta minimising the free-run error of ``rec`` from ``theta0``: our LM on each stage of
    ``plan`` (multiple-shooting windows; on a record longer than ``budget`` samples, stretches
    totalling ``budget`` spread over it), each stage kept only where it lowers its cost."""
    theta = np.asarray(theta0, dtype=float)
    for windows in plan:
        cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def run(th: np.ndarray, windows: int = windows, cache: dict = cache
                ) -> tuple[np.ndarray, np.ndarray]:
            key = th.tobytes()
            if key not in cache:
                cache.clear()
                out, jac, target = simulate(sims, th, rec, windows, budget=budget)
                cache[key] = ((out - target).ravel() / rec.std,
                              jac.reshape(-1, th.size) / rec.std)
            return cache[key]

        r0 = run(theta)[0]
        start = float(seq_sum(r0 * r0))
        if not math.isfinite(start):
            return theta
        with np.errstate(all="ignore"):
            sol = levenberg_marquardt(lambda th: run(th)[0], lambda th: run(th)[1], theta,
                                      max_nfev=int(max_nfev))
        if np.all(np.isfinite(sol.x)) and 2.0 * sol.cost < start:
            theta = sol.x.copy()
    return theta


# ------------------------------------------------------------------------ candidates and choice
def candidate_columns(terms: Sequence[Tree], phi: np.ndarray) -> tuple[list[Tree], np.ndarray]:
    """The terms whose values on ``phi`` are finite and vary, and their columns."""
    kept, cols = [], []
    for t in terms:
        v = evaluate_tree(t, phi)
        if np.all(np.isfinite(v)) and np.ptp(v) > 0.0:
            kept.append(t)
            cols.append(v)
    return kept, (np.column_stack(cols) if cols else np.zeros((phi.shape[0], 0)))


def bounded_genes(genes: Sequence[Tree], phi: np.ndarray, margin: float = MARGIN
                  ) -> list[Tree]:
    """The genes whose interval bound (:func:`gepwb.engine.derivatives.interval_tree`, under
    the envelope's pole rule) is finite over the training regressors' box widened by
    ``margin`` of its width on each side: a gene with a pole near the data (a division by a
    signal that can reach 0, a logarithm of one) is no candidate, so no chosen formula blows
    up just outside the training record."""
    lo, hi = np.min(phi, axis=0), np.max(phi, axis=0)
    pad = margin * (hi - lo)
    lo, hi = (lo - pad)[None, :], (hi + pad)[None, :]
    out = []
    for g in genes:
        glo, ghi = interval_tree(g, lo, hi)
        if np.isfinite(glo[0]) and np.isfinite(ghi[0]):
            out.append(g)
    return out


def library(n_regressors: int, degree: int) -> list[Tree]:
    """The polynomial library of the given degree (:func:`gepwb.engine.narx_terms.monomials`)."""
    return monomials(n_regressors, degree)


def nodes(tree: Tree) -> int:
    """Nodes of a tree."""
    return 1 if tree[0] != "f" else 1 + sum(nodes(c) for c in tree[2])


def prefix_model(path: Path, terms: Sequence[Tree], k: int, lags: Lags
                 ) -> tuple[TermModel, np.ndarray]:
    """The model of the first ``k`` chosen candidates (index 0 the intercept, i > 0 term
    i - 1) and its least-squares theta."""
    return build_model(path.order[:k], path.weights(k), terms, lags)


def build_model(indices: Sequence[int], weights: Sequence[float], terms: Sequence[Tree],
                lags: Lags) -> tuple[TermModel, np.ndarray]:
    """The model of candidate ``indices`` (0 the intercept, i > 0 term i - 1) with
    ``weights``, and its theta."""
    chosen = [(i, float(wi)) for i, wi in zip(indices, weights, strict=True)]
    a = sum(wi for i, wi in chosen if i == 0)
    picked = [(terms[i - 1], wi) for i, wi in chosen if i != 0]
    tm = TermModel(tuple(t for t, _ in picked), any(i == 0 for i, _ in chosen),
                   lags.n_regressors, int(lags.na))
    return tm, tm.initial_theta([wi for _, wi in picked], a)


def semp_candidates(pool: Sequence[Tree], phi: np.ndarray, target: np.ndarray, rec: Record,
                    cut: int, label: str, max_terms: int) -> list[Candidate]:
    """Forward selection by the free-run error (the simulation error minimisation of Piroddi
    and Spinelli 2003): at each step the :data:`SHORTLIST` candidates that best explain the
    current one-step residual are added in turn, the weights fitted by least squares on the
    estimation rows and the model simulated over the estimation part; the one with the
    lowest free-run error stays, until no addition lowers it by :data:`TIE`. Each prefix is
    scored on the carve-out like FROLS's."""
    m = rec.lags.max_lag
    terms, cols = candidate_columns(pool, phi)
    P = np.column_stack([np.ones(phi.shape[0]), cols])[:cut - m]
    t = np.asarray(target[:cut - m], dtype=float)
    est = Record(rec.U[:cut], rec.y[:cut], rec.lags)
    norms = seq_sum(P.T * P.T)
    chosen: list[int] = []
    best, resid, out = math.inf, t, []
    for _ in range(min(int(max_terms), P.shape[1])):
        fit = seq_sum(P.T * resid) ** 2 / np.where(norms > 0.0, norms, np.inf)
        fit[chosen] = -1.0
        trials = []
        for j in np.argsort(-fit, kind="stable")[:SHORTLIST]:
            idx = [*chosen, int(j)]
            w = lstsq(P[:, idx], t)
            model, theta = build_model(idx, w, terms, rec.lags)
            err = free_run_errors(Simulators(model, m), theta, est, est.y.size)[2]
            trials.append((err, len(trials), idx, w))
        err, _, idx, w = min(trials, key=lambda e: (e[0], e[1]))
        if not err < best * (1.0 - TIE):
            break
        best, chosen = err, idx
        resid = t - matmul(P[:, idx], w)
        model, theta = build_model(idx, w, terms, rec.lags)
        out.append(score(model, theta, rec, cut, f"least squares, {label}"))
    return out


@dataclass
class Candidate:
    """One scored model of the archive."""

    model: TermModel
    theta: np.ndarray
    stage: str
    estimation: float
    carve: float
    whole: float
    size: int = 0
    carve_se: float = 0.0
    sims: Any = None


def score(model: TermModel, theta: np.ndarray, rec: Record, cut: int, stage: str,
          sims: Simulators | None = None) -> Candidate:
    """A candidate scored by its free-run errors before and after ``cut``."""
    sims = sims or Simulators(model, rec.lags.max_lag)
    est, carve, whole, se = free_run_errors(sims, theta, rec, cut)
    size = sum(nodes(g) for g in model.formula(theta, ["x"] * model.n_regressors).genes)
    return Candidate(model, theta, stage, est, carve, whole, size + int(model.intercept), se,
                     sims)


def choose(cands: Sequence[Candidate]) -> Candidate | None:
    """The smallest candidate (then the first) whose carve-out error is within one standard
    error of the lowest (the one-standard-error rule of Breiman et al. 1984), and within
    :data:`TIE` of it at least. None when every candidate diverges on the training record."""
    ok = [c for c in cands if math.isfinite(c.carve) and math.isfinite(c.estimation)]
    if not ok:
        return None
    top = min(ok, key=lambda c: (c.carve, c.size))
    limit = top.carve + max(top.carve_se, TIE * top.carve) + 1e-24
    near = [c for c in ok if c.carve <= limit]
    return min(near, key=lambda c: (c.size, c.carve))


def prune(model: TermModel, theta: np.ndarray, phi: np.ndarray
          ) -> tuple[TermModel, np.ndarray] | None:
    """The model without its terms whose contribution (|w_j| times the RMS of T_j on the
    regressor rows) is below :data:`NEGLIGIBLE` of the largest one's; None when none is."""
    w, a, trees = model.split(theta)
    cols = model.columns(phi, theta)
    size = np.abs(w) * np.sqrt(seq_sum(cols.T * cols.T) / max(cols.shape[0], 1))
    keep = size >= NEGLIGIBLE * (float(np.max(size)) if size.size else 0.0)
    if keep.all() or not keep.any():
        return None
    small = TermModel(tuple(t for t, k in zip(trees, keep, strict=True) if k), model.intercept,
                      model.n_regressors, model.na)
    return small, small.initial_theta(w[keep], a)


@dataclass
class MultigeneFit:
    """The result: the chosen model, its theta and the archive rows."""

    model: TermModel
    theta: np.ndarray
    training_error: float
    archive: list[Candidate]
    chosen: Candidate
    n_scored: int


def path_candidates(pool: Sequence[Tree], phi: np.ndarray, target: np.ndarray, rec: Record,
                    cut: int, label: str, max_terms: int, criterion: str) -> list[Candidate]:
    """The prefixes of the FROLS path over ``pool`` (and the intercept) on the rows before
    ``cut``, up to the criterion's best size, with their least-squares weights, scored."""
    lags, m = rec.lags, rec.lags.max_lag
    terms, cols = candidate_columns(pool, phi)
    P = np.column_stack([np.ones(phi.shape[0]), cols])
    path = frols(P[:cut - m], target[:cut - m], max_terms, criterion)
    top = min(max(path.best_size(), 1), len(path.order))
    return [score(*prefix_model(path, terms, k, lags), rec, cut, f"least squares, {label}")
            for k in range(1, top + 1)]


def fit_terms(U: np.ndarray, y: np.ndarray, lags: Lags, extra: Sequence[Tree], *,
              degree: int = 2, carve: float = 0.25, max_terms: int = 40,
              criterion: str = "bic", refine_top: int = 3, max_nfev: int = 40
              ) -> MultigeneFit:
    """Select, choose and refine a term model on (U, y) (see the module); ``extra`` are the
    evolved genes (trees over the regressors). Three selection paths are scored: the linear
    terms, the polynomial library, the library with the evolved genes. Raises ModelError
    when every candidate diverges in free run on the training record."""
    rec = Record(U, y, lags)
    m, n = lags.max_lag, y.size
    cut = max(m + 2 * lags.n_regressors + 2, int(round(n * (1.0 - float(carve)))))
    if n - cut < max(8, 2 * m):
        need = m + 2 * lags.n_regressors + 2 + max(8, 2 * m)
        raise DataError(f"the training record is too short for GEP-NARX's multigene method: "
                        f"{n} samples, at least {need} with these orders (its last quarter "
                        f"chooses the model)")
    phi, target = dynamic.regressors(U, y, lags)
    lib = library(lags.n_regressors, degree)
    pools = {"linear": library(lags.n_regressors, 1), "polynomial": lib}
    extra = bounded_genes(extra, phi)
    if extra:
        pools["polynomial and evolved genes"] = [*lib, *extra]
    archive = [c for label, pool in pools.items()
               for c in path_candidates(pool, phi, target, rec, cut, label, max_terms,
                                        criterion)]
    archive += semp_candidates(pools[list(pools)[-1]], phi, target, rec, cut,
                               "simulation-error selection", max_terms)
    est = Record(U[:cut], y[:cut], lags)
    ranked = sorted((c for c in archive if math.isfinite(c.estimation)),
                    key=lambda c: (c.carve, c.size))[:int(refine_top)]
    for c in ranked:
        th = refine(c.sims, c.theta, est, max_nfev=max_nfev)
        archive.append(score(c.model, th, rec, cut, "refined on the estimation part", c.sims))
    chosen = choose(archive)
    if chosen is None:
        raise ModelError("every GEP-NARX term model diverges in free run on the training "
                         "record")
    final = finish(chosen, rec, cut, phi, max_nfev, archive)
    return MultigeneFit(final.model, final.theta, final.whole * rec.std ** 2, archive, final,
                        len(archive))


def finish(chosen: Candidate, rec: Record, cut: int, phi: np.ndarray, max_nfev: int,
           archive: list[Candidate]) -> Candidate:
    """The chosen structure refined on the free-run error of the whole training record (kept
    where that error falls), without its negligible terms; the new rows go to ``archive``."""
    theta = refine(chosen.sims, chosen.theta, rec, max_nfev=max_nfev)
    final = score(chosen.model, theta, rec, cut, "refined on the training record", chosen.sims)
    if not final.whole < chosen.whole:
        final = chosen
    else:
        archive.append(final)
    pruned = prune(final.model, final.theta, phi)
    if pruned is not None:
        final = score(*pruned, rec, cut, final.stage + ", negligible terms dropped")
        archive.append(final)
    return final


# ------------------------------------------------------------------------ evolution and orders
def unwrap(gene: Tree) -> Tree:
    """The gene tree of a weighted formula's folded gene ``w * T`` (T itself otherwise)."""
    if gene[0] == "f" and gene[1] == "mul" and gene[2][0][0] == "c":
        return gene[2][1]
    return gene


def _reads_a_regressor(t: Tree) -> bool:
    return t[0] == "x" or (t[0] == "f" and any(_reads_a_regressor(c) for c in t[2]))


def evolved_genes(engine: Any, phi: np.ndarray, target: np.ndarray, names: list[str],
                  every: int, size: int) -> tuple[list[Tree], list[dict[str, Any]]]:
    """The distinct genes (of non-zero weight, reading a regressor) of the ``size`` best
    chromosomes of every run's population, every ``every`` generations, as the steady
    multigene engine (``engine``, a GEPRegressor with the weighted linker) evolves them on the
    one-step table (:func:`gepwb.engine.narx_fitness.evolve_archive`); and one row per run."""
    archive, runs = nf.evolve_archive(engine, phi, target, names, every, size)
    genes: dict[Tree, None] = {}
    for formula in archive:
        for g in formula.genes:
            t = unwrap(g)
            if _reads_a_regressor(t):
                genes.setdefault(t, None)
    return list(genes), runs


def order_error(U: np.ndarray, y: np.ndarray, lags: Lags, cut: int, degree: int = 2) -> float:
    """Free-run MSE / var(y) on ``y[cut:]`` (simulated from the start of the record) of the
    sparse polynomial NARX that :func:`frols` selects on ``y[:cut]``, its size by the
    criterion; inf when it diverges or the record is too short for these orders."""
    m = lags.max_lag
    if cut - m < 4 * lags.n_regressors + 4 or y.size - cut < 2 * m + 2:
        return math.inf
    rec = Record(U, y, lags)
    phi, target = dynamic.regressors(U, y, lags)
    terms, cols = candidate_columns(library(lags.n_regressors, degree), phi)
    P = np.column_stack([np.ones(phi.shape[0]), cols])
    path = frols(P[:cut - m], target[:cut - m], 40)
    if not path.order:
        return math.inf
    model, theta = prefix_model(path, terms, max(path.best_size(), 1), lags)
    return free_run_errors(Simulators(model, m), theta, rec, cut)[1]


#: the columns of ``pareto.csv`` (the accuracy/size archive of the dynamic run folder)
ARCHIVE_COLUMNS = ("terms", "nodes", "stage", "estimation_free_run_nmse", "carve_free_run_nmse",
                   "training_free_run_nmse", "front", "chosen", "formula")


def on_front(c: Candidate, archive: Sequence[Candidate]) -> bool:
    """True when no other model of the archive is as small and has a lower carve-out error,
    or is smaller with one as low (the accuracy/size front)."""
    return math.isfinite(c.carve) and not any(
        (o.size <= c.size and o.carve < c.carve) or (o.size < c.size and o.carve <= c.carve)
        for o in archive)


def archive_rows(fit: MultigeneFit, names: Sequence[str]) -> list[dict[str, Any]]:
    """One row per scored model (NMSE: free-run MSE / var of the training output; inf where
    it diverged), the chosen one marked."""
    rows = []
    for c in fit.archive:
        rows.append({"terms": len(c.model.terms) + int(c.model.intercept), "nodes": c.size,
                     "stage": c.stage, "estimation_free_run_nmse": c.estimation,
                     "carve_free_run_nmse": c.carve, "training_free_run_nmse": c.whole,
                     "front": on_front(c, fit.archive), "chosen": c is fit.chosen,
                     "formula": to_sympy_string(c.model.formula(c.theta, names))})
    return rows


#: the orders the multigene method's selection tries: na, nb in 1..4, delay nk 0 or 1
ORDER_GRID = tuple({"na": na, "nb": nb, "nk": nk}
                   for nk in (1, 0) for na in (1, 2, 3, 4) for nb in (1, 2, 3, 4))


def select_orders(u: Any, y: Any, holdout: float, grid: Sequence[dict[str, Any]]
                  ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The grid entry whose sparse polynomial NARX (:func:`order_error`), selected on the
    training record less its last ``holdout`` share, simulates that tail best (the first
    entry within :data:`TIE` of the best: the grid runs from small orders to large). Each
    entry gives every input the same nb and nk."""
    U = dynamic.as_inputs(u)
    y = np.asarray(y, dtype=float).ravel()
    cut = int(round(y.size * (1.0 - holdout)))
    scale = Record(U, y, Lags(1, 1, 1, U.shape[1])).std ** 2  # NMSE -> MSE
    rows = []
    for g in grid:
        try:
            lags = Lags(g["na"], g["nb"], g["nk"], U.shape[1])
            err = order_error(U, y, lags, cut)
        except Exception:  # noqa: BLE001 - orders this record cannot carry: not a candidate
            err = math.inf
        rows.append({**g, "tail_free_run_MSE": err * scale})
    low = min(r["tail_free_run_MSE"] for r in rows)
    best = next(i for i, r in enumerate(rows)
                if r["tail_free_run_MSE"] <= low * (1.0 + TIE) + 1e-24 * scale)
    return dict(grid[best]), rows


def stability(formula: Formula, lags: Lags, phi: np.ndarray, names: Sequence[str],
              max_boxes: int = 1024) -> dict[str, Any]:
    """The contraction certificate of a fitted map over the training regressors' box: an
    interval bound (:func:`gepwb.engine.derivatives.interval_tree`) of
    ``sum_k |df/dy(t-k)|`` on every cell of the box halved along each regressor (one cell when
    that makes more than ``max_boxes``); below 1 on every cell, the map is a contraction in the
    past outputs there (a free run that stays in the box forgets its initial outputs).
    Otherwise "not certified", with the bound found."""
    lo, hi = np.min(phi, axis=0), np.max(phi, axis=0)
    R = lo.size
    cells = np.array(np.meshgrid(*[[0, 1]] * R, indexing="ij")).reshape(R, -1).T \
        if 2 ** R <= max_boxes else np.zeros((1, R), dtype=int)
    split = 2 if cells.shape[0] > 1 else 1
    width = (hi - lo) / split
    blo, bhi = lo + cells * width, lo + (cells + 1) * width
    tree = formula_tree(formula)
    try:
        total = np.zeros(cells.shape[0])
        for k in range(int(lags.na)):
            dlo, dhi = interval_tree(diff(tree, k), blo, bhi)
            total = total + np.maximum(np.abs(dlo), np.abs(dhi))
        bound = float(np.max(total)) if total.size else 0.0
    except NoDerivative:
        bound = math.inf
    certified = bool(np.isfinite(bound) and bound < 1.0)
    return {"certified": certified, "bound_sum_abs_df_dy": bound if math.isfinite(bound)
            else None, "cells": int(cells.shape[0]),
            "box": {n: [float(a), float(b)] for n, a, b in zip(names, lo, hi, strict=True)},
            "statement": ("contraction: sum over k of |df/dy(t-k)| < 1 on the training box"
                          if certified else "not certified: the interval bound of sum over k "
                          "of |df/dy(t-k)| on the training box is not below 1; the free run "
                          "of the training record was checked (it does not diverge)")}
