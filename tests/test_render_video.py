"""Offscreen video of a physics trace: decodes back to the expected frames; clean error without GL."""

import time
from pathlib import Path

import numpy as np
import pytest

from tirl_phys.errors import InputError
from tirl_phys.physics import gl
from tirl_phys.physics.render import frame_indices, overview_camera, render_video
from tirl_phys.physics.scene import build_scene
from tirl_phys.physics.trace import PhysicsTrace
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario

REAL3 = Path(__file__).resolve().parents[1] / "trajectories" / "real3" / "scenario.json"


def straight_trace(scene, seconds: float, rate: float) -> PhysicsTrace:
    """Every robot glides from its start cell straight towards its goal cell (a synthetic run, no physics)."""
    from tirl_phys.frames import cell_to_world

    sc = scene.scenario
    K = int(round(seconds * rate)) + 1
    t = np.arange(K) / rate  # [K]
    a = cell_to_world(sc.starts, sc.shape, sc.cell_size)  # [N, 2]
    b = cell_to_world(sc.goals, sc.shape, sc.cell_size)
    s = (t / t[-1])[:, None, None]
    xy = a * (1 - s) + b * s  # [K, N, 2]
    yaw = np.broadcast_to(np.arctan2(*(b - a).T[::-1]), xy.shape[:2])  # [K, N]
    qpos = np.tile(scene.data.qpos, (K, 1))  # [K, nq]
    for i, adr in enumerate(scene.qpos_adr):
        qpos[:, adr : adr + 2] = xy[:, i]
        qpos[:, adr + 3 : adr + 7] = np.stack([np.cos(yaw[:, i] / 2), 0 * t, 0 * t, np.sin(yaw[:, i] / 2)], axis=1)
    pose = np.concatenate([xy, yaw[..., None]], axis=-1)
    N = sc.num_agents
    return PhysicsTrace(
        scenario=sc,
        robot_names=scene.robot_names,
        sim_dt=0.005,
        control_dt=0.01,
        record_dt=1 / rate,
        time=t,
        step=np.minimum((t // 1.0).astype(np.int64), int(seconds) - 1),
        pose=pose,
        ref_pose=pose,
        qpos=qpos,
        clearance=np.full(K, 0.3),
        track_error=np.zeros((K, N)),
        contacts=(),
        plan=Plan(sc.starts[None]),
        step_start=np.arange(int(seconds), dtype=np.float64),
        settle_time=np.zeros(int(seconds)),
        success=True,
        model_xml=scene.xml,
    )


def decoded_frames(path: Path) -> list[np.ndarray]:
    import imageio.v2 as imageio

    with imageio.get_reader(path) as reader:  # iterate: the reader's len() is inf for streams
        return [f for f in reader]


@pytest.fixture(scope="module")
def scene():
    return build_scene(Scenario.load(REAL3))


def test_frame_indices_pick_the_sample_at_or_before_each_frame():
    t = np.arange(0, 2.001, 0.01)  # 201 samples over 2 s
    idx = frame_indices(t, fps=10)
    assert len(idx) == 21
    assert idx.tolist() == list(range(0, 201, 10))
    fast = frame_indices(t, fps=10, speed=4.0)  # 4x: a frame every 0.4 s of sim time
    assert fast.tolist() == [0, 40, 80, 120, 160, 200]
    uneven = frame_indices(np.array([0.0, 0.05, 0.31, 0.42]), fps=10)  # frames at 0, 0.1, ..., 0.4 s
    assert uneven.tolist() == [0, 1, 1, 1, 2]


def test_camera_frames_the_whole_layout(scene):
    """Every corner of the map and of its border wall (floor and top) projects inside the image."""
    import mujoco

    sc = scene.scenario
    H, W = sc.shape
    c = sc.cell_size
    cam = overview_camera(sc.shape, c, 640 / 480, float(scene.model.vis.global_.fovy))
    renderer = mujoco.Renderer(scene.render_model(), 480, 640)
    try:
        renderer.update_scene(scene.data, camera=cam)
        gl_cam = renderer.scene.camera[0]  # the OpenGL camera MuJoCo derived from ours
        eye, fwd, up = (np.array(v, dtype=np.float64) for v in (gl_cam.pos, gl_cam.forward, gl_cam.up))
        tan_v = gl_cam.frustum_top / gl_cam.frustum_near
    finally:
        renderer.close()
    right = np.cross(fwd, up)
    for x in (-c, (W + 1) * c):
        for y in (-c, (H + 1) * c):
            for z in (0.0, 0.3):
                v = np.array([x, y, z]) - eye
                depth = v @ fwd
                assert depth > 0
                assert abs(v @ up) / depth < tan_v  # inside the vertical field of view
                assert abs(v @ right) / depth < tan_v * 640 / 480  # and the horizontal one


def test_video_decodes_to_the_expected_frame_count(scene, tmp_path):
    trace = straight_trace(scene, seconds=2.0, rate=50)
    out = tmp_path / "out" / "video.mp4"
    info = render_video(scene.render_model(), trace, out, width=320, height=240, fps=15, progress=False)
    assert info.frames == 31 and info.fps == 15 and info.seconds == pytest.approx(31 / 15)
    frames = decoded_frames(out)
    assert len(frames) == info.frames
    assert frames[0].shape == (240, 320, 3)
    assert not np.array_equal(frames[0], frames[-1])  # the robots moved
    assert sorted(p.name for p in out.parent.iterdir()) == ["video.mp4"]  # no temporary left behind
    assert info.render_fps > 0


def test_default_rate_is_real_time_and_settings_are_restored(scene, tmp_path):
    model = scene.render_model()
    before = (model.vis.quality.offsamples, model.vis.quality.shadowsize, model.vis.global_.offwidth)
    sizes = model.geom_size.copy()
    trace = straight_trace(scene, seconds=1.0, rate=20)  # recorded at 20 Hz: played at 20 fps
    info = render_video(model, trace, tmp_path / "v.mp4", width=640, height=480, progress=False)
    assert (info.fps, info.frames) == (20.0, 21)
    frames = decoded_frames(tmp_path / "v.mp4")
    assert len(frames) == 21 and frames[0].shape == (480, 640, 3)
    assert (model.vis.quality.offsamples, model.vis.quality.shadowsize, model.vis.global_.offwidth) == before
    assert np.array_equal(model.geom_size, sizes)  # the floor's render spacing is put back


def test_trails_and_caption_are_drawn(scene, tmp_path):
    trace = straight_trace(scene, seconds=1.0, rate=10)
    render_video(scene.render_model(), trace, tmp_path / "a.mp4", 320, 240, fps=10, progress=False)
    render_video(scene.render_model(), trace, tmp_path / "b.mp4", 320, 240, fps=10, trails=False, progress=False)
    with_trails, without = decoded_frames(tmp_path / "a.mp4"), decoded_frames(tmp_path / "b.mp4")
    # the first frame has no trail yet; the last differs where the trails lie
    assert np.abs(with_trails[0].astype(int) - without[0]).max() < 40
    diff = np.abs(with_trails[-1].astype(int) - without[-1]).sum(axis=-1)
    assert (diff > 60).sum() > 50
    # caption: a dark box in the top-left corner holding light text
    corner = with_trails[-1][2:20, 2:60]
    assert corner.mean() < 90 and corner.max() > 180


def test_missing_gl_is_a_clean_error(scene, tmp_path, monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setattr(gl, "_egl_works", lambda: False)
    monkeypatch.setattr(gl, "_osmesa_works", lambda: False)
    trace = straight_trace(scene, seconds=1.0, rate=10)
    with pytest.raises(InputError, match="libegl1.*libosmesa6"):
        render_video(scene.render_model(), trace, tmp_path / "v.mp4", progress=False)
    assert not (tmp_path / "v.mp4").exists()


def test_trace_from_another_model_is_refused(scene, tmp_path):
    other = build_scene(Scenario(np.zeros((3, 3), bool), [[0, 0]], [[2, 2]], 0.5, "one"))
    trace = straight_trace(scene, seconds=1.0, rate=10)
    with pytest.raises(ValueError, match="nq"):
        render_video(other.render_model(), trace, tmp_path / "v.mp4", progress=False)


def test_trail_simplification_keeps_bends_and_drops_straight_runs():
    from tirl_phys.physics.render import simplify_polyline

    # an L: 0.5 m along +x, then 0.5 m along +y, sampled every 5 cm, with 1 mm of noise
    rng = np.random.default_rng(0)
    leg = np.linspace(0, 0.5, 11)
    pts = np.concatenate([np.stack([leg, 0 * leg], 1), np.stack([0 * leg[1:] + 0.5, leg[1:]], 1)])
    pts = pts + rng.uniform(-0.001, 0.001, pts.shape)
    keep = simplify_polyline(pts, tol=0.01)
    assert keep.tolist() == [0, 10, 20]
    # a reversal along one line is a bend too (the trail must not skip the far end)
    there_and_back = np.stack([np.concatenate([leg, leg[::-1][1:]]), np.zeros(21)], 1)
    assert simplify_polyline(there_and_back, tol=0.01).tolist() == [0, 10, 20]
    # property: every dropped point lies within tol of its kept segment
    walk = np.cumsum(rng.normal(size=(200, 2)) * 0.05, axis=0)
    keep = simplify_polyline(walk, tol=0.02)
    for a, b in zip(keep[:-1], keep[1:]):
        chord = walk[b] - walk[a]
        seg = walk[a : b + 1] - walk[a]
        dev = np.abs(chord[0] * seg[:, 1] - chord[1] * seg[:, 0]) / max(np.hypot(*chord), 1e-12)
        assert dev.max() <= 0.02 + 1e-12


def test_gl_context_failure_is_a_clean_error(scene, tmp_path, monkeypatch):
    """E.g. mujoco imported before tirl_phys chose a headless backend: one message, no traceback."""
    import mujoco

    def broken(*args, **kwargs):
        raise mujoco.FatalError("gladLoadGL error")

    monkeypatch.setattr(mujoco, "Renderer", broken)
    trace = straight_trace(scene, seconds=1.0, rate=10)
    before = scene.render_model().geom_size.copy()
    with pytest.raises(InputError, match="gladLoadGL error.*import tirl_phys.physics before mujoco"):
        render_video(scene.render_model(), trace, tmp_path / "v.mp4", progress=False)
    assert not (tmp_path / "v.mp4").exists()
    assert np.array_equal(scene.render_model().geom_size, before)


def _ffmpeg_children() -> list[int]:
    """pids of ffmpeg processes whose parent is this test process (zombies excluded: they have exited)."""
    import os

    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        comm, rest = stat[stat.index("(") + 1 : stat.rindex(")")], stat[stat.rindex(")") + 2 :].split()
        state, ppid = rest[0], int(rest[1])
        if ppid == os.getpid() and "ffmpeg" in comm and state != "Z":
            out.append(int(d.name))
    return out


def test_interrupted_render_kills_ffmpeg_and_leaves_no_file(scene, tmp_path, monkeypatch):
    """Ctrl-C while frames are being written: ffmpeg is killed (not drained) and nothing is left in the folder."""
    import tirl_phys.physics.render as render

    calls = {"n": 0}
    caption = render._caption

    def interrupt_on_the_tenth_frame(frame, text, font):
        calls["n"] += 1
        if calls["n"] == 10:
            raise KeyboardInterrupt
        return caption(frame, text, font)

    monkeypatch.setattr(render, "_caption", interrupt_on_the_tenth_frame)
    out = tmp_path / "run" / "video.mp4"
    out.parent.mkdir()
    (out.parent / "keep.txt").write_text("an earlier result")
    trace = straight_trace(scene, seconds=2.0, rate=50)
    with pytest.raises(KeyboardInterrupt) as interrupted:
        render_video(scene.render_model(), trace, out, width=320, height=240, fps=15, progress=False)
    # the traceback (held here, as a user's debugger or a crash handler would) keeps render_video's frames
    # alive: ffmpeg must be gone already, not waiting for a garbage collector to close its pipe
    assert interrupted.traceback and calls["n"] == 10
    for _ in range(50):  # SIGKILL is asynchronous: give the kernel a moment
        if not _ffmpeg_children():
            break
        time.sleep(0.05)
    assert _ffmpeg_children() == []
    assert sorted(p.name for p in out.parent.iterdir()) == ["keep.txt"]  # no video, no temporary .mp4
