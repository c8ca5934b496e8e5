"""The rig emulator: MVEM engine + compliant shaft + water brake + servo throttle (Chapter 7).

States: manifold pressure ``p_m`` (Eq. 6.8), fuel-film flow ``m_ff`` (Eq. 6.12), engine
speed ``omega_e`` (Eq. 6.15), shaft twist, brake-rotor speed, water fill and the load-cell
line torque (see :mod:`rig.dynamometer`). The throttle angle comes from the servo model
(:class:`rig.instruments.ThrottleServo`, exact over each step), the fill command from the
discrete PI speed controller.

Integration: classical fixed-step Runge-Kutta 4 with ``dt = 1 ms`` by default. Fixed steps
because (i) the indicated torque uses the fuel flow delayed by the induction-to-power-stroke
time ``2 pi / omega`` (Eq. 6.20, §8.2.3.2), a state-dependent delay that a step history buffer
handles exactly (the delay, >= 16 ms below 3750 rpm, is always longer than a step, so every
stage reads already computed history, linearly interpolated); (ii) the servo, the controller
and the DAQ are discrete-time devices whose instants must fall on steps; (iii) runs are then
bit-for-bit reproducible. ``dt`` is 1/80 of the ~14 Hz shaft period and 1/4 of the fastest
manifold time constant at wide-open throttle (~4 ms, where the linearised flow function is
steepest); tests compare the scheme with ``scipy.integrate.solve_ivp`` (Radau, tight
tolerances) with the delay switched off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gepwb.errors import GepwbError
from rig import mvem
from rig.dynamometer import (
    DynoParams,
    SpeedController,
    absorbed_torque,
    fill_for_torque,
    shaft_damping,
)
from rig.instruments import ThrottleServo
from rig.mvem import RPM_TO_RAD_S, EngineParams, calibrated_params

STATE_NAMES = ("pm_pa", "film_kg_s", "omega_e", "twist_rad", "omega_b", "fill", "cell_nm")


@dataclass(frozen=True)
class RigConfig:
    """Engine, dynamometer and servo models plus the integration step."""

    engine: EngineParams = field(default_factory=calibrated_params)
    dyno: DynoParams = field(default_factory=DynoParams)
    servo: ThrottleServo = field(default_factory=ThrottleServo)
    dt_s: float = 1e-3


@dataclass
class RigRecord:
    """True (noise-free) signals at the sample instants ``time_s``."""

    time_s: np.ndarray
    throttle_cmd_pct: np.ndarray
    throttle_pct: np.ndarray
    manifold_pressure_pa: np.ndarray
    air_kg_s: np.ndarray
    cylinder_air_kg_s: np.ndarray
    fuel_kg_s: np.ndarray
    cylinder_fuel_kg_s: np.ndarray
    engine_speed_rpm: np.ndarray
    brake_speed_rpm: np.ndarray
    engine_torque_nm: np.ndarray
    shaft_torque_nm: np.ndarray
    absorbed_torque_nm: np.ndarray
    load_cell_torque_nm: np.ndarray
    fill: np.ndarray


def check_throttle_pct(values: np.ndarray) -> np.ndarray:
    u = np.asarray(values, dtype=float)
    if u.ndim != 1 or u.size == 0:
        raise GepwbError("throttle signal must be a non-empty 1-D array")
    if not np.all(np.isfinite(u)):
        raise GepwbError("throttle signal contains NaN or inf")
    if u.min() < 0.0 or u.max() > 100.0:
        raise GepwbError(f"throttle must be within 0-100 %, got {u.min():g}..{u.max():g} %")
    return u


def check_speed_rpm(speed_rpm: float) -> float:
    if not (isinstance(speed_rpm, (int, float)) and math.isfinite(speed_rpm)):
        raise GepwbError(f"speed must be a finite number, got {speed_rpm!r}")
    if speed_rpm <= 0:
        raise GepwbError(f"speed must be positive, got {speed_rpm} rpm")
    return float(speed_rpm)


def initial_state(throttle_deg: float, speed_rpm: float, sa_deg: float,
                  cfg: RigConfig) -> tuple[list[float], mvem.SteadyPoint]:
    """Equilibrium of the whole rig (all derivatives zero) with the brake absorbing the torque.

    GepwbError when the engine cannot hold ``speed_rpm`` at this throttle (brake torque <= 0)
    or the brake cannot absorb it.
    """
    sp = mvem.steady_point(throttle_deg, speed_rpm, sa_deg, cfg.engine)
    tb = sp.brake_torque_nm
    pct = throttle_deg / cfg.servo.max_deg * 100.0
    if not math.isfinite(tb) or tb <= 0.0:
        raise GepwbError(
            f"the engine cannot hold {speed_rpm:g} rpm at {pct:g} % throttle and SA "
            f"{sa_deg:g} deg: friction exceeds indicated torque (brake torque {tb:.1f} Nm)")
    fill = fill_for_torque(tb, sp.omega, cfg.dyno)
    y = [sp.manifold_pressure_pa, sp.film_flow_kg_s, sp.omega,
         tb / cfg.dyno.shaft_stiffness_nm_rad, sp.omega, fill, tb]
    return y, sp


class _Model:
    """Right-hand side of the coupled rig ODE (plain floats for speed)."""

    def __init__(self, cfg: RigConfig, sa_deg: float, fuel0: float, use_delay: bool = True):
        self.e, self.d, self.dt = cfg.engine, cfg.dyno, cfg.dt_s
        self.sa = sa_deg
        self.c_shaft = shaft_damping(cfg.dyno, cfg.engine.inertia_kg_m2)
        self.hist: list[float] = []
        self.fuel0 = fuel0
        self.use_delay = use_delay

    def fuel_cyl(self, y: list[float], alpha: float) -> float:
        m_fi = mvem.fuel_metered(mvem.cylinder_air_flow(y[2], y[0], self.e), self.e)
        return mvem.fuel_to_cylinders(y[1], m_fi, self.e)

    def delayed_fuel(self, t_query: float) -> float:
        x = t_query / self.dt
        if x <= 0.0:
            return self.fuel0 if x < 0.0 or not self.hist else self.hist[0]
        k = int(x)
        h = self.hist
        if k + 1 >= len(h):
            return h[-1]
        w = x - k
        return h[k] * (1.0 - w) + h[k + 1] * w

    def signals(self, t: float, y: list[float], alpha: float) -> tuple[float, ...]:
        """The algebraic signals of state ``y``: throttle and cylinder air flows, metered and
        cylinder fuel flows, net engine torque, shaft torque and absorbed torque."""
        e, d = self.e, self.d
        pm, mff, we, tw, wb, fill, _ = y
        m_at = mvem.throttle_flow(alpha, pm, e)
        m_ap = mvem.cylinder_air_flow(we, pm, e)
        m_fi = mvem.fuel_metered(m_ap, e)
        if self.use_delay:
            m_phi = self.delayed_fuel(t - mvem.ips_delay(we, e))
        else:
            m_phi = mvem.fuel_to_cylinders(mff, m_fi, e)
        t_eng = mvem.indicated_torque(m_phi, we, self.sa, e) - mvem.friction_torque(we, pm, e)
        t_sh = d.shaft_stiffness_nm_rad * tw + self.c_shaft * (we - wb)
        return m_at, m_ap, m_fi, m_phi, t_eng, t_sh, absorbed_torque(wb, fill, d)

    def rhs(self, t: float, y: list[float], alpha: float, fill_cmd: float) -> list[float]:
        e, d = self.e, self.d
        _, mff, we, _, wb, fill, cell = y
        m_at, m_ap, m_fi, _, t_eng, t_sh, t_abs = self.signals(t, y, alpha)
        return [
            mvem.R_AIR * e.t_manifold_k / e.manifold_volume_m3 * (m_at - m_ap),
            mvem.film_flow_rate(mff, m_fi, e),
            (t_eng - t_sh) / e.inertia_kg_m2,
            we - wb,
            (t_sh - t_abs) / d.rotor_inertia_kg_m2,
            (fill_cmd - fill) / d.tau_fill_s,
            (t_abs - cell) / d.load_cell_tau_s,
        ]


def _rk4(model: _Model, t: float, y: list[float], h: float, alpha: float, u: float):
    k1 = model.rhs(t, y, alpha, u)
    k2 = model.rhs(t + h / 2, [a + h / 2 * b for a, b in zip(y, k1, strict=False)], alpha, u)
    k3 = model.rhs(t + h / 2, [a + h / 2 * b for a, b in zip(y, k2, strict=False)], alpha, u)
    k4 = model.rhs(t + h, [a + h * b for a, b in zip(y, k3, strict=False)], alpha, u)
    return [a + h / 6 * (b + 2 * c + 2 * dd + ee)
            for a, b, c, dd, ee in zip(y, k1, k2, k3, k4, strict=False)]


def run_rig(throttle_cmd_pct, *, sample_time_s: float, spark_advance_deg: float,
            speed_rpm: float, speed_control: bool = True, config: RigConfig | None = None,
            use_delay: bool = True) -> RigRecord:
    """Run the rig under a throttle command (one value per sample, held between samples).

    The rig starts at its equilibrium for the first command at ``speed_rpm``; with
    ``speed_control`` the PI controller holds ``speed_rpm`` through the fill, without it the
    fill stays at its initial value (the engine then speeds up or slows down).
    Sample ``i`` (time ``i * sample_time_s``) is taken before command ``i`` acts.
    """
    cfg = config or RigConfig()
    u = check_throttle_pct(throttle_cmd_pct)
    speed_rpm = check_speed_rpm(speed_rpm)
    if not (math.isfinite(sample_time_s) and sample_time_s > 0):
        raise GepwbError(f"sample time must be positive, got {sample_time_s}")
    n_sub = int(round(sample_time_s / cfg.dt_s))
    if n_sub < 1 or abs(n_sub * cfg.dt_s - sample_time_s) > 1e-9 * max(sample_time_s, 1.0):
        raise GepwbError(
            f"sample time {sample_time_s} s must be a whole number of {cfg.dt_s} s steps")
    n_ctrl = max(1, int(round(cfg.dyno.control_period_s / cfg.dt_s)))
    servo = cfg.servo
    cmd_deg = np.asarray(servo.pct_to_deg(u), dtype=float)
    y, sp = initial_state(float(cmd_deg[0]), speed_rpm, spark_advance_deg, cfg)
    model = _Model(cfg, spark_advance_deg, sp.fuel_kg_s, use_delay)
    ctrl = SpeedController(cfg.dyno, speed_rpm * RPM_TO_RAD_S, y[5])
    fill_cmd = y[5]
    steps = np.repeat(cmd_deg, n_sub)
    angles = servo.track(np.append(steps, steps[-1]), cfg.dt_s, initial_deg=float(cmd_deg[0]))
    rows = np.empty((u.size, 14))
    dt = cfg.dt_s
    omega_min = 0.2 * speed_rpm * RPM_TO_RAD_S
    for k in range(u.size * n_sub):
        t = k * dt
        alpha = angles[k]
        model.hist.append(model.fuel_cyl(y, alpha))
        if k % n_sub == 0:
            rows[k // n_sub] = _sample(model, t, y, alpha, cfg)
        if speed_control and k % n_ctrl == 0:
            fill_cmd = ctrl.update(y[4])
        y = _rk4(model, t, y, dt, 0.5 * (alpha + angles[k + 1]), fill_cmd)
        if not all(math.isfinite(v) for v in y) or y[2] < omega_min:
            raise GepwbError(f"the engine stalled or the simulation diverged at t={t:.3f} s "
                             f"(engine speed {y[2] / RPM_TO_RAD_S:.0f} rpm)")
    return RigRecord(
        time_s=rows[:, 0], throttle_cmd_pct=u.copy(), throttle_pct=rows[:, 1],
        manifold_pressure_pa=rows[:, 2], air_kg_s=rows[:, 3], cylinder_air_kg_s=rows[:, 4],
        fuel_kg_s=rows[:, 5], cylinder_fuel_kg_s=rows[:, 6], engine_speed_rpm=rows[:, 7],
        brake_speed_rpm=rows[:, 8], engine_torque_nm=rows[:, 9], shaft_torque_nm=rows[:, 10],
        absorbed_torque_nm=rows[:, 11], load_cell_torque_nm=rows[:, 12], fill=rows[:, 13])


def _sample(model: _Model, t: float, y: list[float], alpha: float, cfg: RigConfig) -> tuple:
    """The algebraic signals at one sample instant."""
    pm, _, we, _, wb, fill, cell = y
    m_at, m_ap, m_fi, m_phi, t_eng, t_sh, t_abs = model.signals(t, y, alpha)
    return (t, alpha / cfg.servo.max_deg * 100.0, pm, m_at, m_ap,
            m_fi, m_phi, we / RPM_TO_RAD_S, wb / RPM_TO_RAD_S, t_eng, t_sh, t_abs, cell, fill)
