"""The dynamics chapter of the report (thesis §8.2.3-8.2.5) as document blocks.

One-step-ahead (series-parallel, from measured past torque) and free-run simulation (parallel,
from the model's own past output) are separate columns everywhere; "validation" is the
square-wave record, never used in fitting.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp

from gepwb.engine.pareto import formula_complexity
from gepwb.report import figures
from gepwb.report.doc import Figure, Heading, Para, Table
from gepwb.report.equations import equation
from gepwb.thesis import TABLE_8_7, TABLE_8_8, TABLE_8_10, TABLE_8_13
from gepwb.workflows.compare import orders_text
from gepwb.workflows.report_dynamic import FOCUS_KINDS, LABELS, focus_label, thesis_r


def _src(ctx: dict[str, Any], what: str) -> str:
    return (f"`{ctx['command']}` (seed {ctx['seed']}); {what} on `{ctx['names']['train']}`, "
            f"scored on it and on `{ctx['names']['validation']}`")


def _g(row: dict, key: str) -> Any:
    return row.get(key) if row.get("status", "ok") == "ok" else None


def hammerstein_table(ctx: dict[str, Any], R: dict[str, Any]) -> Table:
    pub, ours = R["ham_published"], R["dyn"]["hammerstein"]["model"]
    t = pub["table"]
    rows = []
    for sign, label in (("thesis", "thesis Table 8.6, Eq. 8.14 sign (A = 1 + Σ a_i q^-i)"),
                        ("flipped", "thesis Table 8.6, other sign (A = 1 − Σ a_i q^-i)")):
        p = pub[sign]
        div = (f"diverges at sample {p['diverged_at']} ({p['diverged_at_s']:g} s)"
               if p["diverged_at"] is not None else "stays bounded")
        rows.append([label, *t["a"], *t["b"], t["gamma_2"], p["max_abs_root"],
                     "stable" if p["stable"] else "UNSTABLE", div])
    a = list(ours.a_) + [None] * (4 - len(ours.a_))
    b = list(ours.b_) + [None] * (4 - len(ours.b_))
    v = R["dyn"]["hammerstein"]["scores"]["validation"]["free_run"]
    rows.append([f"ours, order {ours.order} (order 2 not identifiable, see audit)", *a[:4],
                 *b[:4], None, float(np.max(np.abs(ours.roots_))),
                 "stable" if ours.stable_ else "UNSTABLE",
                 "diverged" if v["diverged"] else f"bounded, MSE {v['MSE']:.4g}"])
    return Table("Table 8.6 — Hammerstein parameters (n = 2, na = 4, b0..b3) and our stability "
                 "verdict", ["model", "a1", "a2", "a3", "a4", "b0", "b1", "b2", "b3", "γ2",
                             "max |root of A|", "verdict", "free run on our square wave"],
                 rows, digits=4, source=_src(ctx, "`HammersteinModel(order=1, na=4, nb=4, "
                                                  "nk=0)`; published model from "
                                                  "`from_published_table_8_6(sign)`"),
                 key="table_8_6")


def table_8_7(ctx: dict[str, Any], rows: list[dict]) -> Table:
    out = [[r["na"], TABLE_8_7[r["na"] - 1] if r["na"] <= 7 else None,
            _g(r, "train_one_step_MSE"), _g(r, "train_free_run_MSE"),
            _g(r, "validation_one_step_MSE"), _g(r, "validation_free_run_MSE"), _g(r, "stable")]
           for r in rows]
    return Table("Table 8.7 — Hammerstein MSE by linear order na = nb = m (our polynomial "
                 "order 1: order 2 is not identifiable from a two-level PRBS)",
                 ["m", "thesis MSE", "train one-step MSE", "train free-run MSE",
                  "validation one-step MSE", "validation free-run MSE", "stable"], out,
                 source=_src(ctx, "`HammersteinModel.sweep(grid=[{na: m, nb: m}], order=1)`"),
                 key="table_8_7")


def table_8_8(ctx: dict[str, Any], rows: list[dict]) -> Table:
    out = []
    for r in rows:
        pub = TABLE_8_8.get(r["order"], {})
        gam = ", ".join(f"{g:g}" for g in pub.get("gamma", [])) or None
        status = ("fitted" if r["status"] == "ok" else "not identifiable" if "levels" in
                  r["message"] else "not fitted: " + r["message"])
        out.append([r["order"], pub.get("MSE"), gam, status, _g(r, "train_one_step_MSE"),
                    _g(r, "validation_free_run_MSE")])
    return Table("Table 8.8 — Hammerstein MSE by polynomial order (na = 4)",
                 ["order", "thesis MSE", "thesis γ2, γ3, γ4", "ours", "train one-step MSE",
                  "validation free-run MSE"], out,
                 source=_src(ctx, "`HammersteinModel.sweep(grid=[{order: k}], na=4, nb=4, "
                                  "nk=0)`"), key="table_8_8")


def table_8_10(ctx: dict[str, Any], rows: list[dict], params: dict) -> Table:
    out = [[f"{k + 1} (na={r['na']}, nb={r['nb']})",
            TABLE_8_10[k] if k < 7 else None, _g(r, "train_one_step_MSE"),
            _g(r, "train_free_run_MSE"), _g(r, "validation_one_step_MSE"),
            _g(r, "validation_free_run_MSE")] for k, r in enumerate(rows)]
    kw = ", ".join(f"{k}={v!r}" for k, v in params.items())
    return Table("Table 8.10 — NARX sigmoidnet MSE by model order",
                 ["order", "thesis MSE", "train one-step MSE", "train free-run MSE",
                  "validation one-step MSE", "validation free-run MSE"], out,
                 source=_src(ctx, f"`SigmoidNARX.sweep(grid=[...], {kw})`"), key="table_8_10")


def neural_sweep(ctx: dict[str, Any], kind: str, rows: list[dict], params: dict) -> Table:
    num = "8.11" if kind == "ffnn" else "8.12"
    out = [[f"nu = ny = {r['na']}, hn = {r['hidden']}", thesis_r(kind, r["na"], r["hidden"]),
            _g(r, "train_one_step_R"), _g(r, "validation_one_step_R"),
            _g(r, "validation_free_run_R"), _g(r, "validation_free_run_MAPE")] for r in rows]
    kw = ", ".join(f"{k}={v!r}" for k, v in params.items())
    cls = "FFNNNARX" if kind == "ffnn" else "ElmanNARX"
    return Table(f"Table {num} — {LABELS[kind]}: R by structure (sweep training, lighter than "
                 "the chosen model's below)",
                 ["structure", "thesis R", "train one-step R", "validation one-step R",
                  "validation free-run R", "validation free-run MAPE %"], out,
                 source=_src(ctx, f"`{cls}.sweep(grid=[...], {kw})`"),
                 key=f"table_{num.replace('.', '_')}")


SHORT = {"hammerstein": "Hammerstein", "narx": "NARX sigmoidnet", "ffnn": "FFNN",
         "rbf": "RBF", "elman": "Elman", "gep": "GEP NARX"}
ORDER = ("ffnn", "rbf", "elman", "hammerstein", "narx", "gep")


def table_8_13(ctx: dict[str, Any], dyn: dict[str, dict]) -> Table:
    rows = []
    for kind, res in sorted(dyn.items(), key=lambda kv: ORDER.index(kv[0])):
        for split, pub_split in (("train", "train"), ("validation", "test")):
            pub = TABLE_8_13.get((kind, pub_split), {})
            for mode in ("one_step", "free_run"):
                s = res["scores"][split][mode]
                rows.append([LABELS[kind], split, mode.replace("_", "-"), s["R"], s["MSE"],
                             s["MAPE"], pub.get("R") if mode == "one_step" else None,
                             pub.get("MSE") if mode == "one_step" else None,
                             pub.get("MAPE") if mode == "one_step" else None])
    return Table("Table 8.13 — the chosen models, train (PRBS) and validation (square wave), "
                 "one-step-ahead and free-run kept apart",
                 ["model", "set", "mode", "R", "MSE", "MAPE %", "thesis R", "thesis MSE*",
                  "thesis MAPE %"], rows,
                 source=_src(ctx, "each model of the settings table below"), key="table_8_13")


def _fits(R: dict[str, Any]) -> list[tuple[str, dict[str, Any], bool]]:
    """(kind, result, chosen) of every dynamic fit in the thesis's order, the chosen model
    (Table 8.13) of each kind first and its fit with the other focus after it."""
    out = []
    for kind in ORDER:
        if kind in R["dyn"]:
            out.append((kind, R["dyn"][kind], True))
        if kind in R.get("dyn_focus", {}):
            out.append((kind, R["dyn_focus"][kind], False))
    return out


def focus_table(ctx: dict[str, Any], R: dict[str, Any]) -> Table:
    """Issue 12's side by side: each model fitted on the free-run error (simulation focus, our
    default) and on the one-step error (prediction focus, the thesis's fit), both scored
    one-step and free run on both records."""
    rows = []
    for kind, res, chosen in _fits(R):
        v, t = res["scores"]["validation"], res["scores"]["train"]
        focus = focus_label(kind, res)
        # the thesis's figure beside its own kind of fit: one-step (prediction focus)
        pub = TABLE_8_13.get((kind, "test"), {}) if focus != "simulation" else {}
        rows.append([SHORT[kind] + (" *" if chosen else ""), focus,
                     orders_text(res["model"]).replace(" ", "\u00a0"), res["fit_seconds"],
                     t["one_step"]["R"], t["free_run"]["R"], v["one_step"]["R"],
                     v["free_run"]["R"], v["free_run"]["MSE"], v["free_run"]["MAPE"],
                     pub.get("R")])
    return Table("Both focuses side by side — each model fitted on the free-run error "
                 "(simulation focus, our default) and on the one-step error (prediction focus, "
                 "the thesis's fit), each scored one-step and in free run; * the model of "
                 "Table 8.13",
                 ["model", "fitted on (focus)", "orders", "fit s", "train one-step R",
                  "train free-run R", "validation one-step R", "validation free-run R",
                  "validation free-run MSE", "validation free-run MAPE %",
                  "thesis test R (one-step)"], rows,
                 source=_src(ctx, "each model of the settings table below, with "
                                  "`focus='simulation'` and `focus='prediction'` where it has "
                                  "that parameter (RBF and Elman have one fit)"),
                 key="dynamic_focus")


def settings_table(ctx: dict[str, Any], R: dict[str, Any]) -> Table:
    rows = []
    for kind, res, chosen in _fits(R):
        m = res["model"]
        params = {k: v for k, v in m.get_params().items()
                  if not callable(v) and k not in ("progress", "on_generation", "checkpoint")}
        shown = ", ".join(f"{k}={v}" for k, v in sorted(params.items()) if v is not None)
        label = LABELS[kind] + ("" if chosen else f", {focus_label(kind, res)} focus")
        rows.append([label, type(m).__name__, res["max_lag"], res["fit_seconds"], shown])
    return Table("Every dynamic model's order and settings", ["model", "class", "max lag",
                                                              "fit seconds", "parameters"],
                 rows, digits=3, source=_src(ctx, "`get_params()` of each fitted model"),
                 key="dynamic_settings")


def gep_difference_equation(res: dict[str, Any]):
    m = res["model"]
    expr = m.sympy(exact=False)
    subs = {}
    for s in expr.free_symbols:
        name = str(s)
        for stem in ("y", "u"):
            if name.startswith(f"{stem}_lag"):
                subs[s] = sp.Symbol(f"{stem}(t-{name.split('lag')[1]})")
    v = res["scores"]["validation"]
    fr = v["free_run"]["R"]

    size = formula_complexity(m.formula_)
    return equation("The dynamic GEP difference equation (GEP NARX)", "y(t)", expr.xreplace(subs),
                    note=f"{size} nodes in {len(m.formula_.genes)} genes and their linking, "
                         f"fitted with focus "
                         f"{m.focus!r}; u = throttle [%], y = torque [Nm]; validation one-step R "
                         f"{v['one_step']['R']:.5g}, free-run R "
                         f"{'diverged' if fr is None else format(fr, '.5g')}.")


def dynamic_figures(R: dict[str, Any]) -> list[Figure]:
    rec, dyn = R["records"], R["dyn"]
    t, u, y = rec["t_validation"], rec["u_validation"], rec["y_validation"]
    out = []
    groups = (("free_run_models", ["hammerstein", "narx", "gep"],
               "Hammerstein, NARX sigmoidnet and GEP NARX"),
              ("free_run_neural", ["ffnn", "rbf", "elman"], "FFNN, RBF and Elman networks"))
    for name, kinds, what in groups:
        sims = {SHORT[k]: dyn[k]["validation_free_run"] for k in kinds if k in dyn}
        out.append(Figure(name, f"Free-run simulation on the square-wave validation record: "
                                f"{what} (dashed) against the measured torque, the throttle "
                                "input underneath (as the thesis's Figs. 8.19, 8.27, 8.33).",
                          figures.free_runs(t, u, y, sims)))
    both = {SHORT[k]: {focus_label(k, r): r["validation_free_run"]
                       for r in (dyn[k], R["dyn_focus"][k])}
            for k in FOCUS_KINDS if k in R.get("dyn_focus", {}) and k in dyn}
    if both:
        sims = {name: fits["simulation"] for name, fits in both.items()}
        alt = {name: fits["prediction"] for name, fits in both.items()}
        labels = dict.fromkeys(both, ("simulation focus", "prediction focus"))
        out.append(Figure("free_run_focus", "Free-run simulation on the square-wave validation "
                          "record of each model fitted both ways: on the free-run error "
                          "(simulation focus) and on the one-step error (prediction focus, "
                          "the thesis's fit), the throttle input underneath.",
                          figures.free_runs(t, u, y, sims, alt=alt, labels=labels)))
    pub = R["ham_published"]
    roots = {"Table 8.6, Eq. 8.14 sign": pub["thesis"]["roots"],
             "Table 8.6, other sign": pub["flipped"]["roots"],
             "ours (order 1)": dyn["hammerstein"]["model"].roots_}
    out.append(Figure("hammerstein_roots", "Roots of A(z) with the unit circle: the published "
                      "Table 8.6 model has a real root outside it under either sign reading.",
                      figures.roots_plot(roots)))
    return out


def section(ctx: dict[str, Any], R: dict[str, Any]) -> list[Any]:
    b = ctx["budget"]
    rec = R["records"]
    blocks: list[Any] = [
        Heading(2, "Dynamics (thesis §8.2.3-8.2.5)"),
        Para(f"Throttle → torque. Training: `{ctx['names']['train']}` "
             f"({rec['u_train'].size} samples, input levels "
             f"{', '.join(f'{v:g}' for v in np.unique(rec['u_train'])[:6])}); validation: "
             f"`{ctx['names']['validation']}` ({rec['u_validation'].size} samples). "
             "**One-step** = one-step-ahead prediction from the measured past torque; "
             "**free-run** = simulation from the model's own past output. The thesis's "
             "'test' figures are put beside our validation rows; its MSE values in Table 8.13 "
             "are on normalised data (they cannot be compared with ours in Nm²)."),
        hammerstein_table(ctx, R),
        table_8_7(ctx, R["sweeps"]["hammerstein_linear"]),
        table_8_8(ctx, R["sweeps"]["hammerstein_poly"]),
        table_8_10(ctx, R["sweeps"]["narx"], b.narx_sweep),
        neural_sweep(ctx, "ffnn", R["sweeps"]["ffnn"], b.ffnn_sweep),
        neural_sweep(ctx, "elman", R["sweeps"]["elman"], b.elman_sweep),
        table_8_13(ctx, R["dyn"]),
        focus_table(ctx, R),
        settings_table(ctx, R),
        gep_difference_equation(R["dyn"]["gep"]),
    ]
    return blocks + dynamic_figures(R)
