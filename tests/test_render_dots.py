"""Large-layout video: robots as dots with trails on a top-down map; the adg caption follows the robots."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tirl_phys.frames import cell_to_world
from tirl_phys.physics.render import caption_text, plan_progress, render_video, use_dots
from tirl_phys.physics.scene import build_scene
from tirl_phys.physics.trace import PhysicsTrace
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario


def _trace(scene, plan: Plan, rate: float = 10.0, per_step: float = 1.0) -> PhysicsTrace:
    """Robots glide cell to cell along ``plan`` (one step per ``per_step`` s), robot 1 a step behind robot 0."""
    sc = scene.scenario
    T = plan.horizon
    K = int(round((T + 1) * per_step * rate)) + 1
    t = np.arange(K) / rate
    pos = cell_to_world(plan.positions, sc.shape, sc.cell_size)  # [T+1, N, 2]
    delay = np.arange(sc.num_agents) * per_step  # robot i starts i steps late
    s = np.clip((t[:, None] - delay[None]) / per_step, 0, T)  # [K, N] plan time of each robot
    lo = np.floor(s).astype(int)
    hi = np.minimum(lo + 1, T)
    w = (s - lo)[..., None]
    ar = np.arange(sc.num_agents)
    xy = pos[lo, ar] * (1 - w) + pos[hi, ar] * w  # [K, N, 2]
    pose = np.concatenate([xy, np.zeros(xy.shape[:2] + (1,))], -1)
    qpos = np.tile(scene.data.qpos, (K, 1))
    for i, adr in enumerate(scene.qpos_adr):
        qpos[:, adr : adr + 2] = xy[:, i]
    N = sc.num_agents
    return PhysicsTrace(
        scenario=sc, robot_names=scene.robot_names, sim_dt=0.005, control_dt=0.01, record_dt=1 / rate, time=t,
        step=np.zeros(K, dtype=np.int64), pose=pose, ref_pose=pose, qpos=qpos, clearance=np.full(K, 0.3),
        track_error=np.zeros((K, N)), contacts=(), plan=plan, step_start=np.zeros(T), settle_time=np.zeros(T),
        success=True, model_xml="", mode="plan", info={"executor": "adg"},
    )  # fmt: skip


@pytest.fixture(scope="module")
def big():
    obstacles = np.zeros((90, 90), dtype=bool)
    obstacles[40:50, 10:80] = True
    starts = np.array([[65, 5], [65, 30]])  # below the caption box
    path0 = [[65, 5 + k] for k in range(6)]
    path1 = [[65, 30 + k] for k in range(6)]
    plan = Plan(np.stack([path0, path1], 1))  # [6, 2, 2]: both move 5 cells east
    sc = Scenario(obstacles, starts, plan.positions[-1], 0.5, "big")
    return build_scene(sc), plan


def test_style_auto_picks_dots_for_large_maps():
    assert use_dots("auto", (80, 80), 640, 480) and not use_dots("auto", (10, 10), 640, 480)
    assert use_dots("dots", (10, 10), 640, 480) and not use_dots("3d", (160, 160), 640, 480)


def test_plan_progress_follows_each_robot(big):
    scene, plan = big
    tr = _trace(scene, plan)
    rows = np.arange(len(tr.time))
    got = plan_progress(tr, rows)
    assert got.shape == (len(rows), 2)
    assert np.all(np.diff(got, axis=0) >= 0) and got[-1].tolist() == [5, 5]
    k = int(np.searchsorted(tr.time, 3.0))  # robot 0 has reached step 3, robot 1 (a step late) step 2
    assert got[k].tolist() == [3, 2]
    assert caption_text(0, 5, 3.0, got[k]).startswith("plan step 2-3/5")
    assert plan_progress(dataclasses.replace(tr, info={"executor": "lockstep"}), rows) is None


def test_dots_video_shows_every_robot(big, tmp_path):
    import imageio.v2 as imageio

    scene, plan = big
    tr = _trace(scene, plan)
    mark = {"time": 1.0, "duration": 0.5, "position": [3.0, 42.0, 0.0], "kind": "contact", "label": "CONTACT x"}
    model = scene.render_model()
    info = render_video(model, tr, tmp_path / "v.mp4", width=320, height=240, progress=False, markers=[mark])
    with imageio.get_reader(tmp_path / "v.mp4") as reader:
        frames = [f for f in reader]
    assert len(frames) == info.frames and frames[0].shape == (240, 320, 3)
    from tirl_phys.physics.render import _MapView

    view = _MapView(scene.scenario, 320, 240)
    colours = model.geom_rgba[[model.geom(f"agv{i}/deck").id for i in range(2)], :3] * 255
    for i, (x, y) in enumerate(view.px(tr.pose[0, :, :2])):  # each robot's dot is in its colour in frame 0
        px = frames[0][int(round(y)), int(round(x))].astype(float)
        assert np.abs(px - colours[i]).max() < 60, (i, px, colours[i])
