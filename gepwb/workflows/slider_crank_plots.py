"""Plots of a slider-crank run in the layout of thesis Figs. 3.3, 3.4 and 3.5."""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gepwb.data import atomic_write_bytes

FIGURES: dict[str, tuple[str, tuple[tuple[str, str], ...]]] = {
    "slider_crank_crank.png": (
        "Fig. 3.3: crank angle, angular velocity, angular acceleration",
        (
            ("theta_rad", "theta [rad]"),
            ("omega_rad_s", "omega [rad/s]"),
            ("alpha_rad_s2", "alpha [rad/s^2]"),
        ),
    ),
    "slider_crank_piston.png": (
        "Fig. 3.4: piston (slider) displacement, velocity, acceleration",
        (
            ("piston_x_m", "x_B [m]"),
            ("piston_v_m_s", "v_B [m/s]"),
            ("piston_a_m_s2", "a_B [m/s^2]"),
        ),
    ),
}


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return atomic_write_bytes(path, buf.getvalue())


def plot_slider_crank(
    data: Mapping[str, np.ndarray], folder: str | os.PathLike[str], *, subtitle: str = ""
) -> list[Path]:
    """Write the three PNGs (Figs. 3.3-3.5) into ``folder``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    t = np.asarray(data["time_s"])
    out = []
    for name, (title, panels) in FIGURES.items():
        fig, axes = plt.subplots(len(panels), 1, figsize=(7, 7.5), sharex=True)
        for ax, (col, label) in zip(axes, panels, strict=True):
            ax.plot(t, data[col], lw=0.8)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(f"{title}\n{subtitle}".strip(), fontsize=10)
        fig.tight_layout()
        out.append(_save(fig, folder / name))
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for col, label in (
        ("kinetic_j", "kinetic"),
        ("potential_j", "potential"),
        ("total_j", "total"),
    ):
        ax.plot(t, data[col], lw=0.9, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"Fig. 3.5: kinetic, potential and total energy\n{subtitle}".strip(), fontsize=10)
    fig.tight_layout()
    out.append(_save(fig, folder / "slider_crank_energy.png"))
    plt.close(fig)
    return out
