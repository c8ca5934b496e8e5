"""``gepwb baseline hammerstein|narx|ffnn|rbf|elman``: dynamic (u -> y) baselines.

    gepwb baseline hammerstein --data TRAIN.csv [--validate VAL.csv] --input throttle_pct
        --output torque_nm [--na 4 --nb 3 --nk 1 --order 2 --hidden H ...] [--sweep]
        --seed S --out DIR

Every model is a :class:`gepwb.dynamic_model.DynamicModel`, driven through that protocol: each
option is the model parameter of the same name, passed only when given (``set_params``
refuses one the model does not take, in one line); ``--sweep`` calls the class's ``sweep``.
Each model class is imported when its command runs, so a broken module breaks only its own
command. The run folder is written by :func:`gepwb.workflows.dynamic_run.run_dynamic`.
"""

from __future__ import annotations

import argparse
import importlib
import time
from typing import Any

from gepwb.cli.common import csv_list, positive_int
from gepwb.errors import GepwbError

#: command -> (module, class, help)
MODELS: dict[str, tuple[str, str, str]] = {
    "hammerstein": ("baselines.hammerstein", "HammersteinModel",
                    "Hammerstein: polynomial nonlinearity + ARX, two-step RLS (§8.2.3)"),
    "narx": ("baselines.narx_sigmoid", "SigmoidNARX", "NARX sigmoidnet (§8.2.4)"),
    "ffnn": ("baselines.ffnn", "FFNNNARX", "feed-forward neural NARX (§8.2.5)"),
    "rbf": ("baselines.rbf", "RBFNARX", "radial-basis-function neural NARX (§8.2.5)"),
    "elman": ("baselines.elman", "ElmanNARX", "Elman recurrent network (§8.2.5)"),
}

#: Input delays --select-orders tries (unless --nk is given).
SELECT_DELAYS = (0, 1)
#: Namespace attribute listing the options of the "model parameters" group.
_MODEL_OPTIONS = "_model_options"


def register(sub: argparse._SubParsersAction) -> None:
    for name, (_, _, help_text) in MODELS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--data", required=True, help="training record (CSV)")
        p.add_argument("--validate", default=None,
                       help="independent validation record (CSV), used for scoring only")
        p.add_argument("--input", required=True, type=csv_list,
                       help="input column(s), e.g. throttle_pct or throttle_pct,speed_rpm")
        p.add_argument("--output", required=True, help="output column, e.g. torque_nm")
        m = p.add_argument_group("model parameters (default: the model's own, see its class)")
        m.add_argument("--na", type=int, default=None, help="past outputs y(t-1..na)")
        m.add_argument("--nb", type=int, default=None,
                       help="input terms u(t-nk..t-nk-nb+1), per input")
        m.add_argument("--nk", type=int, default=None, help="input delay in samples")
        m.add_argument("--order", type=positive_int, default=None,
                       help="polynomial order (Hammerstein)")
        m.add_argument("--hidden", type=int, default=None,
                       help="hidden size: sigmoid units, neurons or RBF centres")
        m.add_argument("--focus", choices=("simulation", "prediction"), default=None,
                       help="what training minimises: the free-run (simulation) error or the "
                       "one-step (prediction) error of the thesis")
        m.add_argument("--forgetting", type=float, default=None, help="RLS forgetting factor")
        m.add_argument("--p0", type=float, default=None, help="RLS initial covariance P0 = p0 I")
        m.add_argument("--max-iter", dest="max_iter", type=positive_int, default=None,
                       help="training iterations (Elman)")
        m.add_argument("--restarts", dest="n_restarts", type=positive_int, default=None,
                       help="training restarts")
        m.add_argument("--max-nfev", dest="max_nfev", type=positive_int, default=None,
                       help="Levenberg-Marquardt function evaluations per restart")
        m.add_argument("--intercept", action="store_true", default=None,
                       help="add a constant term (Hammerstein)")
        m.add_argument("--allow-unstable", dest="allow_unstable", action="store_true",
                       default=None, help="simulate an unstable identified model anyway")
        p.add_argument("--sweep", action="store_true",
                       help="also run the model's order / size sweep and write sweep.csv")
        p.add_argument("--select-orders", dest="select_orders", action="store_true",
                       help="choose the orders / size from the model's sweep grid, and the "
                       "delay nk from 0 and 1, by the free-run error on the last quarter of the "
                       "training record (never on --validate); given --na/--nk/--hidden ... are "
                       "kept")
        p.add_argument("--seed", type=int, default=0,
                       help="random seed, the model's random_state (default: 0)")
        p.add_argument("--json", action="store_true",
                       help="print the summary as one JSON object on stdout")
        p.add_argument("--out", required=True, help="run folder to write")
        p.set_defaults(func=_command(name),
                       **{_MODEL_OPTIONS: tuple(a.dest for a in m._group_actions)})


def _command(name: str):
    def run(args: argparse.Namespace) -> int:
        return run_model(name, args)

    return run


def _load(name: str) -> type:
    mod_name, cls_name, _ = MODELS[name]
    try:
        return getattr(importlib.import_module(mod_name), cls_name)
    except (ImportError, AttributeError) as exc:
        raise GepwbError(
            f"model '{name}' is not available ({mod_name}.{cls_name}: {exc})"
        ) from None


def model_params(args: argparse.Namespace) -> dict[str, Any]:
    """The model parameters given on the command line (and ``random_state`` from --seed)."""
    given = {k: getattr(args, k) for k in getattr(args, _MODEL_OPTIONS, ())
             if getattr(args, k) is not None}
    return {**given, "random_state": int(args.seed)}


def build(cls: type, params: dict[str, Any]) -> Any:
    """``cls()`` with ``params`` set; a parameter the model lacks is a one-line error."""
    model = cls()
    try:
        return model.set_params(**params)
    except ValueError:
        unknown = sorted(set(params) - set(model.get_params()))
        flags = ", ".join("--" + k.replace("_", "-") for k in unknown)
        raise GepwbError(f"{cls.__name__} takes no option {flags}") from None


def _read(path: str, u_cols: str | list[str], y_col: str):
    """(u, y) of a record: u 1-D for one input column, (samples, inputs) for several."""
    from gepwb.data import read_csv

    cols = csv_list(u_cols) if isinstance(u_cols, str) else list(u_cols)
    ds = read_csv(path, require=[*cols, y_col])
    u = ds.column(cols[0]).copy() if len(cols) == 1 else ds.matrix(cols).copy()
    return u, ds.column(y_col).copy()


def run_model(name: str, args: argparse.Namespace) -> int:
    from gepwb.bundled import resolve_data
    from gepwb.workflows.dynamic_run import run_dynamic

    t0 = time.perf_counter()
    args.data = str(resolve_data(args.data))  # a CSV or a bundled dataset's name
    if args.validate:
        args.validate = str(resolve_data(args.validate))
    cls = _load(name)
    params = model_params(args)
    train = _read(args.data, args.input, args.output)
    selected = None
    if getattr(args, "select_orders", False):
        free = [{k: v for k, v in g.items() if k not in params} for g in cls.default_grid()]
        grid = [dict(t) for t in dict.fromkeys(tuple(g.items()) for g in free if g)] or [{}]
        if "nk" not in params:  # the input delay too: 0 (direct feed-through) or 1
            grid = [{**g, "nk": nk} for g in grid for nk in SELECT_DELAYS]
        selected, _ = cls.select_orders(*train, grid=grid, **params)
        params = {**params, **selected}
    model = build(cls, params)
    validation = _read(args.validate, args.input, args.output) if args.validate else None
    sweep_rows = None
    if args.sweep:
        sweep_rows = cls.sweep(*train, *(validation or (None, None)), **params)
    data_files = {"train": args.data, **({"validation": args.validate} if args.validate else {})}
    result = run_dynamic(
        model, train, validation, args.out,
        command=f"gepwb baseline {name}",
        parameters={"model": name, "input": ",".join(args.input), "output": args.output,
                    "seed": int(args.seed), "sweep": bool(args.sweep),
                    "selected_orders": selected, **model.get_params()},
        data_files=data_files, sweep_rows=sweep_rows, output_name=args.output,
    )
    from gepwb.cli.summary import dynamic_lines, dynamic_payload, emit, seconds_text

    seconds = time.perf_counter() - t0
    emit(f"gepwb baseline {name}: {args.output} from {', '.join(args.input)}",
         [*dynamic_lines(result["metrics"]), ("time", seconds_text(seconds)),
          ("folder", str(args.out))],
         {"command": f"baseline {name}", "model": cls.__name__,
          **dynamic_payload(result["metrics"]), "seconds": seconds, "folder": str(args.out)},
         bool(getattr(args, "json", False)))
    return 0
