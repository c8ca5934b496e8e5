"""Mean-value model of the Fiat 131 (1297 cc) spark-ignition engine (thesis Chapter 6).

The sub-models follow the thesis's equations; every parameter of :class:`EngineParams` carries
its source (``field(metadata={"source": ...})``; :func:`param_sources` lists them):

- throttle flow, Eqs. 6.4-6.6: ``m_at = cd A(alpha) p_a / sqrt(R T_a) Psi(p_m/p_a)``, with
  the open area of Eq. 6.5 plus a closed-throttle leakage area, and the flow function of
  Eq. 6.6 (choked, ``1/sqrt(2)``, below ``p_m/p_a = 1/2``) *linearised near a pressure ratio
  of 1*: above ``x_lin`` the square root (whose slope is infinite at 1) is replaced by the
  straight line through ``Psi(x_lin)`` and 0 at ``p_m = p_a``, continued antisymmetrically
  for back-flow (``p_m > p_a``);
- manifold pressure, Eqs. 6.3 / 6.8;
- speed-density cylinder flow, Eq. 6.7, with ``eta_vol = eta_n(N) * eta_p(p_m)``: a speed
  term peaking at the 3000 rpm of Table 7.1's maximum torque and the residual-gas pressure
  term of Guzzella & Onder (2010, Ch. 2), ``eta_p = (r_c - (p_exh/p_m)^(1/kappa))/(r_c - 1)``;
- fuel: the fuel supplied keeps the mixture stoichiometric with the air entering the
  cylinders, ``m_fi = m_ap/(lambda L_th)`` (Eq. 6.11, as §6.3 states it), then wall wetting,
  Eqs. 6.12-6.14 (``m_phi`` lags ``m_fi`` by the film);
- indicated torque, Eq. 6.16, ``T_ind = H_u eta_i m_phi(t - tau_IPS) / omega`` with
  ``eta_i = eta_i_max * eta_sa`` and the spark-advance loss law ``eta_sa = 1 - k_sa (theta -
  theta_MBT(N))^2`` (quadratic around MBT, the usual control-oriented form, e.g. Guzzella &
  Onder 2010, Ch. 2; MBT advancing with speed as Heywood 1988 describes);
  ``tau_IPS = 2 pi/omega`` (§8.2.3.2);
- friction and pumping, Eqs. 6.17-6.19: ``T_f = a0 w^2 + a1 w + a2 + b0 w p_m + b1 p_m``
  with the mechanical part from the Barnes-Moss total-friction fit quoted by Heywood (1988,
  Ch. 13: fmep[bar] = 0.97 + 0.15 (N/1000) + 0.05 (N/1000)^2) times a calibrated scale, and
  the pumping part ``(p_exh - p_m) V_d / (4 pi)``, i.e. ``b1 = -V_d/(4 pi)``, ``b0 = 0``;
- crankshaft, Eqs. 6.15 / 6.20 (``T_f`` is a loss: Eq. 6.15's ``+T_f`` is read as ``-T_f``,
  as Eq. 6.20 has it).

Units inside: Pa, K, kg, s, rad/s. Four parameters (``cd``, ``eta_i_max``, ``k_sa``,
``friction_scale``) are calibrated to Table 8.1's ranges by :mod:`rig.calibration`; their
calibrated values live in ``rig/mvem_calibration.json`` (package data) and are loaded by
:func:`calibrated_params`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from typing import Any

from gepwb.errors import GepwbError

R_AIR = 287.0  # J/(kg K), specific gas constant of dry air
RPM_TO_RAD_S = math.pi / 30.0


def _f(value: float, source: str) -> Any:
    return field(default=value, metadata={"source": source})


@dataclass(frozen=True)
class EngineParams:
    """Parameters of the MVEM, sized for the 1297 cc engine of Table 7.1."""

    displacement_m3: float = _f(1.297e-3, "Table 7.1: swept volume 1297 cm^3")
    compression_ratio: float = _f(7.8, "Table 7.1: compression ratio 7.8:1")
    manifold_volume_m3: float = _f(
        1.8e-3, "assumption: 1.4 V_d, inside the 1-2 V_d of Guzzella & Onder (2010) Ch. 2"
    )
    p_ambient_pa: float = _f(101325.0, "assumption: standard atmosphere (ISO 2533)")
    t_ambient_k: float = _f(298.0, "assumption: test cell at 25 C")
    t_manifold_k: float = _f(298.0, "assumption: T_m = T_a (carburettor, no charge heating)")
    p_exhaust_pa: float = _f(101325.0, "§6.4.2: exhaust pressure nearly constant, atmospheric")
    throttle_diameter_m: float = _f(0.032, "assumption: one 32 mm carburettor barrel (Eq. 6.5's D)")
    alpha0_deg: float = _f(
        10.0, "assumption: closed-plate angle, so that the servo's 80 deg (§7.2.3) is wide open"
    )
    leak_area_m2: float = _f(
        4.0e-6, "assumption: closed-throttle leakage / idle circuit, 4 mm^2 (§6.2.1 by-pass)"
    )
    cd: float = _f(
        0.5, "calibrated (rig.calibration; default = the fit's start): discharge coefficient "
        "of Eq. 6.4, lumping the carburettor venturi restriction")
    x_lin: float = _f(
        0.95, "assumption: Eq. 6.6 linearised for p_m/p_a above 0.95 (slope finite at 1)"
    )
    kappa: float = _f(1.4, "§6.2.1: kappa ~ 1.4 for intake air")
    eta_n_peak: float = _f(0.85, "Heywood (1988) Ch. 6: eta_v 0.8-0.9 for 2-valve SI engines")
    eta_n_peak_rpm: float = _f(3000.0, "Table 7.1: maximum torque at 3000 rpm")
    eta_n_curv: float = _f(0.02, "assumption: eta_n falls 0.02 per (1000 rpm)^2 away from the peak")
    afr_stoich: float = _f(14.67, "§6.3 Eq. 6.11: L_th = 14.67")
    lambda_: float = _f(1.0, "§6.3 Eq. 6.11: lambda = 1")
    x_f: float = _f(0.3, "assumption: Hendricks-type wall-wetting fraction X_f (Eq. 6.12)")
    tau_f_s: float = _f(0.25, "assumption: fuel-film evaporation time constant tau_f (Eq. 6.12)")
    heating_value_j_kg: float = _f(45e6, "§6.4.1: H_u = 45e6 J/kg")
    eta_i_max: float = _f(
        0.38, "calibrated (rig.calibration; default = the fit's start): indicated efficiency "
        "at MBT")
    k_sa: float = _f(
        3e-4, "calibrated (rig.calibration; default = the fit's start): spark loss law "
        "coefficient, 1/deg^2")
    mbt_deg_0: float = _f(
        18.0, "assumption: MBT advance at zero speed (MBT 24-32 deg over 1500-3500 rpm)"
    )
    mbt_deg_per_krpm: float = _f(4.0, "assumption: MBT advances 4 deg per 1000 rpm")
    fmep_bar_0: float = _f(0.97, "Heywood (1988) Ch. 13, Barnes-Moss friction fit: constant")
    fmep_bar_1: float = _f(0.15, "Heywood (1988) Ch. 13, Barnes-Moss fit: term in N/1000 rpm")
    fmep_bar_2: float = _f(0.05, "Heywood (1988) Ch. 13, Barnes-Moss fit: term in (N/1000)^2")
    friction_scale: float = _f(
        1.0, "calibrated (rig.calibration; default = the fit's start): scale on the fmep fit")
    inertia_kg_m2: float = _f(
        0.15, "assumption: flywheel + crank + rods; Guzzella & Onder's example 0.1-0.2 kg m^2"
    )
    ips_delay_revs: float = _f(1.0, "§8.2.3.2: induction-to-power delay tau ~ 2 pi / omega")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise GepwbError(f"engine parameter {f.name} must be a finite number, got {v!r}")
        positive = [
            f.name
            for f in fields(self)
            if f.name
            not in (
                "leak_area_m2",
                "k_sa",
                "mbt_deg_0",
                "x_f",
                "mbt_deg_per_krpm",
                "fmep_bar_1",
                "fmep_bar_2",
                "ips_delay_revs",
                "eta_n_curv",
            )
        ]
        for name in positive:
            if getattr(self, name) <= 0:
                raise GepwbError(
                    f"engine parameter {name} must be positive, got {getattr(self, name)}"
                )
        if not 0 <= self.x_f < 1:
            raise GepwbError(f"wall-wetting fraction x_f must be in [0, 1), got {self.x_f}")
        if not 0.5 < self.x_lin < 1:
            raise GepwbError(f"x_lin must lie in (0.5, 1), got {self.x_lin}")


def param_sources(params: EngineParams | None = None) -> dict[str, dict[str, Any]]:
    """``{name: {"value": v, "source": s}}`` for every engine parameter."""
    p = params or EngineParams()
    return {
        f.name: {"value": getattr(p, f.name), "source": f.metadata["source"]} for f in fields(p)
    }


CALIBRATION_FILE = "mvem_calibration.json"


def calibration_record() -> dict[str, Any]:
    """The stored calibration (free parameters, targets, achieved values), or ``{}``."""
    path = resources.files("rig").joinpath(CALIBRATION_FILE)
    if not path.is_file():
        return {}
    return json.loads(path.read_text())


def calibrated_params(**overrides: float) -> EngineParams:
    """Default parameters with the stored calibration applied, then ``overrides``."""
    free = calibration_record().get("free_parameters", {})
    return replace(EngineParams(), **{**free, **overrides})


# ----------------------------------------------------------------------------- air path


def throttle_area(alpha_deg: float, p: EngineParams) -> float:
    """Open area (m^2), Eq. 6.5, plus the leakage area; ``alpha`` from the closed plate."""
    a0 = math.radians(p.alpha0_deg)
    a = min(math.radians(alpha_deg) + a0, 0.5 * math.pi)
    open_area = 0.25 * math.pi * p.throttle_diameter_m**2 * (1.0 - math.cos(a) / math.cos(a0))
    return max(open_area, 0.0) + p.leak_area_m2


def flow_function(x: float, p: EngineParams) -> float:
    """Psi of Eq. 6.6 as a function of ``x = p_m / p_a``, linearised near ``x = 1``."""
    if x < 0.5:
        return 1.0 / math.sqrt(2.0)
    if x <= p.x_lin:
        return math.sqrt(2.0 * x * (1.0 - x))
    psi_lin = math.sqrt(2.0 * p.x_lin * (1.0 - p.x_lin))
    return psi_lin * (1.0 - x) / (1.0 - p.x_lin)  # negative (back-flow) for x > 1


def throttle_flow(alpha_deg: float, pm: float, p: EngineParams) -> float:
    """Air mass flow past the throttle (kg/s), Eq. 6.4."""
    return (
        p.cd
        * throttle_area(alpha_deg, p)
        * p.p_ambient_pa
        / math.sqrt(R_AIR * p.t_ambient_k)
        * flow_function(pm / p.p_ambient_pa, p)
    )


def volumetric_efficiency(omega: float, pm: float, p: EngineParams) -> float:
    """``eta_vol = eta_n(N) * eta_p(p_m)`` (see the module docstring), clipped at 0."""
    krpm = omega / RPM_TO_RAD_S / 1000.0
    eta_n = p.eta_n_peak - p.eta_n_curv * (krpm - p.eta_n_peak_rpm / 1000.0) ** 2
    rc = p.compression_ratio
    eta_p = (rc - (p.p_exhaust_pa / max(pm, 1.0)) ** (1.0 / p.kappa)) / (rc - 1.0)
    return max(eta_n, 0.0) * max(eta_p, 0.0)


def cylinder_air_flow(omega: float, pm: float, p: EngineParams) -> float:
    """Speed-density air flow into the cylinders (kg/s), Eq. 6.7."""
    return (
        volumetric_efficiency(omega, pm, p)
        * omega
        / (4.0 * math.pi)
        * p.displacement_m3
        * pm
        / (R_AIR * p.t_manifold_k)
    )


def manifold_pressure_rate(alpha_deg: float, pm: float, omega: float, p: EngineParams) -> float:
    """dp_m/dt (Pa/s), Eq. 6.8."""
    return (
        R_AIR
        * p.t_manifold_k
        / p.manifold_volume_m3
        * (throttle_flow(alpha_deg, pm, p) - cylinder_air_flow(omega, pm, p))
    )


# ----------------------------------------------------------------------------- fuel path


def fuel_metered(m_ap: float, p: EngineParams) -> float:
    """Fuel supplied (kg/s), Eq. 6.11: ``m_ap / (lambda L_th)`` of the cylinder air flow."""
    return m_ap / (p.lambda_ * p.afr_stoich)


def film_flow_rate(m_ff: float, m_fi: float, p: EngineParams) -> float:
    """d(m_ff)/dt, Eq. 6.12."""
    return (p.x_f * m_fi - m_ff) / p.tau_f_s


def fuel_to_cylinders(m_ff: float, m_fi: float, p: EngineParams) -> float:
    """m_phi = (1 - X_f) m_fi + m_ff, Eqs. 6.13-6.14."""
    return (1.0 - p.x_f) * m_fi + m_ff


# ----------------------------------------------------------------------------- torque


def mbt_deg(omega: float, p: EngineParams) -> float:
    return p.mbt_deg_0 + p.mbt_deg_per_krpm * omega / RPM_TO_RAD_S / 1000.0


def spark_efficiency(sa_deg: float, omega: float, p: EngineParams) -> float:
    """``1 - k_sa (theta - theta_MBT)^2``, clipped at 0: 1 at MBT, falling either side."""
    return max(1.0 - p.k_sa * (sa_deg - mbt_deg(omega, p)) ** 2, 0.0)


def indicated_torque(m_phi: float, omega: float, sa_deg: float, p: EngineParams) -> float:
    """Eq. 6.16: ``H_u eta_i m_phi / omega`` (Nm)."""
    eta_i = p.eta_i_max * spark_efficiency(sa_deg, omega, p)
    return p.heating_value_j_kg * eta_i * m_phi / max(omega, 1.0)


def friction_coefficients(p: EngineParams) -> dict[str, float]:
    """a0, a1, a2, b0, b1 of Eq. 6.19 (Nm with omega in rad/s and p_m in Pa)."""
    k = p.displacement_m3 / (4.0 * math.pi)  # Nm per Pa of mean effective pressure
    s = p.friction_scale * 1e5 * k  # Nm per bar of fmep
    per_krpm = 1.0 / (1000.0 * RPM_TO_RAD_S)  # (N/1000) per rad/s
    return {
        "a0": s * p.fmep_bar_2 * per_krpm**2,
        "a1": s * p.fmep_bar_1 * per_krpm,
        "a2": s * p.fmep_bar_0 + k * p.p_exhaust_pa,
        "b0": 0.0,
        "b1": -k,
    }


def friction_torque(omega: float, pm: float, p: EngineParams) -> float:
    """Friction and pumping loss torque (Nm), Eq. 6.19."""
    c = friction_coefficients(p)
    return c["a0"] * omega**2 + c["a1"] * omega + c["a2"] + c["b0"] * omega * pm + c["b1"] * pm


def ips_delay(omega: float, p: EngineParams) -> float:
    """Induction-to-power-stroke delay (s), §8.2.3.2: ``2 pi / omega`` per revolution."""
    return p.ips_delay_revs * 2.0 * math.pi / max(omega, 1.0)


# ----------------------------------------------------------------------------- steady state


@dataclass(frozen=True)
class SteadyPoint:
    """The engine's equilibrium at one (throttle, speed, spark advance)."""

    throttle_deg: float
    speed_rpm: float
    spark_advance_deg: float
    manifold_pressure_pa: float
    air_kg_s: float
    fuel_kg_s: float
    film_flow_kg_s: float
    indicated_torque_nm: float
    friction_torque_nm: float

    @property
    def brake_torque_nm(self) -> float:
        return self.indicated_torque_nm - self.friction_torque_nm

    @property
    def omega(self) -> float:
        return self.speed_rpm * RPM_TO_RAD_S


def steady_manifold_pressure(alpha_deg: float, omega: float, p: EngineParams) -> float:
    """p_m where throttle flow equals cylinder flow (Eq. 6.8 with dp_m/dt = 0), by Brent."""
    from scipy.optimize import brentq

    def balance(pm: float) -> float:
        return throttle_flow(alpha_deg, pm, p) - cylinder_air_flow(omega, pm, p)

    lo, hi = 1.0, p.p_ambient_pa
    if balance(hi) >= 0.0:  # no pumping at all (omega ~ 0): ambient
        return hi
    return float(brentq(balance, lo, hi, xtol=1e-9, rtol=1e-13, maxiter=200))


def steady_point(
    throttle_deg: float, speed_rpm: float, sa_deg: float, p: EngineParams
) -> SteadyPoint:
    """All derivatives of the MVEM are zero here (manifold, film; the load balances torque)."""
    for name, v in (
        ("throttle angle", throttle_deg),
        ("speed", speed_rpm),
        ("spark advance", sa_deg),
    ):
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise GepwbError(f"{name} must be a finite number, got {v!r}")
    if speed_rpm <= 0:
        raise GepwbError(f"engine speed must be positive, got {speed_rpm} rpm")
    if throttle_deg < 0:
        raise GepwbError(f"throttle angle must be >= 0 deg, got {throttle_deg}")
    omega = speed_rpm * RPM_TO_RAD_S
    pm = steady_manifold_pressure(throttle_deg, omega, p)
    m_at = throttle_flow(throttle_deg, pm, p)
    m_fi = fuel_metered(cylinder_air_flow(omega, pm, p), p)  # = m_at at equilibrium
    return SteadyPoint(
        throttle_deg=float(throttle_deg),
        speed_rpm=float(speed_rpm),
        spark_advance_deg=float(sa_deg),
        manifold_pressure_pa=pm,
        air_kg_s=m_at,
        fuel_kg_s=m_fi,
        film_flow_kg_s=p.x_f * m_fi,
        indicated_torque_nm=indicated_torque(m_fi, omega, sa_deg, p),
        friction_torque_nm=friction_torque(omega, pm, p),
    )
