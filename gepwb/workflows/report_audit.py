"""Thesis audit of the replication report: each fault recomputed in the report run.

- §8.2.1.3's ANN closed form: output bounded by its leading 30 (T) while Table 8.1 spans
  40.7-92.8 Nm, and U12 missing from the BSFC form (evaluated in
  :func:`gepwb.workflows.report_steady.thesis_formulas`);
- Eqs. 8.1/8.2: sin(2.99 n), cos(3.62 n) and cos(n SA) have periods of a few rpm, so on the
  250 rpm test grid they alias (:func:`aliasing`);
- Table 8.6's A(q^-1) has a root outside the unit circle and the two-level PRBS cannot identify a
  polynomial nonlinearity (:mod:`gepwb.workflows.report_dynamic`);
- §7.5's unit slips (:func:`rig.uncertainty.table_7_2`);
- Eq. 3.27 against the SymPy Lagrange derivation (:func:`eq_3_27`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gepwb.workflows.compare import thesis_eq_8_1, thesis_eq_8_2
from rig import slider_crank as sc
from rig import slider_crank_symbolic as sym
from rig.uncertainty import table_7_2


def aliasing(sa: float = 10.0, tp: float = 100.0) -> dict[str, Any]:
    """Eqs. 8.1 and 8.2 along speed: every rpm from 1500 to 3500 against the 250 rpm grid."""
    n_fine = np.linspace(1500.0, 3500.0, 100_001)  # 0.02 rpm steps, ~105 per period
    n_grid = np.arange(1500.0, 3501.0, 250.0)
    n_zoom = np.linspace(1990.0, 2010.0, 2001)
    with np.errstate(all="ignore"):
        t_zoom = thesis_eq_8_1(sa, tp, n_zoom)
        t_fine, t_grid = thesis_eq_8_1(sa, tp, n_fine), thesis_eq_8_1(sa, tp, n_grid)
        b_fine, b_grid = thesis_eq_8_2(sa, tp, n_fine), thesis_eq_8_2(sa, tp, n_grid)
        t_2000 = float(thesis_eq_8_1(sa, tp, 2000.0))
        t_2001 = float(thesis_eq_8_1(sa, tp, 2001.0))
    periods = {"sin(2.99 n)": 2 * math.pi / 2.99, "cos(3.62 n)": 2 * math.pi / 3.62,
               f"cos(n SA), SA = {sa:g}": 2 * math.pi / sa if sa else math.inf}
    phase_step = {k: float((250.0 * 2 * math.pi / p) % (2 * math.pi)) for k, p in periods.items()}
    bins = t_fine[:-1].reshape(1000, 100)  # 2 rpm bins: the band the formula sweeps
    return {"sa": sa, "tp": tp, "periods_rpm": periods, "phase_step_per_250rpm": phase_step,
            "n_zoom": n_zoom, "t_zoom": t_zoom, "band_n": n_fine[:-1:100] + 1.0,
            "band_lo": bins.min(axis=1), "band_hi": bins.max(axis=1),
            "eq_8_1_at_2000": t_2000, "eq_8_1_at_2001": t_2001,
            "eq_8_1_max_slope_nm_per_rpm": 8.48 * 2.99,
            "eq_8_1_fine_range": [float(np.nanmin(t_fine)), float(np.nanmax(t_fine))],
            "eq_8_1_grid_range": [float(np.nanmin(t_grid)), float(np.nanmax(t_grid))],
            "eq_8_2_fine_range": [float(np.nanmin(b_fine)), float(np.nanmax(b_fine))],
            "eq_8_2_grid_range": [float(np.nanmin(b_grid)), float(np.nanmax(b_grid))],
            "n_grid": n_grid, "t_grid": t_grid, "b_grid": b_grid}


def unit_slips() -> dict[str, Any]:
    """Table 7.2 / §7.5 recomputed: the thesis's arithmetic against the specifications."""
    return table_7_2()


def eq_3_27(rpm: float = 2000.0, n_theta: int = 73) -> dict[str, Any]:
    """theta'' of the printed Eq. 3.27 against the SymPy-derived Lagrange equation (one
    cylinder, no force, no friction) over a crank revolution at ``rpm``, and the energy drift
    of a 0.5 s coast under each (the true equation conserves energy)."""
    import sympy as sp
    from scipy.integrate import solve_ivp


    p = sc.MechanismParams()
    pv = sym.param_values(p)
    printed = sym.lambdify_printed_eq_3_27()
    derived = sym.lambdify_acceleration((0,))
    omega = rpm * 2 * math.pi / 60
    theta = np.linspace(0.0, 2 * math.pi, n_theta)
    a_p = np.array([printed(t, omega, 0.0, pv) for t in theta], dtype=float)
    a_d = np.array([derived(t, omega, 0.0, 0.0, 0.0, [0.0], pv) for t in theta], dtype=float)
    th, om, missing = sym.missing_dc_terms()
    missing_zero = sp.simplify(missing) == 0

    def drift(f) -> float:
        sol = solve_ivp(lambda t, y: (y[1], f(y[0], y[1])), (0.0, 0.5), [0.0, 150.0],
                        method="DOP853", rtol=1e-10, atol=1e-10, t_eval=np.linspace(0, 0.5, 201))
        e = 0.5 * sc.generalised_inertia(sol.y[0], p) * sol.y[1] ** 2 \
            + sc.potential_energy(sol.y[0], p)
        return float(np.max(np.abs(e - e[0])) / abs(e[0]))

    return {"rpm": rpm, "max_abs_diff_rad_s2": float(np.max(np.abs(a_p - a_d))),
            "max_abs_derived_rad_s2": float(np.max(np.abs(a_d))),
            "missing_terms_zero": bool(missing_zero),
            "energy_drift_printed": drift(lambda t, w: printed(t, w, 0.0, pv)),
            "energy_drift_derived": drift(lambda t, w: derived(t, w, 0.0, 0.0, 0.0, [0.0], pv))}
