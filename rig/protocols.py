"""The rig's test protocols (thesis §7.3, §7.4, §8.2.3.5, §9.1 item 4), each a Dataset.

- :func:`steady_state`: §7.3. For SA 10, 5, 0 deg (the thesis's order), throttle 50, 75, 100 %
  and speeds 3500 down to 1500 rpm in 250 rpm steps (81 points) the rig is put at its
  equilibrium, the PI controller holds the speed for ``settle_s`` + ``window_s``, and the
  window is measured: torque = mean of load-cell readings at ``daq_rate_hz`` (transducer +
  12-bit DAQ, :mod:`rig.instruments`), speed = tachometer reading, fuel = the scale over
  ``fuel_interval_s`` (0.1 g resolution), air = :class:`AirFlowMeter`. Power follows Eq. 7.8
  (with the exact 30000/pi, not the printed 9554.1401) and BSFC Eq. 7.11, both from the
  *measured* torque, speed and fuel, so BSFC = fuel / power holds by construction.
- :func:`prbs`: §7.4, a two-level PRBS throttle (2000 samples), speed held by the controller;
  :func:`square`: the validation square wave (§8.2.3.5); :func:`ras` / :func:`rgs`: the
  random-amplitude and random-Gaussian signals §9.1 item 4 asks for (a two-level PRBS cannot
  identify a polynomial input nonlinearity since ``u^2`` is then affine in ``u``).

Defaults (documented choices, the thesis gives none): sample time 0.05 s (20 Hz, a 2000-sample
record is 100 s), PRBS bit time 10 samples (0.5 s, about the torque's settling time scale),
throttle levels 30 and 50 %, 2500 rpm, SA 10 deg (the engine's design value, §7.3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gepwb.data import Dataset
from gepwb.errors import GepwbError
from gepwb.version import __version__
from rig import signals
from rig.calibration import SPARK_ADVANCES_DEG, SPEEDS_RPM, THROTTLES_PCT
from rig.dynamometer import dyno_sources
from rig.emulator import (
    RigConfig,
    RigRecord,
    check_speed_rpm,
    check_throttle_pct,
    initial_state,
    run_rig,
)
from rig.instruments import RigInstruments, default_instruments
from rig.mvem import calibration_record, param_sources

STEADY_COLUMNS = ["spark_advance_deg", "throttle_pct", "speed_rpm", "torque_nm",
                  "fuel_g_per_h", "air_g_per_s", "power_kw", "bsfc_g_per_kwh"]
DYNAMIC_COLUMNS = ["time_s", "throttle_pct", "torque_nm", "speed_rpm", "manifold_pressure_kpa",
                   "servo_throttle_pct"]
UNITS = {"spark_advance_deg": "deg BTDC", "throttle_pct": "% of 0-80 deg", "speed_rpm": "rpm",
         "torque_nm": "N m", "fuel_g_per_h": "g/h", "air_g_per_s": "g/s", "power_kw": "kW",
         "bsfc_g_per_kwh": "g/kWh", "time_s": "s", "manifold_pressure_kpa": "kPa",
         "servo_throttle_pct": "% of 0-80 deg"}
MAX_SPEED_DEVIATION = 0.25  # a dynamic record whose held speed strays further is refused
KW_DIVISOR = 60000.0 / (2.0 * math.pi)  # Eq. 7.8 with the exact constant (printed 9554.1401)


@dataclass(frozen=True)
class AirFlowMeter:
    """Adapter: the thesis records air flow (§7.3) but does not describe the meter."""

    noise_rel_std: float = field(default=0.005, metadata={
        "source": "assumption: +-1 % of reading (2 sigma), a typical laminar-flow element"})

    def measure(self, true_g_per_s: float, rng: np.random.Generator | None) -> float:
        if rng is None:
            return float(true_g_per_s)
        return float(true_g_per_s * (1.0 + self.noise_rel_std * rng.normal()))


def _base_meta(protocol: str, seed: int, params: dict[str, Any], cfg: RigConfig) -> dict:
    return {
        "protocol": protocol, "seed": int(seed), "gepwb_version": __version__,
        "generator": "rig.protocols." + protocol, "parameters": params,
        "units": {}, "engine_parameters": param_sources(cfg.engine),
        "dynamometer_parameters": dyno_sources(cfg.dyno),
        "calibration": calibration_record(),
        "provenance": "synthetic: the thesis's measurements were never published; this is the "
                      "rig emulator of rig/ (MVEM + water brake + instruments)",
    }


def _check_grid(name: str, values: Sequence[float], lo: float, hi: float, unit: str) -> list:
    vals = [float(v) for v in values]
    if not vals:
        raise GepwbError(f"{name} list is empty")
    for v in vals:
        if not (math.isfinite(v) and lo <= v <= hi):
            raise GepwbError(f"{name} must be within {lo:g}-{hi:g} {unit}, got {v:g}")
    return vals


def steady_state(seed: int = 0, *, spark_advances: Sequence[float] = SPARK_ADVANCES_DEG,
                 throttles: Sequence[float] = THROTTLES_PCT,
                 speeds: Sequence[float] = SPEEDS_RPM, settle_s: float = 0.2,
                 window_s: float = 0.5, daq_rate_hz: float = 100.0,
                 fuel_interval_s: float = 60.0, config: RigConfig | None = None,
                 instruments: RigInstruments | None = None) -> Dataset:
    """The §7.3 steady-state test: one measured row per (SA, throttle, speed)."""
    cfg = config or RigConfig()
    ins = instruments or default_instruments()
    sas = _check_grid("spark advance", spark_advances, -10.0, 60.0, "deg")
    tps = _check_grid("throttle", throttles, 0.0, 100.0, "%")
    for n in speeds:
        check_speed_rpm(n)
    if not (settle_s >= 0 and window_s > 0 and daq_rate_hz > 0 and fuel_interval_s > 0):
        raise GepwbError("settle_s >= 0, window_s, daq_rate_hz and fuel_interval_s > 0 needed")
    ts = 1.0 / daq_rate_hz
    n_settle, n_win = int(round(settle_s / ts)), max(1, int(round(window_s / ts)))
    rng = np.random.default_rng(seed)
    meter = AirFlowMeter()
    rows = []
    for sa in sas:
        for tp in tps:
            for n in speeds:
                rec = run_rig(np.full(n_settle + n_win, tp), sample_time_s=ts,
                              spark_advance_deg=sa, speed_rpm=float(n), config=cfg)
                w = slice(n_settle, None)
                torque = float(np.mean(ins.load_cell.measure(rec.load_cell_torque_nm[w], rng)))
                speed = float(ins.tachometer.measure(float(np.mean(rec.engine_speed_rpm[w])),
                                                     rng))
                fuel_g_s = float(ins.fuel_scale.measure_rate(
                    float(np.mean(rec.fuel_kg_s[w])) * 1e3, fuel_interval_s, rng))
                air = meter.measure(float(np.mean(rec.air_kg_s[w])) * 1e3, rng)
                power = torque * speed / KW_DIVISOR
                if not power > 0:
                    raise GepwbError(f"measured power is not positive at SA {sa:g}, {tp:g} %, "
                                     f"{n:g} rpm")
                fuel_h = fuel_g_s * 3600.0
                rows.append((sa, tp, float(n), torque, fuel_h, air, power, fuel_h / power))
    values = np.array(rows)
    if not np.all(np.isfinite(values)):
        raise GepwbError("steady-state table holds non-finite values")
    params = {"spark_advances_deg": sas, "throttles_pct": tps,
              "speeds_rpm": [float(n) for n in speeds], "settle_s": settle_s,
              "window_s": window_s, "daq_rate_hz": daq_rate_hz,
              "fuel_interval_s": fuel_interval_s, "dt_s": cfg.dt_s}
    meta = _base_meta("steady_state", seed, params, cfg)
    meta["units"] = {c: UNITS[c] for c in STEADY_COLUMNS}
    meta["measurement"] = ("torque: mean load-cell reading over the window (transducer + DAQ); "
                           "speed: tachometer; fuel: scale over fuel_interval_s; air: "
                           "AirFlowMeter (+-1 %); power Eq. 7.8; bsfc = fuel_g_per_h/power_kw")
    return Dataset(list(STEADY_COLUMNS), values, meta, None)


def dynamic_record(u: np.ndarray, protocol: str, seed: int, signal_params: dict[str, Any], *,
                   sample_time_s: float, speed_rpm: float, spark_advance_deg: float,
                   config: RigConfig | None = None,
                   instruments: RigInstruments | None = None) -> Dataset:
    """Run the rig under throttle ``u`` (%) with the speed held, and measure the torque."""
    cfg = config or RigConfig()
    ins = instruments or default_instruments()
    u = check_throttle_pct(u)
    for level in (float(u.min()), float(u.max())):  # both extremes must be holdable
        initial_state(float(ins.servo.pct_to_deg(level)), check_speed_rpm(speed_rpm),
                      spark_advance_deg, cfg)
    rec: RigRecord = run_rig(u, sample_time_s=sample_time_s, spark_advance_deg=spark_advance_deg,
                             speed_rpm=speed_rpm, config=cfg)
    dev = float(np.max(np.abs(rec.engine_speed_rpm / speed_rpm - 1.0)))
    if dev > MAX_SPEED_DEVIATION:
        raise GepwbError(f"the dynamometer could not hold {speed_rpm:g} rpm: the speed strayed "
                         f"{100 * dev:.0f} % (limit {100 * MAX_SPEED_DEVIATION:.0f} %)")
    rng = np.random.default_rng([seed, 1])  # measurement noise; the signal used ``seed``
    torque = np.asarray(ins.load_cell.measure(rec.load_cell_torque_nm, rng), dtype=float)
    speed = np.asarray(ins.tachometer.measure(rec.engine_speed_rpm, rng), dtype=float)
    values = np.column_stack([rec.time_s, u, torque, speed, rec.manifold_pressure_pa / 1e3,
                              rec.throttle_pct])
    params = {**signal_params, "n_samples": int(u.size), "sample_time_s": sample_time_s,
              "speed_rpm": speed_rpm, "spark_advance_deg": spark_advance_deg, "dt_s": cfg.dt_s}
    meta = _base_meta(protocol, seed, params, cfg)
    meta["units"] = {c: UNITS[c] for c in DYNAMIC_COLUMNS}
    meta["measurement"] = ("throttle_pct: the commanded throttle (the identification input); "
                           "torque_nm: load cell via transducer + 12-bit DAQ, sampled at each "
                           "time_s before that sample's command acts; speed_rpm: tachometer; "
                           "manifold_pressure_kpa and servo_throttle_pct: true emulator "
                           "signals (the thesis rig had no such sensors)")
    return Dataset(list(DYNAMIC_COLUMNS), values, meta, None)


def _dyn_defaults(kw: dict[str, Any]) -> dict[str, Any]:
    return {"sample_time_s": kw.pop("sample_time_s", 0.05),
            "speed_rpm": kw.pop("speed_rpm", 2500.0),
            "spark_advance_deg": kw.pop("spark_advance_deg", 10.0),
            "config": kw.pop("config", None), "instruments": kw.pop("instruments", None)}


def prbs(seed: int = 0, *, n_samples: int = 2000, low: float = 30.0, high: float = 50.0,
         bit_samples: int = 10, **kw: Any) -> Dataset:
    """§7.4: two-level PRBS throttle, ``n_samples`` samples of torque."""
    run = _dyn_defaults(kw)
    _no_extra(kw)
    u = signals.prbs(n_samples, low=low, high=high, bit_samples=bit_samples, seed=seed)
    sig = {"signal": "prbs", "low_pct": low, "high_pct": high, "bit_samples": bit_samples}
    return dynamic_record(u, "prbs", seed, sig, **run)


def square(seed: int = 0, *, n_samples: int = 1000, low: float = 30.0, high: float = 50.0,
           period_samples: int = 100, **kw: Any) -> Dataset:
    """§8.2.3.5: the validation square wave (default period 100 samples = 5 s)."""
    run = _dyn_defaults(kw)
    _no_extra(kw)
    u = signals.square_wave(n_samples, low=low, high=high, period_samples=period_samples)
    sig = {"signal": "square", "low_pct": low, "high_pct": high,
           "period_samples": period_samples}
    return dynamic_record(u, "square", seed, sig, **run)


def ras(seed: int = 0, *, n_samples: int = 2000, low: float = 25.0, high: float = 55.0,
        hold_min: int = 5, hold_max: int = 20, **kw: Any) -> Dataset:
    """§9.1 item 4: random-amplitude throttle levels with random hold times."""
    run = _dyn_defaults(kw)
    _no_extra(kw)
    u = signals.random_amplitude(n_samples, low=low, high=high, hold_min=hold_min,
                                 hold_max=hold_max, seed=seed)
    sig = {"signal": "ras", "low_pct": low, "high_pct": high, "hold_min": hold_min,
           "hold_max": hold_max}
    return dynamic_record(u, "ras", seed, sig, **run)


def rgs(seed: int = 0, *, n_samples: int = 2000, mean: float = 40.0, std: float = 8.0,
        low: float = 25.0, high: float = 55.0, hold_samples: int = 10, **kw: Any) -> Dataset:
    """§9.1 item 4: Gaussian throttle levels clipped to [low, high], held ``hold_samples``."""
    run = _dyn_defaults(kw)
    _no_extra(kw)
    u = signals.random_gaussian(n_samples, mean=mean, std=std, low=low, high=high,
                                hold_samples=hold_samples, seed=seed)
    sig = {"signal": "rgs", "mean_pct": mean, "std_pct": std, "low_pct": low,
           "high_pct": high, "hold_samples": hold_samples}
    return dynamic_record(u, "rgs", seed, sig, **run)


def _no_extra(kw: dict[str, Any]) -> None:
    if kw:
        raise GepwbError(f"unknown protocol option(s): {', '.join(sorted(kw))}")


PROTOCOLS = {"steady": steady_state, "prbs": prbs, "square": square, "ras": ras, "rgs": rgs}
FILE_NAMES = {"steady": "steady_state", "prbs": "prbs", "square": "square", "ras": "ras",
              "rgs": "rgs"}
