"""Physics of the mean-value engine model (Ch. 6) and the rig emulator, checked against
independent expectations: hand formulas of Eqs. 6.4-6.7, limits (zero throttle, choked flow,
wide-open throttle at low speed), conservation of manifold air mass (Eqs. 6.1-6.2), the
analytic wall-wetting response (Eqs. 6.12-6.14), equilibrium = zero derivatives, and the
fixed-step scheme against scipy's solve_ivp."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gepwb.errors import GepwbError
from rig import mvem
from rig.dynamometer import DynoParams, absorbed_torque, fill_for_torque, torsional_frequency_hz
from rig.emulator import RigConfig, _Model, initial_state, run_rig
from rig.mvem import RPM_TO_RAD_S, calibrated_params

P = calibrated_params()
PA = P.p_ambient_pa
R = 287.0


def hand_choked_flow(area_m2: float) -> float:
    """Eq. 6.4 with Psi = 1/sqrt(2) (Eq. 6.6, p_m < p_a/2)."""
    return P.cd * area_m2 * PA / math.sqrt(R * P.t_ambient_k) / math.sqrt(2.0)


def hand_area(alpha_deg: float) -> float:
    """Eq. 6.5 plus leakage, written out independently."""
    a0 = math.radians(10.0)
    return (math.pi / 4 * 0.032**2 * (1 - math.cos(math.radians(alpha_deg) + a0) / math.cos(a0))
            + P.leak_area_m2)


def test_flow_function_shape():
    f = lambda x: mvem.flow_function(x, P)  # noqa: E731
    assert f(0.1) == f(0.49) == pytest.approx(1 / math.sqrt(2))
    assert f(0.5) == pytest.approx(1 / math.sqrt(2), rel=1e-12)  # continuous at the choke
    assert f(0.8) == pytest.approx(math.sqrt(2 * 0.8 * 0.2))
    assert f(1.0) == pytest.approx(0.0, abs=1e-15)
    assert f(1.02) < 0  # back-flow
    # linear near 1: equal slopes on both sides of 1, finite
    s = (f(0.99) - f(0.97)) / 0.02
    assert (f(1.01) - f(0.99)) / 0.02 == pytest.approx(s)
    assert f(P.x_lin - 1e-9) == pytest.approx(f(P.x_lin + 1e-9), abs=1e-6)
    xs = np.linspace(0.0, 1.0, 201)
    assert np.all(np.diff([f(x) for x in xs]) <= 1e-15)  # non-increasing in p_m/p_a


def test_choked_flow_below_critical_ratio():
    for alpha in (10.0, 40.0, 80.0):
        expected = hand_choked_flow(hand_area(alpha))
        for ratio in (0.05, 0.3, 0.49):
            assert mvem.throttle_flow(alpha, ratio * PA, P) == pytest.approx(expected, rel=1e-12)
    # above the critical ratio the flow is smaller
    assert mvem.throttle_flow(40.0, 0.7 * PA, P) < hand_choked_flow(hand_area(40.0))


def test_throttle_area_is_eq_6_5():
    assert mvem.throttle_area(0.0, P) == pytest.approx(P.leak_area_m2)
    assert mvem.throttle_area(80.0, P) == pytest.approx(math.pi / 4 * 0.032**2 + P.leak_area_m2)
    assert mvem.throttle_area(35.0, P) == pytest.approx(hand_area(35.0))


def test_speed_density_is_eq_6_7():
    omega, pm = 2000 * RPM_TO_RAD_S, 60e3
    eta = mvem.volumetric_efficiency(omega, pm, P)
    assert 0.5 < eta < 0.9
    assert mvem.cylinder_air_flow(omega, pm, P) == pytest.approx(
        eta * omega / (4 * math.pi) * 1.297e-3 * pm / (R * P.t_manifold_k))
    # residual-gas term: eta_p = 1 when p_m = p_exh
    eta_n = 0.85 - 0.02 * (2.0 - 3.0) ** 2
    assert mvem.volumetric_efficiency(omega, P.p_exhaust_pa, P) == pytest.approx(eta_n)


def test_zero_throttle_gives_only_leakage_flow_and_torque_below_friction():
    for rpm in (1500.0, 2500.0):
        sp = mvem.steady_point(0.0, rpm, 10.0, P)
        assert sp.manifold_pressure_pa < 0.5 * PA  # choked across the closed plate
        assert sp.air_kg_s == pytest.approx(hand_choked_flow(P.leak_area_m2), rel=1e-9)
        assert sp.indicated_torque_nm < sp.friction_torque_nm
        assert sp.brake_torque_nm < 0
    with pytest.raises(GepwbError, match="cannot hold"):
        initial_state(0.0, 2000.0, 10.0, RigConfig())


def test_wide_open_throttle_low_speed_tends_to_ambient():
    pms = [mvem.steady_point(80.0, n, 10.0, P).manifold_pressure_pa for n in (3000, 1500, 500, 100)]
    assert all(a < b for a, b in zip(pms, pms[1:], strict=False))  # falls with speed
    assert pms[-1] > 0.995 * PA
    assert all(pm < PA for pm in pms)


def test_steady_point_balances_flows_and_fuel():
    sp = mvem.steady_point(40.0, 2500.0, 5.0, P)
    omega = sp.omega
    assert mvem.throttle_flow(40.0, sp.manifold_pressure_pa, P) == pytest.approx(
        mvem.cylinder_air_flow(omega, sp.manifold_pressure_pa, P), rel=1e-9)
    assert sp.air_kg_s / sp.fuel_kg_s == pytest.approx(14.67)  # Eq. 6.11, lambda = 1
    # Eq. 6.16 by hand: H_u eta_i m / omega
    eta_i = P.eta_i_max * (1 - P.k_sa * (5.0 - (P.mbt_deg_0 + P.mbt_deg_per_krpm * 2.5)) ** 2)
    assert sp.indicated_torque_nm == pytest.approx(45e6 * eta_i * sp.fuel_kg_s / omega)


def test_friction_is_heywood_fit_plus_pumping():
    omega = 2000 * RPM_TO_RAD_S
    k = 1.297e-3 / (4 * math.pi)
    fmep_pa = P.friction_scale * (0.97 + 0.15 * 2 + 0.05 * 4) * 1e5
    assert mvem.friction_torque(omega, P.p_exhaust_pa, P) == pytest.approx(fmep_pa * k)
    assert mvem.friction_torque(omega, 40e3, P) - mvem.friction_torque(omega, 90e3, P) == (
        pytest.approx(50e3 * k))


def test_spark_advance_loss_law():
    omega = 2500 * RPM_TO_RAD_S
    mbt = mvem.mbt_deg(omega, P)
    assert mvem.spark_efficiency(mbt, omega, P) == 1.0
    assert mvem.spark_efficiency(mbt - 7, omega, P) == pytest.approx(
        mvem.spark_efficiency(mbt + 7, omega, P))
    effs = [mvem.spark_efficiency(sa, omega, P) for sa in (0, 5, 10)]
    assert effs[0] < effs[1] < effs[2] < 1.0  # the test advances are all retarded from MBT


def test_wall_wetting_matches_analytic_step():
    """Eqs. 6.12-6.14: for a fuel step from 0 to m, m_phi = m (1 - X_f exp(-t/tau_f))."""
    m = 2e-3
    sol = solve_ivp(lambda t, y: [mvem.film_flow_rate(y[0], m, P)], (0, 1.0), [0.0],
                    rtol=1e-10, atol=1e-14, dense_output=True)
    for t in (0.0, 0.1, 0.3, 1.0):
        phi = mvem.fuel_to_cylinders(sol.sol(t)[0], m, P)
        assert phi == pytest.approx(m * (1 - P.x_f * math.exp(-t / P.tau_f_s)), rel=1e-7)


def test_equilibrium_has_zero_derivatives():
    cfg = RigConfig()
    for alpha, rpm, sa in ((40.0, 3500.0, 0.0), (60.0, 2000.0, 10.0), (80.0, 1500.0, 5.0)):
        y, sp = initial_state(alpha, rpm, sa, cfg)
        model = _Model(cfg, sa, sp.fuel_kg_s, use_delay=True)
        d = model.rhs(0.0, y, alpha, y[5])
        scales = [y[0], y[1] + 1e-9, y[2], abs(y[3]) + 1e-6, y[4], y[5], y[6]]
        for deriv, scale in zip(d, scales, strict=False):
            assert abs(deriv) < 1e-9 * scale / 1e-3  # < 1e-9 of the state per ms


def test_constant_throttle_run_stays_steady():
    rec = run_rig(np.full(50, 60.0), sample_time_s=0.01, spark_advance_deg=10.0, speed_rpm=2250)
    sp = mvem.steady_point(48.0, 2250.0, 10.0, P)
    assert np.allclose(rec.absorbed_torque_nm, sp.brake_torque_nm, rtol=1e-8)
    assert np.allclose(rec.engine_speed_rpm, 2250.0, rtol=1e-10)


def test_manifold_air_mass_is_conserved():
    """Eqs. 6.1-6.2: Delta(p_m V_m / R T_m) = integral of (m_at - m_ap) dt."""
    u = np.r_[np.full(20, 30.0), np.full(180, 55.0)]
    rec = run_rig(u, sample_time_s=0.002, spark_advance_deg=10, speed_rpm=2500,
                  speed_control=False, config=RigConfig(dt_s=2e-4))
    mass = rec.manifold_pressure_pa * P.manifold_volume_m3 / (R * P.t_manifold_k)
    net = np.concatenate([[0.0], np.cumsum(0.5 * (np.diff(rec.time_s)) * (
        (rec.air_kg_s - rec.cylinder_air_kg_s)[1:] + (rec.air_kg_s - rec.cylinder_air_kg_s)[:-1]))])
    assert mass[-1] - mass[0] > 1e-4  # the manifold filled
    assert np.max(np.abs(mass - mass[0] - net)) < 0.02 * (mass[-1] - mass[0])


def test_fixed_step_scheme_matches_solve_ivp():
    """No delay, fixed fill: the rig is an ODE; RK4 (1 ms) must agree with Radau."""
    cfg = RigConfig()
    u = np.r_[np.full(10, 30.0), np.full(140, 50.0)]
    rec = run_rig(u, sample_time_s=0.01, spark_advance_deg=10, speed_rpm=2500,
                  speed_control=False, use_delay=False, config=cfg)
    y0, sp = initial_state(24.0, 2500.0, 10.0, cfg)
    model = _Model(cfg, 10.0, sp.fuel_kg_s, use_delay=False)
    t_grid = np.arange(u.size * 10 + 1) * 1e-3
    cmd = np.append(np.repeat(cfg.servo.pct_to_deg(u), 10), 40.0)
    angles = cfg.servo.track(cmd, 1e-3, initial_deg=24.0)

    def alpha(t: float) -> float:
        return float(np.interp(t, t_grid, angles))

    sol = solve_ivp(lambda t, y: model.rhs(t, list(y), alpha(t), y0[5]), (0, 1.49), y0,
                    method="Radau", rtol=1e-9, atol=1e-9, t_eval=rec.time_s, max_step=2e-3)
    assert sol.success
    torque = [absorbed_torque(wb, f, cfg.dyno) for wb, f in zip(sol.y[4], sol.y[5], strict=False)]
    assert np.allclose(rec.absorbed_torque_nm, torque, rtol=2e-3, atol=0.05)
    assert np.allclose(rec.engine_speed_rpm, sol.y[2] / RPM_TO_RAD_S, rtol=1e-3)
    assert np.allclose(rec.manifold_pressure_pa, sol.y[0], rtol=5e-3)


def test_ips_delay_postpones_torque_response():
    u = np.r_[np.full(5, 30.0), np.full(15, 50.0)]
    kw = dict(sample_time_s=0.002, spark_advance_deg=10, speed_rpm=2500, speed_control=False)
    fast = run_rig(u, use_delay=False, **kw)
    slow = run_rig(u, use_delay=True, **kw)
    k = 5 + 6  # 12 ms after the step: less than 2 pi / omega = 24 ms
    assert fast.cylinder_fuel_kg_s[k] > slow.cylinder_fuel_kg_s[k]
    assert slow.cylinder_fuel_kg_s[k] == pytest.approx(slow.cylinder_fuel_kg_s[0], rel=1e-9)
    assert mvem.ips_delay(2500 * RPM_TO_RAD_S, P) == pytest.approx(60 / 2500)


def test_dynamometer_absorption_and_limits():
    d = DynoParams()
    w = 2000 * RPM_TO_RAD_S
    assert absorbed_torque(w, 0.5, d) == pytest.approx(d.k_water * 0.5 * w**2 + d.c_bearing * w)
    assert absorbed_torque(w, 0.6, d) > absorbed_torque(w, 0.5, d)  # more water, more load
    assert absorbed_torque(1.1 * w, 0.5, d) > absorbed_torque(w, 0.5, d)  # faster, more load
    fill = fill_for_torque(60.0, w, d)
    assert absorbed_torque(w, fill, d) == pytest.approx(60.0)
    with pytest.raises(GepwbError, match="cannot absorb"):
        fill_for_torque(90.0, 800 * RPM_TO_RAD_S, d)
    f = torsional_frequency_hz(d, P.inertia_kg_m2)
    assert f == pytest.approx(math.sqrt(300 * (1 / 0.15 + 1 / 0.05)) / (2 * math.pi))


@pytest.mark.parametrize("kwargs, match", [
    (dict(speed_rpm=-100.0), "speed must be positive"),
    (dict(speed_rpm=float("nan")), "finite"),
    (dict(speed_rpm=3500.0, u=5.0), "cannot hold"),
    (dict(speed_rpm=2000.0, u=120.0), "0-100"),
    (dict(speed_rpm=2000.0, u=-1.0), "0-100"),
    (dict(speed_rpm=700.0, u=100.0), "cannot absorb"),
])
def test_bad_parameters_raise(kwargs, match):
    u = kwargs.pop("u", 50.0)
    with pytest.raises(GepwbError, match=match):
        run_rig(np.full(5, u), sample_time_s=0.01, spark_advance_deg=10, **kwargs)


def test_bad_engine_parameters_raise():
    with pytest.raises(GepwbError, match="manifold_volume_m3"):
        replace(P, manifold_volume_m3=-1.0)
    with pytest.raises(GepwbError, match="x_f"):
        replace(P, x_f=1.5)
    with pytest.raises(GepwbError, match="sample time"):
        run_rig(np.full(5, 50.0), sample_time_s=0.0015, spark_advance_deg=10, speed_rpm=2000)


def test_cli_simulate_mvem_step_and_trace(tmp_path, capsys):
    from gepwb.cli.main import main
    from gepwb.data import read_csv

    out = tmp_path / "step"
    assert main(["simulate", "mvem", "--duration", "1.5", "--step-time", "0.5", "--out",
                 str(out)]) == 0
    ds = read_csv(out / "mvem.csv", require=["time_s", "manifold_pressure_kpa", "speed_rpm"])
    for png in ("manifold_pressure.png", "air_flow.png", "fuel_flow.png", "torque.png",
                "speed.png"):
        assert (out / png).stat().st_size > 1000
    pm, n = ds.column("manifold_pressure_kpa"), ds.column("speed_rpm")
    assert pm[-1] > pm[0] and n[-1] > n[0]  # opening the throttle fills the manifold, speeds up
    trace = tmp_path / "trace.csv"
    trace.write_text("time_s,throttle_pct\n0,40\n0.3,60\n")
    assert main(["simulate", "mvem", "--throttle-trace", str(trace), "--duration", "0.6",
                 "--speed-control", "--out", str(tmp_path / "trace")]) == 0
    u = read_csv(tmp_path / "trace" / "mvem.csv").column("throttle_pct")
    assert u[0] == 40.0 and u[-1] == 60.0
    assert main(["simulate", "mvem", "--step-to", "120", "--out", str(tmp_path / "bad")]) == 2
    assert "0-100" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
