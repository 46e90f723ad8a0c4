"""ExecutorConfig(sleep=True): robots at rest sleep in MuJoCo and are woken when commanded; the plan still runs."""

from __future__ import annotations

import mujoco
import numpy as np

from tirl_phys.experts import solve
from tirl_phys.physics.audit import audit
from tirl_phys.physics.executor import ExecutorConfig, make_executor
from tirl_phys.scenario import Scenario, parse_grid


def test_sleeping_robots_wake_when_commanded_and_reach_their_goals():
    # robot 1 is already on its goal (it sleeps through the run); robot 0 has to cross the map
    sc = Scenario(parse_grid([".....", ".#...", "....."]), [[0, 0], [2, 4]], [[2, 2], [2, 4]], 0.5, "sleep")
    plan = solve(sc, "odrmstar")
    ex = make_executor("adg", sc, config=ExecutorConfig(sleep=True))
    trace = ex.run_plan(plan)
    assert trace.success and np.array_equal(trace.plan.positions[-1], sc.goals)
    assert audit(trace, plan).grade == "CLEAN"
    tree = ex.model.body_treeid[ex.scene.body]
    assert ex.data.tree_awake[tree[1]] == 0  # the idle robot slept
    assert ex.model.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    off = make_executor("adg", sc)
    assert not off.model.opt.enableflags and "sleep" not in off.config.to_dict()
