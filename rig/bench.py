"""The "bench" measurement profile: the rig's records with the thesis bench's error budget.

The default profile of :mod:`rig.protocols` reads Appendix 3's +-0.25 % FS transducer accuracy
as white noise on every 100 Hz DAQ sample, so a 0.5 s window average all but removes it, and
the default records are far cleaner than the thesis's bench (our ANN's torque test MAPE 0.14 %
against Table 8.2's 1.74 %). This profile keeps the same emulator and protocols and changes only
how the instruments err, each term with its source in :class:`BenchProfile`:

- load cell (§7.2.1, Appendix 3, §7.5): the +-0.25 % FS band is a *per-reading* error
  (non-repeatability, hysteresis and non-linearity do not average out inside one reading), drawn
  once per reading with sigma = 0.125 % FS (the band read as 2 sigma, the 95 % level of §7.5);
  the 0.5 V zero set on the digital voltmeter before each test (§7.2.1, §7.3) leaves one offset
  per test session; the DAQ's own noise and 12-bit quantisation (Appendix 5) stay per sample.
- repeatability (§7.3: each point is a fresh setting of the dynamometer load; calibration
  checks before and after each test; the engine left to cool between the spark-advance
  sessions): a relative scatter of the engine's torque from one setting to the next. The
  thesis states no magnitude, so it is the one calibrated term (``datasets/bench/
  calibrate_bench.py`` against Table 8.2); in a steady reading it is drawn once per point, in
  a dynamic record once per sample.
- fuel scale (§7.2.2, §7.5): 0.1 g resolution, +-0.1 g sensitivity (as 2 sigma) on each of the
  two readings, and the timing of the interval (assumption: one scale output per second, each
  end of the interval timestamped to within that period).
- tachometer (§7.5: w_n = 0.5 rpm) and throttle: as in the default profile; the tachometer's
  1 rpm rounding already spans +-0.5 rpm, and the throttle's 12-bit analog-output step
  (Appendix 5) is 0.04 deg, negligible (see datasets/README.md). The factor columns
  (``spark_advance_deg``, ``throttle_pct``, ``speed_rpm``) stay the set points.

The steady-state test is run as one session per spark advance (§7.3: "the engine has been left
to cool. Then the ignition time has been adjusted ... and the above procedure has been
repeated"), each with its own zero offset and noise stream spawned from the seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from gepwb.data import Dataset
from gepwb.errors import GepwbError
from rig import protocols
from rig.calibration import SPARK_ADVANCES_DEG
from rig.instruments import (
    DAQ,
    FuelScale,
    LoadCell,
    PressureTransducer,
    RigInstruments,
    _f,
    default_instruments,
)

#: Calibrated by ``python datasets/bench/calibrate_bench.py`` (see datasets/bench/
#: calibration.json): the relative repeatability that puts the mean ANN torque test MAPE
#: (SteadyANN 3-13-1, 63/18 split, over 8 noise seeds) at Table 8.2's 1.74 %.
REPEATABILITY_REL_STD = 0.0095


@dataclass(frozen=True)
class BenchProfile:
    """The bench's error budget; every field cites its source (``sources(profile)``)."""

    transducer_static_fs: float = _f(
        0.00125, "Appendix 3 Table A.2: accuracy +-0.25 % FS, read as 2 sigma (the 95 % level "
        "of §7.5, Eq. 7.5) and drawn once per reading: it does not average over the window")
    zero_set_v: float = _f(
        0.005, "§7.2.1: the zero is set to 0.5 V on a digital voltmeter before each test "
        "(§7.3: calibration checks before and after each test); assumption: a 3 1/2-digit "
        "voltmeter on its 20 V range (10 mV digit), so the offset is uniform in +-5 mV")
    repeatability_rel_std: float = _f(
        REPEATABILITY_REL_STD, "calibrated (the thesis gives no magnitude): test-to-test "
        "scatter of the engine torque between settings of the load (§7.3), fitted so that the "
        "mean ANN torque test MAPE is Table 8.2's 1.74 %; datasets/bench/calibrate_bench.py")
    fuel_sensitivity_std_g: float = _f(
        0.05, "§7.5: 'weighing machine with sensitivity of +-0.1 g', read as 2 sigma per "
        "reading; the 0.1 g display step of §7.2.2 rounds on top")
    fuel_timestamp_s: float = _f(
        1.0, "assumption: the scale reports over RS-232 (§7.2.2) once a second, so each end "
        "of the interval is known to within one period (uniform), timing error sd 0.41 s")
    fuel_interval_s: float = _f(
        60.0, "assumption: the thesis gives no interval ('over a given length of time', "
        "§7.2.2); the default profile's 60 s")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise GepwbError(f"BenchProfile.{f.name} must be a finite number, got {v!r}")
            if v < 0 or (f.name == "fuel_interval_s" and v == 0):
                raise GepwbError(f"BenchProfile.{f.name} must be positive, got {v!r}")
        if self.repeatability_rel_std >= 0.2:
            raise GepwbError("BenchProfile.repeatability_rel_std must be below 0.2")


def profile_sources(profile: BenchProfile) -> dict[str, dict[str, Any]]:
    """``{field: {"value": ..., "source": ...}}`` for the meta record."""
    return {f.name: {"value": getattr(profile, f.name), "source": f.metadata["source"]}
            for f in fields(profile)}


@dataclass(frozen=True)
class BenchLoadCell(LoadCell):
    """The load cell with the bench's per-reading errors on top of :class:`LoadCell`.

    One call of :meth:`measure` is one reading (a steady-state window or a whole dynamic
    record): the static transducer error is drawn once per call, the zero offset is fixed;
    the repeatability factor ``1 + eps`` is drawn once per call or, with ``per_sample``, for
    every sample.
    """

    static_std_v: float = 0.0
    zero_offset_v: float = 0.0
    rel_std: float = 0.0
    per_sample: bool = False

    def measure(self, torque_nm, rng: np.random.Generator | None) -> np.ndarray | float:
        t = np.asarray(torque_nm, dtype=float)
        offset = self.zero_offset_v
        if rng is not None:
            shape = t.shape if self.per_sample else ()
            t = t * (1.0 + rng.normal(0.0, self.rel_std, size=shape)) if self.rel_std else t
            offset = offset + (rng.normal(0.0, self.static_std_v) if self.static_std_v else 0.0)
        out = super().measure(t + offset * self.nm_per_volt, rng)
        return float(out) if np.ndim(torque_nm) == 0 else out


@dataclass(frozen=True)
class BenchFuelScale(FuelScale):
    """The fuel scale with the interval's timing error: the engine burns for the true elapsed
    time ``interval + d`` (each end timestamped within ``timestamp_s``), the rate divides by
    the nominal ``interval``."""

    timestamp_s: float = 0.0

    def measure_rate(self, true_g_per_s, interval_s: float, rng: np.random.Generator | None):
        rate = np.asarray(true_g_per_s, dtype=float)
        if rng is not None and self.timestamp_s > 0 and interval_s > 0:
            u = rng.uniform(-0.5, 0.5, size=(2, *rate.shape))
            rate = rate * (1.0 + (u[0] - u[1]) * self.timestamp_s / interval_s)
        out = super().measure_rate(rate, interval_s, rng)
        return float(out) if np.ndim(true_g_per_s) == 0 else out


def bench_instruments(profile: BenchProfile, zero_offset_v: float, *,
                      per_sample: bool) -> RigInstruments:
    """The default instruments with the bench's load cell and fuel scale.

    The transducer's +-0.25 % FS moves from per-sample noise (default profile) into the
    per-reading static error, so it is not counted twice; the DAQ keeps its own noise.
    """
    base = default_instruments()
    daq: DAQ = base.daq
    transducer = PressureTransducer(noise_std_fs=0.0)
    span_v = transducer.v_full - transducer.v_zero
    cell = BenchLoadCell(transducer=transducer, daq=daq,
                         static_std_v=profile.transducer_static_fs * span_v,
                         zero_offset_v=float(zero_offset_v),
                         rel_std=profile.repeatability_rel_std, per_sample=per_sample)
    scale = BenchFuelScale(noise_std_g=profile.fuel_sensitivity_std_g,
                           default_interval_s=profile.fuel_interval_s,
                           timestamp_s=profile.fuel_timestamp_s)
    return replace(base, transducer=transducer, load_cell=cell, fuel_scale=scale)


def _zero_offset(profile: BenchProfile, rng: np.random.Generator) -> float:
    return float(rng.uniform(-profile.zero_set_v, profile.zero_set_v))


def _bench_meta(meta: dict[str, Any], name: str, seed: int, profile: BenchProfile,
                extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(meta)
    out["seed"] = int(seed)
    out["generator"] = "rig.bench." + name
    out["profile"] = "bench"
    out["bench_noise"] = profile_sources(profile)
    out.update(extra)
    out["measurement"] = (meta.get("measurement", "") + "; bench profile: per-reading "
                          "transducer error, per-session zero offset, test-to-test "
                          "repeatability, fuel-interval timing (rig/bench.py)")
    return out


def steady_state(seed: int = 0, *, profile: BenchProfile | None = None,
                 spark_advances: Sequence[float] = SPARK_ADVANCES_DEG,
                 **kw: Any) -> Dataset:
    """The §7.3 steady-state test under the bench profile, one session per spark advance.

    ``kw`` goes to :func:`rig.protocols.steady_state` (``throttles``, ``speeds``, ...);
    ``fuel_interval_s`` comes from the profile.
    """
    prof = profile or BenchProfile()
    if "instruments" in kw or "fuel_interval_s" in kw:
        raise GepwbError("the bench profile sets the instruments and the fuel interval itself")
    sas = [float(s) for s in spark_advances]
    if not sas:
        raise GepwbError("spark advance list is empty")
    children = np.random.SeedSequence(int(seed)).spawn(len(sas))
    parts, sessions = [], []
    for sa, child in zip(sas, children, strict=True):
        zero = _zero_offset(prof, np.random.default_rng(child))
        inner_seed = int(child.generate_state(1)[0])
        ins = bench_instruments(prof, zero, per_sample=False)
        parts.append(protocols.steady_state(inner_seed, spark_advances=[sa],
                                            fuel_interval_s=prof.fuel_interval_s,
                                            instruments=ins, **kw))
        sessions.append({"spark_advance_deg": sa, "noise_seed": inner_seed,
                         "zero_offset_v": zero})
    values = np.vstack([p.values for p in parts])
    meta = parts[0].meta
    meta["parameters"]["spark_advances_deg"] = sas
    meta = _bench_meta(meta, "steady_state", seed, prof, {"sessions": sessions})
    return Dataset(list(parts[0].columns), values, meta, None)


def _dynamic(kind: str, seed: int, profile: BenchProfile | None, kw: dict[str, Any]) -> Dataset:
    prof = profile or BenchProfile()
    if "instruments" in kw:
        raise GepwbError("the bench profile sets the instruments itself")
    zero = _zero_offset(prof, np.random.default_rng([int(seed), 2]))
    ins = bench_instruments(prof, zero, per_sample=True)
    ds = protocols.PROTOCOLS[kind](seed, instruments=ins, **kw)
    ds.meta = _bench_meta(ds.meta, kind, seed, prof, {"zero_offset_v": zero})
    return ds


def prbs(seed: int = 0, *, profile: BenchProfile | None = None, **kw: Any) -> Dataset:
    """§7.4 PRBS record (:func:`rig.protocols.prbs`) under the bench profile."""
    return _dynamic("prbs", seed, profile, kw)


def square(seed: int = 0, *, profile: BenchProfile | None = None, **kw: Any) -> Dataset:
    """§8.2.3.5 square-wave record (:func:`rig.protocols.square`) under the bench profile."""
    return _dynamic("square", seed, profile, kw)


PROTOCOLS = {"steady": steady_state, "prbs": prbs, "square": square}
