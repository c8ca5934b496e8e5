"""``gepwb evolve --backend dask`` runs on a local Dask cluster and gives the local result."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from gepwb.cli.main import main

DATA = Path(__file__).resolve().parents[1] / "datasets" / "steady_state_81.csv"


@pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="dask not installed")
def test_evolve_on_dask_matches_local(tmp_path):
    common = ["evolve", "--data", str(DATA), "--target", "torque_nm", "--features",
              "spark_advance_deg,throttle_pct,speed_rpm", "--test-size", "18", "--seed", "3",
              "--generations", "20", "--population", "20", "--runs", "2", "--no-progress"]
    assert main([*common, "--jobs", "2", "--backend", "dask", "--out", str(tmp_path / "d")]) == 0
    assert main([*common, "--jobs", "1", "--out", str(tmp_path / "l")]) == 0
    dask_formula = (tmp_path / "d" / "formula.txt").read_text()
    assert dask_formula == (tmp_path / "l" / "formula.txt").read_text()
