"""Go Power DA 516 water-brake dynamometer, its speed controller and the drive shaft (§7.2.1).

- Water brake (Appendix 2): the absorbed torque grows with speed and water fill (§7.2.1: "as
  the amount of water ... is increased, the load ... is also increased. The resistance ...
  increases with the speed"): ``T_abs = k_w * fill * omega_b^2 + c_b * omega_b``, the
  fan-law ``omega^2`` of a hydraulic absorber plus bearing/seal drag. The fill follows the
  valve command through a first-order lag (the working volume fills through the 2.2 l/s
  inlet of Table A.1).
- Speed controller: a discrete PI law on the rotor speed that sets the fill command, with its
  gain scheduled by ``k_w omega_set^2`` (so the loop gain is the same at every set speed),
  clamped to 0..1 with conditional-integration anti-windup. It holds the speed in the
  steady-state tests (§7.3) and in the dynamic tests (§7.4), where its lag and the fill lag
  give the overshoot and the oscillating torque after throttle steps that §8.2.4.3 reports.
- Shaft: a torsional spring-damper between the engine flywheel and the brake rotor (a
  compliant coupling); with the two inertias it forms the lightly damped mode behind the
  "mechanical vibrations" of §8.2.3.5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from gepwb.errors import GepwbError


def _f(value: float, source: str) -> Any:
    return field(default=value, metadata={"source": source})


@dataclass(frozen=True)
class DynoParams:
    """Water brake, controller and shaft parameters, each with its source."""

    k_water: float = _f(
        0.006, "assumption: full-fill curve k w^2 passes the 100 HP rating (Table A.1) near "
        "2200 rpm and absorbs 148 Nm at 1500 rpm, above the engine's torque")
    c_bearing: float = _f(0.01, "assumption: bearing and seal drag, Nm per rad/s")
    max_torque_nm: float = _f(1017.0, "Appendix 2 Table A.1: maximum torque capacity 1017 Nm")
    max_speed_rpm: float = _f(7400.0, "Appendix 2 Table A.1: maximum allowable speed 7400 rpm")
    tau_fill_s: float = _f(
        0.5, "assumption: a few litres of working volume through the 2.2 l/s inlet (Table A.1)")
    rotor_inertia_kg_m2: float = _f(0.05, "assumption: rotor of the 43 kg DA 516 (Table A.1)")
    shaft_stiffness_nm_rad: float = _f(
        300.0, "assumption: rubber-bushed coupling; with the inertias a ~14 Hz torsional mode")
    shaft_damping_ratio: float = _f(0.05, "assumption: lightly damped rubber coupling")
    kp_nm_per_rad_s: float = _f(
        2.0, "assumption: PI proportional gain, as torque per rad/s of speed error")
    ki_nm_per_rad: float = _f(6.0, "assumption: PI integral gain, torque per rad of error")
    control_period_s: float = _f(0.01, "assumption: 100 Hz controller update")
    load_cell_tau_s: float = _f(
        0.02, "assumption: hydraulic load-cell line lag (load cell -> transducer, §7.2.1)")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise GepwbError(f"dynamometer parameter {f.name} must be >= 0, got {v!r}")
        for name in ("k_water", "tau_fill_s", "rotor_inertia_kg_m2", "shaft_stiffness_nm_rad",
                     "control_period_s", "max_torque_nm", "max_speed_rpm", "load_cell_tau_s"):
            if getattr(self, name) <= 0:
                raise GepwbError(f"dynamometer parameter {name} must be positive")


def dyno_sources(params: DynoParams | None = None) -> dict[str, dict[str, Any]]:
    p = params or DynoParams()
    return {f.name: {"value": getattr(p, f.name), "source": f.metadata["source"]}
            for f in fields(p)}


def absorbed_torque(omega_b: float, fill: float, p: DynoParams) -> float:
    """Torque the water brake absorbs (Nm) at rotor speed ``omega_b`` and ``fill`` in 0..1."""
    return p.k_water * fill * omega_b * abs(omega_b) + p.c_bearing * omega_b


def fill_for_torque(torque_nm: float, omega_b: float, p: DynoParams) -> float:
    """The steady fill that absorbs ``torque_nm`` at ``omega_b``; GepwbError outside 0..1."""
    rpm = omega_b * 30.0 / math.pi
    if torque_nm > p.max_torque_nm:
        raise GepwbError(f"{torque_nm:.1f} Nm exceeds the dynamometer's {p.max_torque_nm} Nm")
    if rpm > p.max_speed_rpm:
        raise GepwbError(f"{rpm:.0f} rpm exceeds the dynamometer's {p.max_speed_rpm} rpm")
    fill = (torque_nm - p.c_bearing * omega_b) / (p.k_water * omega_b**2)
    if fill < 0.0:
        raise GepwbError(
            f"the brake's own drag exceeds the engine's {torque_nm:.1f} Nm at {rpm:.0f} rpm")
    if fill > 1.0:
        raise GepwbError(
            f"the water brake cannot absorb {torque_nm:.1f} Nm at {rpm:.0f} rpm (full fill)")
    return fill


def shaft_damping(p: DynoParams, engine_inertia: float) -> float:
    """Damping coefficient (Nm s/rad) giving ``shaft_damping_ratio`` for the two-inertia mode."""
    j_eff = engine_inertia * p.rotor_inertia_kg_m2 / (engine_inertia + p.rotor_inertia_kg_m2)
    return 2.0 * p.shaft_damping_ratio * math.sqrt(p.shaft_stiffness_nm_rad * j_eff)


def torsional_frequency_hz(p: DynoParams, engine_inertia: float) -> float:
    """Undamped frequency of the engine-shaft-rotor mode: sqrt(k (1/J_e + 1/J_b)) / 2 pi."""
    w = math.sqrt(p.shaft_stiffness_nm_rad * (1 / engine_inertia + 1 / p.rotor_inertia_kg_m2))
    return w / (2.0 * math.pi)


class SpeedController:
    """Discrete PI speed controller acting on the fill command (see the module docstring)."""

    def __init__(self, p: DynoParams, omega_set: float, fill0: float) -> None:
        if not (math.isfinite(omega_set) and omega_set > 0):
            raise GepwbError(f"speed set point must be positive, got {omega_set}")
        self.p = p
        self.omega_set = omega_set
        gain = p.k_water * omega_set**2  # Nm per unit fill at the set speed
        self.kp = p.kp_nm_per_rad_s / gain
        self.ki = p.ki_nm_per_rad / gain
        self.integral = fill0  # bumpless start from the steady fill

    def update(self, omega_b: float) -> float:
        """One controller period: the new fill command in 0..1."""
        e = omega_b - self.omega_set  # too fast -> more water
        proposed = self.integral + self.ki * e * self.p.control_period_s
        cmd = proposed + self.kp * e
        if 0.0 <= cmd <= 1.0 or (cmd > 1.0 and e < 0) or (cmd < 0.0 and e > 0):
            self.integral = proposed  # conditional integration (anti-windup)
        return min(max(self.integral + self.kp * e, 0.0), 1.0)
