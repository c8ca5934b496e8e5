"""The ``gepwb`` entry point: one sub-command per module in :data:`COMMAND_MODULES`.

Each module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed arguments and returning an exit code. Problems the user can fix
(:class:`gepwb.errors.GepwbError`) print one line on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Sequence

from gepwb.errors import GepwbError

COMMAND_MODULES: tuple[str, ...] = (
    "gepwb.cli.evolve",
    "gepwb.cli.evolve_narx",
    "gepwb.cli.export",
    "gepwb.cli.bench",
    "gepwb.cli.simulate",
    "gepwb.cli.rig",
    "gepwb.cli.baseline",
    "gepwb.cli.compare",
    "gepwb.cli.report",
    "gepwb.cli.predict",
    "gepwb.cli.datasets",
)


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line ``gepwb: error: ...`` with exit code 2, like every
    other bad input (``--help`` still prints the full usage)."""

    def error(self, message: str):  # type: ignore[override]
        command = self.prog.split(" ", 1)[1] if " " in self.prog else ""
        where = f"{command}: " if command else ""
        _error(f"{where}{message} (see {self.prog} --help)")
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    from gepwb import __version__

    parser = _Parser(
        prog="gepwb",
        description="Gene Expression Programming workbench for engine modelling and "
        "system identification.",
    )
    parser.add_argument("--version", action="version", version=f"gepwb {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    from gepwb.cli.common import harden_numbers, install_output_options

    install_output_options(parser)
    harden_numbers(parser)
    return parser


def _error(message: str) -> None:
    """Print ``gepwb: error: MESSAGE`` on one line of stderr."""
    text = " ".join(str(message).split()) or "unknown error"
    print(f"gepwb: error: {text[:2000]}", file=sys.stderr)


def _terminate_cleanly() -> None:
    """SIGTERM (``kill``, ``timeout``) unwinds like Ctrl-C, so staging folders are removed."""
    import signal

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # not the main thread
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command. Every failure is one line on stderr: exit 2 for problems the user can
    fix (bad input, a refused output), 1 for internal errors, 130 when interrupted. Set
    ``GEPWB_DEBUG=1`` (or pass ``--traceback`` first) to get the traceback instead."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = bool(os.environ.get("GEPWB_DEBUG"))
    if args_list[:1] == ["--traceback"]:
        args_list, debug = args_list[1:], True
    # deep formulas (a long head) are walked recursively by the exporters
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 20000))
    _terminate_cleanly()
    try:
        return _run(args_list)
    except KeyboardInterrupt:
        print("gepwb: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # ``gepwb export ... | head``: the reader left; no noise at exit
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:  # no traceback reaches the user
        if debug:
            raise
        return _failure(exc)


def _run(args_list: list[str]) -> int:
    """Parse ``args_list`` and run its command (the parser's help and 2 without one)."""
    parser = build_parser()
    args = parser.parse_args(args_list)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from gepwb.cli.common import output_reservation
    from gepwb.cli.console import Console
    from gepwb.cli.preflight import preflight
    from gepwb.data import csv_separator

    # library warnings of any command: caught, then said once per source in our words
    with csv_separator(getattr(args, "sep", None)), output_reservation(args), \
            Console.from_args(args).warnings():
        preflight(args)  # checkpoints, --jobs: checked before any computation
        return int(args.func(args) or 0)


def _failure(exc: Exception) -> int:
    """Say a failed command's exception on one line of stderr; its exit status: 2 for what the
    user can fix (bad input, a refused output), 1 for internal errors."""
    if isinstance(exc, GepwbError):
        _error(str(exc))
        return 2
    if isinstance(exc, OSError):
        from gepwb.runfolder import describe_oserror

        _error(describe_oserror(exc))
        return 2
    if isinstance(exc, RecursionError):
        _error("the formula is nested too deeply to process (RecursionError)")
        return 1
    if isinstance(exc, MemoryError):
        _error("out of memory")
        return 1
    _error(f"internal error ({type(exc).__name__}: {exc}); set GEPWB_DEBUG=1 for the "
           "traceback")
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
