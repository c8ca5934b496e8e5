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
After the runs, :func:`final_model` picks the model. With ``select_final="accurate"`` (the
default, also called "validation") or ``"knee"`` the runs evolve on the training rows less a
validation carve-out (never the test set). "knee" (:func:`gepwb.engine.pareto.knee_choice`)
keeps the model where more size stops buying accuracy on the carve-out: where a node's drop of
error on the fitted rows stops paying the error a node costs on the carve-out (measured over
the whole archive) (docs/decisions, "The knee", for the figures; not yet the default).
"accurate" keeps the simplest archived model whose loss on *every* training row (the
evolution rows and the carve-out, which evolution never saw) is within ``tolerance`` of the
best such loss. Pooling the rows keeps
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
from gepwb.portable import seq_sum

#: "knee": where more size stops buying accuracy on the carve-out
#: (:func:`gepwb.engine.pareto.knee_choice`); "accurate" (the default, also called
#: "validation", the name the default value keeps): the simplest model within ``tolerance`` of
#: the best loss on every training row; "best": no carve-out, the lowest training loss
SELECT_FINAL = ("knee", "accurate", "best")
#: other names of the same rules ("validation": the name of the default value, which run
#: folders, checkpoints and the committed report record)
SELECT_FINAL_ALIASES = {"validation": "accurate"}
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
    ``select_final``: "validation" = "accurate" (the default: carve ``validation_fraction`` of
    the training rows, keep the simplest archived model within ``tolerance`` of the best loss on
    every training row, carve-out included), "knee" (the same carve-out; keep the archived model
    where more size stops buying accuracy: :func:`gepwb.engine.pareto.knee_choice`) or "best"
    (the lowest training loss, no carve-out).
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
        object.__setattr__(self, "select_final",
                           SELECT_FINAL_ALIASES.get(str(self.select_final), self.select_final))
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
    #: the knee's errors: mean squared error on the rows evolution fitted, on the carve-out,
    #: and on each bootstrap resample of the carve-out (:func:`pareto.resample_indices`)
    fit_mse: float = float("nan")
    validation_mse: float = float("nan")
    resampled: np.ndarray | None = None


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


def _mse_spec() -> Any:
    from gepwb.engine.fitness import FitnessSpec

    return FitnessSpec("mse", linear_scaling=False)


def validation_losses(cands: list[Candidate], fitness: Any, X_val: np.ndarray,
                      y_val: np.ndarray, X_all: np.ndarray | None = None,
                      y_all: np.ndarray | None = None, X_fit: np.ndarray | None = None,
                      y_fit: np.ndarray | None = None, resample: bool = True) -> None:
    """Each candidate's loss (the run's measure, its own scaling) on the validation rows; with
    ``X_all``/``y_all`` (every training row) its pooled loss; with ``X_fit``/``y_fit`` (the
    rows evolution fitted) the knee's mean squared errors: on those rows, on the validation
    rows and on each bootstrap resample of them (:func:`gepwb.engine.pareto.resample_indices`;
    only with ``resample``: the knee alone reads them, and on a million rows the draws alone
    are hundreds of MB)."""
    from gepwb.engine.fitness import losses

    mse = _mse_spec()
    knee = X_fit is not None and y_fit is not None
    draws = pareto.resample_indices(y_val.size) if knee and resample else None
    for c in cands:
        with np.errstate(all="ignore"):
            pred = np.asarray(c.formula.evaluate(X_val), dtype=float)
        c.validation_loss = float(losses(fitness, pred[None, :], y_val)[0])
        if knee:
            c.validation_mse = float(losses(mse, pred[None, :], y_val)[0])
            if draws is not None:
                c.resampled = resampled_mse(pred, y_val, draws)
            with np.errstate(all="ignore"):
                fitted = np.asarray(c.formula.evaluate(X_fit), dtype=float)
            c.fit_mse = float(losses(mse, fitted[None, :], y_fit)[0])
        if X_all is not None and y_all is not None:
            with np.errstate(all="ignore"):
                pred = np.asarray(c.formula.evaluate(X_all), dtype=float)
            c.pooled_loss = float(losses(fitness, pred[None, :], y_all)[0])


def resampled_mse(pred: np.ndarray, y: np.ndarray, draws: np.ndarray) -> np.ndarray:
    """Mean squared error of ``pred`` on each bootstrap resample ``draws[r]`` of the rows (each
    summed left to right, as :func:`gepwb.engine.fitness.losses` sums); inf for all of them
    when a prediction is not finite."""
    with np.errstate(all="ignore"):
        err = pred - y
    if not np.all(np.isfinite(err)):
        return np.full(draws.shape[0], np.inf)
    sq = (err * err)[draws]
    return seq_sum(sq) / draws.shape[1]


def knee_arrays(cands: list[Candidate], sub: Sequence[int] | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(complexity, fit MSE, validation MSE, resampled validation MSE) of the candidates
    ``sub`` (all by default), the arguments of :func:`gepwb.engine.pareto.knee_choice`."""
    idx = range(len(cands)) if sub is None else sub
    pick = [cands[i] for i in idx]
    return (np.array([c.complexity for c in pick], dtype=float),
            np.array([c.fit_mse for c in pick], dtype=float),
            np.array([c.validation_mse for c in pick], dtype=float),
            np.stack([c.resampled for c in pick], axis=1))


def _choose(cands: list[Candidate], sub: np.ndarray, rule: str, tolerance: float,
            absolute: float, knee_absolute: float = 0.0) -> int:
    """Index (into ``cands``) of the final choice among the candidates ``sub`` by ``rule``
    (:data:`SELECT_FINAL`); ``ValueError`` when no loss is finite."""
    comp = np.array([cands[i].complexity for i in sub], dtype=float)
    if rule == "knee":
        return int(sub[pareto.knee_choice(*knee_arrays(cands, sub), absolute=knee_absolute)])
    tl = np.array([cands[i].train_loss for i in sub], dtype=float)
    vl = np.array([cands[i].pooled_loss for i in sub], dtype=float) if rule == "accurate" \
        else None
    return int(sub[pareto.final_choice(comp, tl, vl, tolerance, absolute)])


def most_accurate(cands: list[Candidate], use_validation: bool) -> int:
    """Index of the archived model of lowest validation loss (of lowest training loss without
    a carve-out), ties to the simpler: the one the summary shows beside the choice; -1 when
    no loss is finite."""
    key = [(c.validation_loss if use_validation else c.train_loss) for c in cands]
    order = [i for i in sorted(range(len(cands)), key=lambda i: (key[i], cands[i].complexity))
             if np.isfinite(key[i])]
    return order[0] if order else -1


def final_model(cands: list[Candidate], lo: np.ndarray, hi: np.ndarray,
                band: tuple[float, float], tolerance: float, use_validation: bool,
                check: bool, absolute: float = 0.0,
                shape_check: Callable[[Formula], bool] | None = None,
                rule: str = "accurate", knee_absolute: float = 0.0
                ) -> tuple[int, env.EnvelopeResult | None, list[str]]:
    """Index of the final model in ``cands``, its envelope verdict and notes.

    The choice by ``rule`` when ``use_validation`` ("knee": :func:`gepwb.engine.pareto.
    knee_choice` on the mean squared errors, ``knee_absolute`` its rounding; "accurate":
    :func:`gepwb.engine.pareto.final_choice` on the pooled loss of every training row), else
    on the training loss (losses within ``absolute`` of the best count as equal), is repeated
    without a candidate that fails the dense-sample check (``check``), until one passes; if
    none does, the first choice is kept and a note says so. With ``shape_check`` (True for a
    formula that keeps every shape constraint) a candidate must pass it too, and when none
    does the index is -1 (the caller falls back on a model that keeps the constraints).
    """
    rule = rule if use_validation else "best"
    alive = np.ones(len(cands), dtype=bool)
    notes: list[str] = []
    first = None
    while alive.any():
        try:
            j = _choose(cands, np.flatnonzero(alive), rule, tolerance, absolute, knee_absolute)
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
    tl = np.array([c.train_loss for c in cands], dtype=float)
    j = int(first) if first is not None else int(np.argmin(tl))
    notes.append("no archived model passed the envelope check; kept the first choice")
    return j, env.check_envelope(cands[j].formula, lo, hi, band), notes
