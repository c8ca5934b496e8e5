"""``gepwb baseline hammerstein|narx|ffnn|rbf|elman``: dynamic (u -> y) baselines.

    gepwb baseline hammerstein --data TRAIN.csv [--validate VAL.csv] --input throttle_pct
        --output torque_nm [--na 4 --nb 3 --nk 1 --order 2 --hidden H ...] [--sweep]
        --seed S --out DIR

Each model class is imported when its command runs, so a missing or broken module breaks only
its own command. Options are passed to the class only when its ``get_params()`` knows them; an
option the model does not take is an error. The run folder is written by
:func:`gepwb.workflows.dynamic_run.run_dynamic`.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
from typing import Any

from gepwb.cli.common import positive_int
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

#: CLI option -> estimator parameter names it may map to (first one the model has wins).
OPTION_PARAMS: dict[str, tuple[str, ...]] = {
    "na": ("na",),
    "nb": ("nb",),
    "nk": ("nk",),
    "order": ("order",),
    "hidden": ("hidden", "n_hidden", "hidden_size", "n_units", "units", "max_centres"),
    "forgetting": ("forgetting",),
    "p0": ("p0",),
    "intercept": ("intercept",),
    "allow_unstable": ("allow_unstable",),
    "max_iter": ("max_iter", "epochs", "n_iter", "max_epochs"),
    "restarts": ("restarts", "n_restarts"),
    "max_nfev": ("max_nfev",),
}


def register(sub: argparse._SubParsersAction) -> None:
    for name, (_, _, help_text) in MODELS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--data", required=True, help="training record (CSV)")
        p.add_argument("--validate", default=None, help="independent validation record (CSV)")
        p.add_argument("--input", required=True, help="input column, e.g. throttle_pct")
        p.add_argument("--output", required=True, help="output column, e.g. torque_nm")
        p.add_argument("--na", type=int, default=None, help="past outputs y(t-1..na)")
        p.add_argument("--nb", type=positive_int, default=None,
                       help="input terms u(t-nk..t-nk-nb+1)")
        p.add_argument("--nk", type=int, default=None, help="input delay in samples")
        p.add_argument("--order", type=positive_int, default=None,
                       help="polynomial order (Hammerstein)")
        p.add_argument("--hidden", type=positive_int, default=None,
                       help="hidden units / sigmoid units")
        p.add_argument("--forgetting", type=float, default=None, help="RLS forgetting factor")
        p.add_argument("--p0", type=float, default=None, help="RLS initial covariance P0 = p0 I")
        p.add_argument("--max-iter", dest="max_iter", type=positive_int, default=None,
                       help="training iterations / epochs")
        p.add_argument("--restarts", type=positive_int, default=None, help="training restarts")
        p.add_argument("--max-nfev", dest="max_nfev", type=positive_int, default=None,
                       help="Levenberg-Marquardt function evaluations per restart")
        p.add_argument("--intercept", action="store_true", default=None,
                       help="add a constant term (Hammerstein)")
        p.add_argument("--allow-unstable", dest="allow_unstable", action="store_true",
                       default=None, help="simulate an unstable identified model anyway")
        p.add_argument("--sweep", action="store_true",
                       help="also run the model's order / size sweep and write sweep.csv")
        p.add_argument("--seed", type=int, default=0, help="random seed (random_state)")
        p.add_argument("--out", required=True, help="run folder to write")
        p.set_defaults(func=_command(name))


def _command(name: str):
    def run(args: argparse.Namespace) -> int:
        return run_model(name, args)

    return run


def _load(name: str) -> tuple[Any, type]:
    mod_name, cls_name, _ = MODELS[name]
    try:
        module = importlib.import_module(mod_name)
        cls = getattr(module, cls_name)
    except (ImportError, AttributeError) as exc:
        raise GepwbError(
            f"model '{name}' is not available ({mod_name}.{cls_name}: {exc})"
        ) from None
    return module, cls


def model_kwargs(cls: type, args: argparse.Namespace) -> dict[str, Any]:
    """Constructor arguments from the CLI options that ``cls`` understands."""
    known = set(cls().get_params())
    kwargs: dict[str, Any] = {}
    for option, names in OPTION_PARAMS.items():
        value = getattr(args, option, None)
        if value is None:
            continue
        target = next((n for n in names if n in known), None)
        if target is None:
            flag = "--" + option.replace("_", "-")
            raise GepwbError(f"{cls.__name__} has no parameter for {flag}")
        kwargs[target] = value
    if "random_state" in known:
        kwargs["random_state"] = int(args.seed)
    return kwargs


def _read(path: str, u_col: str, y_col: str):
    from gepwb.data import read_csv

    ds = read_csv(path, require=[u_col, y_col])
    return ds.column(u_col).copy(), ds.column(y_col).copy()


#: names under which a baseline module may offer its sweep (first found wins).
SWEEP_FUNCTIONS = ("sweep", "order_sweep", "sweep_orders", "sweep_structures", "sweep_sizes")
#: structural parameters that a sweep varies itself; never passed through ``**kwargs``.
STRUCTURE = frozenset({"na", "nb", "order", "hidden", "n_hidden", "hidden_size", "n_units",
                       "units", "max_centres"})


def _find_sweep(module: Any):
    for name in SWEEP_FUNCTIONS:
        func = getattr(module, name, None)
        if callable(func):
            return func
    raise GepwbError(f"{module.__name__} offers no sweep function")


def call_sweep(module: Any, kwargs: dict[str, Any], train, validation) -> list[dict]:
    """Call the module's sweep with the records (by parameter name or position) and the model
    options it takes: a named option whose default is a scalar is a base value and is passed; one
    whose default is a sequence is the sweep's own grid and is left alone."""
    func = _find_sweep(module)
    u, y = train
    u_val, y_val = validation if validation is not None else (None, None)
    by_name = {"u": u, "y": y, "u_train": u, "y_train": y, "u_val": u_val, "y_val": y_val,
               "u_validation": u_val, "y_validation": y_val, "train": train,
               "validation": validation}
    positional = [u, y, u_val, y_val]
    call_args: list[Any] = []
    call_kwargs: dict[str, Any] = {}
    params = list(inspect.signature(func).parameters.values())
    pos_kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    for idx, p in enumerate(q for q in params if q.kind in pos_kinds):
        if p.name in by_name:
            value = by_name[p.name]
        elif idx < len(positional):
            value = positional[idx]
        elif p.default is inspect.Parameter.empty:
            raise GepwbError(f"{module.__name__} sweep needs an argument '{p.name}' the CLI lacks")
        else:
            continue
        if p.kind == inspect.Parameter.POSITIONAL_ONLY:
            call_args.append(value)
        else:
            call_kwargs[p.name] = value
    named = {p.name: p for p in params if p.kind != inspect.Parameter.VAR_KEYWORD}
    takes_var_kw = any(p.kind == inspect.Parameter.VAR_KEYWORD for p in params)
    for key, value in kwargs.items():
        if key in call_kwargs:
            continue
        if key in named:
            if not isinstance(named[key].default, (list, tuple, range)):
                call_kwargs[key] = value
        elif takes_var_kw and key not in STRUCTURE:
            call_kwargs[key] = value
    return list(func(*call_args, **call_kwargs))


def run_model(name: str, args: argparse.Namespace) -> int:
    from gepwb.workflows.dynamic_run import run_dynamic

    module, cls = _load(name)
    kwargs = model_kwargs(cls, args)
    train = _read(args.data, args.input, args.output)
    validation = _read(args.validate, args.input, args.output) if args.validate else None
    model = cls(**kwargs)
    sweep_rows = call_sweep(module, kwargs, train, validation) if args.sweep else None
    data_files = {"train": args.data, **({"validation": args.validate} if args.validate else {})}
    result = run_dynamic(
        model, train, validation, args.out,
        command=f"gepwb baseline {name}",
        parameters={"model": name, "input": args.input, "output": args.output,
                    "seed": int(args.seed), "sweep": bool(args.sweep), **model.get_params()},
        data_files=data_files, sweep_rows=sweep_rows, output_name=args.output,
    )
    for split, block in result["metrics"].items():
        for mode in ("one_step", "free_run"):
            s = block[mode]
            if s.get("diverged"):
                print(f"{split:10s} {mode:8s} diverged at sample {s['diverged_at']}")
            else:
                print(f"{split:10s} {mode:8s} R={_fmt(s['R'])} MSE={_fmt(s['MSE'])} "
                      f"MAE={_fmt(s['MAE'])} MAPE={_fmt(s['MAPE'])}")
    print(f"wrote {args.out}")
    return 0


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.6g}"
