"""The ``gepwb`` entry point: one sub-command per module in :data:`COMMAND_MODULES`.

Each module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a
callable taking the parsed arguments and returning an exit code. Problems the user can fix
(:class:`gepwb.errors.GepwbError`) print one line on stderr and exit with code 2.
"""

from __future__ import annotations

import argparse
import importlib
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
)


def build_parser() -> argparse.ArgumentParser:
    from gepwb import __version__

    parser = argparse.ArgumentParser(
        prog="gepwb",
        description="Gene Expression Programming workbench for engine modelling and "
        "system identification.",
    )
    parser.add_argument("--version", action="version", version=f"gepwb {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except GepwbError as exc:
        print(f"gepwb: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("gepwb: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
