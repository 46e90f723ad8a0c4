"""Readers for League of Robot Runners (LoRR) problem files (2023 and 2024+ formats).

A problem JSON names a MovingAI-style map (``mapFile``), an agents file (``agentFile``) and a tasks file
(``taskFile``), paths relative to the JSON (a Windows ``\\`` separator is accepted), with ``teamSize`` and
``numTasksReveal``.  2023 files add ``taskAssignmentStrategy`` (``roundrobin`` | ``greedy``); later ones
``version``, ``agentCounter``, ``agentSize`` and ``delayConfig``.  Locations are linearised, row * width + col.

- map: header ``type``, ``height``, ``width``, then ``map``; ``@ T O W #`` obstacles, ``. E S G`` free
  (``E`` emitters and ``S`` service points are traversable);
- agents file: a count line, then one location per line; the first ``teamSize`` robots are used (the room
  example's file holds 250 for a team of 150, as LoRR reads it);
- tasks file: a count line, then one location (2023) or comma-separated errand locations (later) per line;
  lines starting with ``#`` are comments.

Every error is one line naming the file and line (InputError, exit 2): counts that disagree, a location off
the map or on an obstacle, an errand no robot can reach, an unknown strategy.  Fields the grid does not model
are kept in :attr:`LifelongProblem.unmodelled` and printed in every report.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..json_config import check_keys, read_json
from ..scenario import DEFAULT_CELL_SIZE, _components, read_movingai_header
from .tasks import DelayConfig, LifelongProblem, Task, TaskStream, pool_size

MAP_FREE = frozenset(".GSE")
MAP_OBSTACLE = frozenset("@TOW#")
STRATEGIES = {"roundrobin": "roundrobin", "greedy": "greedy"}
KNOWN = {"mapFile", "agentFile", "teamSize", "taskFile", "numTasksReveal", "taskAssignmentStrategy", "version"}
DELAY_KEYS = {
    "seed": "seed",
    "minDelay": "min_delay",
    "maxDelay": "max_delay",
    "eventModel": "event_model",
    "pDelay": "p_delay",
    "durationModel": "duration_model",
    "gaussMeanRatio": "gauss_mean_ratio",
    "gaussStdRatio": "gauss_std_ratio",
}


def _lines(path: Path) -> list[tuple[int, str]]:
    """(1-based line number, stripped text) of the non-empty, non-comment lines."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    out = []
    for k, ln in enumerate(text.splitlines(), 1):
        s = ln.strip()
        if s and not s.startswith("#"):
            out.append((k, s))
    return out


def read_map(path: Path) -> np.ndarray:
    """A LoRR / MovingAI map -> bool[H, W] obstacles (errors name the file and line)."""
    H, W, rows = read_movingai_header(path)
    if len(rows) != H:
        raise InputError(f"{path}: the header says height {H} but the map has {len(rows)} rows")
    obst = np.zeros((H, W), dtype=bool)
    for r, (line, text) in enumerate(rows):
        if len(text) != W:
            raise InputError(f"{path}:{line}: row of {len(text)} cells, the header says width {W}")
        for c, ch in enumerate(text):
            if ch in MAP_OBSTACLE:
                obst[r, c] = True
            elif ch not in MAP_FREE:
                raise InputError(f"{path}:{line}: unknown map character {ch!r} at column {c}")
    return obst


def _cell(loc: int, obst: np.ndarray, path: Path, line: int, what: str) -> tuple[int, int]:
    H, W = obst.shape
    if not 0 <= loc < H * W:
        raise InputError(f"{path}:{line}: {what} location {loc} is off the {H}x{W} map (0..{H * W - 1})")
    r, c = divmod(loc, W)
    if obst[r, c]:
        raise InputError(f"{path}:{line}: {what} location {loc} = (row {r}, col {c}) is on an obstacle")
    return r, c


def _int(text: str, path: Path, line: int, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise InputError(f"{path}:{line}: {what} must be an integer, got {text!r}") from None


def _counted(path: Path, what: str) -> tuple[int, list[tuple[int, str]]]:
    lines = _lines(path)
    if not lines:
        raise InputError(f"{path}: empty {what} file (no count line)")
    line, text = lines[0]
    n = _int(text, path, line, f"the {what} count")
    body = lines[1:]
    if n != len(body):
        raise InputError(f"{path}:{line}: the file states {n} {what} but lists {len(body)}")
    return n, body


def _resolve(base: Path, name: object, key: str, src: Path) -> Path:
    if not isinstance(name, str) or not name:
        raise InputError(f"{src}: {key} must be a file name, got {name!r}")
    return base / name.replace("\\", "/")


def read_lorr(path: str | Path, cell_size: float = DEFAULT_CELL_SIZE) -> LifelongProblem:
    """A LoRR problem JSON -> :class:`LifelongProblem` (the counts as the files state them in ``info``)."""
    src = Path(path)
    data = read_json(src, "LoRR problem file", obj=True)
    for key in ("mapFile", "agentFile", "teamSize", "taskFile"):
        if key not in data:
            raise InputError(f"{src}: missing field {key!r}")
    base = src.parent
    map_path = _resolve(base, data["mapFile"], "mapFile", src)
    agent_path = _resolve(base, data["agentFile"], "agentFile", src)
    task_path = _resolve(base, data["taskFile"], "taskFile", src)
    team = data["teamSize"]
    if not isinstance(team, int) or isinstance(team, bool) or team < 1:
        raise InputError(f"{src}: teamSize must be a positive integer, got {team!r}")
    reveal_raw = data.get("numTasksReveal", 1)
    if not isinstance(reveal_raw, (int, float)) or isinstance(reveal_raw, bool) or reveal_raw <= 0:
        raise InputError(f"{src}: numTasksReveal must be a positive number, got {reveal_raw!r}")
    strategy = data.get("taskAssignmentStrategy")
    fmt = "2023" if strategy is not None else "2024+"
    if strategy is not None and strategy not in STRATEGIES:
        raise InputError(
            f"{src}: taskAssignmentStrategy {strategy!r} is not one we model (known: {', '.join(STRATEGIES)})"
        )

    obst = read_map(map_path)
    n_agents, body = _counted(agent_path, "agents")
    if n_agents < team:
        raise InputError(f"{agent_path}: teamSize is {team} but the file holds {n_agents} robots")
    starts = [
        _cell(_int(t, agent_path, ln, "agent"), obst, agent_path, ln, f"robot {i}")
        for i, (ln, t) in enumerate(body[:team])
    ]
    seen: dict[tuple[int, int], int] = {}
    for i, ((ln, _), rc) in enumerate(zip(body[:team], starts)):
        if rc in seen:
            raise InputError(f"{agent_path}:{ln}: robot {i} starts on robot {seen[rc]}'s cell {rc}")
        seen[rc] = i

    n_tasks, tbody = _counted(task_path, "tasks")
    comp = _components(obst)
    robot_comps = {int(comp[r, c]) for r, c in starts}
    tasks = []
    multi = False
    for k, (ln, text) in enumerate(tbody):
        parts = [p.strip() for p in text.split(",") if p.strip()]
        if not parts:
            raise InputError(f"{task_path}:{ln}: a task with no errand")
        multi |= len(parts) > 1
        errands = tuple(_cell(_int(p, task_path, ln, "errand"), obst, task_path, ln, f"task {k} errand") for p in parts)
        comps = {int(comp[r, c]) for r, c in errands}
        if len(comps) > 1 or not comps <= robot_comps:
            raise InputError(f"{task_path}:{ln}: task {k} has an errand no robot can reach from its start")
        if strategy == "roundrobin":
            if int(comp[starts[k % team]]) not in comps:
                raise InputError(f"{task_path}:{ln}: task {k} (robot {k % team}'s) is unreachable from that robot")
        elif len(robot_comps) > 1:
            raise InputError(f"{task_path}:{ln}: robots in several free components: any robot may get task {k}")
        tasks.append(Task(k, errands, 0))

    if strategy == "roundrobin":
        stream = TaskStream("list", "roundrobin", tuple(tasks), reveal=max(1, int(reveal_raw)), wrap=True)
    elif strategy == "greedy":
        stream = TaskStream("list", "greedy", tuple(tasks), reveal=max(1, int(reveal_raw)) * team, wrap=False)
    else:
        stream = TaskStream("list", "nearest", tuple(tasks), reveal=pool_size(float(reveal_raw), team), wrap=True)

    unmodelled = []
    if fmt == "2024+":
        unmodelled.append(
            (
                "action model",
                "rotation (forward / rotate / wait, LoRR 2024+)",
                "4-connected moves (stay, up, down, left, right); LoRR's best-known throughputs are not comparable",
            )
        )
        unmodelled.append(("task scheduling", "the entrant's scheduler", "greedy-nearest-free over the revealed pool"))
    if "agentCounter" in data:
        unmodelled.append(("agentCounter", repr(data["agentCounter"]), "one grid step per action"))
    if "agentSize" in data:
        unmodelled.append(("agentSize", repr(data["agentSize"]), "one robot per cell (the AGV's footprint in physics)"))
    for key in sorted(set(data) - KNOWN - {"agentCounter", "agentSize", "delayConfig"}):
        unmodelled.append((key, repr(data[key]), "ignored (not a field we know)"))

    delay = None
    dc = data.get("delayConfig")
    if dc is not None:
        if not isinstance(dc, dict):
            raise InputError(f"{src}: delayConfig must be an object")
        check_keys(dc, DELAY_KEYS, src, "delayConfig field")
        delay = DelayConfig(**{DELAY_KEYS[k]: v for k, v in dc.items()})

    info = {
        "format": fmt,
        "version": data.get("version"),
        "team_size": team,
        "agents_in_file": n_agents,
        "tasks_in_file": n_tasks,
        "multi_errand": multi,
        "num_tasks_reveal": reveal_raw,
        "task_assignment": stream.assignment,
        "map": f"{obst.shape[0]}x{obst.shape[1]}",
    }
    return LifelongProblem(
        name=src.stem,
        obstacles=obst,
        starts=np.array(starts, dtype=np.int64),
        stream=stream,
        cell_size=cell_size,
        delay=delay,
        unmodelled=tuple(unmodelled),
        source=str(src),
        info=info,
    )
