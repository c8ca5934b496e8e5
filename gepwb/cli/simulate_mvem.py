"""``gepwb simulate mvem``: the Chapter 6 mean-value engine model on its water brake.

A throttle step (``--step-from/--step-to/--step-time``) or a user throttle trace
(``--throttle-trace CSV`` with ``time_s, throttle_pct``, held between its rows) drives the
MVEM coupled to the shaft and water brake (:mod:`rig.emulator`). By default the water fill
stays at its initial value, so the engine speed moves with the throttle; ``--speed-control``
holds the speed with the dynamometer's PI controller. The run folder holds ``mvem.csv`` (+
``mvem.meta.json``), ``manifest.json`` and the plots of :mod:`gepwb.workflows.mvem_plots`; the
work is :func:`gepwb.workflows.simulate.simulate_mvem`.
"""

from __future__ import annotations

import argparse

from gepwb.cli.options import Formatter

OPTIONS = ("step_from", "step_to", "step_time", "throttle_trace", "duration", "sample_time",
           "speed", "spark_advance", "speed_control")

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mvem", help="mean-value engine model (thesis Ch. 6): throttle step/trace",
                       formatter_class=Formatter)
    p.add_argument("--step-from", type=float, default=30.0, help="throttle before the step, %%")
    p.add_argument("--step-to", type=float, default=50.0, help="throttle after the step, %%")
    p.add_argument("--step-time", type=float, default=1.0, help="time of the step, s")
    p.add_argument("--throttle-trace", default=None,
                   help="CSV with time_s, throttle_pct (replaces the step)")
    p.add_argument("--duration", type=float, default=5.0, help="simulated time, s")
    p.add_argument("--sample-time", type=float, default=0.01, help="output sample time, s")
    p.add_argument("--speed", type=float, default=2500.0, help="initial speed, rpm")
    p.add_argument("--spark-advance", type=float, default=10.0, help="spark advance, deg BTDC")
    p.add_argument("--speed-control", action="store_true",
                   help="hold the speed with the dynamometer controller")
    p.add_argument("--out", required=True, help="run folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gepwb.workflows.simulate import simulate_mvem

    res = simulate_mvem(args.out, {k: getattr(args, k) for k in OPTIONS})
    print(f"wrote {res['csv']} ({res['samples']} samples) and plots")
    return 0
