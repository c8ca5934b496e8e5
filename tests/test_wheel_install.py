"""A wheel of this checkout, installed in a fresh venv, runs the README's main job anywhere.

``pip wheel . --no-deps`` builds the wheel (no build isolation, so no download: the running
environment's setuptools builds it); it must carry the bundled datasets as
``gepwb/datasets/*.csv``. A fresh venv gets the wheel (``--no-deps``) and, through one ``.pth``
line, the running environment's site-packages for the dependencies (numpy, torch==2.13.0,
...), the way ``--system-site-packages`` would: no large downloads, and gepwb itself comes from
the wheel only (a ``.pth`` line adds a folder but runs none of the ``.pth`` files inside it, so
an editable install of the checkout stays out). From an empty folder, ``gepwb evolve --data
steady_state_81 ...`` must print the formula and the test R, and ``gepwb compare steady``
must work.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _run(cmd: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONWARNINGS")}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bin folder of a fresh venv holding the wheel of this checkout."""
    base = tmp_path_factory.mktemp("wheel")
    src = base / "src"  # a clean copy: no build/ or egg-info of the checkout leaks in
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".venv", ".git", "results", "__pycache__", "build", "*.egg-info", ".pytest_cache",
        ".ruff_cache", ".hypothesis"))
    res = _run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation",
                "-w", str(base / "dist"), "-q"], cwd=src)
    assert res.returncode == 0, res.stderr[-2000:]
    (wheel,) = (base / "dist").glob("gepwb-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for ds in ("steady_state_81", "prbs_2000", "square_wave"):
        assert f"gepwb/datasets/{ds}.csv" in names and f"gepwb/datasets/{ds}.meta.json" in names
    for csv in (ROOT / "datasets").glob("bench/*.csv"):  # the bench-like records too
        assert f"gepwb/datasets/bench/{csv.name}" in names
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    bin_dir = env_dir / ("Scripts" if os.name == "nt" else "bin")
    py = bin_dir / "python"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=base).stdout.strip())
    (site / "_deps_from_test_env.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    res = _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q",
                str(wheel)], cwd=base)
    assert res.returncode == 0, res.stderr[-2000:]
    return bin_dir


def test_wheel_gepwb_comes_from_the_wheel(installed: Path, tmp_path: Path) -> None:
    res = _run([str(installed / "python"), "-c",
                "import gepwb, torch; print(gepwb.__file__); print(torch.__version__)"],
               cwd=tmp_path)
    where, torch_version = res.stdout.split()
    assert str(installed.parent) in where and str(ROOT) not in where
    assert torch_version.startswith("2.13.0")


def test_wheel_evolve_from_an_empty_folder(installed: Path, tmp_path: Path) -> None:
    res = _run([str(installed / "gepwb"), "evolve", "--data", "steady_state_81", "--target",
                "torque_nm", "--features", "spark_advance_deg,throttle_pct,speed_rpm",
                "--test-size", "18", "--generations", "50", "--out", "r"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    lines = dict(ln.strip().split(": ", 1) for ln in res.stdout.splitlines()[1:])
    assert lines["formula"].startswith("torque_nm = ")
    assert lines["test"].split()[0] == "R" and float(lines["test"].split()[1]) > 0.5
    assert (tmp_path / "r" / "formula.json").is_file()
    assert "Warning" not in res.stderr and "Traceback" not in res.stderr
    res = _run([str(installed / "gepwb"), "datasets"], cwd=tmp_path)
    assert res.returncode == 0 and str(installed.parent) in res.stdout


def test_wheel_compare_steady_from_an_empty_folder(installed: Path, tmp_path: Path) -> None:
    res = _run([str(installed / "gepwb"), "compare", "steady", "--targets", "torque_nm",
                "--generations", "20", "--runs", "1"], cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    rows = [ln.split()[0] for ln in res.stdout.splitlines()]
    assert "GEP" in rows and "ANN" in rows
    assert list(tmp_path.iterdir()) == []  # compare writes nothing without --json
