"""Floor 3: ``gepwb baseline ann`` as a function: the thesis's steady-state ANN (§8.2.1).

:func:`fit_ann` reads and splits the table as ``evolve`` does, checks that the chosen
normalisation can represent the target (the thesis's divides by max |y| and needs a positive
target; ``minmax`` takes any), fits :class:`baselines.ann.SteadyANN`, checks that the exported
closed form reproduces the network and writes the steady-state run folder with the formula
(§8.2.1.3) and ``weights.json``. It prints nothing.
"""

from __future__ import annotations

import contextlib
import keyword
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines import ann_export
from baselines.ann import SteadyANN
from gepwb.bundled import resolve_data
from gepwb.errors import GepwbError, ModelError
from gepwb.workflows.evolve import read_columns, split_rows
from gepwb.workflows.steady_run import split_scores, write_steady_run

THESIS_HIDDEN = {"torque": 13, "bsfc": 15}  # §8.2.1.2: 3-13-1 for T, 3-15-1 for BSFC


def default_hidden(target: str) -> int:
    """13 hidden units (the thesis's torque network), 15 for a BSFC target."""
    return THESIS_HIDDEN["bsfc"] if "bsfc" in target.lower() else THESIS_HIDDEN["torque"]


@dataclass
class AnnResult:
    model: Any
    title: str
    metrics: dict[str, dict[str, float]]
    seconds: float
    folder: Path
    n_train: int
    n_test: int


def check_normalisation(normalisation: str, target: str, y: np.ndarray) -> None:
    """The thesis's output normalisation y / round_up(max |y|) needs y > 0 everywhere."""
    if normalisation == "thesis" and y.size and float(np.min(y)) <= 0.0:
        raise GepwbError(
            f"target '{target}' has values <= 0 (min {float(np.min(y)):.6g}); the thesis's "
            "normalisation divides by max |y| and needs a positive target: use "
            "--normalisation minmax")


def fit_ann(*, data: str | os.PathLike[str], target: str, features: Sequence[str],
            out: str | os.PathLike[str], hidden: int | None = None,
            hidden_trial: range | None = None, normalisation: str = "thesis",
            restarts: int = 5, max_nfev: int = 3000, weight_decay: float = 1e-6,
            test_size: int | None = None, test_frac: float | None = None, seed: int = 0,
            split_seed: int | None = None, command: str = "gepwb baseline ann",
            stage: Callable[[str], contextlib.AbstractContextManager] | None = None
            ) -> AnnResult:
    """Fit the steady-state ANN of ``target`` on ``features`` and write its run folder."""
    features = list(features)
    check_ann_features(target, features)
    path = resolve_data(data)
    ds = read_columns(path, [*features, target])
    X, y = ds.matrix(features), ds.column(target)
    split = seed if split_seed is None else split_seed
    train, test = split_rows(ds.n_rows, test_size, test_frac, split)
    check_normalisation(normalisation, target, y[train])
    model = SteadyANN(hidden=hidden if hidden is not None else default_hidden(target),
                      normalisation=normalisation, n_restarts=restarts, max_nfev=max_nfev,
                      hidden_trial=hidden_trial, weight_decay=weight_decay, random_state=seed)
    seconds = _train(model, X[train], y[train], normalisation, stage)
    y_pred = model.predict(X)
    if not np.all(np.isfinite(y_pred)):
        raise ModelError("the fitted network gives non-finite predictions; try more --restarts "
                         "or --normalisation minmax")
    source = _checked_source(model, features, target, X, y_pred)
    params = {
        "model": "SteadyANN",
        **{k: v for k, v in model.get_params().items() if k != "hidden_trial"},
        "hidden_trial": list(hidden_trial) if hidden_trial else None,
        "hidden_used": model.hidden_, "seed": seed, "split_seed": split,
        "test_size": test_size, "test_frac": test_frac, "target": target, "features": features,
    }
    title = f"ANN {model.n_features_in_}-{model.hidden_}-1: {target}"
    folder = write_steady_run(
        out, command=command, parameters=params, data_file=path, target=target,
        features=features, y=y, y_pred=y_pred, train_idx=train, test_idx=test,
        formula_tex=ann_export.latex(model, features, target=target), formula_py=source,
        formula_txt=ann_export.to_text(model, features),
        extra_json={"weights.json": model.parameters_dict(),
                    "fit.json": {"fit_seconds": seconds, "nfev": model.nfev_,
                                 "hidden": model.hidden_}},
        title=title,
    )
    return AnnResult(model=model, title=title, metrics=split_scores(y, y_pred, train, test),
                     seconds=seconds, folder=Path(folder), n_train=int(train.size),
                     n_test=int(test.size))


def check_ann_features(target: str, features: Sequence[str]) -> None:
    """The features must be distinct Python identifiers (they name the formula's arguments)
    and exclude the target."""
    if target in features:
        raise GepwbError(f"target '{target}' is also listed as a feature; drop it from --features")
    if len(set(features)) != len(features):
        raise GepwbError(f"duplicate features in {features}")
    bad = [f for f in features if not f.isidentifier() or keyword.iskeyword(f)]
    if bad:
        raise GepwbError(f"feature names must be Python identifiers for the formula: {bad}")


def _train(model: SteadyANN, X: np.ndarray, y: np.ndarray, normalisation: str,
           stage: Callable[[str], contextlib.AbstractContextManager] | None) -> float:
    """Fit the network on the training rows; the seconds it took. A failed fit's
    :class:`ModelError` hints at ``--normalisation minmax`` where the normalisation failed."""
    t0 = time.perf_counter()
    try:
        with (stage or (lambda _: contextlib.nullcontext()))(
                "training the network (Levenberg-Marquardt)"):
            model.fit(X, y)
    except ModelError as exc:
        hint = ("; try --normalisation minmax" if "normalis" in str(exc)
                and normalisation != "minmax" else "")
        raise ModelError(f"{exc}{hint}") from None
    return time.perf_counter() - t0


def _checked_source(model: SteadyANN, features: list[str], target: str, X: np.ndarray,
                    y_pred: np.ndarray) -> str:
    """The network's closed form as Python source (§8.2.1.3), checked to reproduce its
    predictions ``y_pred`` on ``X``."""
    source = ann_export.to_python(model, features, target=target)
    check = ann_export.load_python(source)(**{f: X[:, i] for i, f in enumerate(features)})
    if not np.allclose(check, y_pred, rtol=1e-9, atol=0.0):
        raise ModelError("exported formula does not reproduce the network's predictions")
    return source
