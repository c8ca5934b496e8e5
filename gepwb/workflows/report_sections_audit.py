"""The thesis audit, the honest-data comparison and the provenance of the report, as blocks.

Every number in the audit is computed in the report run (see
:mod:`gepwb.workflows.report_audit`); nothing is pasted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gepwb.report import figures
from gepwb.report.doc import Bullets, Figure, Heading, Para, Table
from gepwb.workflows.report_steady import PUBLISHED, TARGETS


def _fmt_roots(roots) -> str:
    return ", ".join(f"{abs(complex(z)):.4f}" for z in roots)


def _dynamic_items(R: dict[str, Any]) -> list[str]:
    tl, ph = R["two_level"], R["ham_published"]
    return [
        f"**Unstable Table 8.6 model.** |roots of A|: {_fmt_roots(ph['thesis']['roots'])} "
        f"(Eq. 8.14 sign) and {_fmt_roots(ph['flipped']['roots'])} (other sign); its free run "
        f"on our square-wave input diverges at sample {ph['thesis']['diverged_at']} "
        f"({ph['thesis']['diverged_at_s']:g} s) and {ph['flipped']['diverged_at']} "
        f"({ph['flipped']['diverged_at_s']:g} s). The published model cannot have produced "
        "Figs. 8.18/8.19.",
        f"**Two-level PRBS and a polynomial nonlinearity.** The PRBS record has "
        f"{tl['n_levels']} levels ({', '.join(f'{v:g}' for v in tl['levels'])}); on them "
        f"u² = {tl['u2_as_affine'][0]:.6g} + {tl['u2_as_affine'][1]:.6g}·u exactly (largest "
        f"residual {tl['max_abs_residual']:.1e}), so [1, u, u²] has rank {tl['rank_1_u_u2']} "
        f"and γ2 is unidentifiable; our order-2 fit says: “{R['ham_attempt']['message']}”. "
        "Table 8.6's γ2 = −0.0124 cannot come from such a record.",
    ]


def audit_section(ctx: dict[str, Any], R: dict[str, Any], *, dynamic: bool = True
                  ) -> list[Any]:
    """The thesis audit: the faults found in the thesis, Table 7.2 recomputed, the aliasing
    of Eq. 8.1 and the printed formulas against our rows."""
    notes = [f"{k}: {e['note']}" for k, e in R["unit_slips"].items() if not e["reproduced"]]
    return [Heading(2, "Thesis audit"),
            Para("Each fault below was verified in this run; the numbers are computed here."),
            Bullets(_audit_items(R, dynamic=dynamic)), _slips_table(ctx, R), Bullets(notes),
            _aliasing_figure(R["aliasing"]), _thesis_formulas_figure(R)]


def _audit_items(R: dict[str, Any], *, dynamic: bool) -> list[str]:
    """The audit's bullets: the ANN closed forms, aliasing, Eq. 3.27 (and, with ``dynamic``,
    the Table 8.6 model and the two-level PRBS)."""
    tf, al, eq = R["thesis_formulas"], R["aliasing"], R["eq_3_27"]
    rng = {r["column"]: r for r in R["ranges"]}["torque_nm"]
    periods = "; ".join(f"{k}: period {v:.3g} rpm, phase step {al['phase_step_per_250rpm'][k]:.3g}"
                        f" rad per 250 rpm" for k, v in al["periods_rpm"].items())
    items = [
        f"**ANN closed form, output scale (§8.2.1.3).** Printed as T = 30·logsig(W), so T < 30 Nm "
        f"for every input; on our 81 rows it gives {tf['ann_torque']['min']:.2f}-"
        f"{tf['ann_torque']['max']:.2f} Nm while the measured torque spans "
        f"{rng['min']:.1f}-{rng['max']:.1f} Nm (Table 8.1: 40.7-92.8). MAPE as printed: "
        f"{tf['ann_torque']['MAPE']:.1f} %.",
        f"**ANN closed form, missing U12.** The BSFC form sums 15 hidden units but prints 14 "
        f"U_j; evaluating it raises: “{R['u12_error']}”. Bracketing logsig(U12) by 0 and 1 "
        f"gives R {tf['ann_bsfc_u12_0']['R']:.3f} / {tf['ann_bsfc_u12_1']['R']:.3f} on our "
        "data: no value of the missing term rescues it.",
        f"**Aliasing in Eqs. 8.1/8.2.** {periods}. Eq. 8.1 at SA = {al['sa']:g}, TP = "
        f"{al['tp']:g}: {al['eq_8_1_at_2000']:.2f} Nm at 2000 rpm and "
        f"{al['eq_8_1_at_2001']:.2f} Nm at 2001 rpm (slope up to "
        f"{al['eq_8_1_max_slope_nm_per_rpm']:.1f} Nm/rpm); at 0.02 rpm steps it spans "
        f"{al['eq_8_1_fine_range'][0]:.1f}-{al['eq_8_1_fine_range'][1]:.1f} Nm, on the "
        f"250 rpm grid only {al['eq_8_1_grid_range'][0]:.1f}-{al['eq_8_1_grid_range'][1]:.1f}. "
        "A term whose period is a few rpm is seen on a 250 rpm grid only through its alias: "
        "it fits the grid and is no model of speed between the tests.",
        f"**Eq. 3.27 against the SymPy Lagrange derivation.** At {eq['rpm']:g} rpm the printed "
        f"equation's θ'' differs from the derived one by up to {eq['max_abs_diff_rad_s2']:.1f} "
        f"rad/s² (|θ''| up to {eq['max_abs_derived_rad_s2']:.0f}); the missing dc/dθ terms are "
        f"{'zero' if eq['missing_terms_zero'] else 'not zero'}. A 0.5 s free coast drifts in "
        f"energy by {eq['energy_drift_printed']:.2e} (relative) under Eq. 3.27 and "
        f"{eq['energy_drift_derived']:.1e} under the derived equation.",
    ]
    if dynamic:
        items[3:3] = _dynamic_items(R)
    return items


def _slips_table(ctx: dict[str, Any], R: dict[str, Any]) -> Table:
    """Table 7.2's uncertainties: published, the thesis's arithmetic, from the specs."""
    rows = []
    for name, e in R["unit_slips"].items():
        s, r = e["spec_based"], e["spec_relative_pct"]
        rows.append([name, e["published"], e["thesis_arithmetic"], e["arithmetic_holds"],
                     f"{s['min']:.3f}-{s['max']:.3f}", f"{r['min']:.2f}-{r['max']:.2f}",
                     e["reproduced"]])
    return Table("§7.5 / Table 7.2 — uncertainties: published, the thesis's own arithmetic, "
                 "and from the instrument specifications", ["quantity", "published",
                                                            "thesis arithmetic", "holds",
                                                            "from specs", "relative %",
                                                            "reproduced"], rows, digits=4,
                 source=f"`{ctx['command']}`: `rig.uncertainty.table_7_2()` (no seed)",
                 key="table_7_2")


def _aliasing_figure(al: dict[str, Any]) -> Figure:
    """Eq. 8.1 along speed: its few-rpm period and the 250 rpm grid's alias of it."""
    return Figure("aliasing", f"Eq. 8.1 (T) along speed at SA = {al['sa']:g}, TP = {al['tp']:g}: "
                  "it oscillates with a 2.1 rpm period (left); 250 rpm is close to a whole number "
                  "of periods, so the test grid sees only a slow alias of it (right, dots) while "
                  "the formula sweeps the whole band between any two test speeds.",
                  figures.aliasing(al))


def _thesis_formulas_figure(R: dict[str, Any]) -> Figure:
    """Parity of Eqs. 8.1, 8.2 and the §8.2.1.3 ANN, as printed, on our 81 rows."""
    y = R["y_steady"]
    idx = np.arange(y["torque_nm"].size)
    panels = [{"title": "Eq. 8.1 as printed", "unit": "Nm", "y": y["torque_nm"],
               "pred": R["thesis_preds"]["eq_8_1"], "train": idx, "train_label": "all 81 rows"},
              {"title": "Eq. 8.2 as printed", "unit": "g/kWh", "y": y["bsfc_g_per_kwh"],
               "pred": R["thesis_preds"]["eq_8_2"], "train": idx, "train_label": "all 81 rows"},
              {"title": "§8.2.1.3 ANN T as printed", "unit": "Nm", "y": y["torque_nm"],
               "pred": R["thesis_preds"]["ann_torque"], "train": idx,
               "train_label": "all 81 rows"}]
    return Figure("thesis_formulas", "The thesis's printed formulas against our measured rows.",
                  figures.parity(panels))


def honest_section(ctx: dict[str, Any], R: dict[str, Any], *, dynamic: bool = True
                   ) -> list[Any]:
    rows, groups, series = [], [], {"rig defaults": [], "bench-like": []}
    for target in TARGETS:
        for kind in ("ANN", "GEP"):
            pub = PUBLISHED.get((kind, target, "test"), {})
            vals = []
            for label, key in (("rig defaults", "steady"), ("bench-like", "bench_steady")):
                s = R[key][target][kind]["test"]
                rows.append([label, f"{kind} {TARGETS[target][0]}", "test", s["R"], s["MAPE"],
                             pub.get("R"), pub.get("MAPE")])
                vals.append(s["MAPE"])
            groups.append(f"{kind} {TARGETS[target][0]}")
            series["rig defaults"].append(vals[0])
            series["bench-like"].append(vals[1])
    for label, key in (("rig defaults", "default"), ("bench-like", "bench")):
        if not dynamic:
            break
        res = R["honest_dyn"][key]
        for mode in ("one_step", "free_run"):
            s = res["scores"]["validation"][mode]
            rows.append([label, "FFNN NARX 8-10-1 (sweep training)",
                         f"validation {mode.replace('_', '-')}", s["R"], s["MAPE"],
                         0.97317 if mode == "one_step" else None,
                         2.2111 if mode == "one_step" else None])
    names = ctx["names"]
    table = Table("Honest data — the same models on the rig's default records and on the "
                  "bench-like records", ["records", "model", "set", "R", "MAPE %",
                                         "thesis R", "thesis MAPE %"], rows,
                  source=f"`{ctx['command']}` (seed {ctx['seed']}); default records "
                         f"`{names['steady']}`, `{names.get('train', '-')}`; bench "
                         f"`{names['bench_steady']}`, `{names.get('bench_train', '-')}` "
                         "(made by `python -m rig.make_bench_datasets --seed 0 --out "
                         "datasets/bench`)", key="honest_data")
    fig = Figure("honest_data", "Test MAPE on the default and the bench-like records; dashed: "
                 "the thesis's ANN torque test MAPE (Table 8.2).",
                 figures.bars(groups, series, "test MAPE [%]", 1.74, "thesis ANN T, 1.74 %"))
    return [Heading(2, "Honest data"),
            Para("The rig's default records carry only the noise of an ideal instrument chain, "
                 "so the ANN's error there is far below the thesis's. The bench-like records "
                 "(`datasets/bench/`) add Chapter 7's instrument errors per reading, a zero "
                 "offset per session and a calibrated test-to-test repeatability (see "
                 "`datasets/README.md`); the factor columns stay the set points. Both are "
                 "shown; neither is the thesis's engine."), table, fig]


def provenance_section(ctx: dict[str, Any], prov: dict[str, Any]) -> list[Any]:
    rows = [[k, v] for k, v in prov["versions"].items()]
    data = [[name, path, sha] for name, (path, sha) in prov["data"].items()]
    return [Heading(2, "Provenance"),
            Para(f"Made by `{ctx['command']}` in {prov['seconds']:.0f} s "
                 f"({prov['jobs']} worker(s), {'quick' if prov['quick'] else 'default'} "
                 "budget). Every setting is in `report.json` under `budget`."),
            Table("Versions", ["package", "version"], rows, key="versions"),
            Table("Data files (SHA-256)", ["record", "file", "sha256"], data, key="data")]
