"""Argument helpers shared by sub-commands."""

from __future__ import annotations

import argparse
import math

from gepwb.errors import GepwbError


def csv_list(text: str) -> list[str]:
    """``"a,b, c"`` -> ``["a", "b", "c"]``."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return items


def add_split_args(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--test-frac`` or ``--test-size`` (exclusive): the held-out rows of a random split."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--test-frac", type=float, default=None,
                   help="fraction of the rows held out as the test set (default: no test set)")
    g.add_argument("--test-size", type=int, default=None,
                   help="number of rows held out as the test set, e.g. 18 of 81 (default: no "
                   "test set)")


def positive_int(text: str) -> int:
    """A positive integer flag (a count)."""
    v = checked_int(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return v


def nonneg_int(text: str) -> int:
    v = checked_int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return v


#: the seeds a command accepts (numpy, torch and the stdlib all take this range)
MAX_SEED = 2**32 - 1
#: largest magnitude of a number flag: beyond it the engine's sums and squares overflow
MAX_FLAG_MAGNITUDE = 1e100


def finite_float(text: str) -> float:
    """A number flag: finite (no nan, inf) and at most :data:`MAX_FLAG_MAGNITUDE` in size."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    if abs(v) > MAX_FLAG_MAGNITUDE:
        raise argparse.ArgumentTypeError(
            f"expected a number of magnitude at most {MAX_FLAG_MAGNITUDE:g}, got {text!r}")
    return v


def seed_int(text: str) -> int:
    """A seed: an integer from 0 to :data:`MAX_SEED`."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed must be an integer from 0 to {MAX_SEED}, "
                                         f"got {text}")
    return v


def checked_int(text: str) -> int:
    """An integer flag of at most 18 digits (a count, an order, a size)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if abs(v) >= 10**18:
        raise argparse.ArgumentTypeError(f"expected an integer below 10**18, got {text[:30]}")
    return v


def harden_numbers(parser: argparse.ArgumentParser) -> None:
    """Give every number flag of every command a checked type: ``float`` becomes
    :func:`finite_float`, ``int`` :func:`seed_int` for a seed and :func:`checked_int` else, so
    ``--seed -1``, ``--target-fitness nan`` or ``--speed inf`` are one-line usage errors."""
    for leaf in _leaf_parsers(parser):
        for action in leaf._actions:
            if action.type is float:
                action.type = finite_float
            elif action.type is int:
                action.type = seed_int if action.dest.endswith("seed") else checked_int


def require(cond: bool, message: str) -> None:
    if not cond:
        raise GepwbError(message)


# ----------------------------------------------------------------------------- outputs
# (owned by the "reliability" work: every command that writes is reserved by main() before it
# computes anything, through gepwb.runfolder; see install_output_options)

#: the attribute on a parsed Namespace that says how main() reserves the command's output
OUTPUT_SPEC = "_gepwb_output"
#: commands whose --out is a folder of named files (an existing folder is fine), not a run folder
FILES_COMMANDS = ("gepwb rig", "gepwb simulate")
#: options that name input files (--sep is added where one of them exists)
DATA_OPTIONS = ("data", "validate", "steady", "train", "throttle_trace")


def _rig_files(args: argparse.Namespace) -> list[str]:
    from rig import protocols

    stem = getattr(args, "name", None) or protocols.FILE_NAMES[args.kind]
    return [f"{stem}.csv", f"{stem}.meta.json"]


def add_out_option(
    parser: argparse.ArgumentParser,
    *,
    kind: str = "run",
    option: str = "--out",
    required: bool = True,
    help: str | None = None,
) -> None:
    """``--out`` (a ``run`` folder, a folder of ``files`` or one ``file``) and ``--overwrite``.

    main() reserves the output before the command runs (:func:`gepwb.runfolder.reserve`), so
    a bad target is refused in one line before any computation.
    """
    defaults = {"run": "run folder to write (new, or an earlier gepwb run with --overwrite)",
                "files": "folder to write the files into (created if needed)",
                "file": "file to write (new, or replaced with --overwrite)"}
    parser.add_argument(option, required=required, default=None, help=help or defaults[kind])
    _add_overwrite(parser)
    parser.set_defaults(**{OUTPUT_SPEC: (kind, option.lstrip("-").replace("-", "_"))})


def _add_overwrite(parser: argparse.ArgumentParser) -> None:
    if not any("--overwrite" in a.option_strings for a in parser._actions):
        parser.add_argument("--overwrite", action="store_true",
                            help="replace an earlier gepwb output at the target (never files "
                            "gepwb did not write)")


def _leaf_parsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [parser]
    out: list[argparse.ArgumentParser] = []
    for action in subs:
        for child in dict.fromkeys(action.choices.values()):
            out += _leaf_parsers(child)
    return out


def install_output_options(parser: argparse.ArgumentParser) -> None:
    """Give every command that writes ``--overwrite`` and an output spec, and every command
    that reads a CSV ``--sep``. Commands that called :func:`add_out_option` keep theirs.

    ``--out`` is a run folder, except for ``rig`` and ``simulate`` (named files into a folder);
    a ``--json FILE`` option (taking a value) is one file.
    """
    for leaf in _leaf_parsers(parser):
        dests = {a.dest: a for a in leaf._actions}
        if OUTPUT_SPEC not in leaf._defaults:
            if "out" in dests:
                files = any(leaf.prog.startswith(c) for c in FILES_COMMANDS)
                leaf.set_defaults(**{OUTPUT_SPEC: ("files" if files else "run", "out")})
                _add_overwrite(leaf)
            elif "json" in dests and dests["json"].nargs is None and not isinstance(
                    dests["json"], (argparse._StoreTrueAction, argparse._StoreConstAction)):
                leaf.set_defaults(**{OUTPUT_SPEC: ("file", "json")})
                _add_overwrite(leaf)
        if any(d in dests for d in DATA_OPTIONS) and "sep" not in dests:
            leaf.add_argument("--sep", default=None,
                              help="CSV separator (default: detected from the header: , ; tab |)")


def output_reservation(args: argparse.Namespace):
    """The context manager that reserves (and, on failure, cleans up) the command's output."""
    import os

    from gepwb.runfolder import reserved

    spec = getattr(args, OUTPUT_SPEC, None)
    target = getattr(args, spec[1], None) if spec else None
    if not spec or not isinstance(target, (str, os.PathLike)):
        return reserved(None)
    kind, dest = spec
    inputs = [v for k, v in vars(args).items()
              if k != dest and isinstance(v, str) and v and os.path.isfile(v)]
    files = _rig_files(args) if kind == "files" and getattr(args, "protocol", None) else ()
    checkpoint = getattr(args, "checkpoint", None)
    if kind == "run" and isinstance(checkpoint, str) and checkpoint:
        real_out = os.path.realpath(target)
        real_ck = os.path.realpath(checkpoint)
        if real_ck == real_out or real_ck.startswith(real_out.rstrip(os.sep) + os.sep):
            from gepwb.runfolder import OutputError

            raise OutputError(f"--checkpoint {checkpoint} is inside --out {target}, which is "
                              "replaced at the end; put the checkpoint beside the run folder")
    role = "--json file" if dest == "json" else None
    return reserved(target, kind=kind, overwrite=bool(getattr(args, "overwrite", False)),
                    inputs=inputs, files=files, role=role)
