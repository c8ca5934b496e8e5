"""``gepwb datasets``: list the bundled datasets that ``--data NAME`` accepts.

    gepwb datasets                   # name, rows, protocol, columns
    gepwb datasets --path prbs_2000  # the file a name stands for (for other tools)
    gepwb datasets --json            # the list as one JSON object
"""

from __future__ import annotations

import argparse

from gepwb.cli.options import Formatter


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("datasets", help="list the bundled datasets (usable as --data NAME)",
                       formatter_class=Formatter,
                       description="The synthetic rig datasets shipped with gepwb; any command's "
                       "--data takes their name.")
    p.add_argument("--path", metavar="NAME", default=None,
                   help="print only the file that dataset NAME stands for")
    p.add_argument("--json", action="store_true",
                   help="print the list as one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gepwb.bundled import bundled_dir, list_bundled, resolve_data
    from gepwb.cli.summary import emit
    from gepwb.errors import GepwbError

    if args.path is not None:
        print(resolve_data(args.path).resolve())
        return 0
    items = list_bundled()
    if not items:
        raise GepwbError("no bundled datasets found (this installation lacks gepwb/datasets)")
    folder = bundled_dir()
    payload = {"command": "datasets", "folder": str(folder),
               "datasets": [{"name": d.name, "rows": d.n_rows, "protocol": d.protocol,
                             "columns": list(d.columns), "path": str(d.path)} for d in items]}
    if args.json:
        emit("", [], payload, True)
        return 0
    width = max(len(d.name) for d in items)
    print(f"gepwb datasets: {len(items)} bundled in {folder} "
          "(use the name with --data)")
    for d in items:
        print(f"  {d.name.ljust(width)}  {d.n_rows:5d} rows  {d.protocol or '-':13s} "
              f"{', '.join(d.columns)}")
    return 0
