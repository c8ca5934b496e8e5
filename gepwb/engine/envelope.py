"""Envelope validity: is a formula finite and sane over the whole box of its inputs?

Keijzer (2003, "Improving symbolic regression with interval arithmetic and linear scaling")
showed that interval arithmetic rules out formulas that are undefined between the data points.
Here a formula is evaluated over a box of input intervals (the training inputs' bounding box or a
user's bounds) with one interval function per primitive, under the *pole rule*
(:func:`apply_interval`): a divisor interval, or a logarithm's argument, that reaches
``|x| <= 1e-10``, an ``|a|^b`` with ``a`` reaching 0 and ``b`` negative, an overflowing ``exp``,
or any intermediate interval that is not finite make the output unbounded. (The evaluator's
protections, ``a / b`` = 1 where ``|b| <= 1e-10`` and the like, hide such poles from the data
but do not make the formula a model of the engine between the grid points.) A certified formula
therefore never triggers a protection inside the box.

Verdict (:func:`check_envelope`), with the band ``[min(y) - range(y), max(y) + range(y)]`` of
the training target:

- ``"certified"``: the output interval is finite and inside the band; every value the formula
  takes in the box lies in the reported bounds (the records' interval functions,
  :mod:`gepwb.engine.intervals`, widen every bound outward by one ulp);
- otherwise a dense sample (a scrambled Sobol' sequence of ``2**15`` points plus the box's
  corners and centre, :mod:`scipy.stats.qmc`) of the evaluator's own output decides:
  ``"sampled"`` when every sample is finite and inside the band, else ``"failed"``.

Interval functions are the primitive records' (``Primitive.interval``); the node-by-node pass
with its pole rule, the whole-population pass (compiled into the numba kernel where the records
have compiled forms) and the envelope gate of evolution live in
:mod:`gepwb.engine.interval_pass` and are re-exported here. A primitive without an interval
function makes the interval unknown, so sampling decides.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import write_json
from gepwb.engine.interval_pass import (  # noqa: F401 - re-exported: the gate's users import here
    Interval,
    IntervalFn,
    _can_trigger,
    _elementwise,
    _link_and_scale,
    apply_interval,
    expresses,
    gated_evaluator,
    gene_intervals,
    inside_band,
    interval_function,
    population_bounds,
    population_intervals,
)
from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import guarded_args

ENVELOPE_FORMAT = "gepwb.envelope"
N_SAMPLES_LOG2 = 15  # 32,768 Sobol' points, plus the corners and the centre


# ----------------------------------------------------------------------------- one formula


@dataclass
class _Walk:
    unknown: set[str] = field(default_factory=set)
    protections_inactive: bool = True


def _tree_interval(t: Tree, box: Interval, walk: _Walk) -> Interval:
    if t[0] == "x":  # 1-element arrays: numpy's array loops, as for a population
        return np.array([box[0][t[1]]]), np.array([box[1][t[1]]])
    if t[0] == "c":
        return np.array([t[1]], dtype=float), np.array([t[1]], dtype=float)
    args = [_tree_interval(c, box, walk) for c in t[2]]
    k = guarded_args().get(t[1])
    if k is not None and bool(_can_trigger(args[k]).any()):
        walk.protections_inactive = False
    if interval_function(t[1]) is None:
        walk.unknown.add(t[1])
    return apply_interval(t[1], args)



def formula_interval(formula: Formula, lo: Sequence[float], hi: Sequence[float]) -> dict:
    """Output interval of ``formula`` over the box ``[lo, hi]`` (one pair per feature).

    Returns ``{"bounds": (L, U), "unknown": [...], "protections_inactive": bool}``; the last
    is True when every protected argument stays above 1e-10 in magnitude over the whole box, so
    no protection branch can trigger there.
    """
    box = (np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    walk = _Walk()
    genes = [_tree_interval(g, box, walk) for g in formula.genes]
    out = _link_and_scale(genes, formula.linker, np.array([formula.intercept], dtype=float),
                          np.array([formula.slope], dtype=float))
    return {"bounds": (float(out[0][0]), float(out[1][0])), "unknown": sorted(walk.unknown),
            "protections_inactive": walk.protections_inactive}



def target_band(y: np.ndarray) -> tuple[float, float]:
    """``[min(y) - range(y), max(y) + range(y)]``: outside it a formula "blows up"."""
    y = np.asarray(y, dtype=float)
    r = float(np.ptp(y))
    return float(y.min()) - r, float(y.max()) + r



# ----------------------------------------------------------------------------- verdict


def box_from_data(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box of the rows of ``X`` (rows, features)."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    return X.min(axis=0), X.max(axis=0)


def box_samples(lo: np.ndarray, hi: np.ndarray, seed: int = 0,
                log2_n: int = N_SAMPLES_LOG2) -> np.ndarray:
    """Scrambled Sobol' points in the box, plus its corners (up to 10 features) and centre."""
    from scipy.stats import qmc

    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    d = lo.size
    pts = qmc.Sobol(d, scramble=True, seed=seed).random_base2(log2_n)
    extra = [0.5 * np.ones((1, d))]
    if d <= 10:
        extra.append(((np.arange(2**d)[:, None] >> np.arange(d)) & 1).astype(float))
    unit = np.vstack([pts, *extra])
    return lo + unit * (hi - lo)


@dataclass(frozen=True)
class EnvelopeResult:
    """What :func:`check_envelope` found (``ok`` = certified or sampled)."""

    verdict: str
    method: str
    feature_names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    band: tuple[float, float]
    output_bounds: tuple[float, float]
    interval_bounds: tuple[float, float]
    protections_inactive: bool
    unknown_primitives: tuple[str, ...]
    n_samples: int
    worst_point: tuple[float, ...] | None

    @property
    def ok(self) -> bool:
        return self.verdict in ("certified", "sampled")


def check_envelope(
    formula: Formula, lo: Sequence[float], hi: Sequence[float], band: tuple[float, float],
    seed: int = 0, log2_n: int = N_SAMPLES_LOG2,
) -> EnvelopeResult:
    """Interval certificate, or else the dense-sample check, of ``formula`` over a box."""
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if lo_a.shape != (len(formula.feature_names),) or hi_a.shape != lo_a.shape:
        raise ValueError(f"the box needs one (low, high) per feature: {formula.feature_names}")
    if not np.all(np.isfinite(lo_a) & np.isfinite(hi_a)) or np.any(lo_a > hi_a):
        raise ValueError("the box must have finite bounds with low <= high")
    iv = formula_interval(formula, lo_a, hi_a)
    common = dict(feature_names=tuple(formula.feature_names), lower=tuple(map(float, lo_a)),
                  upper=tuple(map(float, hi_a)), band=(float(band[0]), float(band[1])),
                  interval_bounds=iv["bounds"], unknown_primitives=tuple(iv["unknown"]))
    if bool(inside_band(iv["bounds"][0], iv["bounds"][1], band)):
        return EnvelopeResult("certified", "interval", output_bounds=iv["bounds"],
                              protections_inactive=iv["protections_inactive"], n_samples=0,
                              worst_point=None, **common)
    pts = box_samples(lo_a, hi_a, seed, log2_n)
    vals = formula.evaluate(pts)
    bad = ~np.isfinite(vals) | (vals < band[0]) | (vals > band[1])
    finite = vals[np.isfinite(vals)]
    bounds = (float(finite.min()), float(finite.max())) if finite.size else (math.nan,) * 2
    if bad.any():
        mid = 0.5 * (band[0] + band[1])
        dist = np.where(np.isfinite(vals), np.abs(vals - mid), np.inf)
        worst = tuple(map(float, pts[int(np.argmax(dist))]))
        return EnvelopeResult("failed", "sampling", output_bounds=bounds,
                              protections_inactive=False, n_samples=len(pts),
                              worst_point=worst, **common)
    return EnvelopeResult("sampled", "sampling", output_bounds=bounds,
                          protections_inactive=False, n_samples=len(pts), worst_point=None,
                          **common)


def envelope_record(result: EnvelopeResult) -> dict[str, Any]:
    """The JSON-able content of ``envelope.json``."""
    box = {n: [lo, hi] for n, lo, hi in zip(result.feature_names, result.lower, result.upper,
                                            strict=True)}
    return {"format": ENVELOPE_FORMAT, "version": 1, "box": box,
            "target_band": list(result.band), "verdict": result.verdict,
            "method": result.method, "certified": result.verdict == "certified",
            "output_bounds": list(result.output_bounds),
            "interval_bounds": list(result.interval_bounds),
            "protections_inactive": result.protections_inactive,
            "unknown_primitives": list(result.unknown_primitives),
            "n_samples": result.n_samples,
            "worst_point": None if result.worst_point is None else dict(
                zip(result.feature_names, result.worst_point, strict=True))}


def write_envelope_json(path: str | os.PathLike[str], result: EnvelopeResult) -> Path:
    """Atomically write ``envelope.json`` (non-finite bounds become null)."""
    return write_json(path, envelope_record(result))


def parse_bounds(text: str, feature_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """``"speed_rpm=1500:3500,throttle_pct=50:100"`` -> (lo, hi) for every feature.

    Every feature must be named exactly once; raises ``ValueError`` with a one-line reason.
    """
    names = list(feature_names)
    lo, hi = np.full(len(names), np.nan), np.full(len(names), np.nan)
    for part in (p.strip() for p in text.split(",") if p.strip()):
        name, sep, rng = part.partition("=")
        a, sep2, b = rng.partition(":")
        if not sep or not sep2 or name not in names:
            raise ValueError(f"bad bound {part!r}: expected NAME=LOW:HIGH with NAME in "
                             f"{', '.join(names)}")
        try:
            low, high = float(a), float(b)
        except ValueError:
            raise ValueError(f"bad bound {part!r}: LOW and HIGH must be numbers") from None
        k = names.index(name)
        if not np.isnan(lo[k]):
            raise ValueError(f"bound for {name!r} given twice")
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ValueError(f"bad bound {part!r}: need finite LOW <= HIGH")
        lo[k], hi[k] = low, high
    missing = [n for n, v in zip(names, lo, strict=True) if np.isnan(v)]
    if missing:
        raise ValueError(f"no bound for {', '.join(missing)}")
    return lo, hi
