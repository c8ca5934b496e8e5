"""``gepwb predict RUN --data CSV --out CSV``: apply a saved run to new data.

    gepwb predict results/torque --data new_points.csv --out new_points_pred.csv

Writes the data's rows plus a ``y_pred`` column (a NARX run: its free-run simulation from the
record's input and first measured outputs). The run's formula is read from ``formula.json``
(validated; nothing is executed). An existing ``--out`` file is replaced only with
``--overwrite``, and never the input itself.
"""

from __future__ import annotations

import argparse

from gepwb.cli.common import add_out_option


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("predict", help="apply a saved run folder's model to a CSV",
                       description="Write the rows of --data plus a y_pred column computed by "
                       "the model of run folder RUN (gepwb evolve or evolve-narx).")
    p.add_argument("run", metavar="RUN", help="run folder of gepwb evolve or evolve-narx")
    p.add_argument("--data", required=True, help="CSV with the run's feature columns")
    add_out_option(p, kind="file", help="CSV to write (the rows plus y_pred)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gepwb.workflows.predict import predict_csv

    res = predict_csv(args.run, args.data, args.out, sep=getattr(args, "sep", None))
    what = "free-run simulation" if res["kind"] == "narx" else "predictions"
    print(f"gepwb predict: wrote {res['out']} ({res['rows']} rows, {what} in y_pred)")
    if res.get("empty"):
        from gepwb.cli.console import Console

        Console.from_args(args).note(f"{res['empty']} of {res['rows']} rows have no finite "
                                     "prediction (an empty y_pred cell)")
    return 0
