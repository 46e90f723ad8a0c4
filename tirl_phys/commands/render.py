"""``tirl-phys render DIR``: re-render the video of a saved physics run (no re-simulation).

DIR is a run folder written by ``simulate``/``validate``/``reproduce`` (trace.npz, trace.json, model.xml,
audit.json).  The scene is recompiled from DIR/model.xml and the recorded poses are replayed, with the
contacts, margin events and safety stops of DIR/audit.json marked, at another size, speed or style: e.g. a
large warehouse as robots-as-dots (``--style dots``, the default for maps that get under 8 pixels a cell).
Writes DIR/video.mp4 unless ``--out``.  Exit 0 on success, 2 on bad input.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError
from ..physics.executors.orca import video_view
from ..physics.render import model_from_xml, render_video
from ..physics.run import VIDEO, marker_list, video_speed
from ..physics.trace import PhysicsTrace
from ._options import add_video_options, video_options

NAME = "render"
HELP = "re-render the video of a saved physics run (DIR from 'tirl-phys simulate'), e.g. at another size or style"


def add_arguments(p) -> None:
    p.add_argument("dir", help="run folder written by 'tirl-phys simulate' (trace.npz, model.xml, audit.json)")
    p.add_argument("--out", default=None, help="video file to write (default DIR/video.mp4)")
    add_video_options(p)
    p.add_argument(
        "--style",
        choices=("auto", "3d", "dots"),
        default="auto",
        help="3d: MuJoCo's shaded robots; dots: top-down map, robots as dots with trails (no OpenGL); "
        "auto (default): dots when a cell gets under 8 pixels",
    )


def run(args) -> int:
    d = Path(args.dir)
    if not d.is_dir():
        raise InputError(f"{d}: no such run folder")
    for name in ("trace.npz", "trace.json", "model.xml"):
        if not (d / name).is_file():
            raise InputError(f"{d}: {name} is missing (not a run folder written by 'tirl-phys simulate')")
    (width, height), speed = video_options(args)
    trace = PhysicsTrace.load(d)
    model = model_from_xml(trace.model_xml, f"{d}/model.xml")
    margins = []
    if (d / "audit.json").is_file():
        try:
            margins = json.loads((d / "audit.json").read_text()).get("margin_events", [])
        except json.JSONDecodeError as exc:
            raise InputError(f"{d}/audit.json: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    view = trace
    if trace.info.get("executor") == "orca":  # ORCA has no decision steps: its video counts nominal cell moves
        view = video_view(trace)
    out = Path(args.out) if args.out else d / VIDEO
    info = render_video(
        model,
        view,
        out,
        width=width,
        height=height,
        speed=speed or video_speed(trace.duration),
        markers=marker_list(trace, margins),
        style=args.style,
    )
    print(
        f"{out}: {info.frames} frames at {info.fps:g} fps ({info.seconds:.1f} s), rendered at {info.render_fps:.0f} fps"
    )
    return 0
