"""Audit with safety margins: the adversarial cases get the right verdict (COLLISION / MARGIN / CLEAN)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tirl_phys.errors import InputError
from tirl_phys.physics.agv import AgvParams
from tirl_phys.physics.audit import audit
from tirl_phys.physics.consts import AGV_XML
from tirl_phys.physics.executor import ExecutorConfig, make_executor
from tirl_phys.physics.fleet import FleetSpec
from tirl_phys.physics.margins import Thresholds
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario, parse_grid

OPEN = parse_grid(["....."] * 5)
# the right-angle follow: the leader (robot 0) turns and goes up, the follower enters its cell from the left
FOLLOW = Scenario(OPEN, [[2, 2], [2, 1]], [[1, 2], [2, 2]], 0.5, "follow")
FOLLOW_PLAN = Plan(np.array([[[2, 2], [2, 1]], [[1, 2], [2, 2]]]))


def _run(kind, robots=None, agv=None, config=None):
    fleet = FleetSpec(name="adversarial", robots=robots).sample(2, 0) if robots else None
    trace = make_executor(kind, FOLLOW, config, agv, fleet).run_plan(FOLLOW_PLAN)
    return trace, audit(trace, FOLLOW_PLAN)


@pytest.fixture(scope="module")
def nominal():
    return _run("lockstep")


def test_the_nominal_follow_is_clean_and_prints_every_threshold(nominal):
    trace, result = nominal
    assert result.grade == "CLEAN" and result.ok
    text = result.verdict()
    assert text.startswith("CLEAN: 2 robots")
    for name in ("min_clearance 42.4 >= 30.0 mm ok", "max_tracking_error", "max_unsettled_fraction", "max_tilt",
                 "max_wheel_slip", "min_obstacle_clearance"):  # fmt: skip
        assert name in text


@pytest.mark.parametrize("kind,verdict", [("lockstep", "COLLISION"), ("adg", "CLEAN")])
def test_slow_leader(kind, verdict):
    trace, result = _run(kind, [{"limit_scale": 0.7}, {}])
    assert result.grade == verdict, result.verdict()
    assert (len(trace.contacts) > 0) == (verdict == "COLLISION")


@pytest.mark.parametrize("kind,verdict", [("lockstep", "MARGIN"), ("adg", "CLEAN")])
def test_late_leader_at_120_ms(kind, verdict):
    trace, result = _run(kind, [{"start_skew": 0.12}, {}])
    assert result.grade == verdict, result.verdict()
    assert not trace.contacts
    if kind == "lockstep":
        # the near miss is measured at every physics step: the 30 Hz samples alone would miss it by mm
        rec = next(r for r in result.to_dict()["thresholds"] if r["name"] == "min_clearance")
        assert not rec["ok"] and 0 < rec["measured"] < 0.002
        ev = [e for e in result.to_dict()["margin_events"] if e["kind"] == "clearance"]
        assert ev and ev[0]["robots"] == ["agv0", "agv1"] and 0.75 < ev[0]["position"][0] < 1.5


def test_a_0_30_x_0_20_body_is_a_margin_violation(tmp_path):
    xml = AGV_XML.read_text().replace('size="0.12 0.10 0.0575"', 'size="0.15 0.10 0.0575"')
    (tmp_path / "big.xml").write_text(xml)
    agv = AgvParams(str(tmp_path / "big.xml"))
    trace, result = _run("lockstep", agv=agv, config=ExecutorConfig(check_fit=False))
    assert result.grade == "MARGIN" and result.to_dict()["clearance"]["min"] < 0.001, result.verdict()
    trace, result = _run("adg", agv=agv, config=ExecutorConfig(check_fit=False))
    assert result.grade == "CLEAN", result.verdict()


def test_238_mm_lag_is_a_margin_violation(nominal):
    trace, _ = nominal
    te = trace.track_error.copy()
    te[len(te) // 2, 1] = 0.238
    result = audit(dataclasses.replace(trace, track_error=te), FOLLOW_PLAN)
    assert result.grade == "MARGIN" and "max_tracking_error 238.0 <= 50.0 mm BROKEN" in result.verdict()
    assert any(e["kind"] == "tracking" and e["robots"] == ["agv1"] for e in result.to_dict()["margin_events"])


def test_all_steps_unsettled_is_a_margin_violation(nominal):
    trace, _ = nominal
    st = np.full_like(trace.settle_time, 2.0)
    info = {**trace.info, "unsettled_steps": list(range(len(st)))}
    result = audit(dataclasses.replace(trace, settle_time=st, info=info), FOLLOW_PLAN)
    assert result.grade == "MARGIN" and "max_unsettled_fraction 100.0 <= 20.0 % BROKEN" in result.verdict()


def test_tilt_and_slip_are_checked(nominal):
    trace, _ = nominal
    tilt, slip = trace.tilt.copy(), trace.slip.copy()
    tilt[3], slip[5] = 0.2, 0.5
    result = audit(dataclasses.replace(trace, tilt=tilt, slip=slip), FOLLOW_PLAN)
    names = {r["name"] for r in result.to_dict()["thresholds"] if not r["ok"]}
    assert names == {"max_tilt", "max_wheel_slip"} and result.grade == "MARGIN"


def test_thresholds_come_from_one_config_file(tmp_path, nominal):
    trace, _ = nominal
    path = tmp_path / "strict.json"
    path.write_text(json.dumps({"min_clearance": 0.05}))
    result = audit(trace, FOLLOW_PLAN, Thresholds.load(path))
    assert result.grade == "MARGIN" and "min_clearance 42.4 >= 50.0 mm BROKEN" in result.verdict()
    path.write_text(json.dumps({"min_clearence": 0.05}))
    with pytest.raises(InputError, match="threshold min_clearence is unknown"):
        Thresholds.load(path)
    with pytest.raises(InputError, match="max_unsettled_fraction"):
        Thresholds(max_unsettled_fraction=2.0)


def test_the_monitor_sees_every_physics_step(nominal):
    trace, _ = nominal
    # per-interval minima: never above the clearance at the sample itself
    from tirl_phys.physics.footprint import min_clearance

    sampled = np.array([min_clearance(p, 0.12, 0.10)[0] for p in trace.pose])
    assert np.all(trace.clearance <= sampled + 1e-12)
    # no obstacle or wall within a cell of the robots in the middle of the map: nothing to measure
    assert (
        np.isinf(trace.obstacle_clearance).all()
        and audit(trace).to_dict()["measured"]["min_obstacle_clearance"] is None
    )


def test_obstacle_clearance_is_measured_next_to_a_wall():
    sc = Scenario(parse_grid(["...", ".#.", "..."]), [[0, 0]], [[0, 2]], 0.5, "wall")
    trace = make_executor("lockstep", sc).run_plan(Plan(np.array([[[0, 0]], [[0, 1]], [[0, 2]]])))
    # the robot ends facing the border wall: its front is 0.25 - 0.12 = 130 mm from it (its side 150 mm)
    assert trace.obstacle_clearance.min() == pytest.approx(0.13, abs=0.003)


def test_skipping_far_pairs_never_misses_a_clearance_below_the_exact_band():
    from tirl_phys.physics.monitor import EXACT_BELOW, Monitor

    sc = Scenario(parse_grid(["....", ".#..", "...."]), [[0, 0], [2, 3]], [[0, 0], [2, 3]], 0.5, "mon")
    rng = np.random.default_rng(1)
    fast = Monitor(sc, 0.12, 0.10, 0.04, 0.16, step_travel=0.01)
    # two robots random-walking (<= 5 mm a step, within the monitor's travel bound) around the obstacle
    pose = np.array([[0.6, 0.9, 0.0], [0.87, 0.9, 0.0]])
    checked = {"clearance": 0, "obstacle": 0}
    for _ in range(3000):
        pose[:, :2] += rng.uniform(-0.005, 0.005, (2, 2)) * np.sqrt(0.5)
        pose[:, :2] = np.clip(pose[:, :2], 0.1, [1.9, 1.4])
        pose[:, 2] += rng.uniform(-0.02, 0.02, 2)
        fast.physics_step(pose)
        got = fast.take()
        exact = Monitor(sc, 0.12, 0.10, 0.04, 0.16)
        exact.physics_step(pose, exact=True)
        want = exact.take()
        for key in ("clearance", "obstacle"):
            if want[key] < EXACT_BELOW:
                assert got[key] == pytest.approx(want[key], abs=1e-12)
                checked[key] += 1
    assert min(checked.values()) > 100  # both bands were exercised
