"""GEP+ around the bare loop: envelope gate, constant optimisation, archive, final choice.

The bare generational loop (:mod:`gepwb.engine.algorithm`, Ferreira's algorithm, what
``gepwb bench ferreira`` measures) runs unchanged when ``GEPConfig.guards`` is None. With a
:class:`GuardConfig` (``GEPRegressor``'s default), :func:`install` adds, in this order:

- the **envelope gate** (:func:`gepwb.engine.envelope.gated_evaluator`): an individual whose
  output interval over the box of the training inputs (or the user's ``bounds``) is unbounded
  or leaves the band ``[min(y) - range(y), max(y) + range(y)]`` gets no fitness (Keijzer 2003);
- **constant optimisation** (:class:`gepwb.engine.constant_opt.LamarckianStep`, Levenberg-
  Marquardt on the expressed constants of the best few, written back, under the gate since the
  re-scoring goes through the gated ``evaluate``), a per-generation callback;
- the **archive** (:class:`gepwb.engine.pareto.ParetoRecorder`) of the non-dominated
  (complexity, training loss) models of every generation, returned with the run;
- **NSGA-II selection** (``selection="nsga2"``): :class:`gepwb.engine.pareto.NSGA2Selector`.

With the envelope check on, the archive admits only models that do not blow up inside the box
(:func:`archive_validity`), so a more accurate blow-up cannot push a valid model out of it.
After the runs, :func:`final_model` picks the model. With ``select_final="validation"`` the runs
evolve on the training rows less a validation carve-out (never the test set); the choice is the
simplest archived model whose loss on *every* training row (the evolution rows and the carve-out,
which evolution never saw) is within ``tolerance`` of the best such loss. Pooling the rows keeps
the carve-out's check against over-fitting without letting a dozen validation rows alone decide
(measured: the carve-out alone took models of test R 0.59 on the rig's BSFC, 63 rows, and of
test R^2 0.947 on a Saturn-map split, where the archive's lowest-training-loss models had 0.67
and 0.983; see README, "How the defaults were chosen"). The
choice is then checked on a dense sample of the box (:func:`gepwb.engine.envelope.
check_envelope`): one that blows up never wins; the next candidate is taken instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gepwb.engine import envelope as env
from gepwb.engine import pareto
from gepwb.engine.constant_opt import ConstantOptConfig, LamarckianStep
from gepwb.engine.genome import GenomeSpec
from gepwb.engine.karva import Formula, decode
from gepwb.engine.multigene import WEIGHTED, scaled_outputs
from gepwb.errors import check_choice

SELECT_FINAL = ("validation", "best")
#: "gate": interval gate in evolution and the final check; "final": the final check only;
#: "off": no check decides (the verdict is still recorded)
ENVELOPE_MODES = ("gate", "final", "off")


@dataclass(frozen=True)
class GuardConfig:
    """The GEP+ settings (defaults chosen by measurement on real engine maps: README, "How the
    defaults were chosen").

    ``envelope``: "gate" (evolution gives no fitness to an individual whose interval bound
    over the box is unbounded or outside the band, and the final candidates are checked),
    "final" (only the archive's entrants and the final candidates are checked: interval bound,
    else a dense sample; a blow-up never wins) or "off" (True and False mean "gate" and
    "off"). The default is "gate": with the compiled interval pass it costs no more CPU time
    than "final" (2.2 s against 3-5 s per Saturn-map fit of 2 x 1000 generations, LM on), and
    every final formula of those measurements was then certified by intervals;
    ``bounds``: the box as ``((lo, ...), (hi, ...))`` (None: the training inputs' bounding box);
    ``constant_optimisation`` with its budget ``optimise_best`` individuals every
    ``optimise_every`` generations, ``optimise_iterations`` LM iterations each (on by
    default: our own Levenberg-Marquardt, :mod:`gepwb.levmar`, repeats to the bit in any
    process and with or without numba);
    ``select_final``: "validation" (carve ``validation_fraction`` of the training rows, keep
    the simplest archived model within ``tolerance`` of the best loss on every training row,
    carve-out included) or "best" (the lowest training loss, no carve-out).
    """

    envelope: str | bool = "gate"
    bounds: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    #: the target band (low, high); None: from the rows evolution sees. GEPRegressor sets it
    #: from every training row (the carve-out included), as the final check does
    band: tuple[float, float] | None = None
    constant_optimisation: bool = True
    optimise_best: int = 3
    optimise_every: int = 5
    optimise_iterations: int = 10
    select_final: str = "validation"
    validation_fraction: float = 0.2
    tolerance: float = pareto.DEFAULT_TOLERANCE
    #: shape constraints (:class:`gepwb.engine.shape.ShapeConstraint`, parsed): the gate of
    #: evolution, the archive and the final choice keep them (empty: none, as before)
    shape: tuple[Any, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.envelope, (bool, np.bool_)):
            object.__setattr__(self, "envelope", "gate" if self.envelope else "off")
        check_choice("envelope", self.envelope, ENVELOPE_MODES, error=ValueError,
                     also="(or a bool)")
        check_choice("select_final", self.select_final, SELECT_FINAL, error=ValueError)
        if not 0.0 < self.validation_fraction < 1.0:
            raise ValueError("validation_fraction must be in (0, 1)")
        if self.tolerance < 0:
            raise ValueError("tolerance must be non-negative")
        if min(self.optimise_best, self.optimise_every, self.optimise_iterations) < 0 or \
                self.optimise_every == 0:
            raise ValueError("constant optimisation budget must be positive")


def box(guards: GuardConfig, XT: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The envelope: the user's bounds, else the bounding box of the training inputs."""
    if guards.bounds is not None:
        lo, hi = (np.asarray(b, dtype=float) for b in guards.bounds)
        if lo.shape != (XT.shape[0],) or hi.shape != lo.shape or np.any(lo > hi):
            raise ValueError(f"bounds need one (low <= high) per feature ({XT.shape[0]})")
        return lo, hi
    return XT.min(axis=1), XT.max(axis=1)


def install(toolbox: Any, spec: GenomeSpec, config: Any, data: Any) -> list[Callable]:
    """Gate ``toolbox.evaluate`` (in place) and return the per-generation callbacks, the
    archive recorder last; ``toolbox.pareto`` is that recorder."""
    guards: GuardConfig = config.guards
    lo, hi = box(guards, data.XT)
    target = tuple(guards.band) if guards.band is not None else env.target_band(data.y)
    if guards.envelope == "gate":
        # a weighted sum's interval adds up each gene's bound on its own, blind to cancellation
        # between genes, so there the gate asks only for a bounded output and the band is
        # left to the archive's check (interval, else the dense sample)
        band = None if config.linker == WEIGHTED else target
        toolbox.register("evaluate", env.gated_evaluator(
            toolbox.evaluate, spec, config.linker, lo, hi, band))
    if guards.shape:
        from gepwb.engine.shape import shape_gate

        toolbox.register("evaluate", shape_gate(toolbox.evaluate, spec, config.linker,
                                                guards.shape, lo, hi, _y_range(target),
                                                config.backend))
    callbacks: list[Callable] = []
    if guards.constant_optimisation and guards.optimise_best > 0 and spec.uses_constants:
        co = ConstantOptConfig(n_best=guards.optimise_best, every=guards.optimise_every,
                               max_iterations=guards.optimise_iterations,
                               linear_scaling=config.fitness.linear_scaling)
        callbacks.append(LamarckianStep(spec, co, data.XT, data.y, config.linker,
                                        toolbox.evaluate, config.backend))
    valid = None
    if guards.envelope != "off":
        valid = archive_validity(spec, config.linker, lo, hi, target,
                                 config.backend)
    if guards.shape:
        valid = _with_shape(valid, spec, config.linker, guards.shape, lo, hi,
                            _y_range(target), config.backend)
    toolbox.pareto = pareto.ParetoRecorder(spec, valid)
    callbacks.append(toolbox.pareto)
    return callbacks


def _y_range(band: tuple[float, float]) -> float:
    """range(y) from the target band ``[min - range, max + range]``."""
    return (float(band[1]) - float(band[0])) / 3.0


def _with_shape(valid: Callable[..., np.ndarray] | None, spec: GenomeSpec, linker: str,
                shape: Sequence[Any], lo: np.ndarray, hi: np.ndarray, y_range: float,
                backend: str) -> Callable[..., np.ndarray]:
    """The archive's admission: ``valid`` (the envelope's, or None) and the shape probe."""
    from gepwb.engine.shape import shape_validity

    keeps = shape_validity(spec, linker, shape, lo, hi, y_range, backend)
    if valid is None:
        return keeps

    def both(genes: np.ndarray, consts: np.ndarray, a: np.ndarray, b: np.ndarray
             ) -> np.ndarray:
        ok = np.asarray(valid(genes, consts, a, b), dtype=bool)
        rest = np.flatnonzero(ok)
        if rest.size:
            ok[rest] = keeps(genes[rest], consts[rest], np.asarray(a)[rest],
                             np.asarray(b)[rest])
        return ok

    return both


#: Sobol' points (plus corners and centre) of the archive's admission check: the same as the
#: final check's (:func:`gepwb.engine.envelope.check_envelope`), so an archived model passes it
ARCHIVE_SAMPLES_LOG2 = env.N_SAMPLES_LOG2


def archive_validity(spec: GenomeSpec, linker: str, lo: np.ndarray, hi: np.ndarray,
                     band: tuple[float, float], backend: str = "auto",
                     log2_n: int = ARCHIVE_SAMPLES_LOG2) -> Callable[..., np.ndarray]:
    """``valid(genes, consts, a, b)``: True for chromosomes that do not blow up in the box.

    An interval bound inside ``band`` certifies; otherwise the scaled output on a fixed
    scrambled Sobol' sample of the box (corners and centre included) must be finite and inside
    ``band`` everywhere: the final check's own points, so an archived model passes it (up to
    the last bits where numba's and numpy's ``exp``/``log`` differ).
    """
    pts = np.ascontiguousarray(env.box_samples(lo, hi, seed=0, log2_n=log2_n).T)
    cache: dict[bytes, tuple[float, float]] = {}

    def valid(genes: np.ndarray, consts: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        genes, consts = np.ascontiguousarray(genes), np.ascontiguousarray(consts)
        with np.errstate(all="ignore"):
            ilo, ihi = env.population_intervals(spec, genes, consts, lo, hi, linker, a, b, cache)
        ok = env.inside_band(ilo, ihi, band)
        rest = np.flatnonzero(~ok)
        if rest.size:
            v = scaled_outputs(spec, genes[rest], consts[rest], pts, linker, a[rest], b[rest],
                               backend)
            with np.errstate(all="ignore"):
                good = np.all(np.isfinite(v) & (v >= band[0]) & (v <= band[1]), axis=1)
            ok[rest] = good
        return ok

    return valid


# ----------------------------------------------------------------------------- final choice


@dataclass
class Candidate:
    """An archived model of one run."""

    formula: Formula
    complexity: int
    train_loss: float
    run: int
    genes: np.ndarray
    consts: np.ndarray
    validation_loss: float = float("nan")
    #: loss on every training row (evolution rows and validation carve-out): what the choice uses
    pooled_loss: float = float("nan")
    #: the genome spec of its run (a compact run's differs from the others')
    spec: GenomeSpec | None = None


def merged_archive(spec: GenomeSpec | Sequence[GenomeSpec], linker: str,
                   archives: Sequence[Any]) -> list[Candidate]:
    """The non-dominated (complexity, training loss) models over every run's archive;
    ``spec`` is the runs' genome spec, or one per run (compact runs have their own)."""
    specs = [spec] * len(archives) if isinstance(spec, GenomeSpec) else list(spec)
    if len(specs) != len(archives):
        raise ValueError(f"{len(specs)} genome specs for {len(archives)} runs")
    merged = pareto.empty_archive()
    for k, arch in enumerate(archives):
        if arch is None:
            continue
        merged = pareto.update_archive(merged, arch.complexity, arch.loss,
                                       [(k, item) for item in arch.items])
    out = []
    for c, f, (k, (g, cs, a, b)) in zip(merged.complexity, merged.loss, merged.items,
                                        strict=True):
        out.append(Candidate(decode(specs[k], g, cs, linker, a, b), int(c), float(f), k, g, cs,
                             spec=specs[k]))
    return out


def validation_losses(cands: list[Candidate], fitness: Any, X_val: np.ndarray,
                      y_val: np.ndarray, X_all: np.ndarray | None = None,
                      y_all: np.ndarray | None = None) -> None:
    """Each candidate's loss (the run's measure, its own scaling) on the validation rows, and
    with ``X_all``/``y_all`` (every training row) its pooled loss."""
    from gepwb.engine.fitness import losses

    for c in cands:
        with np.errstate(all="ignore"):
            pred = np.asarray(c.formula.evaluate(X_val), dtype=float)
        c.validation_loss = float(losses(fitness, pred[None, :], y_val)[0])
        if X_all is not None and y_all is not None:
            with np.errstate(all="ignore"):
                pred = np.asarray(c.formula.evaluate(X_all), dtype=float)
            c.pooled_loss = float(losses(fitness, pred[None, :], y_all)[0])


def final_model(cands: list[Candidate], lo: np.ndarray, hi: np.ndarray,
                band: tuple[float, float], tolerance: float, use_validation: bool,
                check: bool, absolute: float = 0.0,
                shape_check: Callable[[Formula], bool] | None = None
                ) -> tuple[int, env.EnvelopeResult | None, list[str]]:
    """Index of the final model in ``cands``, its envelope verdict and notes.

    The choice (:func:`gepwb.engine.pareto.final_choice`, on the pooled loss of every training
    row when ``use_validation``, else on the training loss; losses within ``absolute`` of the
    best count as equal) is repeated without a candidate that
    fails the dense-sample check (``check``), until one passes; if none does, the first choice
    is kept and a note says so. With ``shape_check`` (True for a formula that keeps every
    shape constraint) a candidate must pass it too, and when none does the index is -1 (the
    caller falls back on a model that keeps the constraints).
    """
    comp = np.array([c.complexity for c in cands], dtype=float)
    tl = np.array([c.train_loss for c in cands], dtype=float)
    vl = np.array([c.pooled_loss for c in cands], dtype=float) if use_validation else None
    alive = np.ones(len(cands), dtype=bool)
    notes: list[str] = []
    first = None
    while alive.any():
        sub = np.flatnonzero(alive)
        try:
            j = sub[pareto.final_choice(comp[sub], tl[sub], None if vl is None else vl[sub],
                                        tolerance, absolute)]
        except ValueError:  # no finite loss left
            break
        first = j if first is None else first
        result = env.check_envelope(cands[j].formula, lo, hi, band)
        if (not check or result.ok) and (shape_check is None or shape_check(cands[j].formula)):
            return int(j), result, notes
        why = (f"blows up inside the envelope ({result.verdict})" if check and not result.ok
               else "breaks a shape constraint")
        notes.append(f"archived model of complexity {cands[j].complexity} {why}; the next "
                     "candidate was taken")
        alive[j] = False
    if shape_check is not None:
        return -1, None, notes
    j = int(first) if first is not None else int(np.argmin(tl))
    notes.append("no archived model passed the envelope check; kept the first choice")
    return j, env.check_envelope(cands[j].formula, lo, hi, band), notes
