"""Shape constraints: monotone, convex, concave, positive or bounded formulas, over the box.

Shape-constrained symbolic regression (Kronberger, Olivetti de Franca, Burlacu, Haider,
Kommenda, Evolutionary Computation 30(1), 2022) bounds a model and its partial derivatives by
interval arithmetic over the input box. Here a constraint is one of

- ``increasing:X`` / ``decreasing:X``: df/dX >= 0 / <= 0 everywhere in the box;
- ``convex:X`` / ``concave:X``: d2f/dX2 >= 0 / <= 0;
- ``positive``: f > 0;  ``bounds:LO,HI``: LO <= f <= HI.

The derivative of a formula is formed by forward differentiation of its tree with the
primitives' derivative rules (:mod:`gepwb.engine.derivatives`) and bounded by the primitives'
interval forms. Verdicts (:func:`check_shape`):

- ``"certified"``: the interval bound of the quantity satisfies the constraint over the whole
  box; where the bound over the box is too loose, the box is bisected (only the undecided
  parts, each along the feature of largest smear |dq/dx_j| width_j) up to :data:`MAX_DEPTH`
  levels and :data:`MAX_BOXES` boxes, and every part is bounded again. A part's bound
  (:func:`box_bounds`) is the tightest of the natural interval bound, the bound on the face
  where q is least (greatest) along the features its gradient bound shows it monotone in, and
  the centred (mean-value) form q(m) + sum_j dq/dx_j(box) (box_j - m_j) on that face; where
  f is continuous, a pole on the box's face (sqrt at 0) bounds the derivative on one side
  (:func:`gepwb.engine.derivatives.extended_interval`) instead of not at all;
- otherwise a dense sample decides: the quantity (the derivative tree, or finite differences
  along lines of the feature when a primitive has no derivative rule) on :data:`N_DENSE_LOG2`
  scrambled Sobol' points plus the corners and centre: ``"sampled"`` when no point violates,
  else ``"violated"`` (also when an interval bound proves a violation on a part of the box).

A derivative within ``TOL_REL * range(y) / range(X)**order`` of the allowed side counts as
satisfying (rounding: a formula that does not use X has derivative exactly 0).

During evolution (:func:`shape_gate`) a cheap sampled check gives fitness 0 to an individual
whose outputs on probe lines through the box break a constraint (finite differences of the
compiled evaluator's outputs); the archive admits only individuals that pass a denser probe
(:func:`shape_validity`); the final choice (:func:`gepwb.engine.guards.final_model`) takes only a
formula that :func:`check_shapes` passes (certified or sampled).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gepwb.engine import derivatives as dv
from gepwb.engine.interval_pass import interval_function
from gepwb.engine.karva import Formula, Tree
from gepwb.errors import GepwbError

KINDS = ("increasing", "decreasing", "convex", "concave", "positive", "bounds")
TOL_REL = 1e-9
MAX_DEPTH = 64
MAX_BOXES = 4096
N_DENSE_LOG2 = 15  # 32,768 Sobol' points, plus corners and centre
ROUNDING = 64 * np.finfo(float).eps  # finite differences: relative rounding allowance


class ShapeError(GepwbError):
    """A shape constraint that cannot be read or does not fit the features."""


@dataclass(frozen=True)
class ShapeConstraint:
    """One constraint: ``low <= D^order f <= high`` (``order`` 0 is f itself, ``feature`` the
    index of the feature differentiated by); ``strict`` for ``positive`` (f > 0)."""

    text: str
    kind: str
    feature: int | None
    order: int
    low: float
    high: float
    strict: bool = False


def parse_shape(text: str, feature_names: Sequence[str]) -> ShapeConstraint:
    """``"increasing:torque_nm"`` (or decreasing, convex, concave), ``"positive"``,
    ``"bounds:LO,HI"`` -> a :class:`ShapeConstraint`; raises :class:`ShapeError`."""
    names = list(feature_names)
    kind, _, arg = str(text).strip().partition(":")
    kind, arg = kind.strip().lower(), arg.strip()
    if kind not in KINDS:
        raise ShapeError(f"bad shape constraint {text!r}: expected one of increasing:X, "
                         "decreasing:X, convex:X, concave:X, positive, bounds:LO,HI")
    if kind == "positive":
        if arg:
            raise ShapeError(f"bad shape constraint {text!r}: 'positive' takes no argument")
        return ShapeConstraint("positive", kind, None, 0, 0.0, math.inf, strict=True)
    if kind == "bounds":
        try:
            low, high = (float(v) for v in arg.split(","))
        except ValueError:
            raise ShapeError(f"bad shape constraint {text!r}: expected bounds:LO,HI") from None
        if math.isnan(low) or math.isnan(high) or low > high:
            raise ShapeError(f"bad shape constraint {text!r}: need LO <= HI")
        return ShapeConstraint(f"bounds:{low:g},{high:g}", kind, None, 0, low, high)
    if arg not in names:
        raise ShapeError(f"bad shape constraint {text!r}: {arg!r} is not one of the features "
                         f"({', '.join(names)})")
    order = 1 if kind in ("increasing", "decreasing") else 2
    up = kind in ("increasing", "convex")
    return ShapeConstraint(f"{kind}:{arg}", kind, names.index(arg), order,
                           0.0 if up else -math.inf, math.inf if up else 0.0)


def parse_shapes(items: Sequence[str] | str | None,
                 feature_names: Sequence[str]) -> tuple[ShapeConstraint, ...]:
    """Every constraint of a list (a string is one constraint; duplicates are dropped)."""
    if items is None:
        return ()
    if isinstance(items, str):
        items = [items]
    out: list[ShapeConstraint] = []
    for item in items:
        c = parse_shape(item, feature_names)
        if c not in out:
            out.append(c)
    return tuple(out)


def tolerance(c: ShapeConstraint, lo: np.ndarray, hi: np.ndarray, y_range: float) -> float:
    """The rounding allowance of a derivative constraint: ``TOL_REL * range(y) / range(X)**m``."""
    if c.order == 0:
        return 0.0
    width = float(hi[c.feature] - lo[c.feature])
    return TOL_REL * abs(y_range) / (width ** c.order if width > 0 else 1.0)


def satisfied(c: ShapeConstraint, q_lo: np.ndarray, q_hi: np.ndarray, tol: float) -> np.ndarray:
    """True where the quantity's bounds [q_lo, q_hi] lie on the allowed side."""
    low_ok = q_lo > c.low if c.strict else q_lo >= c.low - tol
    return np.asarray(low_ok & (q_hi <= c.high + tol), dtype=bool)


def broken(c: ShapeConstraint, q_lo: np.ndarray, q_hi: np.ndarray, tol: float) -> np.ndarray:
    """True where the bounds prove a violation (the quantity is outside everywhere there)."""
    low_bad = q_hi <= c.low if c.strict else q_hi < c.low - tol
    return np.asarray(low_bad | (q_lo > c.high + tol), dtype=bool)


def quantity_tree(formula: Formula, c: ShapeConstraint) -> Tree:
    """The tree of the constrained quantity: f, df/dX or d2f/dX2 (raises NoDerivative)."""
    t = dv.formula_tree(formula)
    for _ in range(c.order):
        t = dv.diff(t, int(c.feature))
    return t


@dataclass(frozen=True)
class ShapeResult:
    """The verdict on one constraint: ``points`` sampled (0 when certified), ``bounds`` of the
    quantity (the interval enclosure when certified, the sample's range otherwise)."""

    constraint: str
    verdict: str
    points: int
    bounds: tuple[float, float]
    method: str

    @property
    def ok(self) -> bool:
        return self.verdict in ("certified", "sampled")

    def record(self) -> dict[str, Any]:
        """The object of ``envelope.json``'s ``shape`` list (non-finite bounds: null)."""
        b = [v if math.isfinite(v) else None for v in self.bounds]
        return {"constraint": self.constraint, "verdict": self.verdict,
                "points": int(self.points), "bounds": b, "method": self.method}


def _used(t: Tree, out: set[int]) -> set[int]:
    if t[0] == "x":
        out.add(int(t[1]))
    elif t[0] == "f":
        for ch in t[2]:
            _used(ch, out)
    return out


@dataclass(frozen=True)
class _Quantity:
    """What a certificate bounds: ``q`` = D^m f, its ``base`` D^(m-1) f (None for m = 0),
    the features ``dims`` q uses and the trees of dq/dx_j (empty when a rule is missing)."""

    q: Tree
    base: Tree | None
    dims: np.ndarray
    grads: dict[int, Tree]
    f: Tree | None = None


def _quantity(q: Tree, base: Tree | None, f: Tree | None = None) -> _Quantity:
    """The trees of :class:`_Quantity`; ``f`` the formula (None when q is f itself)."""
    used = sorted(_used(q, set()))
    try:
        grads = {j: dv.diff(q, j) for j in used}
    except dv.NoDerivative:
        grads = {}
    dims = sorted(_used(f, set(used))) if f is not None else used
    return _Quantity(q, base, np.array(dims, dtype=np.int64), grads, f)


Bounds = tuple[np.ndarray, np.ndarray]


def _q_bounds(qt: _Quantity, blo: np.ndarray, bhi: np.ndarray, cb: np.ndarray) -> Bounds:
    """q over boxes: the extended bound (one-sided at poles) where the base is continuous, so
    that q is its derivative wherever q is defined; the pole rule's elsewhere."""
    if qt.base is None or not cb.any():
        return dv.interval_tree(qt.q, blo, bhi)
    xlo, xhi = dv.interval_tree(qt.q, blo, bhi, extended=True)
    if cb.all():
        return xlo, xhi
    slo, shi = dv.interval_tree(qt.q, blo, bhi)
    return np.where(cb, xlo, slo), np.where(cb, xhi, shi)


def _reduced(blo: np.ndarray, bhi: np.ndarray, G: dict[int, Bounds], upper: bool
             ) -> tuple[np.ndarray, np.ndarray]:
    """The face of each box where q takes its least (``upper`` False) or greatest value along
    every feature q is monotone in over the box (dq/dx_j of one sign): x_j fixed at that end."""
    rlo, rhi = blo.copy(), bhi.copy()
    for j, (glo, ghi) in G.items():
        rising, falling = glo >= 0, (ghi <= 0) & (glo < 0)
        to_lo, to_hi = (falling, rising) if upper else (rising, falling)
        rhi[to_lo, j] = blo[to_lo, j]
        rlo[to_hi, j] = bhi[to_hi, j]
    return rlo, rhi


def _mean_value(qt: _Quantity, rlo: np.ndarray, rhi: np.ndarray, G: dict[int, Bounds],
                cb: np.ndarray) -> Bounds:
    """The centred form q(box) within q(m) + sum_j dq/dx_j(box) (box_j - m_j), m the box's
    centre (the whole line where a gradient bound is not finite)."""
    mid = 0.5 * (rlo + rhi)
    lo, hi = _q_bounds(qt, mid, mid, cb)
    for j, g in G.items():
        off = dv._widen(rlo[:, j] - mid[:, j], rhi[:, j] - mid[:, j])
        term = dv._xmul(g, off)
        lo, hi = dv._widen(lo + term[0], hi + term[1])
        finite = np.isfinite(g[0]) & np.isfinite(g[1])
        lo, hi = np.where(finite, lo, -np.inf), np.where(finite, hi, np.inf)
    return lo, hi


def box_bounds(qt: _Quantity, c: ShapeConstraint, blo: np.ndarray, bhi: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, dict[int, Bounds]]:
    """Bounds of the constrained quantity over boxes (rows of ``blo``, ``bhi``), and of its
    gradient (where q is continuous). Each side is the tightest of the natural bound, the
    bound on the face q is least (greatest) on (monotonicity along the features whose
    gradient has one sign), and the centred form on that face.

    Soundness: the gradient bounds and the extended bounds hold where the function they
    differentiate is continuous over the box (:func:`gepwb.engine.derivatives.continuous`);
    a continuous function whose derivative keeps a sign wherever it exists, but for finitely
    many points of a line, is monotone along that line. A second derivative bounds nothing
    where the first is not continuous (the derivative rules treat sign(x) as constant)."""
    cq, slo, shi = dv.continuous(qt.q, blo, bhi)
    if qt.base is None:
        cb, q_lo, q_hi = cq, slo, shi
    else:
        cb, base_lo, base_hi = dv.continuous(qt.base, blo, bhi)
        q_lo, q_hi = _q_bounds(qt, blo, bhi, cb) if cb.any() else (slo, shi)
    G: dict[int, Bounds] = {}
    if qt.grads and cq.any():
        for j, g in qt.grads.items():
            glo, ghi = dv.interval_tree(g, blo, bhi, extended=True)
            G[j] = (np.where(cq, glo, -np.inf), np.where(cq, ghi, np.inf))
    for upper, want in ((False, math.isfinite(c.low)), (True, math.isfinite(c.high))):
        if not want or not G:
            continue
        rlo, rhi = _reduced(blo, bhi, G, upper)
        r = _q_bounds(qt, rlo, rhi, cb)
        m = _mean_value(qt, rlo, rhi, G, cb)
        if upper:
            q_hi = np.fmin(q_hi, np.fmin(r[1], m[1]))
        else:
            q_lo = np.fmax(q_lo, np.fmax(r[0], m[0]))
    if c.order >= 2:  # f'' >= 0 makes f convex only where f' is continuous (no |x| kink)
        q_lo, q_hi = np.where(cb, q_lo, -np.inf), np.where(cb, q_hi, np.inf)
    if qt.f is not None and _bounded(qt.f):  # a shape of f only where f is finite (its
        # bound is; unknown for a user's primitive without an interval form: not asked)
        flo, fhi = (dv.interval_tree(qt.f, blo, bhi) if qt.f is not qt.base
                    else (base_lo, base_hi))
        fin = np.isfinite(flo) & np.isfinite(fhi)
        q_lo, q_hi = np.where(fin, q_lo, -np.inf), np.where(fin, q_hi, np.inf)
    return q_lo, q_hi, G


def _bounded(t: Tree) -> bool:
    """True when every primitive of the tree has an interval form (its bound means something)."""
    if t[0] != "f":
        return True
    return interval_function(t[1]) is not None and all(_bounded(ch) for ch in t[2])


def _split_dims(blo: np.ndarray, bhi: np.ndarray, width: np.ndarray, dims: np.ndarray,
                G: dict[int, Bounds]) -> np.ndarray:
    """The feature to halve each box along: the largest smear |dq/dx_j| * width_j (Kearfott's
    rule; among unbounded smears the relatively widest side), the relatively widest side
    where no gradient bound is known."""
    w = (bhi - blo)[:, dims]
    rel = w / width[dims]
    if not G or any(int(j) not in G for j in dims):
        return dims[np.argmax(rel, axis=1)]
    with np.errstate(all="ignore"):
        smear = np.stack([np.maximum(np.abs(G[j][0]), np.abs(G[j][1])) for j in dims], axis=1)
        smear = np.where(np.isnan(smear), np.inf, smear) * w
    smear = np.where(w > 0, np.where(np.isnan(smear), np.inf, smear), -1.0)
    unbounded = np.isinf(smear)
    key = np.where(unbounded.any(axis=1)[:, None], np.where(unbounded, rel, -1.0), smear)
    return dims[np.argmax(key, axis=1)]


def _halve(blo: np.ndarray, bhi: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each box halved along its feature ``k``: twice as many boxes."""
    rows = np.arange(blo.shape[0])
    mid = 0.5 * (blo[rows, k] + bhi[rows, k])
    left_hi, right_lo = bhi.copy(), blo.copy()
    left_hi[rows, k] = mid
    right_lo[rows, k] = mid
    return np.vstack([blo, right_lo]), np.vstack([left_hi, bhi])


def certify(tree: Tree, c: ShapeConstraint, lo: np.ndarray, hi: np.ndarray, tol: float,
            max_depth: int = MAX_DEPTH, max_boxes: int = MAX_BOXES, base: Tree | None = None,
            f: Tree | None = None) -> tuple[str, tuple[float, float]]:
    """Interval verdict on the quantity ``tree`` (``base``: the tree it is the derivative of,
    None for f itself) over the box by adaptive bisection (:func:`box_bounds`,
    :func:`_split_dims`): ("certified", enclosure), ("violated", bounds of a part that breaks
    it) or ("unknown", enclosure)."""
    qt = _quantity(tree, base, f)
    width = np.where(hi > lo, hi - lo, 1.0)
    blo, bhi = lo[None, :].astype(float), hi[None, :].astype(float)
    done_lo, done_hi = [], []
    for depth in range(max_depth + 1):
        q_lo, q_hi, G = box_bounds(qt, c, blo, bhi)
        bad = broken(c, q_lo, q_hi, tol)
        if bad.any():
            j = int(np.argmax(bad))
            return "violated", (float(q_lo[j]), float(q_hi[j]))
        ok = satisfied(c, q_lo, q_hi, tol)
        done_lo.append(q_lo[ok])
        done_hi.append(q_hi[ok])
        if ok.all():
            return "certified", (float(np.concatenate(done_lo).min()),
                                 float(np.concatenate(done_hi).max()))
        rest = ~ok
        if depth == max_depth or qt.dims.size == 0 or 2 * int(rest.sum()) > max_boxes:
            break
        k = _split_dims(blo[rest], bhi[rest], width, qt.dims,
                        {j: (g[0][rest], g[1][rest]) for j, g in G.items()})
        blo, bhi = _halve(blo[rest], bhi[rest], k)
    all_lo, all_hi = np.concatenate([*done_lo, q_lo[~ok]]), np.concatenate([*done_hi, q_hi[~ok]])
    return "unknown", (float(np.nanmin(all_lo)), float(np.nanmax(all_hi)))


def line_points(lo: np.ndarray, hi: np.ndarray, k: int, n_lines: int, n_steps: int,
                seed: int = 0, edges: bool = False) -> np.ndarray:
    """Points on ``n_lines`` lines along feature ``k`` through the box (the other features
    from a scrambled Sobol' sample; with ``edges`` the first lines are the box's edges along
    ``k``, the other features at their corners, up to half the lines: a shape's worst point
    is often on the boundary), ``n_steps`` equally spaced points each, line by line: shape
    (n_lines * n_steps, features)."""
    from scipy.stats import qmc

    d = lo.size
    m = max(1, int(math.ceil(math.log2(max(n_lines, 1)))))
    base = qmc.Sobol(d, scramble=True, seed=seed).random_base2(m)[:n_lines]
    if edges:
        n_edge = min(2 ** (d - 1), n_lines // 2)
        bits = (np.arange(n_edge)[:, None] >> np.arange(d - 1)) & 1
        base[:n_edge, np.arange(d) != k] = bits
    base = lo + base * (hi - lo)
    pts = np.repeat(base, n_steps, axis=0)
    pts[:, k] = np.tile(np.linspace(lo[k], hi[k], n_steps), n_lines)
    return pts


# ----------------------------------------------------------------------------- sampled checks


def _line_quantity(c: ShapeConstraint, V: np.ndarray, h: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The quantity along lines (..., steps) by finite differences (step ``h``), and the
    rounding allowance of each of its values."""
    mag = np.abs(V)
    if c.order == 0:
        return V, np.zeros_like(V)
    if c.order == 1:
        q = (V[..., 1:] - V[..., :-1]) / h
        return q, ROUNDING * np.maximum(mag[..., 1:], mag[..., :-1]) / h
    q = (V[..., 2:] - 2.0 * V[..., 1:-1] + V[..., :-2]) / (h * h)
    big = np.maximum(np.maximum(mag[..., 2:], mag[..., 1:-1]), mag[..., :-2])
    return q, 4.0 * ROUNDING * big / (h * h)


def line_violations(c: ShapeConstraint, V: np.ndarray, h: float, tol: float) -> np.ndarray:
    """True for each leading row of ``V`` (..., lines, steps) whose values along the lines
    break the constraint somewhere (a non-finite value counts as breaking it)."""
    with np.errstate(all="ignore"):
        q, slack = _line_quantity(c, V, h)
        bad = ~np.isfinite(q) | ~satisfied(c, q, q, tol + slack)
    bad |= ~np.isfinite(V).all(axis=-1, keepdims=True)
    return bad.any(axis=(-2, -1))


class ProbeSet:
    """Probe lines for a set of constraints (one block of ``n_lines`` x ``n_steps`` points
    along each constrained feature; one along feature 0 for f's own bounds); ``XT`` are the
    points as (features, points), :meth:`violated` judges outputs on them."""

    def __init__(self, constraints: Sequence[ShapeConstraint], lo: np.ndarray, hi: np.ndarray,
                 y_range: float, n_lines: int, n_steps: int, seed: int = 0) -> None:
        self.constraints = tuple(constraints)
        self.shape = (n_lines, n_steps)
        blocks, self.steps, self.tols = [], [], []
        for c in self.constraints:
            k = 0 if c.feature is None else c.feature
            blocks.append(line_points(lo, hi, k, n_lines, n_steps, seed, edges=True))
            width = float(hi[k] - lo[k])
            self.steps.append(width / (n_steps - 1) if width > 0 else 1.0)
            self.tols.append(tolerance(c, lo, hi, y_range))
        self.XT = np.ascontiguousarray(np.vstack(blocks).T)

    @property
    def n_points(self) -> int:
        return int(self.XT.shape[1])

    def violated(self, V: np.ndarray) -> np.ndarray:
        """True for each row of outputs ``V`` (P, points) that breaks some constraint."""
        V = np.asarray(V, dtype=float)
        n = self.shape[0] * self.shape[1]
        bad = np.zeros(V.shape[0], dtype=bool)
        for j, c in enumerate(self.constraints):
            block = V[:, j * n:(j + 1) * n].reshape(V.shape[0], *self.shape)
            bad |= line_violations(c, block, self.steps[j], self.tols[j])
        return bad


def _digest(genes: np.ndarray, consts: np.ndarray) -> bytes:
    import hashlib

    return hashlib.blake2b(genes.tobytes() + consts.tobytes(), digest_size=16).digest()


def population_checker(spec: Any, linker: str, probes: ProbeSet, backend: str = "auto"
                       ) -> Callable[..., np.ndarray]:
    """``bad(genes, consts, a, b, rows)``: True for the chromosomes among ``rows`` whose
    outputs on the probes break a constraint (each chromosome judged once, remembered)."""
    from gepwb.engine.multigene import scaled_outputs

    cache: dict[bytes, bool] = {}

    def bad(genes: np.ndarray, consts: np.ndarray, a: np.ndarray, b: np.ndarray,
            rows: np.ndarray) -> np.ndarray:
        out = np.zeros(genes.shape[0], dtype=bool)
        keys = {int(i): _digest(genes[i], consts[i]) for i in rows}
        todo = np.array([i for i, k in keys.items() if k not in cache], dtype=np.int64)
        if todo.size:
            V = scaled_outputs(spec, np.ascontiguousarray(genes[todo]),
                               np.ascontiguousarray(consts[todo]), probes.XT, linker,
                               np.asarray(a)[todo], np.asarray(b)[todo], backend)
            if len(cache) > 200_000:
                cache.clear()
            for i, v in zip(todo, probes.violated(V), strict=True):
                cache[keys[int(i)]] = bool(v)
        for i, k in keys.items():
            out[i] = cache[k]
        return out

    return bad


def shape_gate(evaluate: Callable[[np.ndarray, np.ndarray], tuple], spec: Any, linker: str,
               constraints: Sequence[ShapeConstraint], lo: np.ndarray, hi: np.ndarray,
               y_range: float, backend: str = "auto", n_lines: int = 16, n_steps: int = 17
               ) -> Callable[[np.ndarray, np.ndarray], tuple]:
    """Wrap ``evaluate(genes, consts) -> (fitness, loss, a, b)``: an individual whose outputs
    on the probe lines break a constraint gets no fitness (fitness 0, loss inf)."""
    probes = ProbeSet(constraints, np.asarray(lo, float), np.asarray(hi, float), y_range,
                      n_lines, n_steps, seed=1)
    bad = population_checker(spec, linker, probes, backend)

    def gated(genes: np.ndarray, consts: np.ndarray) -> tuple:
        fit, loss, a, b = evaluate(genes, consts)
        live = np.flatnonzero(np.isfinite(loss))
        if live.size == 0:
            return fit, loss, a, b
        no = bad(genes, consts, a, b, live)
        return np.where(no, 0.0, fit), np.where(no, np.inf, loss), a, b

    return gated


def shape_validity(spec: Any, linker: str, constraints: Sequence[ShapeConstraint],
                   lo: np.ndarray, hi: np.ndarray, y_range: float, backend: str = "auto",
                   n_lines: int = 64, n_steps: int = 65) -> Callable[..., np.ndarray]:
    """``valid(genes, consts, a, b)`` for the archive: True where a denser probe than the
    gate's (other lines, finer steps) finds no violation."""
    probes = ProbeSet(constraints, np.asarray(lo, float), np.asarray(hi, float), y_range,
                      n_lines, n_steps, seed=2)
    bad = population_checker(spec, linker, probes, backend)

    def valid(genes: np.ndarray, consts: np.ndarray, a: np.ndarray, b: np.ndarray
              ) -> np.ndarray:
        return ~bad(genes, consts, a, b, np.arange(genes.shape[0]))

    return valid


# ----------------------------------------------------------------------------- one formula


def _dense_check(formula: Formula, c: ShapeConstraint, tree: Tree | None, lo: np.ndarray,
                 hi: np.ndarray, tol: float) -> ShapeResult:
    """The sampled verdict: the quantity on the dense Sobol' sample (or, without a derivative
    rule, finite differences on as many points along lines of the feature)."""
    from gepwb.engine.envelope import box_samples

    if tree is None:
        n_lines, n_steps = 256, 129
        pts = line_points(lo, hi, int(c.feature), n_lines, n_steps, seed=3)
        V = formula.evaluate(pts).reshape(1, n_lines, n_steps)
        width = float(hi[c.feature] - lo[c.feature]) or 1.0
        bad = bool(line_violations(c, V, width / (n_steps - 1), tol)[0])
        q = _line_quantity(c, V, width / (n_steps - 1))[0].ravel()
        method = "finite differences"
    else:
        pts = box_samples(lo, hi, seed=0, log2_n=N_DENSE_LOG2)
        with np.errstate(all="ignore"):
            q = formula.evaluate(pts) if c.order == 0 else dv.evaluate_tree(tree, pts)
            f_ok = np.isfinite(formula.evaluate(pts)) if c.order else True
        bad = bool((~np.isfinite(q) | ~f_ok | ~satisfied(c, q, q, tol)).any())
        method = "sampling"
    fin = q[np.isfinite(q)]
    bounds = (float(fin.min()), float(fin.max())) if fin.size else (math.nan, math.nan)
    return ShapeResult(c.text, "violated" if bad else "sampled", len(pts), bounds, method)


def check_shape(formula: Formula, c: ShapeConstraint, lo: Sequence[float],
                hi: Sequence[float], y_range: float) -> ShapeResult:
    """The verdict of one constraint on one formula over the box ``[lo, hi]`` (module doc)."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    tol = tolerance(c, lo_a, hi_a, y_range)
    ftree = dv.formula_tree(formula)
    try:
        base = None if c.order == 0 else ftree
        for _ in range(c.order - 1):
            base = dv.diff(base, int(c.feature))
        tree = ftree if base is None else dv.diff(base, int(c.feature))
    except dv.NoDerivative:
        tree = None
    if tree is not None:
        verdict, bounds = certify(tree, c, lo_a, hi_a, tol, base=base,
                                  f=None if c.order == 0 else ftree)
        if verdict != "unknown":
            return ShapeResult(c.text, verdict, 0, bounds, "interval")
    return _dense_check(formula, c, tree, lo_a, hi_a, tol)


def check_shapes(formula: Formula, constraints: Sequence[ShapeConstraint],
                 lo: Sequence[float], hi: Sequence[float], y_range: float
                 ) -> list[ShapeResult]:
    """:func:`check_shape` for every constraint (stops at nothing: every verdict is kept)."""
    return [check_shape(formula, c, lo, hi, y_range) for c in constraints]


# ----------------------------------------------------------------------------- notes, fallback


def linear_slopes(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slopes of the least-squares plane through the rows (y on every feature, an intercept)
    and their t statistics (slope / standard error; 0 where a feature is constant)."""
    A = np.column_stack([np.ones(len(y)), X])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    dof = max(len(y) - A.shape[1], 1)
    s2 = float(np.sum((y - A @ coef) ** 2)) / dof
    cov = s2 * np.linalg.pinv(A.T @ A)
    se = np.sqrt(np.maximum(np.diag(cov)[1:], 0.0))
    t = np.divide(coef[1:], se, out=np.zeros_like(se), where=se > 0)
    return coef[1:], t


def data_notes(constraints: Sequence[ShapeConstraint], X: np.ndarray, y: np.ndarray,
               names: Sequence[str]) -> list[str]:
    """Notes where the training data contradict a constraint: a monotone constraint against
    the slope of the least-squares plane through the rows (|t| > 3 the other way), bounds the
    targets leave."""
    slopes, t = linear_slopes(np.asarray(X, float), np.asarray(y, float))
    notes = []
    for c in constraints:
        if c.order == 1:
            k = int(c.feature)
            if (t[k] < -3 and c.kind == "increasing") or (t[k] > 3 and c.kind == "decreasing"):
                way = "fall" if t[k] < 0 else "rise"
                notes.append(f"the training data {way} with {names[k]} (least-squares slope "
                             f"{slopes[k]:+.4g}, t = {t[k]:+.1f}): {c.text} contradicts them, so "
                             "the model keeps the constraint at the cost of accuracy")
        elif c.order == 0:
            out = int(np.sum(~satisfied(c, y, y, 0.0)))
            if out:
                notes.append(f"{out} training target{'s' if out != 1 else ''} break {c.text}")
    return notes


def constant_formula(y: np.ndarray, constraints: Sequence[ShapeConstraint],
                     names: Sequence[str]) -> Formula:
    """A constant model that keeps every constraint: the mean target, moved into the bounds
    (a constant is increasing, decreasing, convex and concave alike)."""
    v = float(np.mean(y))
    for c in constraints:
        if c.order == 0:
            v = min(max(v, c.low), c.high)
            if c.strict and v <= c.low:
                v = c.low + max(abs(c.low), 1.0) * 1e-6 if math.isfinite(c.low) else v
    return Formula((("c", v),), "add", tuple(names), 0.0, 1.0)
