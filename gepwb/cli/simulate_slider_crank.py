"""``gepwb simulate slider-crank``: the Chapter 3 slider-crank simulator (Eqs. 3.27-3.34).

Writes ``slider_crank.csv`` (+ ``slider_crank.meta.json``), ``manifest.json`` and the plots of
Figs. 3.3-3.5 into ``--out``, all-or-nothing; the work is
:func:`gepwb.workflows.simulate.simulate_slider_crank`.
"""

from __future__ import annotations

import argparse

from gepwb.cli.options import Formatter

OPTIONS = ("cylinders", "duration", "dt", "omega0", "theta0", "torque", "free", "gas", "rtol")

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "slider-crank",
        help="single or four-cylinder slider-crank dynamics (thesis Chapter 3)",
        description="Integrate the slider-crank Lagrange equation (thesis Eq. 3.27, SymPy-"
        "checked; Eq. 3.28 for four cylinders) with scipy's solve_ivp and write a CSV, "
        "metadata and the plots of Figs. 3.3-3.5.",
        formatter_class=Formatter,
    )
    p.add_argument("--cylinders", type=int, default=1, help="1 or 4 (in-line, order 1-3-4-2)")
    p.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")
    p.add_argument("--dt", type=float, default=0.001, help="output sample time [s]")
    p.add_argument("--omega0", type=float, default=150.0, help="initial speed [rad/s]")
    p.add_argument("--theta0", type=float, default=0.0, help="initial crank angle [rad] (0 = TDC)")
    p.add_argument("--torque", type=float, default=0.0, help="applied crank torque [N m]")
    p.add_argument(
        "--free",
        action="store_true",
        help="no applied torque, no friction, no gas force: energy is conserved",
    )
    p.add_argument(
        "--gas",
        action="store_true",
        help="add the assumed cylinder-pressure gas force (firing order 1-3-4-2)",
    )
    p.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="solve_ivp DOP853 rtol (= atol); default 1e-10 with --free, else 1e-8",
    )
    p.add_argument("--out", required=True, help="output folder (replaced atomically)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gepwb.workflows.simulate import simulate_slider_crank

    res = simulate_slider_crank(args.out, {k: getattr(args, k) for k in OPTIONS})
    print(f"wrote {res['csv']} ({res['rows']} rows); max relative energy change "
          f"{res['energy_drift']:.3g}; solver {res['solver_seconds']:.2f} s")
    return 0
