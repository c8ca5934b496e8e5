"""Calibration of the MVEM's four free parameters to Table 8.1's output ranges.

The steady-state grid of §7.3 (SA {0, 5, 10} deg x throttle {50, 75, 100} % x 1500-3500 rpm
in 250 rpm steps) is evaluated noise-free with :func:`rig.mvem.steady_point`; the four corner
values of the grid (smallest and largest brake torque and BSFC) are fitted to Table 8.1
(T 40.7-92.8 Nm, BSFC 248.41-458.49 g/kWh) by ``scipy.optimize.least_squares`` (trust-region
reflective, because the parameters need physical bounds) on relative errors. The free
parameters are the throttle discharge coefficient ``cd`` (sets the part-throttle torque), the
peak indicated efficiency ``eta_i_max``, the spark-loss coefficient ``k_sa`` and the scale on
Heywood's friction fit ``friction_scale``; everything else is fixed by physics or by a stated
assumption (:mod:`rig.mvem`). Four targets, four unknowns: where the corners cannot all be met
(the torque maximum and BSFC minimum fall on the same operating point, which ties them), the
least-squares compromise is kept and its residuals are recorded.

Run ``python -m rig.calibration`` to refit and rewrite ``rig/mvem_calibration.json``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gepwb import thesis
from rig import mvem

#: the targets of the calibration: Table 8.1's torque and BSFC ranges (gepwb.thesis)
TABLE_8_1 = {"torque_min_nm": thesis.TABLE_8_1["torque_nm"][0],
             "torque_max_nm": thesis.TABLE_8_1["torque_nm"][1],
             "bsfc_min_g_per_kwh": thesis.TABLE_8_1["bsfc_g_per_kwh"][0],
             "bsfc_max_g_per_kwh": thesis.TABLE_8_1["bsfc_g_per_kwh"][1]}
FREE = ("cd", "eta_i_max", "k_sa", "friction_scale")
LOWER = (0.2, 0.30, 0.0, 0.5)
UPPER = (0.9, 0.42, 8e-4, 1.5)
SPARK_ADVANCES_DEG = (10.0, 5.0, 0.0)
THROTTLES_PCT = (50.0, 75.0, 100.0)
SPEEDS_RPM = tuple(float(n) for n in range(3500, 1499, -250))
THROTTLE_MAX_DEG = 80.0  # §7.2.3: 100 % = 80 deg (as rig.instruments.ThrottleServo)
W_PER_KW_RPM = 1000.0 * 30.0 / math.pi  # P[kW] = T[Nm] N[rpm] / 9549.3 (Eq. 7.8, exact)


def steady_grid(params: mvem.EngineParams) -> np.ndarray:
    """Rows (SA, throttle %, rpm, brake torque Nm, fuel g/h, air g/s, power kW, BSFC g/kWh)."""
    rows = []
    for sa in SPARK_ADVANCES_DEG:
        for tp in THROTTLES_PCT:
            for n in SPEEDS_RPM:
                sp = mvem.steady_point(tp / 100.0 * THROTTLE_MAX_DEG, n, sa, params)
                t = sp.brake_torque_nm
                power = t * n / W_PER_KW_RPM
                fuel = sp.fuel_kg_s * 3.6e6
                bsfc = fuel / power if power > 0 else math.inf
                rows.append((sa, tp, n, t, fuel, sp.air_kg_s * 1e3, power, bsfc))
    return np.array(rows)


def corner_values(grid: np.ndarray) -> dict[str, float]:
    return {"torque_min_nm": float(grid[:, 3].min()), "torque_max_nm": float(grid[:, 3].max()),
            "bsfc_min_g_per_kwh": float(grid[:, 7].min()),
            "bsfc_max_g_per_kwh": float(grid[:, 7].max())}


def _residuals(x: np.ndarray, base: mvem.EngineParams) -> np.ndarray:
    p = replace(base, **{k: float(v) for k, v in zip(FREE, x, strict=True)})
    got = corner_values(steady_grid(p))
    r = [got[k] / TABLE_8_1[k] - 1.0 for k in TABLE_8_1]
    return np.nan_to_num(np.array(r), nan=10.0, posinf=10.0)


def calibrate(base: mvem.EngineParams | None = None) -> dict[str, Any]:
    """Fit :data:`FREE` to :data:`TABLE_8_1`; returns the record stored in the JSON file."""
    from scipy.optimize import least_squares

    base = base or mvem.EngineParams()
    start = np.array([getattr(base, k) for k in FREE])  # the dataclass defaults
    sol = least_squares(_residuals, start, args=(base,), bounds=(LOWER, UPPER),
                        x_scale=np.array([0.1, 0.05, 1e-4, 0.2]), xtol=1e-12, ftol=1e-12)
    free = {k: float(f"{v:.6g}") for k, v in zip(FREE, sol.x, strict=True)}  # rounded: stable file
    achieved = corner_values(steady_grid(replace(base, **free)))
    return {
        "method": "scipy.optimize.least_squares (trf, bounded) on the relative errors of the "
                  "noise-free grid's corner values against Table 8.1",
        "free_parameters": free,
        "bounds": {k: [lo, hi] for k, lo, hi in zip(FREE, LOWER, UPPER, strict=True)},
        "targets_table_8_1": dict(TABLE_8_1),
        "achieved_noise_free": achieved,
        "relative_error": {k: achieved[k] / TABLE_8_1[k] - 1.0 for k in TABLE_8_1},
    }


def main() -> None:  # pragma: no cover - maintenance entry point
    from gepwb.data import write_json

    record = calibrate()
    path = Path(__file__).with_name(mvem.CALIBRATION_FILE)
    write_json(path, record)
    print(f"wrote {path}: {record['free_parameters']}")
    print(f"relative errors: {record['relative_error']}")


if __name__ == "__main__":  # pragma: no cover
    main()
