"""How much work the replication report does: the default budget and ``--quick``.

Every model setting the report uses is here, so the report can print it beside its table
and ``report.json`` can record it. The thesis configuration of GEP follows Table 8.4 at the
low end of its ranges (3000 generations, 30 chromosomes, 3 genes, head 8); the table names no
selection, so roulette (GeneXproTools' default) is used; the linking function is + for torque
and x for BSFC, the forms of Eqs. 8.1 and 8.2.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from gepwb.thesis import THESIS_FUNCTIONS, THESIS_RATES


@dataclass(frozen=True)
class Budget:
    """Model settings and record lengths of one report run."""

    quick: bool = False
    gep: dict[str, Any] = field(default_factory=lambda: {
        "generations": 2000, "n_runs": 4, "population": 50,
        "functions": "+,-,*,/,sqrt,exp,ln,sq"})
    gep_thesis: dict[str, Any] = field(default_factory=lambda: {
        "generations": 3000, "population": 30, "genes": 3, "head": 8, "n_runs": 1,
        "compact_runs": 0,  # the thesis's settings: one run, no compact runs
        "functions": THESIS_FUNCTIONS, "selection": "roulette", **THESIS_RATES})
    ann: dict[str, Any] = field(default_factory=dict)
    #: dynamic models at the thesis's chosen structures (Table 8.13 and the rows beside it)
    hammerstein: dict[str, Any] = field(default_factory=lambda: {
        "order": 1, "na": 4, "nb": 4, "nk": 0})
    narx: dict[str, Any] = field(default_factory=lambda: {"na": 5, "nb": 4, "nk": 1})
    ffnn: dict[str, Any] = field(default_factory=lambda: {"na": 4, "nb": 4, "hidden": 10})
    rbf: dict[str, Any] = field(default_factory=lambda: {"na": 4, "nb": 4, "hidden": 10})
    elman: dict[str, Any] = field(default_factory=lambda: {"na": 4, "nb": 4, "hidden": 10})
    gep_narx: dict[str, Any] = field(default_factory=lambda: {
        "na": 3, "nb": 3, "nk": 1, "generations": 1000})
    #: the order sweeps (Tables 8.10-8.12) use a lighter training than the chosen models
    narx_sweep: dict[str, Any] = field(default_factory=lambda: {"n_restarts": 1,
                                                                  "max_nfev": 100})
    ffnn_sweep: dict[str, Any] = field(default_factory=lambda: {
        "n_restarts": 1, "max_nfev": 200, "focus": "prediction"})
    elman_sweep: dict[str, Any] = field(default_factory=lambda: {"max_iter": 20})
    #: None: the thesis's grids; otherwise a list of overrides
    narx_grid: list[dict[str, int]] | None = None
    neural_grid: list[dict[str, int]] | None = None
    #: first samples of each dynamic record used (None: all)
    samples: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


DEFAULT = Budget()

QUICK = replace(
    DEFAULT, quick=True,
    gep={**DEFAULT.gep, "generations": 40, "n_runs": 1},
    gep_thesis={**DEFAULT.gep_thesis, "generations": 60},
    ann={"n_restarts": 1, "max_nfev": 150},
    narx={**DEFAULT.narx, "n_restarts": 1, "max_nfev": 20},
    ffnn={**DEFAULT.ffnn, "n_restarts": 1, "max_nfev": 20, "focus": "prediction"},
    elman={**DEFAULT.elman, "max_iter": 5},
    gep_narx={**DEFAULT.gep_narx, "generations": 20, "n_runs": 1},
    narx_sweep={"n_restarts": 1, "max_nfev": 10},
    ffnn_sweep={"n_restarts": 1, "max_nfev": 10, "focus": "prediction"},
    elman_sweep={"max_iter": 3},
    narx_grid=[{"na": 1, "nb": 1}, {"na": 2, "nb": 1}],
    neural_grid=[{"na": 2, "nb": 2, "hidden": 7}, {"na": 4, "nb": 4, "hidden": 10}],
    samples=600,
)
