"""The rig's test protocols: §7.3 steady-state table (81 rows, Table 8.1 ranges, BSFC
consistency, physical trends) and the §7.4 dynamic records (PRBS: 2000 samples, two levels,
a lagging and overshooting torque; square; RAS/RGS), timing, seeds and bad options."""

from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest

from gepwb.errors import GepwbError
from rig import protocols
from rig.calibration import steady_grid
from rig.mvem import calibrated_params
from rig.signals import n_levels

TIMINGS: dict[str, float] = {}


def timed(name, fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    TIMINGS[name] = time.perf_counter() - t0
    return out


@pytest.fixture(scope="module")
def steady():
    return timed("steady", protocols.steady_state, 0)


@pytest.fixture(scope="module")
def prbs():
    return timed("prbs", protocols.prbs, 0)


def table(ds):
    return {c: ds.column(c) for c in ds.columns}


def test_steady_table_layout(steady):
    assert steady.columns == ["spark_advance_deg", "throttle_pct", "speed_rpm", "torque_nm",
                              "fuel_g_per_h", "air_g_per_s", "power_kw", "bsfc_g_per_kwh"]
    assert steady.n_rows == 81
    expected = set(itertools.product((0.0, 5.0, 10.0), (50.0, 75.0, 100.0),
                                     [1500.0 + 250 * i for i in range(9)]))
    got = {(r[0], r[1], round(r[2])) for r in steady.values}
    assert got == expected  # tachometer reads the held speed to within its 1 rpm step
    assert np.all(np.isfinite(steady.values))
    assert steady.meta["units"]["bsfc_g_per_kwh"] == "g/kWh"
    assert steady.meta["seed"] == 0


def test_steady_ranges_match_table_8_1(steady):
    t, b = steady.column("torque_nm"), steady.column("bsfc_g_per_kwh")
    for got, want in ((t.min(), 40.7), (t.max(), 92.8), (b.min(), 248.41), (b.max(), 458.49)):
        assert got == pytest.approx(want, rel=0.05)


def test_bsfc_is_fuel_over_power(steady):
    c = table(steady)
    assert np.allclose(c["bsfc_g_per_kwh"], c["fuel_g_per_h"] / c["power_kw"], rtol=5e-3)
    # Eq. 7.8 with the exact constant: P = 2 pi N T / 60000
    assert np.allclose(c["power_kw"], 2 * math.pi * c["speed_rpm"] * c["torque_nm"] / 60000,
                       rtol=1e-12)
    # Eq. 6.11 (lambda = 1): air / fuel = 14.67 within the meters' errors
    afr = c["air_g_per_s"] * 3600 / c["fuel_g_per_h"]
    assert np.allclose(afr, 14.67, rtol=0.03)


def test_steady_is_physically_plausible(steady):
    c = table(steady)
    assert c["torque_nm"].max() < 12.5 * 9.80665  # Table 7.1: max torque 12.5 kgm
    assert c["power_kw"].max() < 52.2  # Table 7.1: 52.2 kW at 5500 rpm
    eff = 3.6e6 / (c["bsfc_g_per_kwh"] * 45e3)  # brake efficiency from H_u = 45 MJ/kg
    assert np.all((eff > 0.15) & (eff < 0.40))


def _by(c, sa, tp, n):
    m = (c["spark_advance_deg"] == sa) & (c["throttle_pct"] == tp) & (np.round(c["speed_rpm"])
                                                                       == n)
    assert m.sum() == 1
    return int(np.flatnonzero(m)[0])


def test_steady_trends(steady):
    c = table(steady)
    t, b = c["torque_nm"], c["bsfc_g_per_kwh"]
    for sa, n in itertools.product((0.0, 5.0, 10.0), range(1500, 3501, 250)):
        i50, i100 = _by(c, sa, 50.0, n), _by(c, sa, 100.0, n)
        assert t[i100] > t[i50]  # torque rises with throttle
        assert b[i100] < b[i50] * 1.005  # BSFC falls with load (within the fuel resolution)
    for tp, n in itertools.product((50.0, 75.0, 100.0), range(1500, 3501, 250)):
        i0, i10 = _by(c, 0.0, tp, n), _by(c, 10.0, tp, n)
        assert t[i10] > t[i0]  # advancing towards MBT raises torque ...
        assert b[i10] < b[i0]  # ... and lowers BSFC
    # the whole table: BSFC and torque are strongly anti-correlated at each spark advance
    for sa in (0.0, 5.0, 10.0):
        m = c["spark_advance_deg"] == sa
        assert np.corrcoef(t[m], b[m])[0, 1] < -0.8


def test_noise_free_grid_trends_are_strict():
    g = steady_grid(calibrated_params())  # columns SA, TP, N, T, fuel, air, P, BSFC
    for sa, n in itertools.product((0.0, 5.0, 10.0), range(1500, 3501, 250)):
        rows = g[(g[:, 0] == sa) & (g[:, 2] == n)]
        rows = rows[np.argsort(rows[:, 1])]
        assert np.all(np.diff(rows[:, 3]) > 0)
        assert np.all(np.diff(rows[:, 7]) < 0)


def test_steady_same_seed_same_table_other_seed_other_noise():
    a = protocols.steady_state(3, speeds=[2000.0, 3000.0])
    b = protocols.steady_state(3, speeds=[2000.0, 3000.0])
    c = protocols.steady_state(4, speeds=[2000.0, 3000.0])
    assert np.array_equal(a.values, b.values)
    assert not np.array_equal(a.values[:, 3], c.values[:, 3])
    assert np.allclose(a.values[:, 3], c.values[:, 3], rtol=0.02)


def _runs(u):
    """(start, end) index pairs of constant stretches of ``u``."""
    edges = np.flatnonzero(np.diff(u) != 0) + 1
    starts = np.r_[0, edges]
    ends = np.r_[edges, u.size]
    return list(zip(starts, ends, strict=False))


def test_prbs_record(prbs):
    c = table(prbs)
    assert prbs.columns[:3] == ["time_s", "throttle_pct", "torque_nm"]
    assert prbs.n_rows == 2000
    assert n_levels(c["throttle_pct"]) == 2
    assert set(np.unique(c["throttle_pct"])) == {30.0, 50.0}
    assert np.allclose(np.diff(c["time_s"]), 0.05)
    assert np.all(np.isfinite(prbs.values))
    # the speed is held: within 15 % of 2500 rpm throughout
    assert np.all(np.abs(c["speed_rpm"] / 2500 - 1) < 0.15)


def test_prbs_torque_lags_and_overshoots(prbs):
    c = table(prbs)
    u, y = c["throttle_pct"], c["torque_nm"]
    up_steps = overshoots = 0
    for (s, e), (s0, _e0) in zip(_runs(u)[1:], _runs(u)[:-1], strict=False):
        if u[s] <= u[s0] or e - s < 40 or s - s0 < 20:  # rising, held 2 s, after 1 s low
            continue
        up_steps += 1
        before, final = y[s - 1], np.mean(y[e - 8:e])
        # the sample at the step precedes its effect: small next to the step's rise
        assert abs(y[s] - before) < 0.1 * (final - before)
        k50 = s + int(np.argmax(y[s:e] > before + 0.5 * (final - before)))
        assert k50 - s >= 2  # lags: half the rise takes more than one sample (> 50 ms)
        if y[s:e].max() > final + 0.05 * (final - before):
            overshoots += 1
    assert up_steps >= 3
    assert overshoots == up_steps
    # cross-correlation of the increments peaks at a positive lag
    du, dy = np.diff(u), np.diff(y)
    xc = [np.dot(du[: du.size - k], dy[k:]) for k in range(0, 20)]
    assert int(np.argmax(xc)) >= 1


def test_square_ras_rgs_records():
    sq = timed("square", protocols.square, 1)
    assert sq.n_rows == 1000 and n_levels(sq.column("throttle_pct")) == 2
    u, y = sq.column("throttle_pct"), sq.column("torque_nm")
    s = 100  # the first rising edge: high for samples 0-49, low 50-99, high again
    assert u[s - 1] == 30.0 and u[s] == 50.0
    assert y[s:s + 50].max() > y[s + 40:s + 50].mean() + 2.0  # overshoot, then settles
    for name, fn in (("ras", protocols.ras), ("rgs", protocols.rgs)):
        ds = timed(name, fn, 0)
        throttle = ds.column("throttle_pct")
        assert ds.n_rows == 2000 and n_levels(throttle) > 20  # many levels
        assert throttle.min() >= 25 and throttle.max() <= 55
        assert np.all(np.isfinite(ds.values))


def test_protocols_run_in_under_30_s(steady, prbs):
    for name in ("square", "ras", "rgs"):
        if name not in TIMINGS:
            timed(name, protocols.PROTOCOLS[name], 0)
    print("protocol timings (s):", {k: round(v, 2) for k, v in TIMINGS.items()})
    assert set(TIMINGS) >= {"steady", "prbs", "square", "ras", "rgs"}
    assert all(v < 30.0 for v in TIMINGS.values())


@pytest.mark.parametrize("fn, kw, match", [
    (protocols.steady_state, dict(speeds=[-1500.0]), "speed must be positive"),
    (protocols.steady_state, dict(throttles=[120.0]), "throttle must be within"),
    (protocols.steady_state, dict(throttles=[5.0], speeds=[3500.0]), "cannot hold"),
    (protocols.prbs, dict(low=60.0, high=40.0), "low must be below high"),
    (protocols.prbs, dict(high=130.0), "0-100"),
    (protocols.prbs, dict(speed_rpm=-10.0), "speed must be positive"),
    (protocols.prbs, dict(n_samples=50, bogus=1), "unknown protocol option"),
    (protocols.square, dict(low=0.0, high=3.0, n_samples=50), "cannot hold"),
])
def test_bad_protocol_options_raise(fn, kw, match):
    with pytest.raises(GepwbError, match=match):
        fn(0, **kw)


def test_dynamic_record_refuses_a_speed_the_brake_cannot_hold():
    from dataclasses import replace

    from rig.dynamometer import DynoParams
    from rig.emulator import RigConfig

    weak = RigConfig(dyno=replace(DynoParams(), kp_nm_per_rad_s=0.01, ki_nm_per_rad=0.01))
    with pytest.raises(GepwbError, match="could not hold 2500 rpm"):
        protocols.square(0, n_samples=200, low=20.0, high=60.0, config=weak)


def test_cli_writes_csv_and_meta(tmp_path, capsys):
    import json

    from gepwb.cli.main import main

    assert main(["rig", "rgs", "--seed", "2", "--out", str(tmp_path), "--n-samples", "300",
                 "--mean", "45", "--std", "5"]) == 0
    meta = json.loads((tmp_path / "rgs.meta.json").read_text())
    assert meta["seed"] == 2 and meta["gepwb_version"] and meta["units"]["torque_nm"] == "N m"
    assert meta["parameters"]["mean_pct"] == 45.0
    head = (tmp_path / "rgs.csv").read_text().splitlines()[0]
    assert head.startswith("time_s,throttle_pct,torque_nm")
    assert main(["rig", "prbs", "--out", str(tmp_path), "--low", "40", "--high", "130"]) == 2
    assert "0-100" in capsys.readouterr().err
    assert main(["rig", "steady", "--out", str(tmp_path / "bad"), "--speeds", "-5"]) == 2
    assert not (tmp_path / "bad").exists()
    assert main(["rig", "uncertainty"]) == 0
    assert "Table 7.2" in capsys.readouterr().out


def test_stored_calibration_is_what_the_documented_fit_gives():
    from rig.calibration import calibrate
    from rig.mvem import calibration_record

    stored = calibration_record()["free_parameters"]
    fresh = calibrate()["free_parameters"]
    for k, v in stored.items():
        assert fresh[k] == pytest.approx(v, rel=1e-3)
    for k, err in calibrate()["relative_error"].items():
        assert abs(err) < 0.05, k
