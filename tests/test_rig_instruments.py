"""Instrument models (thesis §7.2, Eq. 7.1/7.7, Appendices 2-5) against their datasheet values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from gepwb.errors import GepwbError
from rig.instruments import (
    DAQ,
    FuelScale,
    LoadCell,
    PressureTransducer,
    Tachometer,
    ThrottleServo,
    default_instruments,
    sources,
    thesis_eq_7_7,
)

PSI = 6894.757293168  # Pa, 1 lbf / (0.0254 m)^2 * 4.4482216152605 N
FT_LBF = 0.3048 * 4.4482216152605  # N m


def test_daq_step_is_range_over_4096():
    daq = DAQ(noise_std_v=0.0)
    assert daq.lsb_v == pytest.approx(20.0 / 4096, rel=1e-15)
    ramp = np.linspace(-9.99, 9.99, 200001)
    q = daq.quantize(ramp)
    steps = np.diff(np.unique(q))
    assert np.allclose(steps, 20.0 / 4096, rtol=1e-9, atol=0)
    assert np.max(np.abs(q - ramp)) <= 20.0 / 4096 / 2 + 1e-12
    assert daq.quantize(50.0) == pytest.approx(10.0 - 20.0 / 4096)  # saturates at the top code
    assert daq.quantize(-50.0) == -10.0
    assert len(np.unique(daq.codes(np.linspace(-10, 10, 100001)))) == 4096


def test_daq_noise_only_from_rng():
    daq = DAQ()
    v = np.linspace(0.5, 5.5, 1000)
    assert np.array_equal(daq.measure(v, None), daq.quantize(v))
    a = daq.measure(v, np.random.default_rng(1))
    assert np.array_equal(a, daq.measure(v, np.random.default_rng(1)))
    assert not np.array_equal(a, daq.quantize(v))


def test_transducer_eq_7_1_endpoints_and_round_trip():
    tr = PressureTransducer()
    assert tr.volts(0.0) == pytest.approx(0.5, abs=1e-12)
    assert tr.volts(250 * PSI) == pytest.approx(5.5, rel=1e-12)
    assert tr.volts(125 * PSI) == pytest.approx(3.0, rel=1e-12)  # linear
    p = np.linspace(0, 250 * PSI, 101)
    assert np.allclose(tr.pressure_pa(tr.volts(p)), p, rtol=0, atol=1e-6)
    assert tr.accuracy_v == pytest.approx(0.0025 * 5.0)


def test_transducer_measure_noiseless_within_daq_step():
    tr, daq = PressureTransducer(), DAQ()
    p = np.linspace(0, 250 * PSI, 501)
    meas = tr.measure(p, None, daq=daq)
    pa_per_lsb = (20.0 / 4096) / (5.0 / (250 * PSI))
    assert np.max(np.abs(meas - p)) <= pa_per_lsb / 2 + 1e-6
    assert tr.measure(300 * PSI, None) == pytest.approx(250 * PSI)  # saturates at full scale


def test_load_cell_matches_eq_7_7_gain_and_reports_its_offset():
    cell = LoadCell()
    # Eq. 7.7: dT/dV = 250/5 * 1.356 Nm/V (1.356 is ft.lbf -> Nm rounded)
    assert cell.nm_per_volt == pytest.approx(50 * FT_LBF, rel=1e-12)
    assert cell.nm_per_volt == pytest.approx(50 * 1.356, rel=2e-4)
    assert cell.full_scale_nm == pytest.approx(250 * FT_LBF, rel=1e-12)
    v = np.array([0.5, 1.3, 2.0])
    # printed Eq. 7.7 has no 0.5 V zero: it reads 0.5 V * 67.8 Nm/V high
    # (up to the 1.356 rounding: < 0.02 Nm over this range)
    assert np.allclose(thesis_eq_7_7(v) - cell.torque_nm(v), 0.5 * 50 * 1.356, rtol=0, atol=0.02)
    assert cell.torque_nm(0.5) == pytest.approx(0.0, abs=1e-12)


def test_load_cell_noise_statistics_follow_the_chain():
    cell = LoadCell()
    true = np.full(20000, 60.0)
    err = cell.measure(true, np.random.default_rng(3)) - true
    k = 50 * FT_LBF
    sigma_v = np.sqrt((0.00125 * 5) ** 2 + 0.003**2 + (20 / 4096) ** 2 / 12)
    assert abs(err.mean()) < 4 * k * sigma_v / np.sqrt(err.size)
    assert err.std() == pytest.approx(k * sigma_v, rel=0.03)
    assert np.array_equal(cell.measure(true[:10], np.random.default_rng(9)),
                          cell.measure(true[:10], np.random.default_rng(9)))  # fmt: skip


def test_load_cell_rejects_torque_beyond_capacity():
    with pytest.raises(GepwbError, match="1017"):
        LoadCell().measure(1200.0, None)
    with pytest.raises(GepwbError):
        LoadCell().measure(np.array([10.0, np.nan]), None)


def test_fuel_scale_rate_error_bounded_by_resolution_over_interval():
    scale = FuelScale(noise_std_g=0.0)
    rng = np.random.default_rng(0)
    rates = rng.uniform(0.2, 3.0, 5000)
    for interval in (10.0, 60.0):
        err = scale.measure_rate(rates, interval, rng) - rates
        assert np.max(np.abs(err)) <= 2 * 0.1 / interval
        assert np.max(np.abs(err)) <= 0.1 / interval + 1e-9  # each reading within half a step
        # measured rates are whole steps of resolution / interval
        steps = scale.measure_rate(rates, interval, rng) * interval / 0.1
        assert np.allclose(steps, np.round(steps), atol=1e-6)


def test_fuel_scale_noise_statistics_and_errors():
    scale = FuelScale()
    rates = np.full(20000, 1.2)
    err = scale.measure_rate(rates, 30.0, np.random.default_rng(4)) - rates
    expected = np.sqrt(2 * (0.1**2 / 12 + 0.02**2)) / 30.0
    assert err.std() == pytest.approx(expected, rel=0.05)
    with pytest.raises(GepwbError):
        scale.measure_rate(-1.0, 60.0, None)
    with pytest.raises(GepwbError):
        scale.measure_rate(1.0, 0.0, None)
    with pytest.raises(GepwbError):
        scale.measure_rate(100.0, 60.0, None)  # 6000 g > the 3000 g tank


def test_tachometer_rounds_to_resolution():
    tach = Tachometer()
    n = np.random.default_rng(2).uniform(1500, 3500, 1000)
    m = tach.measure(n, np.random.default_rng(5))
    assert np.max(np.abs(m - n)) <= 0.5
    assert np.array_equal(m, np.round(m))


def test_servo_percent_degree_mapping():
    s = ThrottleServo()
    assert s.pct_to_deg(100.0) == 80.0 and s.pct_to_deg(50.0) == 40.0
    x = np.linspace(0, 100, 11)
    assert np.allclose(s.deg_to_pct(s.pct_to_deg(x)), x)
    for bad in (-1.0, 101.0):
        with pytest.raises(GepwbError):
            s.pct_to_deg(bad)
    with pytest.raises(GepwbError):
        s.deg_to_pct(81.0)


def test_servo_large_step_slews_at_rate_then_settles():
    s = ThrottleServo(rate_deg_s=400.0, tau_s=0.01)
    t, a = s.step_response(80.0, 0.5, 0.001)
    slewing = t <= (80.0 - 400.0 * 0.01) / 400.0
    assert np.allclose(a[slewing], 400.0 * t[slewing], atol=1e-9)
    assert np.all(np.diff(a) >= 0) and a.max() <= 80.0
    assert a[-1] == pytest.approx(80.0, abs=1e-6)


def test_servo_small_step_is_first_order():
    s = ThrottleServo(rate_deg_s=400.0, tau_s=0.02)
    t, a = s.step_response(2.0, 0.2, 0.005)  # 2 deg < rate * tau = 8 deg: never rate limited
    assert np.allclose(a, 2.0 * (1 - np.exp(-t / 0.02)), atol=1e-12)


def test_servo_track_matches_ode_integration():
    s = ThrottleServo(rate_deg_s=300.0, tau_s=0.03)
    dt = 0.02
    cmd = np.random.default_rng(6).uniform(0, 80, 60)
    got = s.track(cmd, dt, initial_deg=10.0)

    def rhs(t, x):
        c = cmd[min(int(t / dt + 1e-9), cmd.size - 1)]
        return [np.clip((c - x[0]) / s.tau_s, -s.rate_deg_s, s.rate_deg_s)]

    x, ref = 10.0, [10.0]
    for k in range(cmd.size - 1):  # integrate each hold separately (a kink at every edge)
        sol = solve_ivp(rhs, (k * dt, (k + 1) * dt), [x], rtol=1e-10, atol=1e-10,
                        first_step=1e-6, max_step=dt / 20)  # fmt: skip
        x = float(sol.y[0, -1])
        ref.append(x)
    assert np.allclose(got, ref, atol=1e-5)


def test_default_instruments_share_the_daq_and_cite_sources():
    ins = default_instruments()
    assert ins.load_cell.daq is ins.daq and ins.load_cell.transducer is ins.transducer
    for inst in (ins.daq, ins.transducer, ins.load_cell, ins.fuel_scale, ins.tachometer, ins.servo):
        for name, (_, src) in sources(inst).items():
            assert src, f"{type(inst).__name__}.{name} has no source"
    assert ins.servo.tau_s == pytest.approx(3.53e-3 / 0.42)


def test_bad_instrument_parameters_raise():
    for make in (
        lambda: DAQ(bits=0),
        lambda: DAQ(v_min=1.0, v_max=1.0),
        lambda: PressureTransducer(range_psi=-1.0),
        lambda: FuelScale(resolution_g=0.0),
        lambda: Tachometer(noise_std_rpm=-1.0),
        lambda: ThrottleServo(rate_deg_s=0.0),
    ):
        with pytest.raises(GepwbError):
            make()
    with pytest.raises(dataclasses.FrozenInstanceError):
        DAQ().bits = 16
