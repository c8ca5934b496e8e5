"""The report's figures, drawn with matplotlib and returned as inline SVG text.

Text is drawn as paths (no font is loaded by the page) and the SVG ids are salted so that the
same data give the same bytes. Every function takes plain arrays and returns a string.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Mapping, Sequence

import numpy as np

COLOURS = {"GEP": "tab:blue", "GEP (thesis configuration)": "tab:green", "ANN": "tab:orange",
           "measured": "k"}


def _figure(width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams.update({"svg.hashsalt": "gepwb-report", "svg.fonttype": "path",
                                "font.size": 9})
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100)


def to_svg(fig) -> str:
    """The figure as an ``<svg>`` element (no XML prolog, no date)."""
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    return text[text.index("<svg"):].strip()


def svg_ids(svg: str) -> list[str]:
    return re.findall(r'\sid="([^"]+)"', svg)


def parity(panels: Sequence[dict]) -> str:
    """Measured vs predicted, one panel per (model, target) with train and test points
    (thesis Figs. 8.2, 8.3 and 8.10). A panel: title, unit, y, pred, train, test index arrays."""
    n = len(panels)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig = _figure(3.6 * cols, 3.3 * rows)
    for k, p in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1)
        y, pred = np.asarray(p["y"]), np.asarray(p["pred"])
        ax.scatter(y[p["train"]], pred[p["train"]], s=12, c="tab:gray",
                   label=p.get("train_label", "train"))
        if len(p.get("test", [])):
            ax.scatter(y[p["test"]], pred[p["test"]], s=22, c="tab:red", marker="^",
                       label="test")
        lo, hi = float(min(y.min(), np.nanmin(pred))), float(max(y.max(), np.nanmax(pred)))
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax.set_title(p["title"], fontsize=9)
        ax.set_xlabel(f"measured [{p['unit']}]")
        ax.set_ylabel(f"predicted [{p['unit']}]")
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return to_svg(fig)


def percentage_error(panels: Sequence[dict], split: str) -> str:
    """Percentage error (pred - measured) / measured per sample of one split, each model a
    series (thesis Fig. 8.4 train, Fig. 8.5 test). A panel: title, y, preds {model: array},
    idx."""
    fig = _figure(5.2 * len(panels), 3.3)
    ax = None
    for k, p in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        idx = np.asarray(p["idx"])
        y = np.asarray(p["y"])[idx]
        for name, pred in p["preds"].items():
            err = 100 * (np.asarray(pred)[idx] - y) / y
            ax.plot(np.arange(1, idx.size + 1), err, marker="o", ms=3, lw=0.8, label=name,
                    color=COLOURS.get(name))
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(f"{p['title']} ({split} set)", fontsize=9)
        ax.set_xlabel(f"{split} sample")
        ax.set_ylabel("error [%]")
    if ax is not None:  # one legend above the panels: inside, it covered points
        fig.legend(*ax.get_legend_handles_labels(), loc="upper center", ncol=4, fontsize=7,
                   frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    return to_svg(fig)


def free_runs(t: np.ndarray, u: np.ndarray, y: np.ndarray, sims: Mapping[str, np.ndarray],
              *, u_label: str = "throttle [%]", y_label: str = "torque [Nm]",
              alt: Mapping[str, np.ndarray] | None = None,
              labels: Mapping[str, tuple[str, str]] | None = None) -> str:
    """Measured output with each model's free-run simulation, the input underneath; ``alt``:
    a second simulation per panel (dotted), ``labels[name]``: the two series' names."""
    n = len(sims)
    fig = _figure(10, 1.7 * n + 1.5)
    gs = fig.add_gridspec(n + 1, 1, height_ratios=[3] * n + [2], hspace=0.15)
    axes = []
    for k, (name, sim) in enumerate(sims.items()):
        ax = fig.add_subplot(gs[k], sharex=axes[0] if axes else None)
        ax.plot(t, y, color="k", lw=0.9, label="measured")
        first, second = (labels or {}).get(name, ("free run", "other"))
        ax.plot(t, sim, color="tab:red", lw=0.9, ls="--", label=f"{name}: {first}")
        if alt is not None and name in alt:
            ax.plot(t, alt[name], color="tab:blue", lw=0.9, ls=":", label=f"{name}: {second}")
            sim = np.concatenate([sim, alt[name]])
        if not np.all(np.isfinite(sim)):
            ax.text(0.01, 0.05, "diverged (NaN from the sample shown)", transform=ax.transAxes,
                    fontsize=8, color="tab:red")
        span = float(np.ptp(y)) or 1.0
        lo, hi = float(np.min(y)) - 0.5 * span, float(np.max(y)) + 0.5 * span
        if np.nanmin(sim, initial=lo) < lo or np.nanmax(sim, initial=hi) > hi:
            ax.set_ylim(lo, hi)  # a run far off the record: the axis stays on the record
            ax.text(0.99, 0.05, "clipped to the record's range", transform=ax.transAxes,
                    fontsize=7, ha="right", color="tab:gray")
        ax.set_ylabel(y_label)
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7)
        ax.tick_params(labelbottom=False)
        axes.append(ax)
    ax = fig.add_subplot(gs[n], sharex=axes[0] if axes else None)
    ax.step(t, u, where="post", color="tab:blue", lw=0.9)
    ax.set_ylabel(u_label)
    ax.set_xlabel("time [s]")
    fig.subplots_adjust(left=0.07, right=0.78, top=0.98, bottom=0.08)
    return to_svg(fig)


def roots_plot(roots: Mapping[str, np.ndarray]) -> str:
    """Roots of A(z) in the complex plane with the unit circle (stability of Table 8.6)."""
    fig = _figure(4.6, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), "k-", lw=0.7)
    for (name, z), m in zip(roots.items(), "osx^", strict=False):
        z = np.asarray(z)
        ax.scatter(z.real, z.imag, marker=m, s=40, label=name)
    ax.axhline(0, color="gray", lw=0.4)
    ax.axvline(0, color="gray", lw=0.4)
    ax.set_aspect("equal")
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return to_svg(fig)


def aliasing(al: Mapping[str, np.ndarray], ylabel: str = "torque [Nm]") -> str:
    """A published formula along speed: a 20 rpm zoom at 0.01 rpm steps, and the band it sweeps
    over 1500-3500 rpm against its values on the 250 rpm test grid."""
    fig = _figure(10, 3.2)
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(al["n_zoom"], al["t_zoom"], lw=0.8, color="tab:blue", label="Eq. 8.1")
    on_grid = np.isin(al["n_grid"], [2000.0])
    ax.plot(al["n_grid"][on_grid], al["t_grid"][on_grid], "o", color="tab:orange",
            label="test-grid point")
    ax.set_xlim(al["n_zoom"][0], al["n_zoom"][-1])
    ax.set_xlabel("engine speed n [rpm]")
    ax.set_ylabel(ylabel)
    ax.set_title("around 2000 rpm, every 0.01 rpm", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax = fig.add_subplot(1, 2, 2)
    ax.fill_between(al["band_n"], al["band_lo"], al["band_hi"], color="tab:blue", alpha=0.3,
                    lw=0, label="range within each 2 rpm")
    ax.plot(al["n_grid"], al["t_grid"], "o-", ms=4, color="tab:orange", lw=1.0,
            label="on the 250 rpm test grid")
    ax.set_xlabel("engine speed n [rpm]")
    ax.set_title("1500-3500 rpm", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return to_svg(fig)


def bars(groups: Sequence[str], series: Mapping[str, Sequence[float]], ylabel: str,
         reference: float | None = None, reference_label: str = "") -> str:
    """Grouped bars (e.g. test MAPE on the default and the bench records)."""
    fig = _figure(7, 3.2)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(groups))
    w = 0.8 / max(len(series), 1)
    for k, (name, vals) in enumerate(series.items()):
        ax.bar(x + (k - (len(series) - 1) / 2) * w, vals, w, label=name)
    if reference is not None:
        ax.axhline(reference, color="k", ls="--", lw=0.8, label=reference_label)
    ax.set_xticks(x, groups, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return to_svg(fig)


def _log_tick_label(v: float, _pos: int | None = None) -> str:
    """A log axis's tick label in plain digits, only where the value's leading digit is 1, 2
    or 5 (the other ticks stay, unlabelled)."""
    if not (v > 0 and math.isfinite(v)):
        return ""
    lead = v / 10.0 ** math.floor(math.log10(v) + 1e-9)
    return f"{v:g}" if any(abs(lead - d) < 1e-6 for d in (1.0, 2.0, 5.0)) else ""


def pareto(panels: Sequence[dict]) -> str:
    """Loss against complexity of a GEP run's archive (its non-dominated models), one panel per
    target: training loss (the front, a step line) and the validation loss of the same models
    on the carve-out, the chosen model circled, ``rejected`` complexities crossed. A panel:
    title, loss (its name), points [{complexity, train_loss, validation_loss, chosen}],
    optionally rejected [complexity, ...]."""
    fig = _figure(5.0 * len(panels), 3.4)
    for k, p in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        pts = sorted(p["points"], key=lambda q: q["complexity"])
        c = np.array([q["complexity"] for q in pts], dtype=float)
        tr = np.array([q["train_loss"] for q in pts], dtype=float)
        va = np.array([np.nan if q.get("validation_loss") is None else q["validation_loss"]
                       for q in pts], dtype=float)
        ax.step(c, tr, where="post", color="tab:blue", lw=0.9)
        ax.plot(c, tr, "o", ms=4, color="tab:blue", label="training loss (front)")
        if np.isfinite(va).any():
            ax.plot(c, va, "s", ms=4, mfc="none", color="tab:orange",
                    label="validation loss (carve-out)")
        bad = [q for q in pts if q["complexity"] in set(p.get("rejected", ()))]
        if bad:
            ax.plot([q["complexity"] for q in bad], [q["train_loss"] for q in bad], "x",
                    ms=9, mew=1.4, color="k", label="failed the envelope check")
        for q in pts:
            if q.get("chosen"):
                ys = [v for v in (q["train_loss"], q.get("validation_loss")) if v is not None]
                ax.plot([q["complexity"]] * len(ys), ys, "o", ms=11, mfc="none", mew=1.4,
                        color="tab:red", label=f"chosen (complexity {q['complexity']})")
        both = np.concatenate([tr, va])
        both = both[np.isfinite(both)]
        if both.size and both.min() > 0 and both.max() > 10 * both.min():
            from matplotlib.ticker import FuncFormatter

            ax.set_yscale("log")  # only over more than a decade, with plain tick labels
            plain = FuncFormatter(_log_tick_label)  # 1, 2 and 5 of each decade: no crowding
            ax.yaxis.set_major_formatter(plain)
            ax.yaxis.set_minor_formatter(plain)
        ax.set_xlabel("complexity [nodes]")
        ax.set_ylabel(f"loss ({p['loss'].upper()})")
        ax.set_title(p["title"], fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return to_svg(fig)


def partial_dependence_figure(panels: Sequence[dict], ylabel: str):
    """The matplotlib figure of :func:`partial_dependence` (for a PNG, say)."""
    n = len(panels)
    fig = _figure(3.4 * n, 3.0)
    styles = {0: ("tab:blue", "--"), 1: ("tab:purple", "-")}
    for k, p in enumerate(panels):
        ax = fig.add_subplot(1, n, k + 1)
        for j, (label, y) in enumerate(p["curves"].items()):
            colour, ls = styles.get(j, (None, "-"))
            ax.plot(p["x"], y, ls, color=colour, lw=1.6, label=label)
        ax.set_title(p["title"], fontsize=9)
        ax.set_xlabel(p.get("xlabel", ""))
        if k == 0:
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def partial_dependence(panels: Sequence[dict], ylabel: str) -> str:
    """Partial-dependence curves, one panel per feature, one curve per model (the report's
    shape section). A panel: title, xlabel, x (the grid), curves {label: mean prediction}."""
    return to_svg(partial_dependence_figure(panels, ylabel))
