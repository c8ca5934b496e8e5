"""Uncertainty analysis of the rig's derived results (thesis §7.5, Eqs. 7.2-7.13, Table 7.2).

:func:`kline_mcclintock` is the root-sum-square of Eq. 7.5. The torque, power and BSFC
uncertainties are computed from the instrument specifications of :mod:`rig.instruments`
(Appendices 3-5, §7.2.2, §7.5), each as one SymPy expression of the raw readings so that the
partial derivatives are exact. :func:`table_7_2` recomputes the thesis's own arithmetic and the
independent spec-based values and says, per entry, whether the published number is reproduced.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping

import numpy as np
import sympy as sp

from gepwb import thesis
from gepwb.errors import GepwbError
from rig.instruments import RigInstruments, default_instruments, thesis_eq_7_7

#: kW from rpm and Nm: P = 2*pi*n*T / 60000; Eq. 7.8 prints 9554.1401 (= 30000 / 3.14).
KW_DIVISOR_EXACT = 60000.0 / (2.0 * math.pi)
KW_DIVISOR_EQ_7_8 = 9554.1401

#: Table 8.1: ranges of the measured steady-state data (the operating points for Table 7.2).
TABLE_8_1 = {"torque_nm": thesis.TABLE_8_1["torque_nm"],
             "speed_rpm": tuple(map(float, thesis.TABLE_8_1["speed_rpm"])),
             "bsfc_g_kwh": thesis.TABLE_8_1["bsfc_g_per_kwh"]}

#: §7.5's printed numbers (Table 7.2), and the instrument uncertainties it assumes.
PUBLISHED = thesis.TABLE_7_2
THESIS_W_V, THESIS_W_N, THESIS_W_M = thesis.THESIS_W_V, thesis.THESIS_W_N, thesis.THESIS_W_M

Function = sp.Expr | Callable[..., float]


def _finite_map(name: str, values: Mapping[str, float]) -> dict[str, float]:
    if not isinstance(values, Mapping) or not values:
        raise GepwbError(f"{name} must be a non-empty mapping of variable name -> number")
    out = {}
    for k, v in values.items():
        try:
            out[str(k)] = float(v)
        except (TypeError, ValueError):
            raise GepwbError(f"{name}[{k!r}] is not a number: {v!r}") from None
        if not math.isfinite(out[str(k)]):
            raise GepwbError(f"{name}[{k!r}] is not finite: {v!r}")
    return out


def sensitivities(
    f: Function, nominal: Mapping[str, float], uncertainty: Mapping[str, float]
) -> dict[str, float]:
    """Partial derivative dR/dx_i at ``nominal`` for every variable in ``uncertainty``.

    SymPy differentiation when ``f`` is a SymPy expression (symbols matched by name); otherwise
    ``f(**nominal)`` is differentiated by central differences.
    """
    x0 = _finite_map("nominal", nominal)
    w = _finite_map("uncertainty", uncertainty)
    unknown = sorted(set(w) - set(x0))
    if unknown:
        raise GepwbError(f"uncertainty given for variables without a nominal value: {unknown}")
    if any(v < 0 for v in w.values()):
        raise GepwbError("uncertainties must be >= 0")
    if isinstance(f, sp.Basic):
        symbols = {s.name: s for s in f.free_symbols}
        missing = sorted(set(symbols) - set(x0))
        if missing:
            raise GepwbError(f"no nominal value for the expression's symbols {missing}")
        subs = {symbols[k]: x0[k] for k in symbols}
        out = {}
        for k in w:
            d = sp.diff(f, symbols[k]).subs(subs) if k in symbols else sp.Integer(0)
            try:
                out[k] = float(sp.N(d))
            except TypeError:  # zoo, nan or complex
                out[k] = math.nan
            if not math.isfinite(out[k]):
                raise GepwbError(f"the partial derivative with respect to {k} is not finite")
        return out
    if not callable(f):
        raise GepwbError(f"f must be a SymPy expression or a callable, got {type(f).__name__}")
    out = {}
    for k in w:
        h = np.cbrt(np.finfo(float).eps) * max(abs(x0[k]), w[k], 1e-300)
        hi, lo = dict(x0), dict(x0)
        hi[k] += h
        lo[k] -= h
        out[k] = (float(f(**hi)) - float(f(**lo))) / (2.0 * h)
        if not math.isfinite(out[k]):
            raise GepwbError(f"the partial derivative with respect to {k} is not finite")
    return out


def kline_mcclintock(
    f: Function, nominal: Mapping[str, float], uncertainty: Mapping[str, float]
) -> float:
    """Eq. 7.5: ``w_R = sqrt(sum_i (dR/dx_i * w_i)**2)`` at the nominal (mean) values."""
    d = sensitivities(f, nominal, uncertainty)
    w = _finite_map("uncertainty", uncertainty)
    return math.sqrt(sum((d[k] * w[k]) ** 2 for k in d))


# --- the data reduction of §7.5 as SymPy expressions of the raw readings -------------------
V, V0, K = sp.symbols("V V0 K")  # transducer volts, zero-load volts, Nm per volt
E_TR, E_Q, E_DAQ = sp.symbols("e_tr e_q e_daq")  # transducer, quantisation, DAQ errors (V)
T, N = sp.symbols("T n")  # torque (Nm), speed (rpm)
M0, M1, DT = sp.symbols("m0 m1 dt")  # scale readings at start/end (g), interval (s)

TORQUE_EXPR = (V + E_TR + E_Q + E_DAQ - V0) * K  # Eq. 7.7 with the 0.5 V zero
POWER_EXPR = 2 * sp.pi * N * T / 60000  # Eq. 7.8 (kW)
FUEL_RATE_EXPR = (M0 - M1) / DT  # §7.2.2 timed interval (g/s)
BSFC_EXPR = 3600 * FUEL_RATE_EXPR / POWER_EXPR  # Eq. 7.11 (g/kWh)


def torque_uncertainty_nm(
    instruments: RigInstruments | None = None, *, include_daq: bool = True
) -> float:
    """Torque uncertainty (Nm) from the transducer's +-0.25 % FS of its 5 V span (Appendix 3),
    plus, with ``include_daq``, the DAQ's half-LSB and 0.03 % FSR accuracy (Appendix 5)."""
    ins = instruments or default_instruments()
    tr, daq = ins.transducer, ins.daq
    w = {"e_tr": tr.accuracy_v}
    if include_daq:
        w |= {"e_q": daq.lsb_v / 2.0, "e_daq": daq.accuracy_fsr * (daq.v_max - daq.v_min)}
    nominal = {"V": 1.5, "V0": tr.v_zero, "K": ins.load_cell.nm_per_volt}
    nominal |= {"e_tr": 0.0, "e_q": 0.0, "e_daq": 0.0}
    return kline_mcclintock(TORQUE_EXPR, nominal, w)


def power_uncertainty_kw(
    torque_nm: float,
    speed_rpm: float,
    *,
    w_torque_nm: float | None = None,
    w_speed_rpm: float | None = None,
    instruments: RigInstruments | None = None,
) -> float:
    """Brake-power uncertainty (kW) at one operating point (Eqs. 7.8-7.10, absolute form)."""
    ins = instruments or default_instruments()
    w_t = torque_uncertainty_nm(ins) if w_torque_nm is None else w_torque_nm
    w_n = ins.tachometer.resolution_rpm / 2.0 if w_speed_rpm is None else w_speed_rpm
    return kline_mcclintock(POWER_EXPR, {"T": torque_nm, "n": speed_rpm}, {"T": w_t, "n": w_n})


def fuel_rate_uncertainty_g_s(
    interval_s: float | None = None,
    *,
    w_reading_g: float | None = None,
    w_interval_s: float = 0.0,
    fuel_rate_g_s: float = 1.0,
    instruments: RigInstruments | None = None,
) -> float:
    """Fuel-rate uncertainty (g/s) of the timed-interval method: two readings, each +-0.1 g
    (§7.5's "sensitivity"; default the scale's resolution), over ``interval_s``."""
    ins = instruments or default_instruments()
    dt = ins.fuel_scale.default_interval_s if interval_s is None else float(interval_s)
    if not (math.isfinite(dt) and dt > 0):
        raise GepwbError(f"interval_s must be positive, got {interval_s!r}")
    w_m = ins.fuel_scale.resolution_g if w_reading_g is None else w_reading_g
    nominal = {"m0": 1000.0, "m1": 1000.0 - fuel_rate_g_s * dt, "dt": dt}
    return kline_mcclintock(FUEL_RATE_EXPR, nominal, {"m0": w_m, "m1": w_m, "dt": w_interval_s})


def bsfc_uncertainty_g_kwh(
    torque_nm: float,
    speed_rpm: float,
    bsfc_g_kwh: float,
    *,
    interval_s: float | None = None,
    w_torque_nm: float | None = None,
    w_speed_rpm: float | None = None,
    w_reading_g: float | None = None,
    w_interval_s: float = 0.0,
    instruments: RigInstruments | None = None,
) -> float:
    """BSFC uncertainty (g/kWh) at one operating point (Eqs. 7.11-7.13, absolute form): the
    fuel mass of the interval follows from ``bsfc_g_kwh`` and the power."""
    ins = instruments or default_instruments()
    dt = ins.fuel_scale.default_interval_s if interval_s is None else float(interval_s)
    w_t = torque_uncertainty_nm(ins) if w_torque_nm is None else w_torque_nm
    w_n = ins.tachometer.resolution_rpm / 2.0 if w_speed_rpm is None else w_speed_rpm
    w_m = ins.fuel_scale.resolution_g if w_reading_g is None else w_reading_g
    p_kw = 2 * math.pi * speed_rpm * torque_nm / 60000.0
    burnt = bsfc_g_kwh * p_kw / 3600.0 * dt
    nominal = {"T": torque_nm, "n": speed_rpm, "m0": 1000.0, "m1": 1000.0 - burnt, "dt": dt}
    w = {"T": w_t, "n": w_n, "m0": w_m, "m1": w_m, "dt": w_interval_s}
    return kline_mcclintock(BSFC_EXPR, nominal, w)


def table_8_1_corners() -> list[tuple[float, float, float]]:
    """The 8 combinations (torque, speed, bsfc) of Table 8.1's extremes."""
    return list(itertools.product(*TABLE_8_1.values()))


def _rounds_to(value: float, published: float, decimals: int = 2) -> bool:
    return abs(value - published) <= 0.5 * 10.0**-decimals + 1e-12


def _span(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "max": max(values)}


def table_7_2(
    instruments: RigInstruments | None = None, *, interval_s: float | None = None
) -> dict[str, dict]:
    """Table 7.2 (and the power figure of §7.5's text), recomputed two ways.

    Per entry: ``published``; ``thesis_arithmetic`` (the thesis's own inputs pushed through its
    printed formulas) and ``arithmetic_holds`` (it rounds to the published number);
    ``spec_based`` (independent, from the instrument specifications, as a ``{"min", "max"}``
    span over the corners of Table 8.1's ranges), ``spec_relative_pct`` and ``reproduced``
    (every spec-based value rounds to the published one); ``note`` says why not.
    """
    ins = instruments or default_instruments()
    dt = ins.fuel_scale.default_interval_s if interval_s is None else float(interval_s)
    w_t = torque_uncertainty_nm(ins)
    table = {
        "torque_nm": _torque_entry(ins, w_t),
        "power_kw": _power_entry(ins, w_t),
        "bsfc_g_kwh": _bsfc_entry(ins, dt),
    }
    for entry in table.values():
        entry["arithmetic_holds"] = _rounds_to(entry["thesis_arithmetic"], entry["published"])
        span = entry["spec_based"]
        entry["reproduced"] = _rounds_to(span["min"], entry["published"]) and _rounds_to(
            span["max"], entry["published"]
        )
    return table


def _torque_entry(ins: RigInstruments, w_t: float) -> dict:
    """Table 7.2's torque entry: ``w_t`` is the spec-based torque uncertainty with the DAQ."""
    w_t_tr = torque_uncertainty_nm(ins, include_daq=False)
    half_lsb_nm = ins.daq.lsb_v / 2 * ins.load_cell.nm_per_volt
    return {
        "published": PUBLISHED["torque_nm"],
        "in_table": True,
        "thesis_arithmetic": 50 * 1.356 * THESIS_W_V,
        "spec_based": {"min": w_t, "max": w_t},
        "spec_transducer_only": w_t_tr,
        "spec_relative_pct": _span([100 * w_t / t for t in TABLE_8_1["torque_nm"]]),
        "note": (
            f"§7.5 multiplies dT/dV = 50*1.356 Nm/V by w = 0.0025, the +-0.25 % FS accuracy "
            f"as a bare fraction, as if it were volts; 0.25 % of the 5 V span is "
            f"{ins.transducer.accuracy_v * 1e3:.1f} mV, i.e. +-{w_t_tr:.3f} Nm "
            f"(+-0.625 psi = 0.625 ft.lbf), {w_t:.3f} Nm with the DAQ. (The DAQ half-LSB "
            f"alone, {half_lsb_nm:.3f} Nm, would round to 0.17, but §7.5 does not use it.)"
        ),
    }


def _power_entry(ins: RigInstruments, w_t: float) -> dict:
    """The power figure of §7.5's text, over the corners of Table 8.1."""
    corners = table_8_1_corners()
    p = [power_uncertainty_kw(t, n, w_torque_nm=w_t, instruments=ins) for t, n, _ in corners]
    p_rel = [
        100 * w / (2 * math.pi * n * t / 60000) for w, (t, n, _) in zip(p, corners, strict=True)
    ]
    return {
        "published": PUBLISHED["power_kw"],
        "in_table": False,
        "thesis_arithmetic": math.hypot(PUBLISHED["torque_nm"], THESIS_W_N),
        "spec_based": _span(p),
        "spec_relative_pct": _span(p_rel),
        "note": (
            "stated in §7.5's text only. The thesis puts the absolute w_T = 0.17 Nm and "
            "w_n = 0.5 rpm into the relative form sqrt((w_T/T)^2 + (w_n/n)^2) without "
            "dividing by T and n, and calls the dimensionless result kW; the absolute "
            "uncertainty n*w_T/9549 grows with speed. Eq. 7.8's 9554.1401 is 30000/3.14 "
            f"(exact 60000/(2*pi) = {KW_DIVISOR_EXACT:.4f}, +0.05 %)."
        ),
    }


def _bsfc_entry(ins: RigInstruments, dt: float) -> dict:
    """Table 7.2's BSFC entry, two fuel-scale readings ``dt`` seconds apart."""
    corners = table_8_1_corners()
    b = [bsfc_uncertainty_g_kwh(t, n, s, interval_s=dt, instruments=ins) for t, n, s in corners]
    b_rel = [100 * w / s for w, (_, _, s) in zip(b, corners, strict=True)]
    return {
        "published": PUBLISHED["bsfc_g_kwh"],
        "in_table": True,
        "thesis_arithmetic": math.hypot(THESIS_W_M, PUBLISHED["power_kw"]),
        "spec_based": _span(b),
        "spec_relative_pct": _span(b_rel),
        "note": (
            "the thesis puts w_m = 0.1 g (a mass, not a rate) and w_P = 0.53 into the "
            "relative form sqrt((w_m/m_f)^2 + (w_P/P)^2) without dividing, and calls the "
            "result g/kWh. From the specs (two 0.1 g readings over a "
            f"{dt:g} s interval, an assumption: the thesis gives none) the relative BSFC "
            "uncertainty is dominated by the torque term."
        ),
    }


def uncertainty_report(
    instruments: RigInstruments | None = None, *, interval_s: float | None = None
) -> str:
    """A short table: published vs the thesis's arithmetic vs the instrument specifications."""
    ins = instruments or default_instruments()
    tab = table_7_2(ins, interval_s=interval_s)
    lines = [
        "Table 7.2 (thesis §7.5) recomputed; spec-based spans cover the corners of Table 8.1",
        f"{'quantity':<12}{'published':>10}{'thesis':>9}{'holds':>7}"
        f"{'from specs':>19}{'relative %':>14}{'reproduced':>12}",
    ]
    for name, e in tab.items():
        s, r = e["spec_based"], e["spec_relative_pct"]
        label = name if e["in_table"] else name + "*"
        lines.append(
            f"{label:<12}{e['published']:>10.2f}{e['thesis_arithmetic']:>9.4f}"
            f"{'yes' if e['arithmetic_holds'] else 'no':>7}"
            f"{s['min']:>9.3f} - {s['max']:<7.3f}{r['min']:>6.2f} - {r['max']:<5.2f}"
            f"{'yes' if e['reproduced'] else 'no':>12}"
        )
    lines.append("* not in Table 7.2 itself; stated in §7.5's text")
    lines.append(
        f"torque: transducer alone {tab['torque_nm']['spec_transducer_only']:.3f} Nm, with the "
        f"DAQ (half-LSB {ins.daq.lsb_v * 1e3:.2f} mV, 0.03 % FSR) as above; fuel interval "
        f"{ins.fuel_scale.default_interval_s if interval_s is None else interval_s:g} s (assumed)"
    )
    lines.append(
        "read as percentages instead, 0.17/0.53/0.54 are still below the spec-based relative "
        "uncertainties above"
    )
    offset = thesis_eq_7_7(ins.transducer.v_zero)
    lines.append(f"Eq. 7.7 as printed (no 0.5 V zero) reads {offset:.1f} Nm high at every load")
    for name, e in tab.items():
        if not e["reproduced"]:
            lines.append(f"- {name}: {e['note']}")
    return "\n".join(lines)
