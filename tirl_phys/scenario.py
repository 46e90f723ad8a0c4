"""The Scenario contract: a map, the robots' starts and goals, and the cell size.

Both backends consume it: the grid world steps it, the physics layer builds a
MuJoCo scene from it.  It is validated on construction; every error message
names the file, the agent or the cell at fault.

Readers (picked by suffix in :meth:`Scenario.load`):
- ``.json``: ``{"name", "cell_size", "grid": ["..#.", ...], "starts": [[r, c], ...], "goals": [...]}``
- ``.scen`` (MovingAI; its ``.map`` is found beside it or by the name it gives); first N agents
- ``.npz`` benchmark file, one case: ``file.npz#K`` or ``case=K``
- ``.map`` (MovingAI) alone has no agents and is refused with that reason.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import write_text_atomic
from .errors import ScenarioError
from .json_config import check_keys, read_json

DEFAULT_CELL_SIZE = 0.5  # m: the AGV's cell (assets/agv/README.md); JSON, MovingAI and benchmark scenarios alike
MAX_CELL_SIZE = 10.0  # m: warehouse cells are 0.5-2 m; the physics run time grows with the cell (a cell move at the
# AGV's top speed takes ~20 s at 10 m, minutes at 1000 m), and MuJoCo's and ruckig's tolerances are metric
FREE_CHARS = frozenset(".GS")  # MovingAI: '.', 'G' ground, 'S' swamp are passable
OBSTACLE_CHARS = frozenset("#@TOW")


def _where(source: str | None) -> str:
    return f"{source}: " if source else ""


def _components(obstacles: np.ndarray) -> np.ndarray:
    """Label 4-connected free components (obstacles get -1)."""
    # lazy: scipy (a second to import) only once a scenario is built; the CLI imports this module for --help too
    from scipy.ndimage import label

    lab, _ = label(~obstacles, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    return np.where(obstacles, -1, lab)


#: the keys of a scenario JSON file: grid, starts and goals are required; cell_size (default 0.5 m) and name
#: (default: the file's stem) are optional.  Any other key is refused (a misspelt ``cel_size`` is no silent 0.5).
KEYS = ("grid", "starts", "goals", "cell_size", "name")


@dataclass(frozen=True, eq=False)
class Scenario:
    """obstacles bool[H, W]; starts, goals int[N, 2] as [row, col], 0-based; cell_size in metres."""

    obstacles: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    cell_size: float = DEFAULT_CELL_SIZE
    name: str = "scenario"
    source: str | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        where = _where(self.source)
        obs = np.asarray(self.obstacles)
        if obs.ndim != 2 or obs.size == 0:
            raise ScenarioError(f"{where}obstacles must be a non-empty 2-D array, got shape {obs.shape}")
        if obs.dtype != bool:
            if not np.issubdtype(obs.dtype, np.integer) or not np.isin(obs, (0, 1)).all():
                raise ScenarioError(f"{where}obstacles must be bool (or 0/1 integers), got dtype {obs.dtype}")
            obs = obs.astype(bool)
        H, W = obs.shape
        arrays = {}
        for what in ("starts", "goals"):
            raw = getattr(self, what)
            try:
                arr = np.asarray(raw)
            except Exception as exc:  # ragged nested lists
                raise ScenarioError(f"{where}{what} must be a list of [row, col] pairs ({exc})") from None
            if arr.size == 0:
                raise ScenarioError(f"{where}no agents: {what} is empty")
            if arr.ndim != 2 or arr.shape[1] != 2:
                raise ScenarioError(f"{where}{what} must have shape [N, 2], got {arr.shape}")
            if not np.issubdtype(arr.dtype, np.integer):
                if np.issubdtype(arr.dtype, np.floating) and np.all(np.mod(arr, 1) == 0):
                    arr = arr.astype(np.int64)
                else:
                    raise ScenarioError(f"{where}{what} must be integer [row, col] pairs, got dtype {arr.dtype}")
            arrays[what] = arr.astype(np.int64)
        starts, goals = arrays["starts"], arrays["goals"]
        if len(starts) != len(goals):
            raise ScenarioError(f"{where}{len(starts)} starts but {len(goals)} goals")
        try:
            cell = float(self.cell_size)
        except (TypeError, ValueError):
            raise ScenarioError(f"{where}cell_size must be a number, got {self.cell_size!r}") from None
        if not np.isfinite(cell) or cell <= 0:
            raise ScenarioError(f"{where}cell_size must be positive, got {self.cell_size!r}")
        if cell > MAX_CELL_SIZE:
            raise ScenarioError(
                f"{where}cell_size {cell:g} m is larger than the {MAX_CELL_SIZE:g} m this package supports "
                f"(the AGV's cell is {DEFAULT_CELL_SIZE:g} m)"
            )
        for what, arr in (("start", starts), ("goal", goals)):
            for i, (r, c) in enumerate(arr.tolist()):
                if not (0 <= r < H and 0 <= c < W):
                    raise ScenarioError(f"{where}agent {i} {what} ({r}, {c}) is outside the {H}x{W} map")
                if obs[r, c]:
                    raise ScenarioError(f"{where}agent {i} {what} ({r}, {c}) is on an obstacle")
            seen: dict[tuple[int, int], int] = {}
            for i, rc in enumerate(map(tuple, arr.tolist())):
                if rc in seen:
                    raise ScenarioError(f"{where}agents {seen[rc]} and {i} share the {what} cell {rc}")
                seen[rc] = i
        lab = _components(obs)
        for i, (s, g) in enumerate(zip(starts.tolist(), goals.tolist())):
            if lab[s[0], s[1]] != lab[g[0], g[1]]:
                raise ScenarioError(
                    f"{where}agent {i} goal ({g[0]}, {g[1]}) is unreachable from its start ({s[0]}, {s[1]})"
                )
        for name, arr in (("obstacles", obs), ("starts", starts), ("goals", goals)):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "cell_size", cell)
        object.__setattr__(self, "name", str(self.name))

    # ------------------------------------------------------------------ facts
    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.obstacles.shape)  # type: ignore[return-value]

    @property
    def num_agents(self) -> int:
        return len(self.starts)

    @property
    def density(self) -> float:
        return float(self.obstacles.mean())

    def summary(self) -> str:
        H, W = self.shape
        return f"{self.name}: {H}x{W} map, {self.num_agents} agents, obstacle density {self.density:.3f}"

    def with_agents(self, starts, goals, name: str | None = None) -> Scenario:
        return Scenario(self.obstacles, starts, goals, self.cell_size, name or self.name)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return (
            np.array_equal(self.obstacles, other.obstacles)
            and np.array_equal(self.starts, other.starts)
            and np.array_equal(self.goals, other.goals)
            and self.cell_size == other.cell_size
            and self.name == other.name
        )

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "cell_size": self.cell_size,
            "grid": ["".join("#" if o else "." for o in row) for row in self.obstacles],
            "starts": self.starts.tolist(),
            "goals": self.goals.tolist(),
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write JSON atomically (temporary file + rename)."""
        write_text_atomic(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, d: dict, source: str | None = None) -> Scenario:
        where = _where(source)
        if not isinstance(d, dict):
            raise ScenarioError(f"{where}expected a JSON object, got {type(d).__name__}")
        missing = [k for k in ("grid", "starts", "goals") if k not in d]
        if missing:
            raise ScenarioError(f"{where}missing key(s): {', '.join(missing)}")
        check_keys(d, KEYS, source, "scenario key", ScenarioError)  # a misspelt optional key is no silent default
        obstacles = parse_grid(d["grid"], source)
        return cls(
            obstacles,
            _pairs(d["starts"], "starts", source),
            _pairs(d["goals"], "goals", source),
            d.get("cell_size", 0.5),
            d.get("name", Path(source).stem if source else "scenario"),
            source=source,
        )

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path: str | os.PathLike, *, agents: int | None = None, case: int | None = None) -> Scenario:
        """Read a scenario; the reader is picked by suffix (``file.npz#K`` selects a case).

        ``agents``: keep the first N agents (every format; an error when the file holds fewer, or N < 1).
        """
        if agents is not None and (isinstance(agents, bool) or not isinstance(agents, int) or agents < 1):
            raise ScenarioError(f"{path}: --agents must be a whole number >= 1, got {agents!r}")
        sc = cls._load(path, agents, case)
        if agents is not None and agents != sc.num_agents:
            if agents > sc.num_agents:
                raise ScenarioError(
                    f"{path}: --agents {agents} asks for more agents than the file holds ({sc.num_agents})"
                )
            sc = Scenario(sc.obstacles, sc.starts[:agents], sc.goals[:agents], sc.cell_size, sc.name, source=sc.source)
        return sc

    @classmethod
    def _load(cls, path: str | os.PathLike, agents: int | None, case: int | None) -> Scenario:
        text = str(path)
        if "#" in text and text.rsplit("#", 1)[0].endswith(".npz"):
            text, k = text.rsplit("#", 1)
            try:
                case = int(k)
            except ValueError:
                raise ScenarioError(f"{path}: case index {k!r} is not an integer") from None
        p = Path(text)
        if not p.is_file():
            raise ScenarioError(f"{p}: no such file")
        suffix = p.suffix.lower()
        if suffix == ".json":
            return cls.from_dict(read_json(p, "scenario file", error=ScenarioError), str(p))
        if suffix == ".scen":
            return read_movingai_scen(p, agents)
        if suffix == ".npz":
            return read_npz_case(p, 0 if case is None else case)
        if suffix == ".map":
            raise ScenarioError(f"{p}: a .map holds no agents; pass its .scen file")
        raise ScenarioError(f"{p}: unknown scenario format {suffix!r} (expected .json, .scen or .npz)")


def _pairs(value, what: str, source: str | None) -> np.ndarray:
    where = _where(source)
    if not isinstance(value, list):
        raise ScenarioError(f"{where}{what} must be a list of [row, col] pairs")
    for i, v in enumerate(value):
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)):
            raise ScenarioError(f"{where}{what}[{i}] must be a [row, col] pair of integers, got {v!r}")
    return np.asarray(value, dtype=np.int64).reshape(-1, 2)


def parse_grid(rows, source: str | None = None) -> np.ndarray:
    """ASCII rows -> bool[H, W] ('.' free, '#' and MovingAI '@', 'T', 'O', 'W' obstacles)."""
    where = _where(source)
    if isinstance(rows, str):
        rows = rows.strip("\n").splitlines()
    if not isinstance(rows, list) or not rows:
        raise ScenarioError(f"{where}grid is empty")
    if not all(isinstance(r, str) for r in rows):
        raise ScenarioError(f"{where}grid must be a list of strings")
    width = len(rows[0])
    if width == 0:
        raise ScenarioError(f"{where}grid row 0 is empty")
    out = np.zeros((len(rows), width), dtype=bool)
    for r, row in enumerate(rows):
        if len(row) != width:
            raise ScenarioError(f"{where}grid is ragged: row {r} has {len(row)} cells, row 0 has {width}")
        for c, ch in enumerate(row):
            if ch in OBSTACLE_CHARS:
                out[r, c] = True
            elif ch not in FREE_CHARS:
                raise ScenarioError(f"{where}unknown character {ch!r} at cell ({r}, {c})")
    return out


def read_movingai_header(path: str | os.PathLike) -> tuple[int, int, list[tuple[int, str]]]:
    """A MovingAI .map file's height, width and non-empty map rows as (1-based line number, text)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read ({exc.strerror})") from None
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        i += 1
    if i == len(lines):
        raise ScenarioError(f"{p}: not a MovingAI map (no 'map' line)")
    try:
        H, W = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise ScenarioError(f"{p}: header must give integer height and width") from None
    rows = [(n + 1, ln.rstrip("\r")) for n, ln in enumerate(lines[i + 1 :], i + 1) if ln.strip()]
    return H, W, rows


def read_movingai_map(path: str | os.PathLike) -> np.ndarray:
    """A MovingAI .map file -> bool[H, W]."""
    H, W, rows = read_movingai_header(path)
    grid = parse_grid([text for _, text in rows], str(path))
    if grid.shape != (H, W):
        raise ScenarioError(f"{path}: header says {H}x{W} but the map is {grid.shape[0]}x{grid.shape[1]}")
    return grid


def read_movingai_scen(path: str | os.PathLike, agents: int | None = None) -> Scenario:
    """MovingAI .scen (+ its .map): the first ``agents`` entries (all when None).

    MovingAI gives (x, y) = (col, row); they are converted to [row, col].
    """
    p = Path(path)
    lines = [ln for ln in p.read_text().splitlines() if ln.strip()]
    if not lines or not lines[0].lower().startswith("version"):
        raise ScenarioError(f"{p}: not a MovingAI scenario (no 'version' line)")
    starts, goals, sizes, map_name = [], [], [], None
    for lineno, ln in enumerate(lines[1:], start=2):
        parts = ln.split("\t") if "\t" in ln else ln.split()
        if len(parts) < 8:
            raise ScenarioError(f"{p}:{lineno}: expected 9 fields, got {len(parts)}")
        map_name = map_name or parts[1]
        try:
            sx, sy, gx, gy = (int(v) for v in parts[4:8])
        except ValueError:
            raise ScenarioError(f"{p}:{lineno}: start/goal coordinates must be integers") from None
        try:
            sizes.append((lineno, int(parts[3]), int(parts[2])))  # (line, height, width) the entry was made for
        except ValueError:
            raise ScenarioError(f"{p}:{lineno}: map width and height must be integers") from None
        starts.append([sy, sx])
        goals.append([gy, gx])
        if agents is not None and len(starts) == agents:
            break
    if agents is not None and len(starts) < agents:
        raise ScenarioError(f"{p}: --agents {agents} asks for more agents than the file holds ({len(starts)})")
    candidates = [p.with_suffix(".map"), p.parent / str(map_name), p.parent / Path(str(map_name)).name]
    if p.name.endswith(".map.scen"):
        candidates.insert(0, p.parent / p.name[: -len(".scen")])
    for cand in candidates:
        if cand.is_file():
            obstacles = read_movingai_map(cand)
            break
    else:
        raise ScenarioError(f"{p}: its map {map_name!r} was not found beside it")
    for lineno, H, W in sizes:
        if (H, W) != obstacles.shape:
            raise ScenarioError(
                f"{p}:{lineno}: the entry is for a {W}x{H} (width x height) map, but {cand.name} is "
                f"{obstacles.shape[1]}x{obstacles.shape[0]}"
            )
    name = f"{p.stem}-{len(starts)}"
    return Scenario(obstacles, np.array(starts), np.array(goals), DEFAULT_CELL_SIZE, name, source=str(p))


def read_npz_case(path: str | os.PathLike, case: int) -> Scenario:
    """One case of a benchmark .npz (maps uint8[K, L, L], starts/goals int[K, n, 2])."""
    p = Path(path)
    try:
        with np.load(p) as d:
            maps, starts, goals = d["maps"], d["starts"], d["goals"]
    except KeyError as exc:
        raise ScenarioError(f"{p}: benchmark file lacks array {exc}") from None
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{p}: not a readable .npz ({exc})") from None
    if not (0 <= case < len(maps)):
        raise ScenarioError(f"{p}: case {case} out of range 0..{len(maps) - 1}")
    return Scenario(
        maps[case].astype(bool), starts[case], goals[case], DEFAULT_CELL_SIZE, f"{p.stem}#{case}", source=f"{p}#{case}"
    )
