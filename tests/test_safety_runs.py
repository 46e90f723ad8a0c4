"""The safety layer in closed-loop runs (adg): an unplanned obstacle stops a robot short of it, a held robot is
a delayed one, the delay-aware controller keeps real3 clean at 300 ms, and --safety off is today's executor."""

from __future__ import annotations

import numpy as np
import pytest

from tirl_phys.physics.executors import make_executor
from tirl_phys.physics.fleet import FleetSpec
from tirl_phys.physics.obstacles import ObstacleSpec
from tirl_phys.physics.safety import attach
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario

LANE = Scenario.from_dict(
    {"name": "lane", "cell_size": 0.5, "grid": ["." * 12], "starts": [[0, 0]], "goals": [[0, 11]]}
)


def _lane_plan() -> Plan:
    pos = np.array([[[0, c]] for c in range(12)], dtype=np.int64)  # [T+1, 1, 2]: one cell per step
    return Plan(pos, np.full((11, 1), 4, dtype=np.int64), "manual")


def _run(scenario, plan, mode="on", fleet=None, drops=()):
    ex = make_executor("adg", scenario, fleet=fleet)
    attach(ex, mode, drops=drops)
    return ex.run(plan=plan)


@pytest.mark.slow
def test_a_pallet_dropped_ahead_of_a_robot_at_full_speed_stops_it_short():
    plan = _lane_plan()
    free = _run(LANE, plan, "off")
    for t in (2.0, 3.5):  # the robot cruises at 0.5 m/s between ~1 s and ~10 s
        k = int(np.searchsorted(free.time, t))
        speed = np.hypot(*(free.pose[k + 1, 0, :2] - free.pose[k - 1, 0, :2])) / (free.time[k + 1] - free.time[k - 1])
        assert speed == pytest.approx(0.5, abs=0.02)
        cell = int(free.pose[k, 0, 0] / 0.5) + 2  # two cells ahead: beyond its stopping distance, as a person steps in
        drops = ObstacleSpec(drops=({"kind": "pallet", "cell": [0, cell], "time": t},)).sample(LANE, 0)
        tr = _run(LANE, plan, "on", drops=drops)
        s = tr.info["safety"]
        assert not tr.contacts
        assert s["unplanned_min_clearance"] > 0.0
        assert s["summary"]["protective_stop"]["count"] >= 1
        assert "robot 0 is stuck" in tr.failure  # it waits for the pallet to go, then reports itself stuck
        # without the safety layer the same pallet is hit
        hit = _run(LANE, plan, "off", drops=drops)
        assert any(c.kind == "robot-obstacle" for c in hit.contacts)


@pytest.mark.slow
def test_safety_off_is_todays_executor_and_on_delays_without_changing_the_cells():
    sc = Scenario.load("trajectories/real3/scenario.json")
    from tirl_phys.experts import solve_detailed

    plan = solve_detailed(sc, "odrmstar", time_limit=10).plan
    ex = make_executor("adg", sc)
    base = ex.run(plan=plan)
    off = _run(sc, plan, "off")
    assert np.array_equal(base.pose, off.pose) and np.array_equal(base.qpos, off.qpos)
    assert "safety" not in off.info
    fleet = FleetSpec.from_dict({"preset": "realistic", "latency": 0.3}).sample(sc.num_agents, 1)
    on = _run(sc, plan, "on", fleet=fleet)
    assert on.success and not on.contacts and not on.failure
    assert np.array_equal(on.plan.positions[-1], sc.goals)
    assert on.info["safety"]["nominal_lag_periods"] == [30, 30, 30]
