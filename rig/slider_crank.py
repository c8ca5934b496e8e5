"""The slider-crank engine mechanism of thesis Chapter 3 (Eqs. 3.1-3.34, Table 3.1).

One degree of freedom, the crank angle ``theta``. With the generalised inertia ``J(theta)``
(kinetic energy ``T = J(theta) omega**2 / 2``, Eqs. 3.1-3.21) and the potential ``V(theta)``
(Eqs. 3.22-3.23) the Lagrange equation (3.26) reads::

    J(theta) * alpha + J'(theta) * omega**2 / 2 + V'(theta) = Q

with the generalised force of Eq. 3.25, ``Q = tau - b*omega + sum_n F_n * dx_n/dtheta``, where
``F_n`` is the force on piston ``n`` along the cylinder axis (gas force plus the slider friction
``F_B = -c_p * dx_n/dt``) and ``b`` an optional crank viscous friction. ``J`` is written through
velocity coefficients (``J = I_c + m_c r_1^2 + I_cr beta'^2 + m_cr (x_cr'^2 + y_cr'^2) +
m_p x_p'^2``, primes = d/dtheta), which is Eqs. 3.5, 3.16 and 3.20 summed; ``J'`` follows
exactly. The printed Eq. 3.27 treats ``c = sqrt(l_2^2 - l_1^2 sin^2 theta)`` (Eq. 3.13) as a
constant when differentiating, so its omega**2 coefficient lacks the ``dc/dtheta`` terms; this
module uses the SymPy-checked form (see :mod:`rig.slider_crank_symbolic`).

The in-line four-cylinder engine (Eq. 3.28) is the same equation summed over cylinders whose
crank angles are ``theta - gamma_n``, gamma = (0, pi, pi, 0); the firing angles (cylinder
cycle of 4 pi) are beta = (0, 3 pi, pi, 2 pi), i.e. firing order 1-3-4-2.

Gravity acts along -y, perpendicular to the cylinder axis, as in the thesis's Eq. 3.22
(``V_p = 0``). ``theta = 0`` is top dead centre (piston at ``x = l_1 + l_2``).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from gepwb.errors import GepwbError, ModelError

CRANK_PHASES: dict[int, tuple[float, ...]] = {1: (0.0,), 4: (0.0, math.pi, math.pi, 0.0)}
FIRING_PHASES: dict[int, tuple[float, ...]] = {
    1: (0.0,),
    4: (0.0, 3.0 * math.pi, math.pi, 2.0 * math.pi),  # thesis below Eq. 3.28: order 1-3-4-2
}

PARAMETER_SOURCES: dict[str, str] = {
    "crank_mass_kg": "Table 3.1 m_c = 2.61 kg (one crank throw)",
    "rod_mass_kg": "Table 3.1 m_cr = 0.560 kg",
    "piston_mass_kg": "Table 3.1 m_p = 0.278 kg",
    "crank_radius_m": "Table 3.1 'crankshaft radius r1' = 35.75 mm (l_1 of Eqs. 3.7-3.34)",
    "rod_length_m": "Table 3.1 l_2 = 107.25 mm",
    "rod_com_from_pin_m": "Table 3.1 note: rod mass centre 35.75 mm from the crank pin (r_2)",
    "crank_com_m": "Table 3.1 note: crank mass centre 1.917 mm off the axis towards the "
    "counterweights, i.e. opposite the pin: r_1 of Eq. 3.3 = -1.917 mm (signed)",
    "crank_inertia_kgm2": "Table 3.1 I_c = 0.00781 kg m^2 (one crank throw)",
    "rod_inertia_kgm2": "Table 3.1 I_cr = 0.00236 kg m^2",
    "gravity_m_s2": "standard gravity, acting perpendicular to the cylinder axis (Eq. 3.22)",
    "friction": "assumption: viscous slider friction F_B = -c_p dx/dt (Eq. 3.25's F_B) and "
    "crank viscous torque -b omega; values are order-of-magnitude choices, not thesis data",
    "gas": "assumption: Otto-like cylinder pressure (polytropic compression/expansion, Wiebe "
    "burn, blowdown ramp); bore 76 mm and CR 7.8 from Table 7.1",
}


@dataclass(frozen=True)
class MechanismParams:
    """One slider-crank (Table 3.1); lengths in m, masses in kg, inertias in kg m^2."""

    crank_mass_kg: float = 2.61
    rod_mass_kg: float = 0.560
    piston_mass_kg: float = 0.278
    crank_radius_m: float = 35.75e-3
    rod_length_m: float = 107.25e-3
    rod_com_from_pin_m: float = 35.75e-3
    crank_com_m: float = -1.917e-3
    crank_inertia_kgm2: float = 0.00781
    rod_inertia_kgm2: float = 0.00236
    gravity_m_s2: float = 9.80665

    def validate(self) -> None:
        for name, value in asdict(self).items():
            if not math.isfinite(value):
                raise GepwbError(f"slider-crank parameter {name} is not finite: {value}")
        positive = (
            "crank_mass_kg",
            "rod_mass_kg",
            "piston_mass_kg",
            "crank_radius_m",
            "rod_length_m",
            "crank_inertia_kgm2",
            "rod_inertia_kgm2",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise GepwbError(f"slider-crank parameter {name} must be > 0")
        if self.rod_length_m <= self.crank_radius_m:
            raise GepwbError("slider-crank rod length must exceed the crank radius (Eq. 3.13)")


@dataclass(frozen=True)
class FrictionParams:
    """Assumed viscous friction: crank torque ``-b*omega``; slider force ``-c_p * v``."""

    crank_viscous_nms: float = 0.01
    piston_viscous_ns_m: float = 10.0


@dataclass(frozen=True)
class GasParams:
    """Assumed cylinder-pressure model; angles are cylinder cycle degrees from firing TDC."""

    bore_m: float = 0.076  # Table 7.1
    compression_ratio: float = 7.8  # Table 7.1
    intake_kpa: float = 100.0
    exhaust_kpa: float = 105.0
    crankcase_kpa: float = 100.0
    polytropic_index: float = 1.3
    pressure_rise: float = 3.5  # constant-volume combustion pressure ratio (Otto)
    burn_start_deg: float = -15.0
    burn_duration_deg: float = 60.0
    wiebe_a: float = 5.0
    wiebe_m: float = 2.0
    exhaust_open_deg: float = 140.0  # blowdown ramps pressure to exhaust by BDC (180 deg)
    valve_overlap_deg: float = 20.0  # exhaust -> intake pressure ramp around 360 deg


# ----------------------------------------------------------------------------- kinematics


def rod_angle(phi, p: MechanismParams):
    """beta from Eq. 3.9: ``sin beta = (l_1 / l_2) sin phi``."""
    return np.arcsin(p.crank_radius_m / p.rod_length_m * np.sin(phi))


def piston_kinematics(theta, omega, alpha, p: MechanismParams, phase: float = 0.0):
    """Piston (slider) position, velocity, acceleration by Eqs. 3.29-3.34."""
    l1, l2 = p.crank_radius_m, p.rod_length_m
    th = np.asarray(theta, dtype=float) - phase
    beta = rod_angle(th, p)
    cb, sb = np.cos(beta), np.sin(beta)
    x = l1 * np.cos(th) + l2 * cb  # Eq. 3.29
    beta_d = l1 * omega * np.cos(th) / (l2 * cb)  # Eq. 3.33
    beta_dd = (
        l1 * alpha * np.cos(th) * cb
        + l1 * omega * beta_d * np.cos(th) * sb
        - l1 * omega**2 * np.sin(th) * cb
    ) / (l2 * cb**2)  # Eq. 3.34
    v = -l1 * omega * np.sin(th) - l2 * beta_d * sb  # Eq. 3.30
    a = (
        -l1 * alpha * np.sin(th)
        - l1 * omega**2 * np.cos(th)
        - l2 * beta_dd * sb
        - l2 * beta_d**2 * cb
    )  # Eq. 3.31
    return x, v, a


def _coefficients(phi, p: MechanismParams):
    """First and second theta-derivatives of beta, x_cr, y_cr, x_p (Eqs. 3.7-3.19)."""
    l1, l2, r2 = p.crank_radius_m, p.rod_length_m, p.rod_com_from_pin_m
    s, co = np.sin(phi), np.cos(phi)
    c = np.sqrt(l2**2 - (l1 * s) ** 2)  # Eq. 3.13
    c1 = -(l1**2) * s * co / c
    c2 = -(l1**2) * (co**2 - s**2) / c - l1**4 * s**2 * co**2 / c**3
    k = (l2 - r2) * l1 / l2
    beta1, beta2 = l1 * co / c, -l1 * s / c + l1**3 * s * co**2 / c**3
    xcr1, xcr2 = -l1 * s + r2 / l2 * c1, -l1 * co + r2 / l2 * c2
    ycr1, ycr2 = k * co, -k * s
    xp1, xp2 = -l1 * s + c1, -l1 * co + c2
    return (beta1, xcr1, ycr1, xp1), (beta2, xcr2, ycr2, xp2)


def _per_cylinder(theta, phases):
    return np.asarray(theta, dtype=float)[..., None] - np.asarray(phases, dtype=float)


def _inertia_terms(theta, p: MechanismParams, phases):
    """(J, dJ/dtheta, dx_n/dtheta): J from velocity coefficients, J' by the product rule."""
    (b1, xc1, yc1, xp1), (b2, xc2, yc2, xp2) = _coefficients(_per_cylinder(theta, phases), p)
    j = p.crank_inertia_kgm2 + p.crank_mass_kg * p.crank_com_m**2 + p.rod_inertia_kgm2 * b1**2
    j = j + p.rod_mass_kg * (xc1**2 + yc1**2) + p.piston_mass_kg * xp1**2
    dj = p.rod_inertia_kgm2 * b1 * b2 + p.rod_mass_kg * (xc1 * xc2 + yc1 * yc2)
    dj = 2.0 * (dj + p.piston_mass_kg * xp1 * xp2)
    return j.sum(axis=-1), dj.sum(axis=-1), xp1


def generalised_inertia(theta, p: MechanismParams, phases=(0.0,)):
    """J(theta) of ``T = J omega^2 / 2`` (Eq. 3.21; Eq. 3.28 sums it over ``phases``)."""
    return _inertia_terms(theta, p, phases)[0]


def generalised_inertia_derivative(theta, p: MechanismParams, phases=(0.0,)):
    """dJ/dtheta, exact."""
    return _inertia_terms(theta, p, phases)[1]


def potential_energy(theta, p: MechanismParams, phases=(0.0,)):
    """V(theta) of Eq. 3.23 (summed over cylinders; zero for the 0-pi-pi-0 crank)."""
    k = (p.rod_length_m - p.rod_com_from_pin_m) * p.crank_radius_m / p.rod_length_m
    s = np.sin(_per_cylinder(theta, phases))
    v = p.gravity_m_s2 * (p.crank_mass_kg * p.crank_com_m + p.rod_mass_kg * k) * s
    return v.sum(axis=-1)


def potential_energy_derivative(theta, p: MechanismParams, phases=(0.0,)):
    k = (p.rod_length_m - p.rod_com_from_pin_m) * p.crank_radius_m / p.rod_length_m
    co = np.cos(_per_cylinder(theta, phases))
    return (p.gravity_m_s2 * (p.crank_mass_kg * p.crank_com_m + p.rod_mass_kg * k) * co).sum(-1)


def piston_lever(theta, p: MechanismParams, phases=(0.0,)):
    """dx_n/dtheta of each piston (Eq. 3.25's virtual displacement), shape (..., n)."""
    return _coefficients(_per_cylinder(theta, phases), p)[0][3]


def acceleration(
    theta,
    omega,
    p: MechanismParams,
    phases=(0.0,),
    *,
    torque=0.0,
    crank_viscous=0.0,
    piston_viscous=0.0,
    piston_forces=None,
):
    """theta'' from the Lagrange equation with Q of Eq. 3.25 (``piston_forces``: (..., n))."""
    omega = np.asarray(omega, dtype=float)
    j, dj, xp1 = _inertia_terms(theta, p, phases)
    force = -piston_viscous * xp1 * omega[..., None]
    if piston_forces is not None:
        force = force + np.asarray(piston_forces, dtype=float)
    q = torque - crank_viscous * omega + (force * xp1).sum(axis=-1)
    rest = 0.5 * dj * omega**2 + potential_energy_derivative(theta, p, phases)
    return (q - rest) / j


# ----------------------------------------------------------------------------- gas force


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def cylinder_pressure_pa(
    theta, p: MechanismParams, gas: GasParams, crank_phase=0.0, firing_phase=0.0
):
    """Assumed cylinder pressure (Pa) of a cylinder; theta is the engine crank angle.

    Cycle angle psi in [-180, 540) deg from firing TDC: compression and expansion follow
    ``p_in (V_bdc / V)^k`` multiplied by ``1 + (pressure_rise - 1) x_b`` (Wiebe burn fraction
    x_b), blowdown ramps it to the exhaust pressure by BDC, then exhaust and intake strokes.
    """
    l1, l2 = p.crank_radius_m, p.rod_length_m
    area = math.pi * gas.bore_m**2 / 4.0
    v_clear = area * 2.0 * l1 / (gas.compression_ratio - 1.0)
    th = np.asarray(theta, dtype=float) - crank_phase
    x = l1 * np.cos(th) + np.sqrt(l2**2 - (l1 * np.sin(th)) ** 2)
    volume = v_clear + area * (l1 + l2 - x)
    v_bdc = v_clear + area * 2.0 * l1
    psi = (
        np.degrees(np.mod(np.asarray(theta, dtype=float) - firing_phase + math.pi, 4.0 * math.pi))
        - 180.0
    )
    p_in, p_ex = gas.intake_kpa * 1e3, gas.exhaust_kpa * 1e3
    z = np.clip((psi - gas.burn_start_deg) / gas.burn_duration_deg, 0.0, None)
    burn = 1.0 - np.exp(-gas.wiebe_a * z ** (gas.wiebe_m + 1.0))
    closed = p_in * (v_bdc / volume) ** gas.polytropic_index
    closed = closed * (1.0 + (gas.pressure_rise - 1.0) * burn)
    w_open = _smoothstep((psi - gas.exhaust_open_deg) / (180.0 - gas.exhaust_open_deg))
    half = gas.valve_overlap_deg / 2.0
    open_p = p_ex + (p_in - p_ex) * _smoothstep((psi - 360.0 + half) / (2.0 * half))
    return np.where(psi < 180.0, closed + (p_ex - closed) * w_open, open_p)


def gas_forces(theta, p: MechanismParams, gas: GasParams, n_cylinders: int):
    """Gas force on each piston along +x (N), shape (..., n): ``-(p - p_crankcase) A``."""
    area = math.pi * gas.bore_m**2 / 4.0
    th = np.asarray(theta, dtype=float)[..., None]
    pressure = cylinder_pressure_pa(
        th, p, gas, np.asarray(CRANK_PHASES[n_cylinders]), np.asarray(FIRING_PHASES[n_cylinders])
    )
    return -(pressure - gas.crankcase_kpa * 1e3) * area


# ----------------------------------------------------------------------------- simulation


@dataclass(frozen=True)
class SliderCrankModel:
    """The engine mechanism plus its loads. ``friction=None`` and ``gas=None``: conservative."""

    n_cylinders: int = 1
    params: MechanismParams = field(default_factory=MechanismParams)
    torque_nm: float = 0.0
    friction: FrictionParams | None = None
    gas: GasParams | None = None

    def __post_init__(self) -> None:
        if self.n_cylinders not in CRANK_PHASES:
            raise GepwbError(f"cylinders must be 1 or 4, got {self.n_cylinders}")
        if not math.isfinite(self.torque_nm):
            raise GepwbError(f"applied torque is not finite: {self.torque_nm}")
        self.params.validate()

    @property
    def phases(self) -> tuple[float, ...]:
        return CRANK_PHASES[self.n_cylinders]

    def acceleration(self, theta, omega):
        fr = self.friction or FrictionParams(0.0, 0.0)
        forces = (
            None if self.gas is None else gas_forces(theta, self.params, self.gas, self.n_cylinders)
        )
        return acceleration(
            theta,
            omega,
            self.params,
            self.phases,
            torque=self.torque_nm,
            crank_viscous=fr.crank_viscous_nms,
            piston_viscous=fr.piston_viscous_ns_m,
            piston_forces=forces,
        )

    def kinetic_energy(self, theta, omega):
        return 0.5 * generalised_inertia(theta, self.params, self.phases) * omega**2

    def potential_energy(self, theta):
        return potential_energy(theta, self.params, self.phases)


COLUMNS: tuple[str, ...] = (
    "time_s",
    "theta_rad",
    "omega_rad_s",
    "alpha_rad_s2",
    "piston_x_m",
    "piston_v_m_s",
    "piston_a_m_s2",
    "kinetic_j",
    "potential_j",
    "total_j",
)


@dataclass
class SimulationResult:
    """Columns of :data:`COLUMNS` (piston columns of cylinder 1) plus solver facts."""

    data: dict[str, np.ndarray]
    model: SliderCrankModel
    solver: dict

    def matrix(self) -> np.ndarray:
        return np.column_stack([self.data[c] for c in COLUMNS])

    @property
    def energy_drift(self) -> float:
        """max |E(t) - E(0)| / max(|E(0)|, max T) of the total energy E (0 if all is at rest)."""
        e = self.data["total_j"]
        scale = max(abs(e[0]), float(np.max(np.abs(self.data["kinetic_j"]))))
        change = float(np.max(np.abs(e - e[0])))
        return change / scale if scale > 0 else change


def simulate(
    model: SliderCrankModel,
    *,
    duration: float = 2.0,
    dt: float = 1e-3,
    omega0: float = 150.0,
    theta0: float = 0.0,
    method: str = "DOP853",
    rtol: float = 1e-10,
    atol: float = 1e-10,
    omega_limit: float = 2000.0,
) -> SimulationResult:
    """Integrate the equation of motion with ``solve_ivp``; samples every ``dt`` seconds.

    Raises :class:`GepwbError` for bad settings and :class:`ModelError` if the solver fails
    or ``|omega|`` passes ``omega_limit`` (rad/s): a diverging run.
    """
    t_eval = _sample_times(duration=duration, dt=dt, omega0=omega0, theta0=theta0, rtol=rtol,
                           atol=atol, omega_limit=omega_limit)

    def rhs(_t, y):
        return (y[1], float(model.acceleration(y[0], y[1])))

    def runaway(_t, y):
        return omega_limit - abs(y[1])

    runaway.terminal = True
    start = time.perf_counter()
    with np.errstate(all="ignore"):
        sol = solve_ivp(
            rhs,
            (0.0, t_eval[-1]),
            [theta0, omega0],
            method=method,
            t_eval=t_eval,
            rtol=rtol,
            atol=atol,
            events=runaway,
        )
    wall = time.perf_counter() - start
    if sol.status == 1:
        raise ModelError(
            f"slider-crank simulation diverged: |omega| reached {omega_limit} "
            f"rad/s at t = {sol.t_events[0][0]:.4g} s"
        )
    if sol.status != 0 or not np.all(np.isfinite(sol.y)):
        raise ModelError(f"slider-crank integration failed: {sol.message}")
    solver = {
        "method": method,
        "rtol": rtol,
        "atol": atol,
        "dt": dt,
        "duration": duration,
        "nfev": int(sol.nfev),
        "wall_s": wall,
        "omega_limit": omega_limit,
    }
    return SimulationResult(data=_columns(model, sol.t, *sol.y), model=model, solver=solver)


def _sample_times(*, duration: float, dt: float, omega0: float, theta0: float, rtol: float,
                  atol: float, omega_limit: float) -> np.ndarray:
    """The sample times ``0, dt, ..., n dt`` of :func:`simulate`, after checking its settings
    (:class:`GepwbError` naming the first bad one)."""
    for name, value in (
        ("duration", duration),
        ("dt", dt),
        ("omega0", omega0),
        ("theta0", theta0),
        ("rtol", rtol),
        ("atol", atol),
    ):
        if not math.isfinite(value):
            raise GepwbError(f"{name} is not finite: {value}")
    if duration <= 0:
        raise GepwbError(f"duration must be > 0 s, got {duration}")
    if dt <= 0 or dt > duration:
        raise GepwbError(f"dt must be in (0, duration], got {dt}")
    if rtol <= 0 or atol <= 0:
        raise GepwbError("rtol and atol must be > 0")
    if abs(omega0) >= omega_limit:
        raise GepwbError(f"|omega0| must be below the divergence limit {omega_limit} rad/s")
    n = int(math.floor(duration / dt + 1e-9))
    if n > 5_000_000:
        raise GepwbError(f"duration / dt gives {n} samples; at most 5,000,000 are allowed")
    return np.arange(n + 1) * dt


def _columns(model: SliderCrankModel, t: np.ndarray, theta: np.ndarray,
             omega: np.ndarray) -> dict[str, np.ndarray]:
    """The :data:`COLUMNS` of a solved trajectory (piston columns of cylinder 1)."""
    alpha = model.acceleration(theta, omega)
    x, v, a = piston_kinematics(theta, omega, alpha, model.params, model.phases[0])
    ke, pe = model.kinetic_energy(theta, omega), model.potential_energy(theta)
    values = (t, theta, omega, alpha, x, v, a, ke, pe, ke + pe)
    return {c: np.asarray(v_, dtype=float) for c, v_ in zip(COLUMNS, values, strict=True)}


def build_model(
    n_cylinders: int,
    *,
    free: bool = False,
    torque_nm: float = 0.0,
    gas: bool = False,
    params: MechanismParams | None = None,
) -> SliderCrankModel:
    """``free``: no torque, no friction, no gas force (conservative, energy is conserved)."""
    params = params or MechanismParams()
    if free:
        return SliderCrankModel(n_cylinders, params)
    return SliderCrankModel(
        n_cylinders,
        params,
        torque_nm=torque_nm,
        friction=FrictionParams(),
        gas=GasParams() if gas else None,
    )
