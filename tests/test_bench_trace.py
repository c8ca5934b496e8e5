"""``gepwb bench map --trace``: test R^2 against CPU seconds at fixed generation counts, the
last count being the plain fit of that length (a checkpointed run extended equals the
uninterrupted one)."""

from __future__ import annotations

import pytest

from gepwb.workflows.bench import map_comparison
from gepwb.workflows.bench_trace import checkpoints, summarise

MAP = "datasets/maps/saturn_1p9l_fuel_map.csv"
SMALL = dict(generations=6, population=12, genes=3, n_runs=1, compact_runs=1)


def test_checkpoints_stop_at_the_budget_and_end_with_it():
    assert checkpoints(2000) == [25, 50, 100, 200, 300, 500, 750, 1000, 1500, 2000]
    assert checkpoints(60, [40, 20, 20, 80]) == [20, 40, 60]
    assert checkpoints(10, []) == [10]


def test_summary_reports_the_first_count_that_reaches():
    traces = [[{"generation": 5, "test_r2": 0.90, "cpu_seconds": 1.0, "size": 9},
               {"generation": 10, "test_r2": 0.97, "cpu_seconds": 2.0, "size": 11}],
              [{"generation": 5, "test_r2": 0.96, "cpu_seconds": 1.2, "size": 7},
               {"generation": 10, "test_r2": 0.99, "cpu_seconds": 2.4, "size": 13}]]
    out = summarise(traces, 0.975)
    assert [r["median_test_r2"] for r in out["checkpoints"]] == pytest.approx([0.93, 0.98])
    assert out["reached"]["generation"] == 10
    assert out["reached"]["median_cpu_seconds"] == pytest.approx(2.2)
    assert summarise(traces, 0.999)["reached"] is None


def test_the_trace_ends_at_the_plain_fit():
    plain = map_comparison(MAP, "fuel_g_per_s", ["speed_rpm", "torque_nm"], seeds=1,
                           first_seed=3, **SMALL)
    traced = map_comparison(MAP, "fuel_g_per_s", ["speed_rpm", "torque_nm"], seeds=1,
                            first_seed=3, trace=[2, 4], reach=0.0, **SMALL)
    rows = traced["trace"]["per_seed"][0]
    assert [r["generation"] for r in rows] == [2, 4, 6]
    assert rows[-1]["test_r2"] == plain["test_r2"][0]
    assert rows[-1]["size"] == plain["sizes"][0]
    assert traced["formulas"] == plain["formulas"]
    cpu = [r["cpu_seconds"] for r in rows]
    assert all(c > 0 for c in cpu)
    assert traced["trace"]["reached"]["generation"] == 2
