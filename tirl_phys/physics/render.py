"""Offscreen video of a physics run: the whole layout, goal markers, robot trails and a step/time caption.

The renderer replays a recorded :class:`~tirl_phys.physics.trace.PhysicsTrace` (its ``qpos``
rows) in a MuJoCo model, so a video never re-simulates anything and always shows exactly what
was audited.  Rendering is headless (EGL or OSMesa, chosen by :mod:`tirl_phys.physics.gl`
before mujoco is imported); a machine without either gets one clean error naming the Debian
packages to install.

Speed on Mesa llvmpipe (CPU) at 640x480: MuJoCo's default quality (4x multisampling, 4096
shadow map) gives 6-10 fps.  For the duration of a render (restored afterwards) the renderer
turns multisampling off, caps the shadow map, draws no shadows, reflections or skybox (shadows
alone halve the rate), coarsens the floor plane's tessellation, and draws trails as GL lines
through the bends of each path (a few thousand shaded capsules would cost 100s of ms a frame).
scripts/bench_render.py measures it.

Large layouts (fewer than ``DOTS_BELOW_PX`` pixels a cell, e.g. 80x80 and up at 640x480, where a robot is a
pixel or two and MuJoCo's shaded robots vanish) are drawn as a top-down map instead (``style="dots"``, no
OpenGL): obstacles and walls, goal ticks, every robot a dot in its colour with a fading trail of its last
``DOT_TRAIL_S`` seconds, contacts as red rings and margin events as orange ones.

The caption counts decision steps; for a plan run of an executor whose robots do not move in lockstep
(``adg``) it shows the plan steps the robots have reached, slowest to fastest ("plan step 3-9/21"), read
from their cells along their own plan paths.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..errors import InputError
from . import gl
from .video_limits import check_video_size

gl.configure()  # MUJOCO_GL must be set before mujoco is imported

import mujoco  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402
from tqdm import tqdm  # noqa: E402

from ..frames import cell_to_world, world_to_cell  # noqa: E402
from ..viz.palette import robot_colors  # noqa: E402

DEFAULT_FPS = 30  # playback rate when the trace is recorded finer than this
TRAIL_Z = 0.004  # metres above the floor: above the drawn grid lines, below the robots
MAX_TRAIL_SEGMENTS = 4000  # geoms added per frame in all (keeps big scenes inside the geom buffer)
DOTS_BELOW_PX = 8.0  # pixels a cell below which style "auto" draws the top-down dot map
DOT_TRAIL_S = 8.0  # seconds of path behind each dot
STYLES = ("auto", "3d", "dots")


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`render_video` wrote: frames in the file, playback fps, video seconds, rendering speed (frames/s)."""

    frames: int
    fps: float
    seconds: float
    render_fps: float
    path: str = ""


def frame_indices(times: np.ndarray, fps: float, speed: float = 1.0) -> np.ndarray:
    """Trace rows shown by each video frame: the last sample at or before t0 + j * speed / fps.

    times float[K] (non-decreasing) -> int[F], F = floor((t_end - t0) * fps / speed) + 1.
    """
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1 or len(times) == 0:
        raise ValueError("trace has no samples to render")
    span = float(times[-1] - times[0])
    n = int(np.floor(span * fps / speed + 1e-9)) + 1
    t = times[0] + np.arange(n) * (speed / fps)  # [F]
    # small epsilon so a sample exactly on a frame time is taken despite float rounding
    return np.clip(np.searchsorted(times, t + 1e-9, side="right") - 1, 0, len(times) - 1)


def default_fps(record_dt: float | None) -> float:
    """Real-time playback of a trace recorded every ``record_dt`` s: its own rate, capped at DEFAULT_FPS."""
    if not record_dt or record_dt <= 0:
        return float(DEFAULT_FPS)
    return float(min(DEFAULT_FPS, round(1.0 / record_dt)))


def overview_camera(
    shape: tuple[int, int], cell_size: float, aspect: float, fovy_deg: float, elevation: float = -72.0
) -> mujoco.MjvCamera:
    """A free camera, tilted by ``elevation`` degrees, that frames the whole H x W map (world x right, y up).

    The framed box is the map plus one cell all round (the scene's border wall) up to 0.6 cell
    high (obstacles, robots).  For a corner p, lookat L, view direction f and image up u, p is
    inside the vertical field of view iff |(p - L).u| <= tan(fovy/2) * ((p - L).f + distance);
    the distance is the smallest that satisfies this (and the horizontal twin) for all corners,
    with a 5% margin.
    """
    H, W = shape
    c = cell_size
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.fixedcamid, cam.trackbodyid = -1, -1
    cam.lookat[:] = (W * c / 2, H * c / 2, 0.0)
    cam.azimuth = 90.0  # camera behind -y looking toward +y: world x is image right
    cam.elevation = float(elevation)
    az, el = np.deg2rad(cam.azimuth), np.deg2rad(cam.elevation)
    fwd = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    xs, ys, zs = (-c, (W + 1) * c), (-c, (H + 1) * c), (0.0, 0.6 * c)
    corners = np.array([[x, y, z] for x in xs for y in ys for z in zs]) - np.asarray(cam.lookat)  # [8, 3]
    tan_v = 0.95 * np.tan(np.deg2rad(fovy_deg) / 2)
    need_v = np.abs(corners @ up) / tan_v - corners @ fwd
    need_h = np.abs(corners @ right) / (tan_v * aspect) - corners @ fwd
    cam.distance = float(max(need_v.max(), need_h.max()))
    return cam


def simplify_polyline(points: np.ndarray, tol: float) -> np.ndarray:
    """Indices of ``points`` float[M, 2] to keep so that every dropped point lies within ``tol`` of the kept polyline.

    Greedy: extend the current straight piece while all points it covers stay within ``tol``
    of the chord.  AGV paths are straight cell moves joined by in-place turns, so a whole run
    of collinear moves becomes one segment.
    """
    M = len(points)
    if M <= 2:
        return np.arange(M)
    keep = [0]
    anchor, j = 0, 2
    while j < M:
        chord = points[j] - points[anchor]
        span = points[anchor + 1 : j] - points[anchor]  # [j-anchor-1, 2]
        length = np.hypot(*chord)
        if length > 0:
            dev = np.abs(chord[0] * span[:, 1] - chord[1] * span[:, 0]) / length
            # also break where the path doubles back along the chord (a robot reversing)
            along = span @ chord / length
            bad = (dev > tol).any() or (along < -tol).any() or (along > length + tol).any()
        else:
            bad = (np.hypot(span[:, 0], span[:, 1]) > tol).any()
        if bad:
            anchor = j - 1
            keep.append(anchor)
        j += 1
    keep.append(M - 1)
    return np.array(keep, dtype=np.int64)


class _Trails:
    """Per-robot trail knots: trace rows where the robot's (simplified) driven path bends."""

    def __init__(self, xy: np.ndarray, spacing: float, max_segments: int):
        # xy float[K, N, 2]
        K, N, _ = xy.shape
        self.xy = xy
        self.knots: list[np.ndarray] = []
        per_robot = max(2, max_segments // max(N, 1))
        for i in range(N):
            step = np.linalg.norm(np.diff(xy[:, i], axis=0), axis=-1)  # [K-1]
            dist = np.concatenate([[0.0], np.cumsum(step)])  # [K]
            # candidate knots each time the travelled distance passes a multiple of spacing ...
            bucket = np.floor(dist / spacing).astype(np.int64)
            cand = np.flatnonzero(np.diff(bucket, prepend=-1) > 0)
            # ... reduced to the bends of the path (straight runs become one segment)
            knots = cand[simplify_polyline(xy[cand, i], tol=spacing / 4)]
            if len(knots) > per_robot:  # thin uniformly so the whole path stays visible
                knots = knots[np.linspace(0, len(knots) - 1, per_robot).astype(np.int64)]
            self.knots.append(knots)

    def add_to(self, scene: mujoco.MjvScene, k: int, colors: np.ndarray, width_px: float) -> None:
        """Append line segments from each robot's knots up to row k (and its pose at k) to scene.

        GL lines, not capsules: a capsule is a shaded mesh and a few thousand of them cost
        llvmpipe several hundred ms per frame; lines cost almost nothing.
        """
        for i, knots in enumerate(self.knots):
            upto = knots[: np.searchsorted(knots, k, side="right")]
            pts = self.xy[np.append(upto, k), i]  # [M, 2]
            if len(pts) < 2:
                continue
            rgba = np.array([*colors[i, :3], 1.0], dtype=np.float32)
            for a, b in zip(pts[:-1], pts[1:]):
                if scene.ngeom >= scene.maxgeom:
                    return
                if a[0] == b[0] and a[1] == b[1]:
                    continue
                g = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
                mujoco.mjv_connector(
                    g,
                    mujoco.mjtGeom.mjGEOM_LINE,
                    width_px,
                    np.array([a[0], a[1], TRAIL_Z]),
                    np.array([b[0], b[1], TRAIL_Z]),
                )
                g.category = mujoco.mjtCatBit.mjCAT_DECOR
                scene.ngeom += 1


def _caption(frame: np.ndarray, text: str, font) -> np.ndarray:
    """Draw text in a dark box at the top-left of an RGB uint8[H, W, 3] frame."""

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    box = draw.textbbox((8, 6), text, font=font)
    draw.rectangle((box[0] - 4, box[1] - 3, box[2] + 4, box[3] + 3), fill=(20, 20, 20))
    draw.text((8, 6), text, fill=(255, 255, 255), font=font)
    return np.asarray(img)


def _font(height: int):

    try:
        return ImageFont.load_default(size=max(10, height // 26))
    except (TypeError, OSError):  # Pillow without FreeType: bitmap font
        return ImageFont.load_default()


def _open_renderer(model: mujoco.MjModel, height: int, width: int, max_geom: int) -> mujoco.Renderer:
    """An offscreen renderer, or an InputError saying why no GL context could be made."""
    try:
        return mujoco.Renderer(model, height, width, max_geom=max_geom)
    except Exception as exc:  # mujoco.FatalError, glfw/EGL/OSMesa errors: all mean "no usable context"
        backend = os.environ.get("MUJOCO_GL", "unset")
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(
            f"cannot create an offscreen OpenGL context (MUJOCO_GL={backend}: {first}); MuJoCo fixes its GL "
            "backend when first imported, so import tirl_phys.physics before mujoco, or set MUJOCO_GL=egl "
            f"(Debian: {gl.PACKAGES['egl']}) or MUJOCO_GL=osmesa ({gl.PACKAGES['osmesa']})"
        ) from None


class _Abort(BaseException):
    """Thrown into the ffmpeg writer when rendering fails: imageio-ffmpeg then kills ffmpeg instead of
    waiting for it to encode what it has buffered (minutes for large frames)."""


def _frame_writer(path: Path, width: int, height: int, fps: float):
    """imageio-ffmpeg's frame generator (libx264; quality 7: small files, no visible blocking on flat colours)."""
    import imageio_ffmpeg  # lazy: finds (or unpacks) the ffmpeg binary; only when a video is written

    gen = imageio_ffmpeg.write_frames(
        str(path), (width, height), fps=fps, codec="libx264", quality=7, macro_block_size=8, ffmpeg_log_level="error"
    )
    gen.send(None)  # starts ffmpeg
    return gen


def _abort(gen) -> None:
    """Stop ffmpeg now (killed, not drained) so that it neither keeps running nor writes after cleanup."""
    try:
        gen.throw(_Abort())
    except (_Abort, StopIteration):
        pass


MARKER_LEAD = 0.3  # s a marker shows before its event (the approach is visible)
MARKER_HOLD = 1.5  # s it stays after the event ended (long enough to notice at 30 fps)
MARKER_RGBA = {"contact": (0.95, 0.05, 0.05, 0.9), "margin": (1.0, 0.6, 0.0, 0.85), "safety": (0.85, 0.1, 0.85, 0.85)}


def _live_markers(markers, t: float) -> list[dict]:
    if not markers:
        return []
    live = [m for m in markers if m["time"] - MARKER_LEAD <= t <= m["time"] + m["duration"] + MARKER_HOLD]
    return sorted(live, key=lambda m: (m["kind"] != "contact", m["time"]))


def _add_markers(scene: mujoco.MjvScene, live: list[dict], cell: float) -> None:
    """A flat ring on the floor and a sphere above each live marker's position."""
    for m in live:
        if scene.ngeom + 2 > scene.maxgeom:
            return
        rgba = np.array(MARKER_RGBA.get(m["kind"], MARKER_RGBA["margin"]), dtype=np.float32)
        x, y = float(m["position"][0]), float(m["position"][1])
        for kind, size, z in (
            (mujoco.mjtGeom.mjGEOM_CYLINDER, [0.45 * cell, 0.002, 0.0], 0.004),
            (mujoco.mjtGeom.mjGEOM_SPHERE, [0.06 * cell, 0.0, 0.0], 0.35),
        ):
            g = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                g, kind, np.array(size, dtype=np.float64), np.array([x, y, z]), np.eye(3).reshape(-1), rgba
            )
            scene.ngeom += 1


def plan_progress(trace, rows: np.ndarray) -> np.ndarray | None:
    """int[F, N]: the plan step each robot has reached at trace rows ``rows`` (its own plan path, by cells).

    None unless the trace is a plan run whose robots need not move together (``adg``): there the recorded
    decision step is not where the robots are.  Robot i has reached step t when it stands on the cell its
    path enters at t (waits in the plan do not count as progress); it advances along its own path only.
    """
    plan = getattr(trace, "plan", None)
    info = getattr(trace, "info", None) or {}
    if plan is None or getattr(trace, "mode", "") != "plan" or info.get("executor") != "adg":
        return None

    pos = np.asarray(plan.positions, dtype=np.int64)  # [T+1, N, 2]
    T1, N, _ = pos.shape
    moved = np.concatenate([np.ones((1, N), dtype=bool), np.any(pos[1:] != pos[:-1], axis=-1)])  # [T+1, N]
    count = moved.sum(0)  # cells on each robot's deduplicated path
    M = int(count.max())
    path = np.zeros((N, M, 2), dtype=np.int64)
    when = np.zeros((N, M), dtype=np.int64)  # plan step at which the path enters each of its cells
    t_idx, r_idx = np.nonzero(moved)  # row-major over t: each robot's cells in time order
    order = np.lexsort((t_idx, r_idx))
    t_idx, r_idx = t_idx[order], r_idx[order]
    slot = np.arange(len(r_idx)) - np.repeat(np.cumsum(count) - count, count)
    path[r_idx, slot] = pos[t_idx, r_idx]
    when[r_idx, slot] = t_idx
    path[np.arange(M)[None, :] >= count[:, None]] = -1  # no cell past the end
    cells, _ = world_to_cell(np.asarray(trace.pose)[rows, :, :2], trace.scenario.shape, trace.scenario.cell_size)
    ptr = np.zeros(N, dtype=np.int64)
    out = np.zeros((len(rows), N), dtype=np.int64)
    ar = np.arange(N)
    for f in range(len(rows)):
        for _ in range(4):  # a fast video can pass a few cells between frames
            nxt = np.minimum(ptr + 1, count - 1)
            ptr = np.where(np.all(cells[f] == path[ar, nxt], axis=-1), nxt, ptr)
        out[f] = when[ar, ptr]
    return out


def caption_text(step: int, total: int, t: float, progress: np.ndarray | None) -> str:
    """ "step s/T   t = x.xx s", or with plan progress per robot "plan step lo-hi/T   t = ..." ."""
    if progress is None:
        return f"step {min(step + 1, total)}/{total}   t = {t:6.2f} s"
    lo, hi = int(progress.min()), int(progress.max())
    span = f"{lo}" if lo == hi else f"{lo}-{hi}"
    return f"plan step {span}/{total}   t = {t:6.2f} s"


def use_dots(style: str, shape: tuple[int, int], width: int, height: int) -> bool:
    """Whether ``style`` ("auto", "3d", "dots") renders the top-down dot map for a map of ``shape``."""
    if style not in STYLES:
        raise InputError(f"video style must be one of {', '.join(STYLES)}, got {style!r}")
    if style != "auto":
        return style == "dots"
    H, W = shape
    return min(width / (W + 2), height / (H + 2)) < DOTS_BELOW_PX


class _MapView:
    """World metres -> pixels of a top-down map of the scenario (one cell of wall all round), and its background."""

    def __init__(self, scenario, width: int, height: int):
        H, W = scenario.shape
        c = scenario.cell_size
        self.scale = min(width / ((W + 2) * c), height / ((H + 2) * c))  # px per metre
        self.ox = (width - (W + 2) * c * self.scale) / 2 + c * self.scale  # pixel x of world x = 0
        self.oy = (height - (H + 2) * c * self.scale) / 2 + c * self.scale  # pixel y of world y = H c
        self.H, self.c = H, c
        # background: each pixel's cell (nearest), -1 / H or W outside the map is the wall
        px = (np.arange(width) + 0.5 - self.ox) / (self.scale * c)  # [W_px] column coordinate
        py = (np.arange(height) + 0.5 - self.oy) / (self.scale * c)  # [H_px] row coordinate
        col = np.floor(px).astype(np.int64)
        row = np.floor(py).astype(np.int64)
        inside_c = (col >= 0) & (col < W)
        inside_r = (row >= 0) & (row < H)
        blocked = np.ones((height, width), dtype=bool)
        sub = scenario.obstacles[np.clip(row, 0, H - 1)][:, np.clip(col, 0, W - 1)]
        blocked[np.ix_(inside_r, inside_c)] = sub[np.ix_(inside_r, inside_c)]
        outside = ~(inside_r[:, None] & inside_c[None, :])
        img = np.empty((height, width, 3), dtype=np.uint8)
        img[:] = (222, 222, 216)
        img[blocked] = (92, 95, 108)
        img[outside & blocked] = (60, 62, 70)
        self.background = img

    def px(self, xy: np.ndarray) -> np.ndarray:
        """float[..., 2] metres -> float[..., 2] pixels (x right, y down)."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.stack([self.ox + xy[..., 0] * self.scale, self.oy + (self.H * self.c - xy[..., 1]) * self.scale], -1)


def _render_dots(trace, rows, writer, width, height, times, steps, total, markers, trails, progress, font, colors):
    """The top-down dot map: one frame per row of ``rows`` sent to ``writer``."""

    sc = trace.scenario
    view = _MapView(sc, width, height)
    pose = np.asarray(trace.pose, dtype=np.float64)
    pix = view.px(pose[..., :2])  # [K, N, 2]
    goals = view.px(cell_to_world_xy(sc))
    rgb = [tuple(int(255 * v) for v in col[:3]) for col in colors]
    dot = max(2.5, 0.35 * sc.cell_size * view.scale)  # px radius: the footprint, at least a visible dot
    edge = (20, 20, 20) if dot >= 4 else None  # an outline only where it leaves the colour visible
    tick = max(1.0, dot * 0.6)
    back = Image.fromarray(view.background)
    draw0 = ImageDraw.Draw(back)
    for i, (gx, gy) in enumerate(goals):  # goal ticks: small squares in the robot's colour (drawn once)
        draw0.rectangle((gx - tick, gy - tick, gx + tick, gy + tick), outline=rgb[i])
    record_dt = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    lag = max(1, int(round(DOT_TRAIL_S / max(record_dt, 1e-6))))
    stride = max(1, lag // 24)  # ~24 points a trail
    plan_steps = plan_progress(trace, rows)
    for f, k in enumerate(tqdm(rows, desc="render (dots)", unit="frame", disable=not progress, leave=False)):
        img = back.copy()
        draw = ImageDraw.Draw(img)
        if trails:
            idx = np.unique(np.append(np.arange(max(0, k - lag), k + 1, stride), k))
            if len(idx) > 1:
                for i in range(pix.shape[1]):
                    draw.line([tuple(p) for p in pix[idx, i]], fill=rgb[i], width=1)
        for i, (x, y) in enumerate(pix[k]):
            draw.ellipse((x - dot, y - dot, x + dot, y + dot), fill=rgb[i], outline=edge)
        live = _live_markers(markers, float(times[k]))
        for m in live:
            mx, my = view.px(np.asarray(m["position"][:2]))
            r = max(10.0, 0.9 * sc.cell_size * view.scale)  # visible among a thousand dots
            colour = (230, 20, 20) if m["kind"] == "contact" else (255, 150, 0)
            draw.ellipse((mx - r, my - r, mx + r, my + r), outline=colour, width=3)
        caption = caption_text(int(steps[k]), total, float(times[k]), None if plan_steps is None else plan_steps[f])
        if live:
            caption += "   " + live[0]["label"] + (f" (+{len(live) - 1})" if len(live) > 1 else "")
        writer.send(np.ascontiguousarray(_caption(np.asarray(img), caption, font)))


def cell_to_world_xy(scenario) -> np.ndarray:
    """Goal centres float[N, 2] (metres)."""

    return cell_to_world(scenario.goals, scenario.shape, scenario.cell_size)


def model_from_xml(xml: str, source: str) -> mujoco.MjModel:
    """A saved run's scene (its model.xml text), compiled here so that the GL backend is chosen before mujoco loads."""
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise InputError(f"{source}: MuJoCo cannot compile it ({str(exc).splitlines()[0]})") from None


def render_video(
    model: mujoco.MjModel,
    trace,
    path,
    width: int = 640,
    height: int = 480,
    fps: float | None = None,
    *,
    speed: float = 1.0,
    trails: bool = True,
    shadows: bool = False,
    progress: bool = True,
    markers: list[dict] | None = None,
    style: str = "auto",
) -> VideoInfo:
    """Render ``trace`` (a PhysicsTrace recorded in ``model``) to an H.264 MP4 at ``path``, atomically.

    fps: playback frame rate (default: the trace's record rate, at most 30); speed: sim seconds
    per video second; shadows: off by default (they halve the frame rate on llvmpipe and a
    directional light's shadow map shows acne on small layouts).  Each frame shows the trace row
    at or before its time: robots from ``trace.qpos``, trails from ``trace.pose``, the caption
    "step s/T  t = x.xx s" (the decision step being executed, 1-based, and the sim time).
    markers: contacts and margin violations ({time, duration, position [x, y, z], kind "contact" | "margin",
    label}) drawn where they happen (a red / orange ring and sphere) from MARKER_LEAD s before until
    MARKER_HOLD s after, with their label in the caption.
    style: "3d" (MuJoCo, shaded robots), "dots" (top-down map, robots as dots with trails; no OpenGL) or
    "auto" (dots when a cell gets fewer than ``DOTS_BELOW_PX`` pixels).
    """

    path = Path(path)
    qpos = np.asarray(trace.qpos, dtype=np.float64)  # [K, nq]
    pose = np.asarray(trace.pose, dtype=np.float64)  # [K, N, 3]
    times = np.asarray(trace.time, dtype=np.float64)  # [K]
    steps = np.asarray(trace.step, dtype=np.int64)  # [K]
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"trace qpos has shape {qpos.shape}, the model has nq={model.nq}")
    if width <= 0 or height <= 0 or speed <= 0:
        raise ValueError("width, height and speed must be positive")
    check_video_size(width, height)
    fps = float(fps) if fps else default_fps(getattr(trace, "record_dt", None))
    rows = frame_indices(times, fps, speed)  # [F]
    scenario = trace.scenario
    colors = robot_colors(pose.shape[1])
    # decision steps shown 1-based out of the run's total (step k is being executed at a sample)
    plan = getattr(trace, "plan", None)
    total = int(plan.horizon) if plan is not None else int(steps.max(initial=-1)) + 1
    if use_dots(style, scenario.shape, width, height):
        with atomic_path(path, suffix=path.suffix) as tmp:
            writer = _frame_writer(tmp, width, height, fps)
            t0 = time.perf_counter()
            try:
                _render_dots(trace, rows, writer, width, height, times, steps, total, markers, trails, progress,
                             _font(height), colors)  # fmt: skip
            except BaseException:
                _abort(writer)
                raise
            writer.close()
            elapsed = time.perf_counter() - t0
        n = len(rows)
        return VideoInfo(frames=n, fps=fps, seconds=n / fps, render_fps=n / max(elapsed, 1e-9), path=str(path))
    gl.require()
    plan_steps = plan_progress(trace, rows)

    vis = model.vis
    saved = (vis.quality.offsamples, vis.quality.shadowsize, vis.global_.offwidth, vis.global_.offheight)
    planes = np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    plane_spacing = model.geom_size[planes, 2].copy()
    renderer = None
    try:  # everything below changes the caller's model only until the finally clause
        vis.quality.offsamples = 0
        vis.quality.shadowsize = min(int(vis.quality.shadowsize), 1024)
        vis.global_.offwidth = max(int(vis.global_.offwidth), width)
        vis.global_.offheight = max(int(vis.global_.offheight), height)
        # MuJoCo draws a plane as a mesh of quads of side size[2]: a 22 m floor at 5 cm is ~200k quads
        # and costs llvmpipe ~40 ms a frame.  Under flat lighting ~20 quads a side look identical.
        model.geom_size[planes, 2] = np.maximum(plane_spacing, model.geom_size[planes, :2].max(axis=1) / 10)
        data = mujoco.MjData(model)
        cam = overview_camera(scenario.shape, scenario.cell_size, width / height, float(vis.global_.fovy))
        trail = _Trails(pose[..., :2], spacing=scenario.cell_size / 10, max_segments=MAX_TRAIL_SEGMENTS)
        font = _font(height)
        renderer = _open_renderer(model, height, width, max_geom=model.ngeom + MAX_TRAIL_SEGMENTS + 100)
        flags = renderer.scene.flags  # persist across update_scene calls
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0  # the floor is matte: the pass costs time and shows nothing
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0  # the camera looks down at the floor: no sky in view
        # the temporary file keeps the suffix: ffmpeg picks the container by it
        with atomic_path(path, suffix=path.suffix) as tmp:
            writer = _frame_writer(tmp, width, height, fps)
            t0 = time.perf_counter()
            try:
                for f, k in enumerate(
                    tqdm(rows, desc=f"render {path.name}", unit="frame", disable=not progress, leave=False)
                ):
                    data.qpos[:] = qpos[k]
                    mujoco.mj_kinematics(model, data)
                    mujoco.mj_comPos(model, data)
                    mujoco.mj_camlight(model, data)
                    renderer.update_scene(data, camera=cam)
                    if trails:
                        trail.add_to(renderer.scene, int(k), colors, width_px=max(2.0, height / 160))
                    live = _live_markers(markers, float(times[k]))
                    _add_markers(renderer.scene, live, scenario.cell_size)
                    frame = renderer.render()  # uint8[height, width, 3]
                    reached = None if plan_steps is None else plan_steps[f]
                    caption = caption_text(int(steps[k]), total, float(times[k]), reached)
                    if live:
                        caption += "   " + live[0]["label"] + (f" (+{len(live) - 1})" if len(live) > 1 else "")
                    writer.send(np.ascontiguousarray(_caption(frame, caption, font)))
            except BaseException:  # an error or Ctrl-C: ffmpeg is killed before atomic_path removes the file
                _abort(writer)
                raise
            writer.close()  # ffmpeg encodes what it has buffered and exits
            elapsed = time.perf_counter() - t0
    finally:
        if renderer is not None:
            renderer.close()
        vis.quality.offsamples, vis.quality.shadowsize, vis.global_.offwidth, vis.global_.offheight = saved
        model.geom_size[planes, 2] = plane_spacing
    n = len(rows)
    return VideoInfo(frames=n, fps=fps, seconds=n / fps, render_fps=n / max(elapsed, 1e-9), path=str(path))
