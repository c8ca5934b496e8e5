"""The steady-state chapter of the report (thesis §8.2.1-8.2.2) as document blocks."""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp

from gepwb.engine.pareto import formula_complexity
from gepwb.report import figures
from gepwb.report.doc import Bullets, Figure, Heading, Para, Table
from gepwb.report.equations import ann_equation, equation, lines_equation, rounded
from gepwb.report.trees import tree_figure
from gepwb.workflows.report_steady import SCORES, TARGETS, published

KIND_LABEL = {"GEP": "GEP (our defaults)", "GEP-thesis": "GEP (thesis configuration)",
              "ANN": "ANN"}


def _src(ctx: dict[str, Any], model: str, data: str = "steady") -> str:
    return (f"`{ctx['command']}` (seed {ctx['seed']}); {model} on `{ctx['names'][data]}`, "
            f"split `split_indices({ctx['n_rows']}, test_size={ctx['test_size']}, "
            f"seed={ctx['seed']})`")


def _call(kind: str, res: dict[str, Any]) -> str:
    shown = {**res["params"], **{k: v for k, v in res["model"].get_params().items()
                                 if k in ("hidden", "linker", "random_state")}}
    params = ", ".join(f"{k}={v!r}" for k, v in shown.items())
    name = "SteadyANN" if kind == "ANN" else "GEPRegressor"
    return f"`{name}({params})`"


def thesis_eq_8_1_expr() -> sp.Expr:
    SA, TP, n = sp.symbols("SA TP n")
    f = sp.Float
    with sp.evaluate(False):
        return (f(4.93) * (1 + sp.sin(2 * SA**2 * TP - f(40.85)))
                + f(8.48) * sp.sin(f(2.99) * n) + (2 * SA + f(8.48)) / sp.sin(f(8.48))
                + TP * sp.sin(sp.sin(TP + SA / n + f(1.057))))


def thesis_eq_8_2_expr() -> sp.Expr:
    SA, TP, n = sp.symbols("SA TP n")
    f = sp.Float
    with sp.evaluate(False):
        return ((sp.cos(TP + 2 * SA / n) * (f(9.9516) + sp.cos(f(-17.8228))))
                * (sp.cos(sp.cos(TP) - sp.log(sp.log(TP)) + f(3.62) * n) + f(4.7926))
                * (sp.cos(SA + f(0.6181) * sp.cos(n * SA + f(7.6941))) + f(7.6941)))


def ranges_table(ctx: dict[str, Any], rows: list[dict], bench: list[dict]) -> Table:
    names = ctx["names"]
    with_bench = "bench_steady" in names  # a report run without the bench-like records
    out = [[r["column"], r["thesis_min"], r["thesis_max"], r["min"], r["max"]]
           + ([b["min"], b["max"]] if with_bench else [])
           for r, b in zip(rows, bench, strict=True)]
    records = f"`{names['steady']}`" + (f" and `{names['bench_steady']}`" if with_bench else "")
    return Table("Table 8.1 — ranges of the inputs and outputs",
                 ["column", "thesis min", "thesis max", "ours min", "ours max"]
                 + (["bench-like min", "bench-like max"] if with_bench else []), out,
                 source=f"`{ctx['command']}` (seed {ctx['seed']}): column min/max of {records}",
                 key="table_8_1")


def ann_table(ctx: dict[str, Any], steady: dict) -> Table:
    rows = []
    for target, fits in steady.items():
        res = fits["ANN"]
        for split in ("train", "test"):
            pub = published("ANN", target, split)
            rows.append([TARGETS[target][0], split, res[split]["R"], res[split]["MSE"],
                         res[split]["MAPE"], pub.get("R"), pub.get("MSE"), pub.get("MAPE")])
    calls = "; ".join(_call("ANN", steady[t]["ANN"]) for t in steady)
    return Table("Table 8.2 — ANN (3-13-1 for T, 3-15-1 for BSFC, logsig, Levenberg-Marquardt)",
                 ["target", "set", "R", "MSE", "MAPE %", "thesis R", "thesis MSE*",
                  "thesis MAPE %"], rows, source=_src(ctx, calls), key="table_8_2")


def gep_ann_table(ctx: dict[str, Any], steady: dict) -> Table:
    rows = []
    for target, fits in steady.items():
        for split in ("train", "test"):
            for kind, res in fits.items():
                pub = published(kind, target, split)
                s = res[split]
                rows.append([TARGETS[target][0], split, KIND_LABEL[kind], *(s[k] for k in SCORES),
                             pub.get("R"), pub.get("MSE"), pub.get("MAE", pub.get("MAPE"))])
    calls = "; ".join(f"{KIND_LABEL[k]}: {_call(k, r)}"
                      for k, r in next(iter(steady.values())).items())
    return Table("Table 8.5 — GEP and ANN, train and test (our MAE is the plain mean absolute "
                 "error, our MAPE divides by the measurement)",
                 ["target", "set", "model", "R", "MSE", "MAE", "MAPE %", "thesis R",
                  "thesis MSE", "thesis MAE*"], rows, source=_src(ctx, calls), key="table_8_5")


def _envelope_text(env: dict[str, Any] | None) -> str:
    if env is None:
        return ""
    lo, hi = env["output_bounds"]
    bounds = "unbounded" if lo is None or hi is None else f"{lo:.4g} to {hi:.4g}"
    how = ("interval arithmetic (certified)" if env["verdict"] == "certified" else
           f"{env['n_samples']} sampled points ({env['verdict']})")
    return (f" Envelope over the training box (SA, TP, n): output {bounds} by {how}; "
            f"target band {env['target_band'][0]:.4g} to {env['target_band'][1]:.4g}.")


def _linking(model: Any) -> str:
    """How a fitted GEPRegressor's genes are linked, as the report says it."""
    if model.linker == "weighted":
        return "weighted sum (least-squares weights)"
    return model.best_.linker


def _gep_equation(kind: str, target: str, res: dict[str, Any], env: dict | None = None):
    model = res["model"]
    expr = model.sympy(exact=False)
    size = formula_complexity(model.best_)
    link = _linking(model) + ("; each weight is a node" if model.linker == "weighted" else "")
    note = (f"{size} nodes in {len(model.best_.genes)} genes and their linking "
            f"({link}); "
            f"test R {res['test']['R']:.5g}, test MAPE {res['test']['MAPE']:.4g} %. "
            "Protected operators (division by ~0 gives 1, ln|x|, sqrt|x|) are shown "
            "in plain form." + _envelope_text(env))
    return equation(f"{KIND_LABEL[kind]} — {TARGETS[target][0]} [{TARGETS[target][1]}]",
                    TARGETS[target][0], expr, note=note), size


def pareto_table(ctx: dict[str, Any], target: str, res: dict[str, Any]) -> Table | None:
    """The engine's Pareto front (complexity against loss) of a GEP fit, when it keeps one."""
    front = getattr(res["model"], "pareto_", None)
    if not front:
        return None
    from gepwb.export import to_sympy

    def text(f) -> str:
        return (f"`{rounded(to_sympy(f, exact=False), 4)}`" if hasattr(f, "genes")
                else str(f))

    rows = [[p["complexity"], p["train_loss"], p.get("validation_loss"),
             "yes" if p.get("chosen") else "", text(p["formula"])] for p in front]
    return Table(f"Pareto front of GEP (our defaults) — {TARGETS[target][0]}: complexity "
                 "against loss (the engine's archive; the chosen formula marked)",
                 ["complexity", "train loss", "validation loss", "chosen", "formula"], rows,
                 digits=4, source=_src(ctx, _call("GEP", res)),
                 key=f"pareto_{TARGETS[target][0].lower()}")


def formulas(ctx: dict[str, Any], steady: dict, envelopes: dict[str, Any]
             ) -> tuple[list[Any], dict[str, Any]]:
    blocks: list[Any] = [Heading(3, "The formulas")]
    sizes: dict[str, Any] = {}
    for target, fits in steady.items():
        sym, unit = TARGETS[target][:2]
        for kind in ("GEP", "GEP-thesis"):
            eq, size = _gep_equation(kind, target, fits[kind], envelopes.get(f"{kind}/{target}"))
            sizes[f"{kind}/{target}"] = size
            blocks.append(eq)
            front = pareto_table(ctx, target, fits[kind]) if kind == "GEP" else None
            if front is not None:
                blocks.append(front)
        ann = fits["ANN"]["model"]
        n_w = ann.W1_.size + ann.b1_.size + ann.W2_.size + 1
        sizes[f"ANN/{target}"] = n_w
        blocks.append(ann_equation(
            ann, ["SA", "TP", "n"], sym, f"ANN closed form (§8.2.1.3 layout) — {sym} [{unit}]",
            note=f"{n_w} weights; logsig(x) = 1/(1 + e^−x); the input and output scalings are "
                 "folded into the coefficients, so the formula takes raw SA (deg), TP (%) and "
                 "n (rpm)."))
    fig = pareto_figure(steady)
    if fig is not None:
        blocks.append(fig)
    blocks.append(lines_equation(
        "The thesis's printed GEP formulas, Eqs. 8.1 and 8.2 (evaluated on our data below; "
        "log read as ln)", [("T", thesis_eq_8_1_expr()), ("BSFC", thesis_eq_8_2_expr())],
        digits=None))
    return blocks, sizes


def thesis_on_our_data(ctx: dict[str, Any], tf: dict[str, Any]) -> Table:
    names = {"eq_8_1": "Eq. 8.1 (GEP, T)", "eq_8_2": "Eq. 8.2 (GEP, BSFC)",
             "ann_torque": "§8.2.1.3 ANN, T as printed (30·logsig)",
             "ann_bsfc_u12_0": "§8.2.1.3 ANN, BSFC with logsig(U12) = 0",
             "ann_bsfc_u12_1": "§8.2.1.3 ANN, BSFC with logsig(U12) = 1"}
    rows = [[names[k], v["n_finite"], v["min"], v["max"], v["R"], v["MSE"], v["MAPE"]]
            for k, v in tf.items()]
    return Table("The thesis's published formulas evaluated on our 81 rows",
                 ["formula", "finite rows", "min", "max", "R", "MSE", "MAPE %"], rows,
                 source=f"`{ctx['command']}`: `gepwb.workflows.compare.thesis_eq_8_1/8_2`, "
                        f"`baselines.ann_export.thesis_printed_torque/bsfc` on "
                        f"`{ctx['names']['steady']}` (no fitting, no seed)",
                 key="thesis_formulas")


def _envelope_rejected(model: Any) -> list[int]:
    """Complexities of the archived models the final choice passed over for their envelope
    (the engine says so in ``notes_``)."""
    import re

    return [int(m.group(1)) for n in getattr(model, "notes_", [])
            if (m := re.match(r"archived model of complexity (\d+) blows up", n))]


def pareto_figure(steady: dict) -> Figure | None:
    """Loss against complexity of each default GEP fit's archive, the chosen model circled."""
    fronts = [{"title": f"{KIND_LABEL['GEP']}: {TARGETS[t][0]}",
               "loss": fits["GEP"]["model"].get_params()["fitness"],
               "points": fits["GEP"]["model"].pareto_,
               "rejected": _envelope_rejected(fits["GEP"]["model"])}
              for t, fits in steady.items() if getattr(fits["GEP"]["model"], "pareto_", None)]
    if not fronts:
        return None
    gp = next(iter(steady.values()))["GEP"]["model"].get_params()
    return Figure("pareto", "Pareto front of each default GEP fit: the loss of the archive's "
                  f"non-dominated models ({gp['n_runs']} runs and {gp['compact_runs']} compact "
                  f"runs of {gp['compact_genes']} genes of head {gp['compact_head']}) "
                  "against their complexity, on the training rows the "
                  "runs evolved on and on the validation rows carved from them (never the test "
                  "rows); circled: the engine's final choice (select_final="
                  f"{gp['select_final']!r}, tolerance {gp['tolerance']:g}, envelope "
                  f"{gp['envelope']!r}; the rule is `gepwb.engine.guards.final_model`'s), the "
                  "formulas shown above; crossed, if any: models passed over because they blow "
                  "up inside the training box.", figures.pareto(fronts))


def steady_figures(ctx: dict[str, Any], steady: dict, y: dict[str, np.ndarray]) -> list[Figure]:
    tr, te = ctx["train_idx"], ctx["test_idx"]
    panels = [{"title": f"{KIND_LABEL[k]}: {TARGETS[t][0]}", "unit": TARGETS[t][1],
               "y": y[t], "pred": res["pred"], "train": tr, "test": te}
              for t, fits in steady.items() for k, res in fits.items()]
    figs = [Figure("parity", "Measured against predicted, train and test rows, for each model "
                   "and target (as the thesis's Figs. 8.2, 8.3 and 8.10).",
                   figures.parity(panels))]
    for split, idx, fig in (("train", tr, "8.4"), ("test", te, "8.5")):
        pe = [{"title": TARGETS[t][0], "y": y[t], "idx": idx,
               "preds": {KIND_LABEL[k]: r["pred"] for k, r in fits.items()}}
              for t, fits in steady.items()]
        figs.append(Figure(f"percentage_error_{split}",
                           f"Percentage error (predicted − measured)/measured of each {split} "
                           f"row (the thesis's Fig. {fig}).",
                           figures.percentage_error(pe, split)))
    for t, fig in zip(steady, ("8.8", "8.9"), strict=False):
        figs.append(Figure(f"tree_{TARGETS[t][0].lower()}",
                           f"Expression tree of our default GEP formula for {TARGETS[t][0]}, "
                           f"one sub-tree per gene (as the thesis's Fig. {fig}).",
                           tree_figure(steady[t]["GEP"]["model"].best_,
                                       f"GEP {TARGETS[t][0]} — linked by "
                                       f"{_linking(steady[t]['GEP']['model'])}")))
    return figs


def section(ctx: dict[str, Any], R: dict[str, Any]) -> list[Any]:
    steady = R["steady"]
    blocks: list[Any] = [
        Heading(2, "Steady state (thesis §8.2.1-8.2.2)"),
        Para(f"The {ctx['n_rows']} rows of `{ctx['names']['steady']}` (SA × TP × n grid of "
             f"§7.3) are split at random into {ctx['n_rows'] - ctx['test_size']} training and "
             f"{ctx['test_size']} test rows by the seed; every model sees the same split. The "
             "thesis configuration of GEP uses Table 8.4's settings (3000 generations, 30 "
             "chromosomes, 3 genes, head 8, its function set and rates); Table 8.4 names no "
             "selection, so it uses **roulette** (GeneXproTools' default), and + (T) or × "
             "(BSFC) as linking function, the forms of Eqs. 8.1 and 8.2."),
        ranges_table(ctx, R["ranges"], R["bench_ranges"]),
        ann_table(ctx, steady),
        gep_ann_table(ctx, steady),
        Para("* The thesis's ANN MSE values (0.0001-0.002) can only be on normalised data, and "
             "the MAE column of its NN rows repeats Table 8.2's MAPE; its GP MAE values have "
             "the size of a plain mean absolute error (1.57 Nm with MSE 3.57), although "
             "Eq. 8.5 defines a relative error."),
    ]
    eq_blocks, sizes = formulas(ctx, steady, R.get("envelopes", {}))
    R.setdefault("json_extra", {})["formula_sizes"] = sizes
    blocks += eq_blocks
    blocks.append(thesis_on_our_data(ctx, R["thesis_formulas"]))
    blocks.append(Bullets([
        "Eq. 8.1 and Eq. 8.2 as printed do not reproduce our data (R and MAPE above); the "
        "audit below shows why no smooth data could be reproduced by them between grid points.",
        "The ANN closed form as printed cannot exceed 30 Nm (30·logsig), and its BSFC form "
        "needs U12, which is not printed: both values of logsig(U12) are shown.",
    ]))
    blocks += steady_figures(ctx, steady, R["y_steady"])
    return blocks
