"""``gepwb simulate mvem``: the Chapter 6 mean-value engine model on its water brake.

A throttle step (``--step-from/--step-to/--step-time``) or a user throttle trace
(``--throttle-trace CSV`` with ``time_s, throttle_pct``, held between its rows) drives the
MVEM coupled to the shaft and water brake (:mod:`rig.emulator`). By default the water fill
stays at its initial value, so the engine speed moves with the throttle; ``--speed-control``
holds the speed with the dynamometer's PI controller. The run folder holds ``mvem.csv`` (+
``mvem.meta.json``), ``manifest.json`` and the plots of :mod:`gepwb.workflows.mvem_plots`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from gepwb.cli.options import Formatter
from gepwb.data import atomic_write_bytes, read_csv, write_csv
from gepwb.errors import GepwbError

COLUMNS = ["time_s", "throttle_pct", "servo_throttle_pct", "manifold_pressure_kpa",
           "throttle_air_g_per_s", "cylinder_air_g_per_s", "fuel_metered_g_per_s",
           "fuel_cylinder_g_per_s", "engine_torque_nm", "torque_nm", "speed_rpm", "fill"]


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


def throttle_samples(args: argparse.Namespace, times: np.ndarray) -> np.ndarray:
    """The throttle command at each sample time (zero-order hold of the step or trace)."""
    if args.throttle_trace is None:
        return np.where(times < args.step_time, args.step_from, args.step_to).astype(float)
    ds = read_csv(args.throttle_trace, require=["time_s", "throttle_pct"])
    tt, uu = ds.column("time_s"), ds.column("throttle_pct")
    if ds.n_rows < 1:
        raise GepwbError(f"throttle trace {args.throttle_trace} has no rows")
    if np.any(np.diff(tt) <= 0):
        raise GepwbError(f"time_s in {args.throttle_trace} must increase strictly")
    idx = np.clip(np.searchsorted(tt, times, side="right") - 1, 0, tt.size - 1)
    return uu[idx]


def run(args: argparse.Namespace) -> int:
    from gepwb import __version__
    from gepwb.runfolder import staged_dir, write_manifest
    from gepwb.workflows.mvem_plots import mvem_figures
    from rig.emulator import RigConfig, run_rig
    from rig.mvem import param_sources

    for name in ("duration", "sample_time"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise GepwbError(f"--{name.replace('_', '-')} must be positive, got {v}")
    n = int(math.floor(args.duration / args.sample_time + 1e-9)) + 1
    times = np.arange(n) * args.sample_time
    u = throttle_samples(args, times)
    cfg = RigConfig()
    rec = run_rig(u, sample_time_s=args.sample_time, spark_advance_deg=args.spark_advance,
                  speed_rpm=args.speed, speed_control=args.speed_control, config=cfg)
    values = np.column_stack([
        rec.time_s, u, rec.throttle_pct, rec.manifold_pressure_pa / 1e3, rec.air_kg_s * 1e3,
        rec.cylinder_air_kg_s * 1e3, rec.fuel_kg_s * 1e3, rec.cylinder_fuel_kg_s * 1e3,
        rec.engine_torque_nm, rec.absorbed_torque_nm, rec.engine_speed_rpm, rec.fill])
    params = {k: v for k, v in vars(args).items() if k != "func"}
    meta = {"generator": "gepwb simulate mvem", "gepwb_version": __version__,
            "parameters": params, "engine_parameters": param_sources(cfg.engine),
            "units": {"time_s": "s", "throttle_pct": "%", "servo_throttle_pct": "%",
                      "manifold_pressure_kpa": "kPa", "throttle_air_g_per_s": "g/s",
                      "cylinder_air_g_per_s": "g/s", "fuel_metered_g_per_s": "g/s",
                      "fuel_cylinder_g_per_s": "g/s", "engine_torque_nm": "N m (at crank)",
                      "torque_nm": "N m (absorbed by the brake)", "speed_rpm": "rpm",
                      "fill": "water fill fraction"}}
    with staged_dir(args.out) as folder:
        write_csv(folder / "mvem.csv", COLUMNS, values, meta=meta)
        for fname, png in mvem_figures(COLUMNS, values).items():
            atomic_write_bytes(folder / fname, png)
        write_manifest(folder, command="simulate mvem", parameters=params,
                       data_file=folder / "mvem.csv")
    print(f"wrote {Path(args.out) / 'mvem.csv'} ({n} samples) and plots")
    return 0
