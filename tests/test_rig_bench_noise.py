"""The bench profile (rig/bench.py): its noise statistics against the thesis's specifications.

Expected values are computed here from the printed specifications (Appendix 3: +-0.25 % FS of
a 0.5-5.5 V, 250 psi transducer; Eq. 7.1: 1 psi <-> 1 ft.lbf; Appendix 5: 12-bit DAQ over
+-10 V; §7.2.2/§7.5: 0.1 g scale, +-0.1 g sensitivity), not taken from the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from gepwb.errors import GepwbError
from rig import bench, protocols
from rig.emulator import run_rig

FT_LBF = 0.3048 * 4.4482216152605  # N m per ft.lbf
NM_PER_V = 250 / 5 * FT_LBF  # Eq. 7.1 gain (67.79 Nm/V)
STATIC_NM = 0.0025 / 2 * 5.0 * NM_PER_V  # +-0.25 % of the 5 V span as 2 sigma: 0.424 Nm
DAQ_NM = 0.003 * NM_PER_V  # DAQ input noise 3 mV per sample
LSB_NM = 20.0 / 4096 * NM_PER_V  # 12-bit step over 20 V


def _cell(**kw) -> bench.BenchLoadCell:
    prof = bench.BenchProfile(**kw)
    return bench.bench_instruments(prof, 0.0, per_sample=False).load_cell


def test_static_transducer_error_is_per_reading_not_averaged():
    cell = _cell(repeatability_rel_std=0.0)
    rng = np.random.default_rng(11)
    window = np.full(50, 60.0)  # one 0.5 s reading at 100 Hz
    means = np.array([cell.measure(window, rng).mean() for _ in range(3000)])
    # the +-0.25 % FS band survives the 50-sample average; only the DAQ noise averages
    expected = np.sqrt(STATIC_NM**2 + (DAQ_NM**2 + LSB_NM**2 / 12) / 50)
    assert means.std() == pytest.approx(expected, rel=0.06)
    assert abs(means.mean() - 60.0) < 4 * expected / np.sqrt(means.size)
    default = protocols.default_instruments().load_cell  # the default profile averages it away
    dmeans = np.array([default.measure(window, rng).mean() for _ in range(500)])
    assert dmeans.std() < 0.25 * means.std()


def test_repeatability_adds_in_quadrature_at_each_reading():
    rel = bench.REPEATABILITY_REL_STD
    cell = _cell()
    rng = np.random.default_rng(12)
    t = 80.0
    means = np.array([cell.measure(np.full(50, t), rng).mean() for _ in range(3000)])
    expected = np.sqrt((rel * t) ** 2 + STATIC_NM**2 + (DAQ_NM**2 + LSB_NM**2 / 12) / 50)
    assert means.std() == pytest.approx(expected, rel=0.06)


def test_dynamic_mode_draws_repeatability_per_sample_and_offset_per_record():
    prof = bench.BenchProfile()
    cell = bench.bench_instruments(prof, 0.004, per_sample=True).load_cell
    t = np.full(20000, 50.0)
    y = cell.measure(t, np.random.default_rng(13))
    per_sample = np.sqrt((prof.repeatability_rel_std * 50.0) ** 2 + DAQ_NM**2 + LSB_NM**2 / 12)
    assert y.std() == pytest.approx(per_sample, rel=0.03)
    # one static draw and the zero offset shift the whole record
    offsets = [cell.measure(t[:2000], np.random.default_rng(s)).mean() - 50.0 for s in range(300)]
    assert np.mean(offsets) == pytest.approx(0.004 * NM_PER_V, abs=4 * STATIC_NM / np.sqrt(300))
    assert np.std(offsets) == pytest.approx(STATIC_NM, rel=0.12)


def test_zero_offset_is_uniform_over_the_voltmeter_digit():
    prof = bench.BenchProfile()
    z = np.array([bench._zero_offset(prof, np.random.default_rng(s)) for s in range(4000)])
    assert z.min() >= -0.005 and z.max() <= 0.005
    assert z.std() == pytest.approx(0.01 / np.sqrt(12), rel=0.05)


def test_fuel_rate_error_matches_resolution_sensitivity_and_timing():
    scale = bench.bench_instruments(bench.BenchProfile(), 0.0, per_sample=False).fuel_scale
    rate, interval = 1.5, 60.0  # g/s
    err = scale.measure_rate(np.full(40000, rate), interval, np.random.default_rng(14)) - rate
    # two readings: 0.1 g rounding (uniform) and +-0.1 g sensitivity as 2 sigma, each
    mass = 2 * (0.1**2 / 12 + 0.05**2) / interval**2
    timing = rate**2 * (2 / 12) * 1.0**2 / interval**2  # each end within a 1 s output period
    assert err.std() == pytest.approx(np.sqrt(mass + timing), rel=0.03)
    assert abs(err.mean()) < 4 * err.std() / np.sqrt(err.size)


def test_repeated_steady_readings_at_one_point_scatter_as_specified():
    sa, tp, n = 10.0, 75.0, 2500.0
    rec = run_rig(np.full(70, tp), sample_time_s=0.01, spark_advance_deg=sa, speed_rpm=n)
    true = float(rec.load_cell_torque_nm[20:].mean())
    rows = np.vstack([bench.steady_state(s, spark_advances=[sa], throttles=[tp],
                                         speeds=[n]).values for s in range(150)])
    torque = rows[:, 3]
    zero_nm = 0.005 / np.sqrt(3) * NM_PER_V  # per-session offset, uniform +-5 mV
    expected = np.sqrt((bench.REPEATABILITY_REL_STD * true) ** 2 + STATIC_NM**2 + zero_nm**2
                       + (DAQ_NM**2 + LSB_NM**2 / 12) / 50)
    assert torque.std() == pytest.approx(expected, rel=0.2)  # 150 draws: sd of sd ~ 6 %
    assert abs(torque.mean() - true) < 4 * expected / np.sqrt(torque.size)
    assert np.all(rows[:, :3] == [sa, tp, n])  # the factor columns stay the set points
    assert np.allclose(rows[:, 7], rows[:, 4] / rows[:, 6], rtol=1e-12)  # bsfc = fuel / power


def test_bench_steady_keeps_the_grid_and_the_default_order():
    ds = bench.steady_state(0)
    default = protocols.steady_state(0)
    assert ds.columns == default.columns
    assert np.array_equal(ds.values[:, :3], default.values[:, :3])
    rel = ds.column("torque_nm") / default.column("torque_nm") - 1.0
    assert 0.004 < rel.std() < 0.03  # noisier than the default, but torque still tracks it
    assert ds.meta["profile"] == "bench" and len(ds.meta["sessions"]) == 3
    for entry in ds.meta["bench_noise"].values():
        assert entry["source"]


def test_same_seed_same_record_and_seeds_differ():
    a, b, c = bench.prbs(3, n_samples=200), bench.prbs(3, n_samples=200), bench.prbs(
        4, n_samples=200)
    assert np.array_equal(a.values, b.values)
    assert not np.array_equal(a.column("torque_nm"), c.column("torque_nm"))


def test_bad_profiles_and_options_raise():
    for kw in ({"transducer_static_fs": -1.0}, {"fuel_interval_s": 0.0},
               {"repeatability_rel_std": float("nan")}, {"repeatability_rel_std": 0.5}):
        with pytest.raises(GepwbError):
            bench.BenchProfile(**kw)
    with pytest.raises(GepwbError):
        bench.steady_state(0, fuel_interval_s=10.0)
    with pytest.raises(GepwbError):
        bench.prbs(0, instruments=protocols.default_instruments())
    with pytest.raises(GepwbError):
        bench.steady_state(0, spark_advances=[])
