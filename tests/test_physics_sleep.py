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


def test_a_noisy_fleets_holding_robot_parks_and_sleeps(monkeypatch):
    # the realistic fleet reads floor codes with noise every period: without parking the hold answers it and the
    # idle robot never comes to rest; parked (zero drive commands while in position) it sleeps
    from tirl_phys.physics.executors.base import Executor
    from tirl_phys.physics.fleet import preset

    sc = Scenario(parse_grid([".....", ".#...", "....."]), [[0, 0], [2, 4]], [[2, 2], [2, 4]], 0.5, "sleep")
    plan = solve(sc, "odrmstar")
    ex = make_executor("adg", sc, config=ExecutorConfig(sleep=True), fleet=preset("realistic").sample(2, 0))
    trace = ex.run_plan(plan)
    assert trace.success and audit(trace, plan).grade == "CLEAN"
    tree = ex.model.body_treeid[ex.scene.body]
    assert ex._parked[1] and ex.data.tree_awake[tree[1]] == 0

    monkeypatch.setattr(Executor, "_park", lambda ex, errors, ref, vel, wheels: None)
    awake = make_executor("adg", sc, config=ExecutorConfig(sleep=True), fleet=preset("realistic").sample(2, 0))
    awake.run_plan(plan)
    assert awake.data.tree_awake[tree[1]] == 1


def test_park_latches_in_position_until_the_reference_moves_or_the_estimate_leaves_the_tolerance():
    from tirl_phys.physics.control import tracking_errors
    from tirl_phys.physics.executors.base import PARK_WINDOW

    sc = Scenario(parse_grid(["...."]), [[0, 0], [0, 1], [0, 2]], [[0, 0], [0, 1], [0, 2]], 0.5, "park")
    ex = make_executor("adg", sc, config=ExecutorConfig(sleep=True))
    ex._parked, ex._park_ref = np.zeros(3, dtype=bool), np.full((3, 3), np.nan)
    win = PARK_WINDOW * ex.config.settle_position
    ref = np.array([[0.25, 0.25, 0.0], [0.75, 0.25, 0.0], [1.25, 0.25, 0.0]])
    vel = np.zeros((3, 2))
    vel[2, 0] = 0.1  # robot 2's reference moves

    def park(sensed_dx, ref_now):
        sensed = ref_now.copy()
        sensed[:, 0] -= sensed_dx
        wheels = np.ones((3, 2))
        ex._park(tracking_errors(sensed, ref_now), ref_now, vel, wheels)
        return ~wheels.any(axis=1)

    assert not park(np.zeros(3), ref).any()  # no reference before: nothing is known to be at rest
    assert park(np.array([0.4 * win, 1.5 * win, 0.0]), ref).tolist() == [True, False, False]
    assert park(np.array([1.5 * win, 1.5 * win, 0.0]), ref).tolist() == [True, False, False]  # latched
    # a reading that puts robot 0 outside the settle tolerance (2 x the window) unparks it; back inside the window
    # it parks again
    assert park(np.array([2.2 * win, 1.5 * win, 0.0]), ref).tolist() == [False, False, False]
    assert park(np.array([1.5 * win, 1.5 * win, 0.0]), ref).tolist() == [False, False, False]
    assert park(np.array([0.4 * win, 1.5 * win, 0.0]), ref).tolist() == [True, False, False]
    moved = ref.copy()
    moved[0, 0] += 0.001
    # robot 0's reference moved: unparked; robot 1 came into position: parked
    assert park(np.zeros(3), moved).tolist() == [False, True, False]
