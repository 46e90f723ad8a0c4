"""Issue 18 point 5: the own-memory decoding rule (no step into a cell visited in the last K steps while another
move is free)."""

from __future__ import annotations

import numpy as np
import pytest

from tirl_phys.errors import InputError
from tirl_phys.grid import BatchGridEnv
from tirl_phys.policy.action_selection import ActionSelection, select_actions
from tirl_phys.policy.memory_rule import OwnMemoryRule, ruled_out
from tirl_phys.rules import MOVES
from tirl_phys.scenario import Scenario, parse_grid

REVERSE = np.array([0, 2, 1, 4, 3])  # stay, up<->down, left<->right


class BackAndForth:
    """A stub learned policy whose best action undoes its last move (it oscillates between two cells)."""

    border = "wall"
    name = "back_and_forth"

    def __init__(self, selection: ActionSelection | None = None) -> None:
        self.selection = selection or ActionSelection("greedy")

    def q_values(self, obs):
        prev = np.argmax(np.asarray(obs.prev_action), axis=-1)  # [B]
        q = np.zeros((len(prev), 5))
        q[:, 4] = 1.0  # first step (prev = stay): right
        moved = prev > 0
        q[moved] = 0.0
        q[np.flatnonzero(moved), REVERSE[prev[moved]]] = 2.0  # then back where it came from
        q[:, 0] -= 1.0  # never prefers to stay
        return q


def test_ruled_out_removes_a_recent_cell_only_while_another_move_is_free():
    pos = np.array([[1, 1], [1, 1]])
    hist = np.array([[[1, 2], [-1, -1]], [[1, 2], [-1, -1]]])  # both came from the right
    open_map = np.zeros((3, 3), dtype=bool)
    near = np.zeros((2, 4), dtype=bool)
    near[1, :3] = True  # robot 1 has robots above, below and to its left: the way back is its only move
    got = ruled_out(pos, hist, near, open_map)
    assert got[0].tolist() == [False, False, False, False, True]  # right (back) is ruled out
    assert not got[1].any()  # no other free move: nothing ruled out
    walls = np.ones((2, 3, 3), dtype=bool)
    walls[:, 1, :] = False  # a corridor: left and right only
    got = ruled_out(pos, hist, np.zeros((2, 4), bool), walls, np.array([0, 1]))
    assert got[:, 4].all() and not got[:, :4].any()  # left is free, so the way back is removed


def _run(policy, steps, rule_k=None):
    sc = Scenario(parse_grid(["......", "......", "......"]), [[1, 1]], [[0, 5]], 1.0, "corridor")
    env = BatchGridEnv([sc], max_steps=50)
    obs = env.reset()
    pol = OwnMemoryRule(policy, rule_k) if rule_k else policy
    state = pol.new_state(1, 1) if rule_k else None
    cells = [tuple(env.positions[0, 0])]
    for _ in range(steps):
        o = obs.flat()
        if rule_k:
            a = pol.decide(o, None, env.positions, env.goals, env.obstacles, state, np.array([0]))
        else:
            a = select_actions(policy.q_values(o), policy.selection, None)
        obs, *_ = env.step(a.reshape(1, 1))
        cells.append(tuple(env.positions[0, 0]))
    return cells


def test_without_the_rule_the_stub_oscillates_and_with_it_never_steps_back_into_its_last_k_cells():
    plain = _run(BackAndForth(), 8)
    assert len(set(plain)) == 2  # (1,1) <-> (1,2)
    for k in (1, 3):
        cells = _run(BackAndForth(), 8, rule_k=k)
        for t in range(1, len(cells)):
            if cells[t] != cells[t - 1]:  # a move (bumping a wall is no step into a cell)
                assert cells[t] not in cells[max(0, t - 1 - k) : t - 1], (k, t, cells)  # open map: a move is free
        assert len(set(cells)) > 2


def test_where_nothing_is_ruled_out_the_draws_are_the_plain_policys():
    sel = ActionSelection("softmax", 0.5)
    pol = BackAndForth(sel)
    sc = Scenario(parse_grid(["....", "...."]), [[0, 0], [1, 3]], [[0, 3], [1, 0]], 1.0, "two")
    env = BatchGridEnv([sc])
    o = env.reset().flat()
    rule = OwnMemoryRule(pol, 3)
    a = rule.decide(o, np.random.default_rng(5), env.positions, env.goals, env.obstacles, rule.new_state(1, 2))
    b = select_actions(pol.q_values(o), sel, np.random.default_rng(5))  # empty memory: nothing ruled out
    assert np.array_equal(a, b)
    assert np.array_equal(np.asarray(MOVES[1]), [-1, 0])  # the rule's move order is the rules' (up first)


def test_bad_k_and_non_learned_policies_are_refused():
    with pytest.raises(InputError, match="K >= 1"):
        OwnMemoryRule(BackAndForth(), 0)
    with pytest.raises(InputError, match="learned policy"):
        OwnMemoryRule(object(), 3)


@pytest.mark.slow  # an untrained policy runs the 256-step limit: ~5 s alone, more on a shared box
def test_validate_policies_runs_the_rule_beside_the_plain_selection(tmp_path):
    import importlib.util
    import json
    from pathlib import Path

    from tirl_phys.policy import ObservationSpec, build_network, save_checkpoint

    net = build_network("tirl", {"dim": 16, "depth": 1, "heads": 2, "ffn": 32, "head_hidden": 16}, seed=0)
    ckpt = save_checkpoint(tmp_path / "p.pt", net, ObservationSpec(), ActionSelection("softmax", 0.3))
    path = Path(__file__).resolve().parents[1] / "scripts" / "validate_policies.py"
    spec = importlib.util.spec_from_file_location("validate_policies", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    argv = [str(ckpt), "--sizes", "10", "--agents", "2", "--cases", "2", "--temperatures", "0.3", "--memory", "0,3"]
    assert mod.main([*argv, "--out", str(tmp_path / "v")]) == 0
    rows = json.loads((tmp_path / "v" / "validation.json").read_text())["rows"]
    assert sorted(r["selection"] for r in rows if "selection" in r) == ["T=0.3", "T=0.3+memory3"]
    assert all(r["cases"] == 2 for r in rows if "cases" in r)
