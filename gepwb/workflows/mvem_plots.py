"""Floor 3: plots of a mean-value engine run (thesis Chapter 6 signals).

One figure per quantity group, as PNG bytes, so the caller writes them atomically:
manifold pressure, air flows (throttle and cylinder), fuel flows (metered and into the
cylinders, Eqs. 6.11-6.14), torque (engine brake torque and the dynamometer's absorbed
torque) and speed, each against time with the throttle on a twin axis.
"""

from __future__ import annotations

import io
from collections.abc import Mapping

import numpy as np

PANELS = {
    "manifold_pressure.png": ("Manifold pressure (Eq. 6.8)", "kPa", ["manifold_pressure_kpa"]),
    "air_flow.png": ("Air mass flow (Eqs. 6.4, 6.7)", "g/s",
                     ["throttle_air_g_per_s", "cylinder_air_g_per_s"]),
    "fuel_flow.png": ("Fuel mass flow (Eqs. 6.11-6.14)", "g/s",
                      ["fuel_metered_g_per_s", "fuel_cylinder_g_per_s"]),
    "torque.png": ("Torque (Eqs. 6.16-6.19)", "N m", ["engine_torque_nm", "torque_nm"]),
    "speed.png": ("Engine speed (Eq. 6.15)", "rpm", ["speed_rpm"]),
}


def mvem_figures(columns: list[str], values: np.ndarray) -> Mapping[str, bytes]:
    """``{file name: PNG bytes}`` for the run's table (columns as written in its CSV)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {c: values[:, i] for i, c in enumerate(columns)}
    t = col["time_s"]
    out: dict[str, bytes] = {}
    for name, (title, unit, keys) in PANELS.items():
        fig, ax = plt.subplots(figsize=(7, 3.2))
        for k in keys:
            if k in col:
                ax.plot(t, col[k], label=k)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(unit)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax2 = ax.twinx()
        ax2.plot(t, col["throttle_pct"], color="0.6", lw=0.8, ls="--", label="throttle_pct")
        ax2.set_ylabel("throttle (%)")
        lines = ax.get_legend_handles_labels()
        lines2 = ax2.get_legend_handles_labels()
        ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="best")
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        plt.close(fig)
        out[name] = buf.getvalue()
    return out
