"""Shape constraints (gepwb.engine.shape): parsing, certificates, sampled checks, the engine.

Tiny runs only: a formula known to break a constraint is never certified (nor passed by the
sampled check), the regressor's chosen formula keeps its constraints (a deliberately impossible
one gives a note and a model that keeps it), and ``gepwb evolve --shape`` on the bundled rig
data certifies ``increasing:throttle_pct`` and writes envelope.json's ``shape``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from gepwb.engine import shape as sh
from gepwb.engine.karva import Formula

NAMES = ("u", "v")
LO, HI = np.array([0.0, 1.0]), np.array([6.0, 4.0])


def _x(k: int) -> tuple:
    return ("x", k)


def _f(name: str, *args: tuple) -> tuple:
    return ("f", name, args)


def _c(v: float) -> tuple:
    return ("c", float(v))


def _formula(*genes: tuple, intercept: float = 0.0) -> Formula:
    return Formula(tuple(genes), "add", NAMES, intercept, 1.0)


def test_parse_constraints() -> None:
    cs = sh.parse_shapes(["increasing:u", "convex:v", "positive", "bounds:0,5",
                          "increasing:u"], NAMES)
    assert [c.text for c in cs] == ["increasing:u", "convex:v", "positive", "bounds:0,5"]
    assert (cs[0].feature, cs[0].order, cs[1].order) == (0, 1, 2)
    for bad in ("rising:u", "increasing:w", "bounds:3", "bounds:5,1", "positive:u"):
        with pytest.raises(sh.ShapeError) as err:
            sh.parse_shape(bad, NAMES)
        assert "\n" not in str(err.value)


@pytest.mark.parametrize("text, verdict", [
    ("increasing:u", "certified"), ("increasing:v", "certified"), ("convex:v", "certified"),
    ("concave:u", "certified"), ("positive", "certified"), ("bounds:0,100", "certified"),
    ("decreasing:u", "violated"), ("concave:v", "violated"), ("bounds:0,10", "violated"),
])
def test_certificate_of_a_known_formula(text: str, verdict: str) -> None:
    """2 u + v^2 + 1 over u in [0, 6], v in [1, 4]."""
    F = _formula(_f("mul", _c(2.0), _x(0)), _f("sq", _x(1)), intercept=1.0)
    r = sh.check_shape(F, sh.parse_shape(text, NAMES), LO, HI, y_range=30.0)
    assert r.verdict == verdict, r


VIOLATORS = [
    # sin(u) over [0, 6] falls on (pi/2, 3 pi/2)
    ("increasing:u", _formula(_f("sin", _x(0)))),
    # u - 0.01 u^3: falls beyond u = 5.77, a sliver of the box
    ("increasing:u", _formula(_x(0), _f("mul", _c(-0.01), _f("cube", _x(0))))),
    # u + 0.03 sin(50 u): increasing on average, wiggles down
    ("increasing:u", _formula(_x(0), _f("mul", _c(0.03), _f("sin", _f("mul", _c(50.0), _x(0)))))),
    # cancellation between genes: 3 v - v^2 over v in [1, 4] falls beyond 1.5
    ("increasing:v", _formula(_f("mul", _c(3.0), _x(1)), _f("mul", _c(-1.0), _f("sq", _x(1))))),
    ("convex:u", _formula(_f("sqrt", _f("add", _x(0), _c(1.0))))),
    ("positive", _formula(_f("sub", _x(0), _c(0.001)))),
]


@pytest.mark.parametrize("text, formula", VIOLATORS)
def test_a_violating_formula_is_never_certified(text: str, formula: Formula) -> None:
    r = sh.check_shape(formula, sh.parse_shape(text, NAMES), LO, HI, y_range=10.0)
    assert r.verdict == "violated" and not r.ok, r


def test_probe_lines_catch_the_violators() -> None:
    """The sampled check of evolution (finite differences on probe lines) sees them too."""
    for text, formula in VIOLATORS[:2] + VIOLATORS[3:]:
        c = sh.parse_shape(text, NAMES)
        probes = sh.ProbeSet([c], LO, HI, 10.0, n_lines=16, n_steps=17)
        V = formula.evaluate(probes.XT.T)[None, :]
        assert probes.violated(V)[0], text


def test_unknown_derivative_is_not_certified() -> None:
    import gepwb

    gepwb.register_primitive("mysinh", 1, numpy=np.sinh, sympy=sp.sinh)
    try:
        F = _formula(_f("mysinh", _x(0)))
        r = sh.check_shape(F, sh.parse_shape("increasing:u", NAMES), LO, HI, 10.0)
        assert r.verdict == "sampled" and r.method == "finite differences"
    finally:
        gepwb.unregister_primitive("mysinh")


def test_register_primitive_with_derivative_is_certified() -> None:
    import gepwb

    gepwb.register_primitive("mysinh2", 1, numpy=np.sinh, sympy=sp.sinh,
                             derivative=lambda x: (("f", "mycosh", (x,)),))
    gepwb.register_primitive("mycosh", 1, numpy=np.cosh, sympy=sp.cosh,
                             interval=lambda x: (1.0, float(np.cosh(max(abs(x[0]), abs(x[1]))))
                                                 * (1 + 1e-15)))
    try:
        F = _formula(_f("mysinh2", _x(0)))
        r = sh.check_shape(F, sh.parse_shape("increasing:u", NAMES), LO, HI, 10.0)
        assert r.verdict == "certified", r
    finally:
        gepwb.unregister_primitive("mysinh2")
        gepwb.unregister_primitive("mycosh")


def _rig(target: str = "torque_nm") -> tuple[np.ndarray, np.ndarray, list[str]]:
    path = Path(__file__).resolve().parents[1] / "datasets" / "steady_state_81.csv"
    d = np.genfromtxt(path, delimiter=",", names=True)
    feats = ["spark_advance_deg", "throttle_pct", "speed_rpm"]
    return np.column_stack([d[f] for f in feats]), d[target], feats


def test_regressor_keeps_its_constraint_and_no_shape_is_unchanged() -> None:
    from gepwb import GEPRegressor

    X, y, feats = _rig()
    kw = dict(generations=20, population=20, random_state=2, compact_runs=0, n_runs=1)
    plain = GEPRegressor(**kw).fit(X, y, feature_names=feats)
    again = GEPRegressor(**kw, shape=[]).fit(X, y, feature_names=feats)
    assert np.array_equal(plain.predict(X), again.predict(X)) and plain.shape_ == []
    m = GEPRegressor(**kw, shape=["increasing:throttle_pct"]).fit(X, y, feature_names=feats)
    assert len(m.shape_) == 1 and m.shape_[0].ok
    lo, hi = X.min(axis=0), X.max(axis=0)
    grid = sh.line_points(lo, hi, 1, 64, 65, seed=9)
    v = m.predict(grid).reshape(64, 65)
    assert np.all(np.diff(v, axis=1) >= -1e-9 * np.ptp(y))


def test_impossible_constraint_gives_a_note_and_a_model_that_keeps_it() -> None:
    from gepwb import GEPRegressor

    X, y, feats = _rig()  # torque rises with throttle
    m = GEPRegressor(generations=20, population=20, random_state=1, compact_runs=0, n_runs=1,
                     shape=["decreasing:throttle_pct"]).fit(X, y, feature_names=feats)
    assert m.shape_ and all(r.ok for r in m.shape_)
    assert any("contradicts" in n for n in m.notes_)


def test_cli_evolve_shape_certifies_throttle(tmp_path: Path, capsys) -> None:
    from gepwb.cli.main import main

    out = tmp_path / "run"
    rc = main(["evolve", "--data", "steady_state_81", "--target", "torque_nm",
               "--features", "spark_advance_deg,throttle_pct,speed_rpm", "--test-frac", "0.2",
               "--seed", "1", "--generations", "20", "--population", "20",
               "--compact-runs", "0", "--shape", "increasing:throttle_pct", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "shape: increasing:throttle_pct certified" in text
    record = json.loads((out / "envelope.json").read_text())
    assert record["shape"][0]["constraint"] == "increasing:throttle_pct"
    assert record["shape"][0]["verdict"] == "certified"
    assert "--shape increasing:throttle_pct" in json.loads(
        (out / "manifest.json").read_text())["command"]


def test_cli_bad_shape_is_one_line(tmp_path: Path, capsys) -> None:
    from gepwb.cli.main import main

    rc = main(["evolve", "--data", "steady_state_81", "--target", "torque_nm",
               "--features", "throttle_pct,speed_rpm", "--generations", "2",
               "--shape", "increasing:torque", "--out", str(tmp_path / "r"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "increasing:torque" in err


def test_extrapolation_split_and_bench_map(tmp_path: Path, capsys) -> None:
    from gepwb.cli.main import main
    from gepwb.data import DataError
    from gepwb.workflows.bench import extrapolation_split

    X, _, feats = _rig()
    tr, te = extrapolation_split(X, feats, "extrapolate:speed_rpm")
    assert X[tr, 2].max() < X[te, 2].min() and len(tr) + len(te) == len(X)
    for bad in ("extrapolate:rpm", "extrapolate:speed_rpm:1.5", "beyond"):
        with pytest.raises(DataError):
            extrapolation_split(X, feats, bad)
    out = tmp_path / "map.json"
    rc = main(["bench", "map", "--data", "steady_state_81", "--target", "torque_nm",
               "--features", ",".join(feats), "--seeds", "1", "--generations", "5",
               "--population", "10", "--split", "extrapolate:speed_rpm:0.7",
               "--shape", "increasing:throttle_pct", "--json", str(out)])
    assert rc == 0 and "extrapolate:speed_rpm:0.7 split" in capsys.readouterr().out
    res = json.loads(out.read_text())
    assert res["split"] == "extrapolate:speed_rpm:0.7"
    assert res["parameters"]["shape"] == ["increasing:throttle_pct"]
