"""Slider-crank simulator (thesis Chapter 3) against independent expectations.

Expectations: conservation of energy, the work-energy theorem, the SymPy derivation from body
positions, exact dead-centre positions, finite-difference derivatives, p-dV work and the
thesis's firing order 1-3-4-2.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import sympy as sp

from gepwb.cli.main import main
from gepwb.errors import GepwbError, ModelError
from rig import slider_crank as sc
from rig import slider_crank_symbolic as sym

P = sc.MechanismParams()
PV = sym.param_values(P)
FOUR = sc.CRANK_PHASES[4]


def _rel(a, b, floor=1.0):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.maximum(np.abs(b), floor))


# ----------------------------------------------------------------------------- conservation


@pytest.mark.parametrize("cylinders", [1, 4])
def test_free_run_conserves_energy_over_2_s(cylinders):
    result = sc.simulate(sc.build_model(cylinders, free=True), duration=2.0, dt=1e-3)
    assert len(result.data["time_s"]) == 2001
    assert result.data["time_s"][-1] == pytest.approx(2.0)
    e = result.data["total_j"]
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-6
    # speed fluctuates with J(theta) (energy moves between angle-dependent inertia terms)
    assert np.ptp(result.data["omega_rad_s"]) > 1.0


def test_driven_run_obeys_work_energy_theorem():
    model = sc.build_model(1, torque_nm=3.0)
    fr = model.friction
    r = sc.simulate(model, duration=0.3, dt=1e-4, omega0=80.0)
    d = r.data
    power = (
        model.torque_nm * d["omega_rad_s"]
        - fr.crank_viscous_nms * d["omega_rad_s"] ** 2
        - fr.piston_viscous_ns_m * d["piston_v_m_s"] ** 2
    )
    work = np.trapezoid(power, d["time_s"])
    change = d["total_j"][-1] - d["total_j"][0]
    assert abs(work) > 1.0
    assert change == pytest.approx(work, rel=1e-5)


def test_four_cylinder_crank_is_statically_balanced():
    theta = np.linspace(-7.0, 7.0, 301)
    assert np.max(np.abs(sc.potential_energy(theta, P, FOUR))) < 1e-14
    # single cylinder: V = g * (m_c * y_crank_com + m_cr * y_rod_com), Eqs. 3.3, 3.7
    beta = np.arcsin(P.crank_radius_m / P.rod_length_m * np.sin(theta))
    y_rod = (P.rod_length_m - P.rod_com_from_pin_m) * np.sin(beta)
    y_crank = P.crank_com_m * np.sin(theta)
    expected = P.gravity_m_s2 * (P.crank_mass_kg * y_crank + P.rod_mass_kg * y_rod)
    np.testing.assert_allclose(sc.potential_energy(theta, P), expected, rtol=1e-12, atol=1e-15)


# ----------------------------------------------------------------------------- inertia


def test_four_cylinder_inertia_is_sum_of_phase_shifted_single_cylinders():
    theta = np.random.default_rng(1).uniform(-10, 10, 500)
    four = sc.generalised_inertia(theta, P, FOUR)
    summed = sum(sc.generalised_inertia(theta - g, P) for g in (0.0, math.pi, math.pi, 0.0))
    np.testing.assert_allclose(four, summed, rtol=1e-13)
    d_four = sc.generalised_inertia_derivative(theta, P, FOUR)
    d_sum = sum(sc.generalised_inertia_derivative(theta - g, P) for g in FOUR)
    np.testing.assert_allclose(d_four, d_sum, rtol=1e-10, atol=1e-15)
    # and the 0-pi-pi-0 engine's J has period pi, not 2 pi
    np.testing.assert_allclose(sc.generalised_inertia(theta + math.pi, P, FOUR), four, rtol=1e-13)


@pytest.mark.parametrize("phases", [(0,), (0, sp.pi, sp.pi, 0)])
def test_inertia_matches_sympy_kinetic_energy_of_bodies(phases):
    theta = np.random.default_rng(2).uniform(-10, 10, 200)
    j_sym = sym.lambdify_inertia(phases)(theta, PV)
    ph = tuple(float(g) for g in phases)
    np.testing.assert_allclose(sc.generalised_inertia(theta, P, ph), j_sym, rtol=1e-12)
    h = 1e-6
    fd = sc.generalised_inertia(theta + h, P, ph) - sc.generalised_inertia(theta - h, P, ph)
    np.testing.assert_allclose(
        sc.generalised_inertia_derivative(theta, P, ph), fd / (2 * h), atol=1e-9
    )


def test_printed_kinetic_energies_eqs_3_16_3_20_are_right():
    theta_s, omega_s, t_printed = sym.printed_kinetic_energy()
    s = sym.param_symbols()
    f = sp.lambdify([theta_s, omega_s, *[s[n] for n in sym.PARAM_NAMES]], t_printed)
    theta = np.random.default_rng(3).uniform(-6, 6, 100)
    printed = f(theta, 1.0, *[PV[n] for n in sym.PARAM_NAMES])
    np.testing.assert_allclose(2 * printed, sym.lambdify_inertia((0,))(theta, PV), rtol=1e-12)


# ----------------------------------------------------------------------------- Lagrange eq.


@pytest.mark.parametrize("phases", [(0,), (0, sp.pi, sp.pi, 0)])
def test_sympy_derived_equation_matches_implementation(phases):
    rng = np.random.default_rng(4)
    accel = sym.lambdify_acceleration(phases)
    ph = tuple(float(g) for g in phases)
    worst = 0.0
    for _ in range(200):
        theta, omega = rng.uniform(-20, 20), rng.uniform(-600, 600)
        tau, b, c_p = rng.uniform(-200, 200), rng.uniform(0, 0.1), rng.uniform(0, 50)
        forces = rng.uniform(-3e4, 3e4, len(phases))
        expected = accel(theta, omega, tau, b, c_p, forces, PV)
        got = sc.acceleration(
            theta,
            omega,
            P,
            ph,
            torque=tau,
            crank_viscous=b,
            piston_viscous=c_p,
            piston_forces=forces,
        )
        worst = max(worst, abs(got - expected) / max(abs(expected), 1.0))
    assert worst < 1e-9


def _eval(expr, values):
    return float(expr.subs(values).subs({sym.param_symbols()[k]: v for k, v in PV.items()}))


def test_printed_eq_3_27_holds_c_constant_and_misses_dc_dtheta_terms():
    th, om, al, f, printed = sym.printed_eq_3_27()
    th_c, om_c, al_c, f_c, c_sym, c_const = sym.c_constant_eq_3_27()
    th_m, om_m, missing = sym.missing_dc_terms()
    d = sym.derive((0,))
    rng = np.random.default_rng(5)
    for _ in range(6):
        x = {
            "th": rng.uniform(-3, 3),
            "om": rng.uniform(-400, 400),
            "al": rng.uniform(-1e4, 1e4),
            "f": rng.uniform(-1e4, 1e4),
        }
        c_val = math.sqrt(P.rod_length_m**2 - (P.crank_radius_m * math.sin(x["th"])) ** 2)
        p_val = _eval(printed, {th: x["th"], om: x["om"], al: x["al"], f: x["f"]})
        cc_val = _eval(
            c_const, {th_c: x["th"], om_c: x["om"], al_c: x["al"], f_c: x["f"], c_sym: c_val}
        )
        correct = _eval(
            d["eom"],
            {
                d["theta"]: x["th"],
                d["omega"]: x["om"],
                d["alpha"]: x["al"],
                d["tau"]: 0,
                d["b"]: 0,
                d["c_p"]: 0,
                d["forces"][0]: x["f"],
            },
        )
        miss = _eval(missing, {th_m: x["th"], om_m: x["om"]})
        scale = abs(correct) + abs(x["om"]) ** 2 * 1e-4
        assert p_val == pytest.approx(cc_val, rel=1e-10, abs=1e-10 * scale)
        assert correct - p_val == pytest.approx(miss, rel=1e-8, abs=1e-9 * scale)
    # the missing term is not negligible: a few % of the true omega^2 coefficient J'/2
    theta = np.linspace(0, 2 * math.pi, 2001)
    s = sym.param_symbols()
    miss_f = sp.lambdify([th_m, om_m, *[s[n] for n in sym.PARAM_NAMES]], missing)
    ratio = np.max(np.abs(miss_f(theta, 1.0, *[PV[n] for n in sym.PARAM_NAMES]))) / np.max(
        np.abs(0.5 * sc.generalised_inertia_derivative(theta, P))
    )
    assert 0.01 < ratio < 0.2


def test_printed_eq_3_27_violates_energy_conservation():
    from scipy.integrate import solve_ivp

    f = sym.lambdify_printed_eq_3_27()
    sol = solve_ivp(
        lambda t, y: (y[1], f(y[0], y[1], 0.0, PV)),
        (0.0, 0.5),
        [0.0, 150.0],
        method="DOP853",
        rtol=1e-10,
        atol=1e-10,
        t_eval=np.linspace(0, 0.5, 501),
    )
    th, om = sol.y
    e = 0.5 * sc.generalised_inertia(th, P) * om**2 + sc.potential_energy(th, P)
    assert np.max(np.abs(e - e[0])) / e[0] > 1e-4  # the corrected form holds 1e-6 (above)


# ----------------------------------------------------------------------------- kinematics


def test_dead_centres():
    x, v, _ = sc.piston_kinematics(np.array([0.0, math.pi, 2 * math.pi]), 100.0, 0.0, P)
    l1, l2 = P.crank_radius_m, P.rod_length_m
    np.testing.assert_allclose(x, [l1 + l2, l2 - l1, l1 + l2], rtol=1e-14)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    x4, _, _ = sc.piston_kinematics(0.0, 1.0, 0.0, P, phase=math.pi)  # cylinders 2, 3
    assert x4 == pytest.approx(l2 - l1, rel=1e-14)


def test_piston_velocity_and_acceleration_are_time_derivatives_of_position():
    def angle(t):  # an arbitrary smooth crank motion
        return 0.3 + 120.0 * t + 900.0 * t**2 - 4000.0 * t**3

    t = np.linspace(0.0, 0.1, 57)
    omega = 120.0 + 1800.0 * t - 12000.0 * t**2
    alpha = 1800.0 - 24000.0 * t
    _, v, a = sc.piston_kinematics(angle(t), omega, alpha, P)

    def pos(tt):
        return sc.piston_kinematics(angle(tt), 0.0, 0.0, P)[0]

    h = 1e-6
    np.testing.assert_allclose(v, (pos(t + h) - pos(t - h)) / (2 * h), atol=1e-6)
    h = 3e-6
    np.testing.assert_allclose(a, (pos(t + h) - 2 * pos(t) + pos(t - h)) / h**2, atol=2e-3)
    assert np.ptp(a) > 100.0


def test_simulated_columns_are_consistent_derivatives():
    r = sc.simulate(sc.build_model(1, free=True), duration=0.05, dt=1e-5)
    d, t = r.data, r.data["time_s"]
    inner = slice(2, -2)
    for pos, vel, tol in (
        ("theta_rad", "omega_rad_s", 1e-5),
        ("omega_rad_s", "alpha_rad_s2", 1e-5),
        ("piston_x_m", "piston_v_m_s", 1e-5),
        ("piston_v_m_s", "piston_a_m_s2", 1e-5),
    ):
        fd = np.gradient(d[pos], t)
        assert _rel(fd[inner], d[vel][inner], floor=np.max(np.abs(d[vel]))) < tol, vel


# ----------------------------------------------------------------------------- gas force


def test_gas_work_equals_p_dv_and_firing_order_is_1_3_4_2():
    gas = sc.GasParams()
    theta = np.linspace(0.0, 4 * math.pi, 40001)
    forces = sc.gas_forces(theta, P, gas, 4)
    lever = sc.piston_lever(theta, P, FOUR)
    area = math.pi * gas.bore_m**2 / 4
    for n, (gamma, beta) in enumerate(zip(FOUR, sc.FIRING_PHASES[4], strict=True)):
        p = sc.cylinder_pressure_pa(theta, P, gas, gamma, beta)
        volume = area * (
            P.crank_radius_m + P.rod_length_m - sc.piston_kinematics(theta, 0.0, 0.0, P, gamma)[0]
        )
        p_dv = np.trapezoid(p - gas.crankcase_kpa * 1e3, volume)
        work = np.trapezoid(forces[:, n] * lever[:, n], theta)
        assert work == pytest.approx(p_dv, rel=1e-4)
        assert work > 100.0  # J per cycle per cylinder: the engine does work
    peaks = [theta[np.argmax(forces[:, n] * -1.0)] for n in range(4)]
    assert [int(k) + 1 for k in np.argsort(peaks)] == [1, 3, 4, 2]


def test_gas_driven_engine_accelerates_against_light_load():
    r = sc.simulate(
        sc.build_model(4, torque_nm=-20.0, gas=True), duration=0.1, dt=1e-3, rtol=1e-8, atol=1e-8
    )
    assert r.data["omega_rad_s"][-1] > r.data["omega_rad_s"][0] + 5.0


# ----------------------------------------------------------------------------- errors


def test_bad_parameters_raise():
    with pytest.raises(GepwbError, match="cylinders"):
        sc.build_model(3)
    with pytest.raises(GepwbError, match="duration"):
        sc.simulate(sc.build_model(1), duration=-1.0)
    with pytest.raises(GepwbError, match="dt"):
        sc.simulate(sc.build_model(1), dt=0.0)
    with pytest.raises(GepwbError, match="rod length"):
        sc.build_model(1, params=sc.MechanismParams(rod_length_m=0.03))
    with pytest.raises(ModelError, match="diverged"):
        sc.simulate(sc.build_model(1, torque_nm=1e5), duration=1.0)


# ----------------------------------------------------------------------------- CLI


def test_cli_writes_csv_meta_and_plots(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(
        [
            "simulate",
            "slider-crank",
            "--cylinders",
            "4",
            "--duration",
            "0.05",
            "--gas",
            "--torque",
            "-30",
            "--rtol",
            "1e-8",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    lines = (out / "slider_crank.csv").read_text().splitlines()
    assert lines[0].split(",") == list(sc.COLUMNS)
    assert len(lines) == 1 + 51
    meta = json.loads((out / "slider_crank.meta.json").read_text())
    assert set(meta["units"]) == set(sc.COLUMNS)
    assert meta["parameters"]["cylinders"] == 4 and meta["gas"] is not None
    for name in (
        "slider_crank_crank.png",
        "slider_crank_piston.png",
        "slider_crank_energy.png",
        "manifest.json",
    ):
        assert (out / name).stat().st_size > 100
    assert (out / "slider_crank_energy.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize(
    "args",
    [
        ["--cylinders", "3"],
        ["--duration", "-1"],
        ["--dt", "0"],
        ["--free", "--gas"],
        ["--torque", "1e6"],
    ],
)
def test_cli_rejects_bad_parameters_without_output(tmp_path, capsys, args):
    out = tmp_path / "bad"
    rc = main(["simulate", "slider-crank", "--duration", "0.5", *args, "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gepwb: error:")
    assert list(tmp_path.iterdir()) == []
