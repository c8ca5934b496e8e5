"""Models outlive their runs: ``gepwb.load_run(DIR)`` gives back a run folder's formula.

    >>> import gepwb
    >>> model = gepwb.load_run("results/torque")
    >>> model.feature_names            # the run's features, in order
    >>> model.predict(X)               # 2-D array, columns in that order
    >>> model.predict({"speed_rpm": n, "throttle_pct": tp, "spark_advance_deg": sa})
    >>> model.sympy(), model.latex()

The model is rebuilt from the folder's lossless ``formula.json`` (a GEP ``evolve`` run) or from
the formula in ``parameters.json`` (an ``evolve-narx`` run), both validated on load
(:func:`gepwb.export.formula_from_json`: known primitives, arities, feature indices, feature
names); no code from the folder is imported or executed. Predictions are those of the
evaluator itself (:meth:`gepwb.engine.karva.Formula.evaluate`), so they reproduce
``formula.py`` to rounding.

A NARX run (thesis Eq. 8.17: y(t) = f(y(t-1..na), u_i(t-nk_i..t-nk_i-nb_i+1) for each input
u_i) predicts by free-run
simulation: from the record's inputs and its first ``max_lag`` measured outputs, the formula is
fed back its own outputs (:meth:`RunModel.simulate`), as ``GEPNARX.simulate`` does; samples
from a divergence on (non-finite, or beyond the fitted model's bound, which is recomputed from
the training record when it is still there unchanged) are NaN. :meth:`RunModel.one_step` gives
the one-step-ahead prediction from measured outputs.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import DataError, file_sha256, open_regular, read_csv, read_regular
from gepwb.dynamic import Lags, as_inputs, divergence_bound, free_run, one_step
from gepwb.engine.karva import Formula
from gepwb.errors import GepwbError, RunFolderError
from gepwb.export import formula_from_json, to_latex, to_sympy
from gepwb.export.names import check_feature_name, code_names
from gepwb.export.protections import box_from_record

#: bounds on what is read from a run folder (a tampered or corrupt file is refused, in one
#: line naming the limit, before it can exhaust memory, recursion or time)
MAX_JSON_BYTES = 8 << 20
MAX_FORMULA_NODES = 100_000
MAX_FORMULA_DEPTH = 2_000
MAX_NUMBER_CHARS = 64
#: constants, intercept and slope of a loaded formula: finite and at most this in magnitude
MAX_CONSTANT = 1e150
_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')


def _nesting_depth(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in JSON text (strings skipped), without recursion."""
    codes = np.frombuffer(_STRING.sub("", text).encode("utf-8"), dtype=np.uint8)
    step = np.isin(codes, (0x5B, 0x7B)).astype(np.int64) - np.isin(codes, (0x5D, 0x7D))
    return int(np.cumsum(step).max()) if step.size else 0


def loads_bounded(text: str, where: str, *, max_depth: int = 2 * MAX_FORMULA_DEPTH + 8) -> Any:
    """``json.loads`` for a run folder's file: NaN and Infinity refused, a number of more than
    :data:`MAX_NUMBER_CHARS` characters or beyond the float range refused, the nesting depth
    checked first; every refusal a :class:`RunFolderError` naming the limit."""
    depth = _nesting_depth(text)
    if depth > max_depth:
        raise RunFolderError(f"{where} is nested {depth:,} brackets deep, beyond the limit of "
                             f"{max_depth:,}")

    def number(s: str) -> float | int:
        if len(s) > MAX_NUMBER_CHARS:
            raise RunFolderError(f"{where} holds a number of {len(s):,} characters, beyond the "
                                 f"limit of {MAX_NUMBER_CHARS}")
        value = float(s) if any(c in s for c in ".eE") else int(s)
        if isinstance(value, float) and not math.isfinite(value):
            raise RunFolderError(f"{where} holds the number {s}, beyond the float range")
        return value

    def constant(s: str) -> None:
        raise RunFolderError(f"{where} holds {s}, which is not a finite number")

    try:
        return json.loads(text, parse_float=number, parse_int=number, parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise RunFolderError(f"{where} is not valid JSON (line {exc.lineno})") from None
    except RecursionError:
        raise RunFolderError(f"{where} is nested too deeply to read") from None


def _read_json(path: Path, what: str) -> Any:
    raw = read_regular(path, what, limit=MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise GepwbError(f"{what} {path} is not UTF-8 text") from None
    return loads_bounded(text, f"{what} {path}")


def _finite(value: Any, what: str, where: str) -> float:
    """A constant of formula.json (a number, or the text of one) checked finite and bounded."""
    if isinstance(value, str) and len(value) > MAX_NUMBER_CHARS:
        raise RunFolderError(f"{where}: {what} has {len(value):,} characters, beyond the limit "
                             f"of {MAX_NUMBER_CHARS}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise RunFolderError(f"{where}: {what} is not a number: {str(value)[:40]!r}") from None
    if not math.isfinite(v) or abs(v) > MAX_CONSTANT:
        raise RunFolderError(f"{where}: {what} is {str(value)[:40]}; a formula's numbers must "
                             f"be finite and at most {MAX_CONSTANT:g} in magnitude")
    return v


def check_formula_bounds(obj: Any, where: str) -> None:
    """Refuse a formula dict beyond :data:`MAX_FORMULA_NODES` nodes or
    :data:`MAX_FORMULA_DEPTH` levels, or with a constant, intercept or slope that is not
    finite or beyond :data:`MAX_CONSTANT` (walked without recursion, before the formula is
    rebuilt)."""
    if not isinstance(obj, dict):
        return
    for key in ("intercept", "slope"):
        if key in obj:
            _finite(obj[key], f"the {key}", where)
    genes = obj.get("genes")
    stack = [(g, 1) for g in genes] if isinstance(genes, list) else []
    nodes = 0
    while stack:
        node, depth = stack.pop()
        nodes += 1
        if nodes > MAX_FORMULA_NODES:
            raise RunFolderError(f"{where} holds more than {MAX_FORMULA_NODES:,} nodes (the "
                                 "limit of a formula gepwb loads)")
        if depth > MAX_FORMULA_DEPTH:
            raise RunFolderError(f"{where} is nested more than {MAX_FORMULA_DEPTH:,} levels "
                                 "deep (the limit of a formula gepwb loads)")
        if not isinstance(node, list) or len(node) < 2:
            continue  # formula_from_dict names the bad node
        if node[0] == "c":
            _finite(node[1], "a constant", where)
        elif node[0] == "f" and len(node) == 3 and isinstance(node[2], list):
            stack.extend((c, depth + 1) for c in node[2])


def read_formula(path: str | os.PathLike[str], what: str = "formula") -> Formula:
    """The :class:`Formula` of a ``formula.json`` file: a regular file (never a FIFO) of at most
    :data:`MAX_JSON_BYTES`, read by :func:`loads_bounded`, bounded by
    :func:`check_formula_bounds`, then validated by :func:`gepwb.export.formula_from_json`."""
    p = Path(path)
    raw = read_regular(p, what, limit=MAX_JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise GepwbError(f"{p} is not UTF-8 text") from None
    return formula_from_text(text, str(p))


def formula_from_text(text: str | Mapping[str, Any], where: str) -> Formula:
    """A formula JSON text (a file's, or ``parameters.json``'s ``formula_json``, which may also
    be its parsed object), bounded and validated as :func:`read_formula` does."""
    obj = loads_bounded(text, where) if isinstance(text, str) else text
    if not isinstance(obj, Mapping):
        raise RunFolderError(f"{where} is not a gepwb formula JSON (expected an object)")
    check_formula_bounds(dict(obj), where)
    with _recursion_room(MAX_FORMULA_DEPTH):
        return formula_from_json(obj)


@contextlib.contextmanager
def _recursion_room(depth: int) -> Iterator[None]:
    """Enough recursion for a formula of ``depth`` levels (a few frames per level)."""
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 4 * depth + 2000))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


def _columns(data: Any, names: Sequence[str]) -> np.ndarray:
    """``data`` by column name (a mapping or a DataFrame-like object) as (rows, len(names))."""
    cols = []
    for name in names:
        try:
            col = data[name]
        except (KeyError, IndexError, TypeError, ValueError):
            raise DataError(f"column '{name}' not found in the data") from None
        cols.append(np.asarray(col, dtype=float).ravel())
    sizes = {c.size for c in cols}
    if len(sizes) > 1:
        raise DataError(f"the columns {', '.join(names)} have different lengths")
    return np.column_stack(cols) if cols else np.empty((0, 0))


def _by_name(data: Any) -> bool:
    return isinstance(data, Mapping) or hasattr(data, "columns")


class RunModel:
    """A run folder's model: ``predict``, ``sympy``, ``latex`` and its names."""

    def __init__(self, folder: Path, formula: Formula, *, target: str | None,
                 manifest: Mapping[str, Any], narx: Mapping[str, Any] | None = None) -> None:
        self.folder = folder
        self.formula = formula
        self.target = target
        self.manifest = dict(manifest)
        self.narx = dict(narx) if narx is not None else None

    # ------------------------------------------------------------------ names
    @property
    def kind(self) -> str:
        """``"steady"`` (y = f(features)) or ``"narx"`` (a dynamic model, simulated)."""
        return "steady" if self.narx is None else "narx"

    @property
    def feature_names(self) -> list[str]:
        """The formula's inputs in order (for a NARX run, its lagged regressors)."""
        return list(self.formula.feature_names)

    @property
    def code_names(self) -> list[str]:
        """The argument names of ``formula.py`` / ``formula.c`` (safe identifiers)."""
        return code_names(self.feature_names)

    @property
    def n_features_in_(self) -> int:
        return len(self.formula.feature_names)

    @property
    def lags(self) -> Any:
        """A NARX run's orders (:class:`gepwb.dynamic.Lags`; None for a steady model)."""
        if self.narx is None:
            return None

        n = self.narx
        return Lags(n["na"], n["nb"], n["nk"], len(n["inputs"]))

    @property
    def max_lag(self) -> int:
        """Samples of measured output a NARX free run starts from (0 for a steady model)."""
        return 0 if self.narx is None else int(self.lags.max_lag)

    @property
    def inputs(self) -> list[str]:
        """A NARX run's input columns, in order (empty for a steady model)."""
        return [] if self.narx is None else list(self.narx["inputs"])

    @property
    def input_names(self) -> list[str]:
        """The data columns :meth:`predict` needs by name (a NARX run: its inputs, then its
        output, whose first :attr:`max_lag` values start the free run)."""
        if self.narx is None:
            return self.feature_names
        return [*self.narx["inputs"], self.narx["output"]]

    def __repr__(self) -> str:
        return (f"RunModel({str(self.folder)!r}, kind={self.kind!r}, target={self.target!r}, "
                f"features={self.feature_names!r})")

    # ------------------------------------------------------------------ predictions
    def predict(self, data: Any) -> np.ndarray:
        """Predictions for ``data``.

        Steady model: a 2-D array with the columns in :attr:`feature_names` order (1-D for a
        single feature), or a mapping / DataFrame with those columns by name. NARX model: the
        free-run simulation (:meth:`simulate`) from a mapping / DataFrame with the input
        columns and the output column (only its first :attr:`max_lag` values are used) or an
        array holding them in :attr:`input_names` order.
        """
        if self.narx is not None:
            width = len(self.input_names)
            X = _columns(data, self.input_names) if _by_name(data) else \
                self._array(data, width)
            return self.simulate(X[:, :-1], X[:, -1])
        X = _columns(data, self.feature_names) if _by_name(data) else \
            self._array(data, self.n_features_in_)
        if not np.all(np.isfinite(X)):
            raise DataError("the features hold NaN or inf")
        return np.asarray(self.formula.evaluate(X), dtype=float)

    def _array(self, data: Any, width: int) -> np.ndarray:
        try:
            X = np.asarray(data, dtype=float)
        except (TypeError, ValueError):
            raise DataError("the data must be numeric") from None
        if X.ndim == 1 and width == 1:
            X = X[:, None]
        if X.ndim != 2 or X.shape[1] != width:
            raise DataError(f"expected a 2-D array with {width} column(s), got shape {X.shape}")
        return X

    def _inputs(self, u: Any, what: str) -> np.ndarray:
        """The input signals as (samples, inputs): 1-D for one input, else one column each."""
        if self.narx is None:
            raise GepwbError(f"{what} needs a NARX run (gepwb evolve-narx)")
        U = as_inputs(u)
        if U.shape[1] != len(self.inputs):
            raise DataError(f"the run has {len(self.inputs)} input(s) "
                            f"({', '.join(self.inputs)}), the data {U.shape[1]}")
        return U

    def simulate(self, u: Any, y_init: Any) -> np.ndarray:
        """NARX free run: outputs fed back from the first :attr:`max_lag` values of ``y_init``;
        ``u`` is 1-D for one input, (samples, inputs) in :attr:`inputs` order for several.

        NaN from the sample where the simulation leaves the finite numbers (or the run's
        divergence bound, when its parameters record one)."""
        U = self._inputs(u, "simulate")
        y0 = np.asarray(y_init, dtype=float).ravel()
        m = self.max_lag
        if y0.size < m:
            raise DataError(f"the free run needs {m} initial outputs, got {y0.size}")
        if not np.all(np.isfinite(U)) or not np.all(np.isfinite(y0[:m])):
            raise DataError("the input or the initial outputs hold NaN or inf")
        if U.shape[0] <= m:
            out = np.full(U.shape[0], np.nan)
            out[:U.shape[0]] = y0[:U.shape[0]]
            return out
        bound = float(self.narx.get("bound") or np.inf)
        ys, _ = free_run(lambda row: float(self.formula.evaluate(row[None, :])[0]), U, y0,
                         self.lags, bound=bound)
        return ys

    def one_step(self, u: Any, y: Any) -> np.ndarray:
        """NARX one-step-ahead prediction from measured outputs (first :attr:`max_lag` kept)."""
        U = self._inputs(u, "one_step")
        y = np.asarray(y, dtype=float).ravel()
        if U.shape[0] != y.size:
            raise DataError(f"input has {U.shape[0]} samples but output has {y.size}")
        if y.size <= self.max_lag:
            return y.copy()
        return one_step(self.formula.evaluate, U, y, self.lags)

    # ------------------------------------------------------------------ forms
    def sympy(self, exact: bool = True):
        """The SymPy expression (Symbols named by the real feature names)."""
        return to_sympy(self.formula, exact=exact)

    def latex(self, digits: int | None = 6) -> str:
        """``formula.tex`` text; made faithful on the run's training rows when the data file
        named in the manifest is still there, unchanged (same SHA-256); over the run's envelope
        box (``envelope.json``) as the run wrote it (protections the box proves idle dropped)."""
        X = self.training_rows() if digits is not None else None
        return to_latex(self.formula, target=self.target, digits=digits, X=X, box=self.box())

    def box(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """The envelope box of ``envelope.json`` (validated), or None without one."""
        path = self.folder / "envelope.json"
        if self.narx is not None or not path.is_file():
            return None
        return box_from_record(_read_json(path, "envelope"), list(self.feature_names))

    def training_rows(self) -> np.ndarray | None:
        """The training rows of a steady run's data file, or None when not available as run."""
        m = self.manifest
        path, sha = m.get("data_file"), m.get("data_sha256")
        if self.narx is not None or not isinstance(path, str) or not os.path.isfile(path):
            return None
        try:
            if file_sha256(path) != sha:
                return None
            ds = read_csv(path, require=self.feature_names)
            X = ds.matrix(self.feature_names)
            rows = _train_rows(self.folder, X.shape[0])
        except (GepwbError, OSError, ValueError):
            return None
        return X if rows is None else X[rows]


def _train_rows(folder: Path, n: int) -> np.ndarray | None:
    import csv

    path = folder / "predictions.csv"
    if not path.is_file():
        return None
    with open(open_regular(path, "predictions"), encoding="utf-8", newline="") as fh:
        rows = [int(r["row"]) for r in csv.DictReader(fh) if r.get("split") == "train"]
    rows = [r for r in rows if 0 <= r < n]
    return np.array(rows, dtype=int) if rows else None


def load_run(folder: str | os.PathLike[str]) -> RunModel:
    """The model of a GEP run folder (``gepwb evolve`` or ``gepwb evolve-narx``).

    Raises :class:`GepwbError` (one line) for a missing folder, a folder without a formula, or
    a formula that does not validate. Nothing from the folder is executed.
    """
    p = Path(folder)
    if not p.is_dir():
        raise GepwbError(f"run folder not found: {p}")
    manifest_path = p / "manifest.json"
    manifest = _read_json(manifest_path, "manifest") if os.path.lexists(manifest_path) else {}
    if not isinstance(manifest, dict):
        raise GepwbError(f"manifest {manifest_path} must hold a JSON object")
    narx = None
    params_path = p / "parameters.json"
    params = _read_json(params_path, "parameters") if os.path.lexists(params_path) else None
    if os.path.lexists(p / "formula.json"):
        formula = read_formula(p / "formula.json")
    elif isinstance(params, dict) and "formula_json" in params:
        formula = formula_from_text(params["formula_json"], f"{params_path} (formula_json)")
        narx = _narx_spec(params, manifest, formula)
    else:
        raise GepwbError(f"no formula.json in {p} (not a gepwb GEP run folder?)")
    if narx is None and manifest.get("model") == "GEPNARX" and isinstance(params, dict):
        narx = _narx_spec(params, manifest, formula)
    target = manifest.get("target")
    target = target if isinstance(target, str) else None
    if target is not None:
        check_feature_name(target, "target name")
    features = manifest.get("features")
    if narx is None and isinstance(features, list) \
            and list(features) != list(formula.feature_names):
        raise GepwbError(f"{p}: manifest.json and formula.json name different features")
    if narx is not None:
        target = narx["output"]
        if "bound" not in narx:
            bound = _training_bound(manifest, narx["output"])
            if bound is not None:
                narx["bound"] = bound
    return RunModel(p, formula, target=target, manifest=manifest, narx=narx)


def _training_bound(manifest: Mapping[str, Any], output: str) -> float | None:
    """The divergence bound of the fitted NARX model (``gepwb.dynamic.divergence_bound`` of the
    training output), from the training record named in the manifest when it is unchanged."""
    files = manifest.get("data_files")
    train = files.get("train") if isinstance(files, dict) else None
    if not isinstance(train, dict):
        return None
    path, sha = train.get("path"), train.get("sha256")
    if not isinstance(path, str) or not os.path.isfile(path):
        return None
    try:
        if file_sha256(path) != sha:
            return None

        return float(divergence_bound(read_csv(path, require=[output]).column(output)))
    except (GepwbError, OSError, ValueError, ImportError):
        return None


def _order(key: str, v: Any) -> int | tuple[int, ...]:
    """An order of parameters.json: a non-negative integer, or (nb, nk) one per input."""
    def ok(x: Any) -> bool:
        return not isinstance(x, bool) and isinstance(x, int) and x >= 0

    if ok(v):
        return int(v)
    if key != "na" and isinstance(v, list) and v and all(ok(x) for x in v):
        return tuple(int(x) for x in v)
    raise GepwbError(f"parameters.json: {key} must be a non-negative integer"
                     + (" or a list of them, one per input" if key != "na" else ""))


def _narx_spec(params: Mapping[str, Any], manifest: Mapping[str, Any],
               formula: Formula) -> dict[str, Any]:
    spec: dict[str, Any] = {key: _order(key, params.get(key)) for key in ("na", "nb", "nk")}
    given = manifest.get("parameters") if isinstance(manifest.get("parameters"), dict) else {}
    inputs = given.get("inputs", params.get("inputs"))
    if inputs is None:
        inputs = [given.get("input", params.get("input"))]
    name = given.get("output", params.get("output"))
    if not isinstance(name, str) or not isinstance(inputs, list) or not inputs \
            or not all(isinstance(c, str) for c in inputs):
        raise GepwbError("the run does not record its input and output columns")
    spec["inputs"] = [check_feature_name(c, "input column") for c in inputs]
    spec["output"] = check_feature_name(name, "output column")
    spec["input"] = ",".join(spec["inputs"])
    try:
        lags = Lags(spec["na"], spec["nb"], spec["nk"], len(inputs))
    except GepwbError as exc:
        raise GepwbError(f"parameters.json: {exc}") from None
    if lags.n_regressors != len(formula.feature_names):
        raise GepwbError(f"parameters.json: the orders give {lags.n_regressors} regressors but "
                         f"the formula has {len(formula.feature_names)} inputs")
    bound = params.get("bound")
    if isinstance(bound, (int, float)) and not isinstance(bound, bool) and bound > 0:
        spec["bound"] = float(bound)
    return spec
