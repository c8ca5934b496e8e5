"""Floor 3: the simulators as functions (``gepwb simulate mvem`` and ``slider-crank``).

- :func:`simulate_mvem`: the Chapter 6 mean-value engine model on its water brake
  (:mod:`rig.emulator`), driven by a throttle step or a user trace (zero-order hold), written as
  ``mvem.csv`` (+ ``mvem.meta.json``), ``manifest.json`` and the plots of
  :mod:`gepwb.workflows.mvem_plots`;
- :func:`simulate_slider_crank`: the Chapter 3 slider-crank dynamics (Eqs. 3.27-3.34) with
  ``solve_ivp``, written as ``slider_crank.csv``, ``manifest.json`` and the plots of
  Figs. 3.3-3.5.

Both write all-or-nothing (:func:`gepwb.runfolder.staged_dir`) and print nothing.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from gepwb.data import atomic_write_bytes, file_sha256, read_csv, write_csv
from gepwb.errors import GepwbError
from gepwb.runfolder import staged_dir, write_manifest
from gepwb.version import __version__
from gepwb.workflows.mvem_plots import mvem_figures
from gepwb.workflows.slider_crank_plots import plot_slider_crank
from rig import slider_crank as sc
from rig.emulator import RigConfig, run_rig
from rig.mvem import param_sources

COLUMNS = ["time_s", "throttle_pct", "servo_throttle_pct", "manifold_pressure_kpa",
           "throttle_air_g_per_s", "cylinder_air_g_per_s", "fuel_metered_g_per_s",
           "fuel_cylinder_g_per_s", "engine_torque_nm", "torque_nm", "speed_rpm", "fill"]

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


def throttle_samples(opts: Any, times: np.ndarray) -> np.ndarray:
    """The throttle command at each sample time (zero-order hold of the step or trace)."""
    if opts.throttle_trace is None:
        return np.where(times < opts.step_time, opts.step_from, opts.step_to).astype(float)
    ds = read_csv(opts.throttle_trace, require=["time_s", "throttle_pct"])
    tt, uu = ds.column("time_s"), ds.column("throttle_pct")
    if ds.n_rows < 1:
        raise GepwbError(f"throttle trace {opts.throttle_trace} has no rows")
    if np.any(np.diff(tt) <= 0):
        raise GepwbError(f"time_s in {opts.throttle_trace} must increase strictly")
    idx = np.clip(np.searchsorted(tt, times, side="right") - 1, 0, tt.size - 1)
    return uu[idx]


def simulate_mvem(out: str | os.PathLike[str], options: Mapping[str, Any]) -> dict[str, Any]:
    """Run the MVEM on its brake with ``options`` (the ``simulate mvem`` option names) and write
    the run folder ``out``; returns ``{"csv": path, "samples": n}``."""
    opts = SimpleNamespace(**options)
    for name in ("duration", "sample_time"):
        v = getattr(opts, name)
        if not (math.isfinite(v) and v > 0):
            raise GepwbError(f"--{name.replace('_', '-')} must be positive, got {v}")
    n = int(math.floor(opts.duration / opts.sample_time + 1e-9)) + 1
    times = np.arange(n) * opts.sample_time
    u = throttle_samples(opts, times)
    cfg = RigConfig()
    rec = run_rig(u, sample_time_s=opts.sample_time, spark_advance_deg=opts.spark_advance,
                  speed_rpm=opts.speed, speed_control=opts.speed_control, config=cfg)
    values = np.column_stack([
        rec.time_s, u, rec.throttle_pct, rec.manifold_pressure_pa / 1e3, rec.air_kg_s * 1e3,
        rec.cylinder_air_kg_s * 1e3, rec.fuel_kg_s * 1e3, rec.cylinder_fuel_kg_s * 1e3,
        rec.engine_torque_nm, rec.absorbed_torque_nm, rec.engine_speed_rpm, rec.fill])
    params = dict(options)
    meta = {"generator": "gepwb simulate mvem", "gepwb_version": __version__,
            "parameters": params, "engine_parameters": param_sources(cfg.engine),
            "units": {"time_s": "s", "throttle_pct": "%", "servo_throttle_pct": "%",
                      "manifold_pressure_kpa": "kPa", "throttle_air_g_per_s": "g/s",
                      "cylinder_air_g_per_s": "g/s", "fuel_metered_g_per_s": "g/s",
                      "fuel_cylinder_g_per_s": "g/s", "engine_torque_nm": "N m (at crank)",
                      "torque_nm": "N m (absorbed by the brake)", "speed_rpm": "rpm",
                      "fill": "water fill fraction"}}
    with staged_dir(out) as folder:
        write_csv(folder / "mvem.csv", COLUMNS, values, meta=meta)
        for fname, png in mvem_figures(COLUMNS, values).items():
            atomic_write_bytes(folder / fname, png)
        write_manifest(folder, command="simulate mvem", parameters=params,
                       data_file=folder / "mvem.csv")
    return {"csv": Path(out) / "mvem.csv", "samples": n}


#: the ``simulate slider-crank`` options recorded as the run's parameters, in order
SLIDER_CRANK_PARAMETERS = ("cylinders", "duration", "dt", "omega0", "theta0", "torque", "free",
                           "gas", "rtol")


def simulate_slider_crank(out: str | os.PathLike[str], options: Mapping[str, Any]
                          ) -> dict[str, Any]:
    """Integrate the slider crank with ``options`` (the ``simulate slider-crank`` option names)
    and write the folder ``out``; returns the CSV path, rows, energy change and solver time."""
    opts = SimpleNamespace(**options)
    if opts.free and (opts.gas or opts.torque != 0.0):
        raise GepwbError("--free excludes --gas and a non-zero --torque")
    if opts.rtol is None:
        opts.rtol = 1e-10 if opts.free else 1e-8
    model = sc.build_model(opts.cylinders, free=opts.free, torque_nm=opts.torque, gas=opts.gas)
    result = sc.simulate(
        model,
        duration=opts.duration,
        dt=opts.dt,
        omega0=opts.omega0,
        theta0=opts.theta0,
        rtol=opts.rtol,
        atol=opts.rtol,
    )
    parameters = {k: getattr(opts, k) for k in SLIDER_CRANK_PARAMETERS}
    meta = _slider_crank_meta(model, result, parameters)
    out = Path(out)
    with staged_dir(out) as stage:
        write_csv(stage / "slider_crank.csv", sc.COLUMNS, result.matrix(), meta=meta)
        mode = (
            "free" if opts.free else f"torque {opts.torque:g} N m" + (", gas" if opts.gas else "")
        )
        plot_slider_crank(result.data, stage, subtitle=f"{opts.cylinders} cylinder(s), {mode}")
        write_manifest(
            stage,
            command="simulate slider-crank",
            parameters=parameters,
            extra={
                "data_file": "slider_crank.csv",
                "data_sha256": file_sha256(stage / "slider_crank.csv"),
            },
        )
    return {"csv": out / "slider_crank.csv", "rows": len(result.data["time_s"]),
            "energy_drift": result.energy_drift, "solver_seconds": result.solver["wall_s"]}


def _slider_crank_meta(model: sc.SliderCrankModel, result: sc.SimulationResult,
                       parameters: Mapping[str, Any]) -> dict[str, Any]:
    """``slider_crank.meta.json``: sources, units, mechanism, solver and energy change."""
    return {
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
