"""Kline-McClintock (Eq. 7.5) and Table 7.2 against hand derivations and the datasheets."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from gepwb.errors import GepwbError
from rig.instruments import LoadCell, default_instruments
from rig.uncertainty import (
    KW_DIVISOR_EQ_7_8,
    bsfc_uncertainty_g_kwh,
    fuel_rate_uncertainty_g_s,
    kline_mcclintock,
    power_uncertainty_kw,
    sensitivities,
    table_7_2,
    torque_uncertainty_nm,
    uncertainty_report,
)

FT_LBF = 0.3048 * 4.4482216152605  # N m per ft.lbf
NOMINAL = {"x": 3.0, "y": 7.0, "z": 2.5}
UNC = {"x": 0.03, "y": 0.2, "z": 0.01}


def _hand_relative_product_quotient() -> float:
    """R = x*y/z: derive the partials with SymPy by hand and sum in quadrature."""
    x, y, z = sp.symbols("x y z", positive=True)
    r = x * y / z
    terms = [
        (sp.diff(r, s) * w) ** 2 for s, w in zip((x, y, z), sp.symbols("wx wy wz"), strict=True)
    ]
    w_r = sp.sqrt(sum(terms))
    rel = sp.simplify(w_r / r)  # expected: sqrt((wx/x)^2 + (wy/y)^2 + (wz/z)^2)
    subs = {sp.Symbol("x", positive=True): 3.0, sp.Symbol("y", positive=True): 7.0}
    subs |= {sp.Symbol("z", positive=True): 2.5, sp.Symbol("wx"): 0.03, sp.Symbol("wy"): 0.2}
    subs |= {sp.Symbol("wz"): 0.01}
    return float(rel.subs(subs))


def test_product_quotient_relative_uncertainties_add_in_quadrature():
    rel = _hand_relative_product_quotient()
    assert rel == pytest.approx(math.sqrt((0.03 / 3) ** 2 + (0.2 / 7) ** 2 + (0.01 / 2.5) ** 2))
    r0 = 3.0 * 7.0 / 2.5
    x, y, z = sp.symbols("x y z")
    assert kline_mcclintock(x * y / z, NOMINAL, UNC) / r0 == pytest.approx(rel, rel=1e-12)
    numeric = kline_mcclintock(lambda x, y, z: x * y / z, NOMINAL, UNC)
    assert numeric / r0 == pytest.approx(rel, rel=1e-7)


def test_linear_combination_and_sign_of_partials():
    x, y = sp.symbols("x y")
    # Eq. 7.5 squares each term, so a negative partial does not cancel (unlike Eq. 7.3)
    w = kline_mcclintock(2 * x - 5 * y, {"x": 1.0, "y": 1.0}, {"x": 0.3, "y": 0.1})
    assert w == pytest.approx(math.hypot(2 * 0.3, 5 * 0.1))
    d = sensitivities(2 * x - 5 * y, {"x": 1.0, "y": 1.0}, {"x": 0.3, "y": 0.1})
    assert d == pytest.approx({"x": 2.0, "y": -5.0})


def test_bad_inputs_raise():
    x, y = sp.symbols("x y")
    with pytest.raises(GepwbError, match="symbols"):
        kline_mcclintock(x * y, {"x": 1.0}, {"x": 0.1})
    with pytest.raises(GepwbError, match="nominal"):
        kline_mcclintock(x, {"x": 1.0}, {"q": 0.1})
    with pytest.raises(GepwbError):
        kline_mcclintock(x, {"x": 1.0}, {"x": -0.1})
    with pytest.raises(GepwbError):
        kline_mcclintock(x, {"x": float("nan")}, {"x": 0.1})
    with pytest.raises(GepwbError):
        kline_mcclintock(1 / x, {"x": 0.0}, {"x": 0.1})
    with pytest.raises(GepwbError):
        kline_mcclintock("x*2", {"x": 1.0}, {"x": 0.1})


def test_torque_uncertainty_from_appendix_3_and_5():
    # +-0.25 % FS of 250 psi = 0.625 psi = 0.625 ft.lbf with Eq. 7.1's 1 psi <-> 1 ft.lbf
    assert torque_uncertainty_nm(include_daq=False) == pytest.approx(0.625 * FT_LBF, rel=1e-12)
    w_v = math.sqrt((0.0025 * 5.0) ** 2 + (20 / 4096 / 2) ** 2 + (0.0003 * 20) ** 2)
    assert torque_uncertainty_nm() == pytest.approx(w_v * 50 * FT_LBF, rel=1e-12)


def test_spec_torque_uncertainty_is_a_95_percent_bound_of_the_emulated_chain():
    ins = default_instruments()
    w = torque_uncertainty_nm(ins)
    true = np.full(40000, 70.0)
    err = ins.load_cell.measure(true, np.random.default_rng(12)) - true
    inside = np.mean(np.abs(err) <= w)
    assert 0.93 < inside < 0.97
    assert isinstance(ins.load_cell, LoadCell)


def test_power_uncertainty_matches_hand_partials():
    t, n, w_t, w_n = 80.0, 3000.0, 0.9, 0.5
    c = 2 * math.pi / 60000
    expected = math.hypot(c * n * w_t, c * t * w_n)
    assert power_uncertainty_kw(t, n, w_torque_nm=w_t, w_speed_rpm=w_n) == pytest.approx(expected)


def test_bsfc_relative_uncertainty_is_quadrature_of_fuel_rate_and_power():
    ins = default_instruments()
    t, n, bsfc, dt = 60.0, 2500.0, 300.0, 45.0
    p_kw = 2 * math.pi * n * t / 60000
    mdot = bsfc * p_kw / 3600
    w_mdot = math.sqrt(2) * 0.1 / dt  # two readings each +-0.1 g
    assert fuel_rate_uncertainty_g_s(dt, instruments=ins) == pytest.approx(w_mdot)
    w_p = power_uncertainty_kw(t, n, instruments=ins)
    expected_rel = math.hypot(w_mdot / mdot, w_p / p_kw)  # Eq. 7.13 / Eq. 7.11, done per unit
    got = bsfc_uncertainty_g_kwh(t, n, bsfc, interval_s=dt, instruments=ins)
    assert got / bsfc == pytest.approx(expected_rel, rel=1e-10)


def test_table_7_2_thesis_arithmetic_holds_but_specs_do_not_reproduce_it():
    tab = table_7_2()
    assert set(tab) == {"torque_nm", "power_kw", "bsfc_g_kwh"}
    assert tab["torque_nm"]["published"] == 0.17 and tab["bsfc_g_kwh"]["published"] == 0.54
    assert tab["torque_nm"]["in_table"] and tab["bsfc_g_kwh"]["in_table"]
    assert not tab["power_kw"]["in_table"]
    # the thesis's own inputs through its own formulas give its printed numbers
    assert tab["torque_nm"]["thesis_arithmetic"] == pytest.approx(50 * 1.356 * 0.0025)
    assert tab["power_kw"]["thesis_arithmetic"] == pytest.approx(math.hypot(0.17, 0.5))
    assert tab["bsfc_g_kwh"]["thesis_arithmetic"] == pytest.approx(math.hypot(0.1, 0.53))
    assert all(e["arithmetic_holds"] for e in tab.values())
    # ... but +-0.25 % FS is 12.5 mV, not 0.0025 V: five times the published torque figure
    spec_t = tab["torque_nm"]["spec_transducer_only"]
    assert spec_t / tab["torque_nm"]["thesis_arithmetic"] == pytest.approx(5 * FT_LBF / 1.356)
    for e in tab.values():
        assert not e["reproduced"] and e["note"]
        assert e["spec_based"]["min"] <= e["spec_based"]["max"]
    # relative BSFC uncertainty is at least the relative torque uncertainty at the same point
    assert (
        tab["bsfc_g_kwh"]["spec_relative_pct"]["max"]
        >= tab["torque_nm"]["spec_relative_pct"]["max"]
    )


def test_eq_7_8_constant_is_30000_over_3_14():
    assert KW_DIVISOR_EQ_7_8 == pytest.approx(30000 / 3.14, abs=1e-4)
    assert KW_DIVISOR_EQ_7_8 / (60000 / (2 * math.pi)) - 1 == pytest.approx(5.07e-4, abs=1e-6)


def test_report_lists_every_entry():
    text = uncertainty_report()
    for word in ("Table 7.2", "torque_nm", "power_kw", "bsfc_g_kwh", "0.17", "0.54"):
        assert word in text
    assert len(text.splitlines()) < 20
