"""``gepwb simulate slider-crank``: the Chapter 3 slider-crank simulator (Eqs. 3.27-3.34).

Writes ``slider_crank.csv`` (+ ``slider_crank.meta.json``), ``manifest.json`` and the plots of
Figs. 3.3-3.5 into ``--out``, all-or-nothing.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from gepwb.cli.options import Formatter

UNITS = {
    "time_s": "s",
    "theta_rad": "rad",
    "omega_rad_s": "rad/s",
    "alpha_rad_s2": "rad/s^2",
    "piston_x_m": "m",
    "piston_v_m_s": "m/s",
    "piston_a_m_s2": "m/s^2",
    "kinetic_j": "J",
    "potential_j": "J",
    "total_j": "J",
}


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
    from gepwb import __version__
    from gepwb.data import file_sha256, write_csv
    from gepwb.errors import GepwbError
    from gepwb.runfolder import staged_dir, write_manifest
    from gepwb.workflows.slider_crank_plots import plot_slider_crank
    from rig import slider_crank as sc

    if args.free and (args.gas or args.torque != 0.0):
        raise GepwbError("--free excludes --gas and a non-zero --torque")
    if args.rtol is None:
        args.rtol = 1e-10 if args.free else 1e-8
    model = sc.build_model(args.cylinders, free=args.free, torque_nm=args.torque, gas=args.gas)
    result = sc.simulate(
        model,
        duration=args.duration,
        dt=args.dt,
        omega0=args.omega0,
        theta0=args.theta0,
        rtol=args.rtol,
        atol=args.rtol,
    )
    parameters = {
        k: getattr(args, k)
        for k in (
            "cylinders",
            "duration",
            "dt",
            "omega0",
            "theta0",
            "torque",
            "free",
            "gas",
            "rtol",
        )
    }
    meta = {
        "generator": "gepwb simulate slider-crank",
        "version": __version__,
        "source": "thesis Chapter 3: Eqs. 3.1-3.34, Table 3.1; Lagrange equation derived with "
        "SymPy (rig.slider_crank_symbolic), Eq. 3.27's omega^2 term corrected",
        "units": UNITS,
        "piston_columns": "cylinder 1",
        "parameters": parameters,
        "mechanism": asdict(model.params),
        "friction": None if model.friction is None else asdict(model.friction),
        "gas": None if model.gas is None else asdict(model.gas),
        "crank_phases_rad": list(model.phases),
        "firing_phases_rad": list(sc.FIRING_PHASES[model.n_cylinders]),
        "parameter_sources": sc.PARAMETER_SOURCES,
        "solver": result.solver,
        "energy_change_relative": result.energy_drift,
        "energy_change_note": "max |E(t) - E(0)| / |E(0)|; a conservation error only with --free",
    }
    out = Path(args.out)
    with staged_dir(out) as stage:
        write_csv(stage / "slider_crank.csv", sc.COLUMNS, result.matrix(), meta=meta)
        mode = (
            "free" if args.free else f"torque {args.torque:g} N m" + (", gas" if args.gas else "")
        )
        plot_slider_crank(result.data, stage, subtitle=f"{args.cylinders} cylinder(s), {mode}")
        write_manifest(
            stage,
            command="simulate slider-crank",
            parameters=parameters,
            extra={
                "data_file": "slider_crank.csv",
                "data_sha256": file_sha256(stage / "slider_crank.csv"),
            },
        )
    print(
        f"wrote {out / 'slider_crank.csv'} ({len(result.data['time_s'])} rows); max relative "
        f"energy change {result.energy_drift:.3g}; solver {result.solver['wall_s']:.2f} s"
    )
    return 0
