"""Models of the thesis rig's instruments (Chapter 7, Appendices 2-5).

Every field carries its source in ``dataclasses.field(metadata={"source": ...})`` -- a thesis
section/appendix/equation, a datasheet value quoted there, or "assumption: ..." where the thesis is
silent; :func:`sources` lists them. Noise comes only from the ``rng`` argument of ``measure*``
(a ``numpy.random.Generator``; ``None`` means a noiseless, still quantised, reading), so the
same seed gives the same measurements.

Signal chain for torque (§7.2.1): torque -> force on the dynamometer arm -> pressure in the
hydraulic load cell -> Cole Parmer transducer volts (0.5-5.5 V over 0-250 psi, Appendix 3)
-> 12-bit DT 304 DAQ (Appendix 5) -> volts -> pressure -> torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from gepwb.errors import GepwbError

PA_PER_PSI = 6894.757293168  # exact: 1 lbf/in^2
NM_PER_FT_LBF = 1.3558179483314  # exact; the thesis (Eq. 7.7) rounds it to 1.356
M_PER_FT = 0.3048
M2_PER_IN2 = 6.4516e-4


def _f(value, source: str):
    return field(default=value, metadata={"source": source})


def sources(instrument) -> dict[str, tuple[object, str]]:
    """``{field: (value, source)}`` for an instrument dataclass."""
    return {
        f.name: (getattr(instrument, f.name), f.metadata.get("source", ""))
        for f in fields(instrument)
    }


def _array(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise GepwbError(f"{name} contains NaN or inf")
    return a


def _positive(obj, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise GepwbError(f"{type(obj).__name__}.{n} must be positive and finite, got {v!r}")


def _non_negative(obj, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise GepwbError(f"{type(obj).__name__}.{n} must be >= 0 and finite, got {v!r}")


def _check_step(name: str, v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise GepwbError(f"{name} must be a positive finite number, got {v!r}")


def _noise(rng: np.random.Generator | None, std: float, shape) -> np.ndarray | float:
    if rng is None or std == 0:
        return 0.0
    return rng.normal(0.0, std, size=shape)


def _out(a: np.ndarray, like) -> np.ndarray | float:
    return float(a) if np.ndim(like) == 0 else a


@dataclass(frozen=True)
class DAQ:
    """Data Translation DT 304 analog input (§7.2.4, Appendix 5)."""

    bits: int = _f(12, "Appendix 5 Table A.4: resolution 12 bits")
    v_min: float = _f(-10.0, "§7.2.4: analog inputs measure -10 to +10 V")
    v_max: float = _f(10.0, "§7.2.4: analog inputs measure -10 to +10 V")
    accuracy_fsr: float = _f(0.0003, "Appendix 5 Table A.4: 400 kS/s @ 0.03 % accuracy")
    noise_std_v: float = _f(
        0.003, "assumption: the 0.03 % of the 20 V range read as a 2-sigma bound (6 mV / 2)"
    )
    sample_rate_hz: float = _f(400e3, "Appendix 5 Table A.4 / §7.4: 400 kS/s")

    def __post_init__(self) -> None:
        bits = self.bits
        if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 24:
            raise GepwbError(f"DAQ.bits must be an integer in 1..24, got {self.bits!r}")
        lo, hi = self.v_min, self.v_max
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
            raise GepwbError(f"DAQ needs v_min < v_max, got {self.v_min!r} and {self.v_max!r}")
        _non_negative(self, "accuracy_fsr", "noise_std_v")
        _positive(self, "sample_rate_hz")

    @property
    def n_codes(self) -> int:
        return 2**self.bits

    @property
    def lsb_v(self) -> float:
        """Quantisation step: input range / 2**bits (20 V / 4096 = 4.88 mV)."""
        return (self.v_max - self.v_min) / self.n_codes

    def codes(self, volts) -> np.ndarray:
        """ADC output codes 0..2**bits-1 (nearest code; out-of-range inputs saturate)."""
        v = _array(volts, "volts")
        c = np.rint((v - self.v_min) / self.lsb_v)
        return np.clip(c, 0, self.n_codes - 1).astype(np.int64)

    def quantize(self, volts) -> np.ndarray | float:
        """Noiseless conversion: volts -> code -> volts (error <= lsb/2 inside the range)."""
        return _out(self.v_min + self.codes(volts) * self.lsb_v, volts)

    def measure(self, volts, rng: np.random.Generator | None) -> np.ndarray | float:
        """Noisy conversion: volts plus input noise, then :meth:`quantize`."""
        v = _array(volts, "volts")
        q = np.asarray(self.quantize(v + _noise(rng, self.noise_std_v, v.shape)), dtype=float)
        return _out(q, volts)


@dataclass(frozen=True)
class PressureTransducer:
    """Cole Parmer C-68075-50 on the hydraulic load cell (§7.2.1, Eq. 7.1/7.7, Appendix 3)."""

    range_psi: float = _f(250.0, "Appendix 3 Table A.2: range 0 to 250 psig")
    v_zero: float = _f(0.5, "Appendix 3 Table A.2 / §7.2.1: output 0.5 V at 0 psi")
    v_full: float = _f(5.5, "Appendix 3 Table A.2 / §7.2.1: output 5.5 V at 250 psi")
    accuracy_fs: float = _f(0.0025, "Appendix 3 Table A.2: accuracy +-0.25 % full scale")
    noise_std_fs: float = _f(
        0.00125, "assumption: the +-0.25 % FS read as a 95 % (2-sigma) bound, as §7.5 uses it"
    )

    def __post_init__(self) -> None:
        _positive(self, "range_psi")
        _non_negative(self, "accuracy_fs", "noise_std_fs")
        if not self.v_zero < self.v_full:
            raise GepwbError(f"transducer needs v_zero < v_full, got {self.v_zero}, {self.v_full}")

    @property
    def range_pa(self) -> float:
        return self.range_psi * PA_PER_PSI

    @property
    def volts_per_pa(self) -> float:
        return (self.v_full - self.v_zero) / self.range_pa

    @property
    def accuracy_v(self) -> float:
        """+-0.25 % of the 5 V span = 12.5 mV."""
        return self.accuracy_fs * (self.v_full - self.v_zero)

    def volts(self, p_pa) -> np.ndarray | float:
        """Ideal linear output: 0.5 V at 0 psi, 5.5 V at 250 psi."""
        p = _array(p_pa, "pressure")
        return _out(self.v_zero + p * self.volts_per_pa, p_pa)

    def pressure_pa(self, volts) -> np.ndarray | float:
        """Inverse of :meth:`volts`."""
        v = _array(volts, "volts")
        return _out((v - self.v_zero) / self.volts_per_pa, volts)

    def measure(self, p_pa, rng: np.random.Generator | None, daq: DAQ | None = None):
        """Measured pressure (Pa): the true pressure saturates at the span ends (assumption),
        plus output noise; read through ``daq`` when given."""
        p = np.clip(_array(p_pa, "pressure"), 0.0, self.range_pa)
        std_v = self.noise_std_fs * (self.v_full - self.v_zero)
        v = self.v_zero + p * self.volts_per_pa + _noise(rng, std_v, p.shape)
        if daq is not None:
            v = daq.measure(v, rng)
        return _out(np.asarray(self.pressure_pa(v), dtype=float), p_pa)


@dataclass(frozen=True)
class LoadCell:
    """Go Power DA 516 water brake: torque arm on a hydraulic load cell (§7.2.1, Appendix 2).

    Eq. 7.1 (``T[ft.lbf] = V * 250/5``) maps 1 psi to 1 ft.lbf, i.e. piston area x arm length
    = 1 in^2 x 1 ft; the thesis gives neither, so these two values are that reading of Eq. 7.1.
    """

    arm_length_m: float = _f(M_PER_FT, "assumption: 1 ft, so that 1 psi <-> 1 ft.lbf (Eq. 7.1)")
    piston_area_m2: float = _f(
        M2_PER_IN2, "assumption: 1 in^2, so that 1 psi <-> 1 ft.lbf (Eq. 7.1)"
    )
    max_torque_nm: float = _f(1017.0, "Appendix 2 Table A.1: maximum torque capacity 1017 Nm")
    max_speed_rpm: float = _f(7400.0, "Appendix 2 Table A.1: maximum allowable speed 7400 rpm")
    transducer: PressureTransducer = field(
        default_factory=PressureTransducer, metadata={"source": "Appendix 3"}
    )
    daq: DAQ | None = field(default_factory=DAQ, metadata={"source": "Appendix 5"})

    def __post_init__(self) -> None:
        _positive(self, "arm_length_m", "piston_area_m2", "max_torque_nm", "max_speed_rpm")

    @property
    def nm_per_pa(self) -> float:
        return self.arm_length_m * self.piston_area_m2

    @property
    def nm_per_volt(self) -> float:
        """dT/dV: 50 psi/V x 1.3558 Nm/psi = 67.79 Nm/V (Eq. 7.7 has 50 x 1.356)."""
        return self.nm_per_pa / self.transducer.volts_per_pa

    @property
    def full_scale_nm(self) -> float:
        """Torque at the transducer's 250 psi: 250 ft.lbf = 339 Nm."""
        return self.transducer.range_pa * self.nm_per_pa

    def pressure_pa(self, torque_nm) -> np.ndarray | float:
        t = _array(torque_nm, "torque")
        return _out(t / self.nm_per_pa, torque_nm)

    def torque_nm(self, volts) -> np.ndarray | float:
        """Torque from transducer volts, with the 0.5 V zero subtracted."""
        p = np.asarray(self.transducer.pressure_pa(volts), dtype=float)
        return _out(p * self.nm_per_pa, volts)

    def measure(self, torque_nm, rng: np.random.Generator | None) -> np.ndarray | float:
        """Measured torque (Nm) through transducer and DAQ; the cell reads 0 for motoring."""
        t = _array(torque_nm, "torque")
        if np.any(np.abs(t) > self.max_torque_nm):
            raise GepwbError(f"torque exceeds the dynamometer capacity of {self.max_torque_nm} Nm")
        p = self.transducer.measure(self.pressure_pa(t), rng, daq=self.daq)
        return _out(np.asarray(p, dtype=float) * self.nm_per_pa, torque_nm)


def thesis_eq_7_7(volts) -> np.ndarray | float:
    """Torque (Nm) exactly as printed: ``T = V * 250/5 * 1.356`` (Eq. 7.7; no 0.5 V offset)."""
    v = _array(volts, "volts")
    return _out(v * 250.0 / 5.0 * 1.356, volts)


@dataclass(frozen=True)
class FuelScale:
    """Electronic scale under the fuel tank, read over a timed interval (§7.2.2)."""

    resolution_g: float = _f(0.1, "§7.2.2: electronic scales with 0.1 g resolution")
    noise_std_g: float = _f(0.02, "assumption: repeatability a fifth of the resolution")
    tank_mass_g: float = _f(3000.0, "assumption: fuel in the 'small tank' of §7.2.2 at the start")
    default_interval_s: float = _f(60.0, "assumption: the thesis does not give the interval")

    def __post_init__(self) -> None:
        _positive(self, "resolution_g", "tank_mass_g", "default_interval_s")
        _non_negative(self, "noise_std_g")

    def read(self, mass_g, rng: np.random.Generator | None) -> np.ndarray | float:
        """Displayed mass: true mass plus noise, rounded to the resolution."""
        m = _array(mass_g, "mass")
        shown = np.rint((m + _noise(rng, self.noise_std_g, m.shape)) / self.resolution_g)
        return _out(shown * self.resolution_g, mass_g)

    def measure_rate(self, true_g_per_s, interval_s: float, rng: np.random.Generator | None):
        """Fuel rate (g/s) from two readings ``interval_s`` apart: (m_start - m_end) / interval.

        Without noise the error is at most ``resolution / interval`` (each reading within
        half a step). The start mass is offset by a uniform fraction of a step drawn from
        ``rng`` so that successive points do not share one rounding error.
        """
        rate = _array(true_g_per_s, "fuel rate")
        _check_step("interval_s", interval_s)
        if np.any(rate < 0):
            raise GepwbError("fuel rate must be >= 0 g/s")
        if np.any(rate * interval_s > self.tank_mass_g):
            raise GepwbError(f"the interval burns more than the {self.tank_mass_g} g in the tank")
        m0 = self.tank_mass_g
        if rng is not None:
            m0 = m0 + rng.uniform(0.0, self.resolution_g, size=rate.shape)
        start = np.asarray(self.read(m0 + 0 * rate, rng), dtype=float)
        end = np.asarray(self.read(m0 - rate * interval_s, rng), dtype=float)
        return _out((start - end) / interval_s, true_g_per_s)


@dataclass(frozen=True)
class Tachometer:
    """Engine speed pick-up (§7.5: uncertainty w_n = 0.5)."""

    resolution_rpm: float = _f(1.0, "assumption: §7.5's +-0.5 rpm read as half a 1 rpm step")
    noise_std_rpm: float = _f(0.0, "assumption: no noise beyond the display rounding")

    def __post_init__(self) -> None:
        _positive(self, "resolution_rpm")
        _non_negative(self, "noise_std_rpm")

    def measure(self, rpm, rng: np.random.Generator | None) -> np.ndarray | float:
        n = _array(rpm, "speed")
        shown = np.rint((n + _noise(rng, self.noise_std_rpm, n.shape)) / self.resolution_rpm)
        return _out(shown * self.resolution_rpm, rpm)


@dataclass(frozen=True)
class ThrottleServo:
    """Servo-driven throttle, 0-80 deg (§7.2.3) with the ECMA-C30807GS motor (Appendix 4).

    The throttle follows the command through a first-order lag ``tau_s`` whose slew is limited
    to ``rate_deg_s``: ``d(angle)/dt = clip((command - angle) / tau_s, -rate, +rate)``.
    """

    max_deg: float = _f(80.0, "§7.2.3: throttle valve range 0 to about 80 deg")
    rate_deg_s: float = _f(
        400.0, "assumption: full stroke in 0.2 s; the gearing is not given (Appendix 4)"
    )
    tau_s: float = _f(
        3.53e-3 / 0.42,
        "Appendix 4: armature L/R = 3.53 mH / 0.42 Ohm = 8.4 ms (position loop not documented)",
    )
    rated_power_w: float = _f(750.0, "Appendix 4 Table A.3")
    rated_speed_rpm: float = _f(3000.0, "Appendix 4 Table A.3")
    rated_torque_nm: float = _f(2.39, "Appendix 4 Table A.3")

    def __post_init__(self) -> None:
        _positive(self, "max_deg", "rate_deg_s", "rated_power_w", "rated_speed_rpm")
        _non_negative(self, "tau_s")

    def pct_to_deg(self, pct) -> np.ndarray | float:
        """Throttle opening 0-100 % -> 0-80 deg."""
        p = _array(pct, "throttle %")
        if np.any(p < -1e-9) or np.any(p > 100 + 1e-9):
            raise GepwbError("throttle must be within 0-100 %")
        return _out(np.clip(p, 0, 100) * self.max_deg / 100.0, pct)

    def deg_to_pct(self, deg) -> np.ndarray | float:
        d = self._check_deg(deg)
        return _out(d * 100.0 / self.max_deg, deg)

    def _check_deg(self, deg) -> np.ndarray:
        d = _array(deg, "throttle angle")
        if np.any(d < -1e-9) or np.any(d > self.max_deg + 1e-9):
            raise GepwbError(f"throttle angle must be within 0-{self.max_deg} deg")
        return np.clip(d, 0.0, self.max_deg)

    def _advance(self, x: float, c: float, dt: float) -> float:
        """Exact solution over one zero-order-hold step of length ``dt``."""
        e = c - x
        s, a = math.copysign(1.0, e), abs(e)
        r, tau = self.rate_deg_s, self.tau_s
        if tau == 0.0:
            return x + s * min(a, r * dt)
        rem = dt
        if a > r * tau:  # slewing at the rate limit until |error| = rate * tau
            t1 = (a - r * tau) / r
            if t1 >= dt:
                return x + s * r * dt
            rem, a = dt - t1, r * tau
        return c - s * a * math.exp(-rem / tau)

    def track(self, command_deg, dt: float, initial_deg: float | None = None) -> np.ndarray:
        """Actual angle at each sample for a command held constant over each ``dt``.

        ``angle[0]`` is ``initial_deg`` (default: the first command, i.e. settled).
        """
        c = self._check_deg(command_deg)
        if c.ndim != 1 or c.size == 0:
            raise GepwbError("command_deg must be a non-empty 1-D array")
        _check_step("dt", dt)
        x = float(c[0]) if initial_deg is None else float(self._check_deg(initial_deg))
        out = np.empty(c.size)
        for k in range(c.size):
            out[k] = x
            x = self._advance(x, float(c[k]), float(dt))
        return out

    def step_response(
        self, step_deg: float, duration_s: float, dt: float, initial_deg: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(t, angle)`` after the command jumps from ``initial_deg`` to ``step_deg`` at t=0."""
        _check_step("duration_s", duration_s)
        _check_step("dt", dt)
        n = int(math.floor(duration_s / dt + 1e-9)) + 1
        t = np.arange(n) * dt
        return t, self.track(np.full(n, float(step_deg)), dt, initial_deg=initial_deg)


@dataclass(frozen=True)
class RigInstruments:
    """The thesis rig's instruments, sharing one DAQ."""

    daq: DAQ
    transducer: PressureTransducer
    load_cell: LoadCell
    fuel_scale: FuelScale
    tachometer: Tachometer
    servo: ThrottleServo


def default_instruments() -> RigInstruments:
    daq, transducer = DAQ(), PressureTransducer()
    return RigInstruments(
        daq=daq,
        transducer=transducer,
        load_cell=LoadCell(transducer=transducer, daq=daq),
        fuel_scale=FuelScale(),
        tachometer=Tachometer(),
        servo=ThrottleServo(),
    )
