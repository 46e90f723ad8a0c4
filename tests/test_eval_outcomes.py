"""Evaluation metrics on hand-made ASCII suites whose outcomes are known exactly.

Map (3 x 7): two corridors separated by a wall row.  The greedy baseline provably
- solves case 0 in 5 steps (agent 0: 3 steps along row 0, agent 1: 5 along row 2; SOC 8),
- solves case 1 in 2 steps (2 + 1; SOC 3),
- never solves case 2 (head-on in the row-0 corridor): steps 1-2 approach, step 3 both claim
  (0, 3) and agent 0 (lower index) wins, from step 4 on they swap-bounce forever; bounces
  1 + 2 per later step.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tirl_phys.baselines import GreedyPolicy, RandomPolicy
from tirl_phys.evaluate import EvalOptions, Setting, Suite, evaluate, parse_solver
from tirl_phys.evaluate.episodes import policy_episodes
from tirl_phys.evaluate.report import case_stats
from tirl_phys.observation import Observation, observe
from tirl_phys.rules import NUM_ACTIONS
from tirl_phys.scenario import Scenario, parse_grid

GRID = parse_grid([".......", "#######", "......."])
L = 20  # step limit of these tests


def corridor_cases() -> list[Scenario]:
    return [
        Scenario(GRID, [[0, 0], [2, 0]], [[0, 3], [2, 5]], 1.0, "two-corridors"),
        Scenario(GRID, [[0, 0], [2, 6]], [[0, 2], [2, 5]], 1.0, "short"),
        Scenario(GRID, [[0, 0], [0, 6]], [[0, 6], [0, 0]], 1.0, "head-on"),
    ]


def corridor_suite() -> Suite:
    scs = corridor_cases()
    return Suite("corridors", (Setting((3, 7), 2, tuple(scs), (0, 1, 2)),))


HEAD_ON_BOUNCES = 1 + 2 * (L - 3)


@pytest.mark.parametrize("tie_break", ["first", "random"])
def test_greedy_outcomes_per_case(tie_break):
    pol = GreedyPolicy(tie_break)
    scs = corridor_cases()
    recs = policy_episodes(scs, [0, 1, 2], pol, L, seed=None if tie_break == "first" else 0,
                           deterministic=pol.deterministic)  # fmt: skip
    by = {r.case: r for r in recs}
    assert (by[0].success, by[0].steps, by[0].soc, by[0].bounces) == (True, 5, 8, 0)
    assert (by[1].success, by[1].steps, by[1].soc, by[1].bounces) == (True, 2, 3, 0)
    assert (by[2].success, by[2].steps, by[2].soc, by[2].bounces) == (False, L, None, HEAD_ON_BOUNCES)
    if pol.deterministic:  # stopped at the first repeated joint state: after step 4 equals after step 3
        assert (by[2].end, by[2].repeat_at, by[2].period) == ("repeat", 4, 1)
    else:
        assert by[2].end == "limit"
    # records arrive as cases finish: the repeat is caught at step 4, before case 0 ends at step 5
    assert [r.case for r in recs] == ([1, 2, 0] if pol.deterministic else [1, 0, 2])


def test_setting_metrics_exact():
    recs = policy_episodes(corridor_cases(), [0, 1, 2], GreedyPolicy("first"), L, deterministic=True)
    st = case_stats(recs)
    assert st["cases"] == 3
    assert st["success_rate"] == pytest.approx(0.6667)
    assert st["avg_steps_success"] == pytest.approx((5 + 2) / 2)
    assert st["avg_steps_all"] == pytest.approx(round((5 + 2 + L) / 3, 4))
    assert st["avg_soc_success"] == pytest.approx((8 + 3) / 2)
    assert st["bounces_per_case"] == pytest.approx(round(HEAD_ON_BOUNCES / 3, 4))
    assert st["ends"] == {"solved": 2, "repeat": 1}


def test_evaluate_report_on_tiny_suite(tmp_path):
    rep = evaluate(
        parse_solver("greedy"), corridor_suite(), tmp_path, EvalOptions(max_steps=L, seeds=2, progress=False)
    )
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["solver"] == "greedy" and on_disk["suite"] == "corridors"
    (row,) = rep["results"]
    assert (row["map_size"], row["agents"], row["cases"]) == ("3x7", 2, 3)
    # every seed gives the same outcomes here (each move is forced), so the std over seeds is 0
    assert row["success_rate"] == pytest.approx(0.6667) and row["success_rate_std"] == 0.0
    assert row["avg_steps_success"] == 3.5 and row["avg_steps_all"] == pytest.approx(round(27 / 3, 4))
    assert row["avg_soc_success"] == 5.5
    assert row["seeds"] == [0, 1] and [p["seed"] for p in row["per_seed"]] == [0, 1]
    # the deterministic companion run (first-move tie-breaking) stops the head-on case early
    (g,) = rep["greedy_results"]
    assert g["success_rate"] == pytest.approx(0.6667) and g["ends"] == {"solved": 2, "repeat": 1}
    assert "seeds" not in g
    assert len(rep["cases"]) == 3 * 2 + 3
    for f in ("report.md", "success.png", "steps.png", "cases.jsonl"):
        assert (tmp_path / f).stat().st_size > 0
    md = (tmp_path / "report.md").read_text()
    assert "| 3x7 | 2 | 3 | 0.667 ± 0.000 | 3.50 ± 0.00 |" in md


def test_already_solved_case_counts_zero_steps():
    sc = Scenario(GRID, [[0, 0], [2, 0]], [[0, 0], [2, 0]], 1.0, "at-goal")
    (rec,) = policy_episodes([sc], [0], GreedyPolicy("first"), L, deterministic=True)
    assert (rec.success, rec.steps, rec.soc) == (True, 0, 0)


def test_greedy_moves_only_closer_and_stays_on_goal():
    obs_field = observe(GRID, np.array([[0, 3], [2, 2]]), np.array([[0, 3], [2, 5]]))  # agent 0 on its goal
    obs = Observation(obs_field, np.zeros((2, NUM_ACTIONS), bool), np.array([[0, 3], [2, 2]]))
    rng = np.random.default_rng(0)
    for pol in (GreedyPolicy("first"), GreedyPolicy("random")):
        assert pol.act(obs, rng).tolist() == [0, 4]


def test_greedy_random_tie_break_uses_both_options():
    free = np.zeros((5, 5), dtype=bool)
    field = observe(free, np.array([[0, 0]]), np.array([[4, 4]]))  # down and right are both closer
    obs = Observation(np.repeat(field, 400, axis=0), np.zeros((400, NUM_ACTIONS), bool), np.zeros((400, 2), int))
    acts = GreedyPolicy("random").act(obs, np.random.default_rng(1))
    assert set(acts.tolist()) == {2, 4}
    assert 150 < (acts == 2).sum() < 250
    assert set(GreedyPolicy("first").act(obs).tolist()) == {2}


def test_baselines_need_an_rng_when_random():
    obs = Observation(np.zeros((1, 6, 9, 9), bool), np.zeros((1, 5), bool), np.zeros((1, 2), int))
    with pytest.raises(ValueError):
        GreedyPolicy("random").act(obs)
    with pytest.raises(ValueError):
        RandomPolicy().act(obs)
    with pytest.raises(ValueError):
        GreedyPolicy("sideways")
