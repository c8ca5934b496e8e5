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

A NARX run (thesis Eq. 8.17: y(t) = f(y(t-1..na), u(t-nk..t-nk-nb+1))) predicts by free-run
simulation: from the record's input and its first ``max_lag`` measured outputs, the formula is
fed back its own outputs (:meth:`RunModel.simulate`), as ``GEPNARX.simulate`` does; samples
from a divergence on (non-finite, or beyond the fitted model's bound, which is recomputed from
the training record when it is still there unchanged) are NaN. :meth:`RunModel.one_step` gives
the one-step-ahead prediction from measured outputs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gepwb.data import DataError, file_sha256, read_csv
from gepwb.engine.karva import Formula
from gepwb.errors import GepwbError
from gepwb.export import formula_from_json, to_latex, to_sympy
from gepwb.export.names import check_feature_name, code_names


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise GepwbError(f"{what} {path} is not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise GepwbError(f"{what} {path} is not valid JSON (line {exc.lineno})") from None
    except OSError as exc:
        raise GepwbError(f"cannot read {what} {path}: {exc.strerror or exc}") from None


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
    def max_lag(self) -> int:
        """Samples of measured output a NARX free run starts from (0 for a steady model)."""
        if self.narx is None:
            return 0
        na, nb, nk = (int(self.narx[k]) for k in ("na", "nb", "nk"))
        return max(na, nk + nb - 1 if nb else 0, 1)

    @property
    def input_names(self) -> list[str]:
        """The data columns :meth:`predict` needs by name."""
        if self.narx is None:
            return self.feature_names
        return [self.narx["input"], self.narx["output"]]

    def __repr__(self) -> str:
        return (f"RunModel({str(self.folder)!r}, kind={self.kind!r}, target={self.target!r}, "
                f"features={self.feature_names!r})")

    # ------------------------------------------------------------------ predictions
    def predict(self, data: Any) -> np.ndarray:
        """Predictions for ``data``.

        Steady model: a 2-D array with the columns in :attr:`feature_names` order (1-D for a
        single feature), or a mapping / DataFrame with those columns by name. NARX model: the
        free-run simulation (:meth:`simulate`) from a mapping / DataFrame with the input and
        output columns (only the first :attr:`max_lag` outputs are used) or an (n, 2) array
        holding input and output.
        """
        if self.narx is not None:
            X = _columns(data, self.input_names) if _by_name(data) else self._array(data, 2)
            return self.simulate(X[:, 0], X[:, 1])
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

    def _regressors(self, u: np.ndarray, y: np.ndarray, t: int) -> np.ndarray:
        na, nb, nk = (int(self.narx[k]) for k in ("na", "nb", "nk"))
        return np.array([[*(y[t - i] for i in range(1, na + 1)),
                          *(u[t - nk - j] for j in range(nb))]])

    def simulate(self, u: Any, y_init: Any) -> np.ndarray:
        """NARX free run: outputs fed back from the first :attr:`max_lag` values of ``y_init``.

        NaN from the sample where the simulation leaves the finite numbers (or the run's
        divergence bound, when its parameters record one)."""
        if self.narx is None:
            raise GepwbError("simulate needs a NARX run (gepwb evolve-narx)")
        u = np.asarray(u, dtype=float).ravel()
        y0 = np.asarray(y_init, dtype=float).ravel()
        m = self.max_lag
        if y0.size < m:
            raise DataError(f"the free run needs {m} initial outputs, got {y0.size}")
        if not np.all(np.isfinite(u)) or not np.all(np.isfinite(y0[:m])):
            raise DataError("the input or the initial outputs hold NaN or inf")
        bound = float(self.narx.get("bound") or np.inf)
        ys = np.full(u.size, np.nan)
        ys[:m] = y0[:m]
        for t in range(m, u.size):
            v = float(self.formula.evaluate(self._regressors(u, ys, t))[0])
            if not np.isfinite(v) or abs(v) > bound:
                break
            ys[t] = v
        return ys

    def one_step(self, u: Any, y: Any) -> np.ndarray:
        """NARX one-step-ahead prediction from measured outputs (first :attr:`max_lag` kept)."""
        if self.narx is None:
            raise GepwbError("one_step needs a NARX run (gepwb evolve-narx)")
        u = np.asarray(u, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        out = y.copy()
        m = self.max_lag
        if u.size > m:
            rows = np.vstack([self._regressors(u, y, t) for t in range(m, u.size)])
            out[m:] = self.formula.evaluate(rows)
        return out

    # ------------------------------------------------------------------ forms
    def sympy(self, exact: bool = True):
        """The SymPy expression (Symbols named by the real feature names)."""
        return to_sympy(self.formula, exact=exact)

    def latex(self, digits: int | None = 6) -> str:
        """``formula.tex`` text; made faithful on the run's training rows when the data file
        named in the manifest is still there, unchanged (same SHA-256)."""
        X = self.training_rows() if digits is not None else None
        return to_latex(self.formula, target=self.target, digits=digits, X=X)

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
    with path.open(encoding="utf-8", newline="") as fh:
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
    manifest = _read_json(manifest_path, "manifest") if manifest_path.is_file() else {}
    if not isinstance(manifest, dict):
        raise GepwbError(f"manifest {manifest_path} must hold a JSON object")
    narx = None
    params_path = p / "parameters.json"
    if (p / "formula.json").is_file():
        try:
            text = (p / "formula.json").read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise GepwbError(f"{p / 'formula.json'} is not UTF-8 text") from None
        formula = formula_from_json(text)
    elif params_path.is_file() and isinstance(_read_json(params_path, "parameters"), dict) \
            and "formula_json" in _read_json(params_path, "parameters"):
        params = _read_json(params_path, "parameters")
        formula = formula_from_json(params["formula_json"])
        narx = _narx_spec(params, manifest, formula)
    else:
        raise GepwbError(f"no formula.json in {p} (not a gepwb GEP run folder?)")
    if narx is None and manifest.get("model") == "GEPNARX" and params_path.is_file():
        params = _read_json(params_path, "parameters")
        if isinstance(params, dict):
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
        from gepwb.dynamic import divergence_bound

        return float(divergence_bound(read_csv(path, require=[output]).column(output)))
    except (GepwbError, OSError, ValueError, ImportError):
        return None


def _narx_spec(params: Mapping[str, Any], manifest: Mapping[str, Any],
               formula: Formula) -> dict[str, Any]:
    spec: dict[str, Any] = {}
    for key in ("na", "nb", "nk"):
        v = params.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise GepwbError(f"parameters.json: {key} must be a non-negative integer")
        spec[key] = v
    want = spec["na"] + spec["nb"]
    if want != len(formula.feature_names) or want == 0:
        raise GepwbError(f"parameters.json: na + nb = {want} but the formula has "
                         f"{len(formula.feature_names)} inputs")
    given = manifest.get("parameters") if isinstance(manifest.get("parameters"), dict) else {}
    for key in ("input", "output"):
        name = given.get(key, params.get(key))
        if not isinstance(name, str):
            raise GepwbError(f"the run does not record its {key} column")
        spec[key] = check_feature_name(name, f"{key} column")
    bound = params.get("bound")
    if isinstance(bound, (int, float)) and not isinstance(bound, bool) and bound > 0:
        spec["bound"] = float(bound)
    return spec
