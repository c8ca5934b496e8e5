"""Compact runs: extra runs on short chromosomes whose archives join the front.

Independent expectations: ``SeedSequence.spawn`` gives child k the same stream whatever the
number of children (so adding compact runs cannot change the main runs); a compact chromosome
of G genes of head h over binary functions expresses at most ``2 h + 1`` nodes a gene, so with
the weighted linker (weight and product nodes per gene, ``G - 1`` links) no compact model can
exceed ``G (2 h + 3) + G - 1`` nodes.
"""

from __future__ import annotations

import numpy as np
import pytest

from gepwb.cli.evolve import runs_text
from gepwb.data import DataError
from gepwb.engine.regressor import DEFAULTS, GEPRegressor


def _problem():
    rng = np.random.default_rng(3)
    X = rng.uniform(1, 4, (48, 2))
    y = X[:, 0] ** 2 + 3 * X[:, 1] + 0.5 * X[:, 0] * X[:, 1]
    return X, y


KW = dict(generations=30, population=20, n_runs=2, random_state=5,
          functions="+,-,*")


def test_compact_runs_leave_the_main_runs_unchanged_and_join_the_front():
    X, y = _problem()
    plain = GEPRegressor(compact_runs=0, **KW).fit(X, y)
    more = GEPRegressor(compact_runs=2, compact_genes=2, compact_head=2, **KW).fit(X, y)
    assert [r["compact"] for r in plain.runs_] == [False, False]
    assert [r["compact"] for r in more.runs_] == [False, False, True, True]
    assert more.runs_[:2] == plain.runs_  # the same seeds, so the same results
    assert more.n_evaluations_ > plain.n_evaluations_
    compact = [p for p in more.pareto_ if p["run"] >= 2]
    assert compact, "no compact model on the front"
    bound = 2 * (2 * 2 + 3) + 2 - 1  # G (2h + 1 + 2) + G - 1 with G = h = 2
    assert max(p["complexity"] for p in compact) <= bound
    # the front stays non-dominated after the merge
    front = sorted((p["complexity"], p["train_loss"]) for p in more.pareto_)
    losses = [f for _, f in front]
    assert all(a > b for a, b in zip(losses, losses[1:], strict=False))


def test_a_compact_model_can_be_the_final_one_with_its_own_genome():
    X, y = _problem()
    # a main run of one gene of head 1 cannot fit y; the compact run (3 genes of head 3) can
    m = GEPRegressor(compact_runs=1, compact_genes=3, compact_head=3,
                     **{**KW, "n_runs": 1, "genes": 1, "head": 1}).fit(X, y)
    chosen = [p for p in m.pareto_ if p["chosen"]][0]
    assert chosen["run"] == m.best_run_ == 1 and m.runs_[1]["compact"]
    assert (m.best_spec_.n_genes, m.best_spec_.head) == (3, 3)
    assert m.best_genes_.shape == (3, m.best_spec_.gene_length)
    np.testing.assert_array_equal(m.predict(X), chosen["formula"].evaluate(X))
    assert m.score(X, y) > 0.999


def test_checkpoints_get_one_file_per_compact_run(tmp_path):
    X, y = _problem()
    ck = tmp_path / "run.ckpt"
    kw = {**KW, "n_runs": 1}
    full = GEPRegressor(compact_runs=1, **kw).fit(X, y)
    GEPRegressor(compact_runs=1, checkpoint=str(ck), checkpoint_every=10, **kw).fit(X, y)
    assert ck.exists() and (tmp_path / "run.ckpt.compact0").exists()
    resumed = GEPRegressor(compact_runs=1, checkpoint=str(ck), checkpoint_every=10,
                           **kw).fit(X, y)
    assert resumed.best_ == full.best_ and resumed.runs_ == full.runs_


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_compact_runs_must_be_a_count(bad):
    X, y = _problem()
    with pytest.raises(DataError, match="compact_runs"):
        GEPRegressor(compact_runs=bad, **KW).fit(X, y)


def test_defaults_and_the_summary_line():
    assert DEFAULTS["compact_runs"] == GEPRegressor().compact_runs == 2
    runs = [{"loss": 0.1, "compact": False}, {"loss": 0.2, "compact": False},
            {"loss": 0.5, "compact": True}]
    text = runs_text(runs, 2)
    assert text.startswith("2 runs + 1 compact, final losses 0.1, 0.2 (compact 0.5)")
    assert text.endswith("is from compact run 2")
    assert runs_text([{"loss": 0.3}], 0) == "1 run, final losses 0.3"
