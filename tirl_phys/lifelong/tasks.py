"""The lifelong problem contract: a map, a team, and the stream of tasks it serves.

A **task** is one or more **errand** cells visited in order (LoRR 2023: one cell; later LoRR: several, e.g.
pick then drop); it is released at a step and, once revealed, assigned to one robot.  A :class:`TaskStream`
says where tasks come from:

- ``list``: a fixed list (a LoRR tasks file), ``wrap`` = cycle through it as LoRR's ``task_id % tasks.size()``;
- ``component``: POGEMA's lifelong recipe: each robot draws its next single-errand task uniformly from the free
  cells of its own connected component (never the cell it stands on), from its own generator seeded per robot;
- ``pickdrop``: warehouse tasks drawn from one seeded generator: a pick station cell, then a drop-off cell.

Assignment (``assignment``), over a revealed pool of ``reveal`` tasks:

- ``roundrobin`` (LoRR 2023): task k of the list goes to robot k mod teamSize; each robot sees its next
  ``reveal`` tasks (``reveal`` is per robot here, LoRR 2023's ``numTasksReveal``);
- ``greedy`` (LoRR 2023): the next free robot (lowest index first) takes the next task of the queue;
- ``nearest`` (greedy-nearest-free, our scheduler for LoRR 2024+ files, whose scheduling is the entrant's):
  the pool holds ``reveal`` = ceil(numTasksReveal x teamSize) revealed tasks; each free robot, lowest index
  first, takes the unassigned pool task whose first errand is nearest by BFS distance;
- ``own`` (``component`` streams): every robot has its own stream.

:class:`Dispatcher` is the run-time side (mutable, one per episode); the dataclasses are the contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..distance import UNREACHABLE, distance_tables
from ..errors import InputError
from ..scenario import DEFAULT_CELL_SIZE, _components

KINDS = ("list", "component", "pickdrop")
ASSIGNMENTS = ("roundrobin", "greedy", "nearest", "own")


@dataclass(frozen=True)
class Task:
    """One task: errand cells ((row, col), ...) visited in order, released at step ``release``."""

    id: int
    errands: tuple[tuple[int, int], ...]
    release: int = 0


@dataclass(frozen=True)
class DelayConfig:
    """LoRR's ``delayConfig``: each tick every robot not already held starts a delay with probability ``p_delay``
    (``bernoulli``) or Poisson(teamSize x p_delay) robots do (``poisson``); the delay lasts a duration drawn
    uniformly in [min, max] or from a Gaussian (mean min + span x mean_ratio, sd span x std_ratio), clamped."""

    seed: int = 0
    min_delay: int = 1
    max_delay: int = 1
    event_model: str = "bernoulli"
    p_delay: float = 0.0
    duration_model: str = "uniform"
    gauss_mean_ratio: float = 0.5
    gauss_std_ratio: float = 0.22

    def __post_init__(self) -> None:
        if self.min_delay <= 0 or self.max_delay < self.min_delay:
            raise InputError(f"delayConfig: need 0 < minDelay <= maxDelay, got {self.min_delay}, {self.max_delay}")
        if not 0.0 <= self.p_delay <= 1.0:
            raise InputError(f"delayConfig: pDelay must lie in [0, 1], got {self.p_delay}")
        if self.event_model not in ("bernoulli", "poisson"):
            raise InputError(f"delayConfig: eventModel must be bernoulli or poisson, got {self.event_model!r}")
        if self.duration_model not in ("uniform", "gaussian"):
            raise InputError(f"delayConfig: durationModel must be uniform or gaussian, got {self.duration_model!r}")


@dataclass(frozen=True)
class TaskStream:
    """Where tasks come from and how they are assigned (see the module docstring)."""

    kind: str
    assignment: str
    tasks: tuple[Task, ...] = ()  # kind "list"
    reveal: int = 1
    wrap: bool = True
    seed: int = 0  # kinds "component" and "pickdrop"
    picks: tuple[tuple[int, int], ...] = ()  # kind "pickdrop": pick station cells
    drops: tuple[tuple[int, int], ...] = ()  # kind "pickdrop": drop-off cells

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"task stream kind must be one of {KINDS}, got {self.kind!r}")
        if self.assignment not in ASSIGNMENTS:
            raise InputError(f"task assignment must be one of {ASSIGNMENTS}, got {self.assignment!r}")
        if self.kind == "list" and not self.tasks:
            raise InputError("a task list stream needs at least one task")
        if self.kind == "pickdrop" and (not self.picks or not self.drops):
            raise InputError("a pick/drop stream needs pick and drop-off cells")
        if self.reveal < 1:
            raise InputError(f"the revealed pool must hold at least one task, got {self.reveal}")


@dataclass(frozen=True, eq=False)
class LifelongProblem:
    """obstacles bool[H, W]; starts int[N, 2]; the task stream; LoRR's delays (None: none).

    ``unmodelled``: (field, value, what we do instead) for every input field the grid does not model (LoRR's
    rotation action model, ``agentCounter``, ``agentSize``): reported in every run's report, never dropped.
    """

    name: str
    obstacles: np.ndarray
    starts: np.ndarray
    stream: TaskStream
    cell_size: float = DEFAULT_CELL_SIZE
    delay: DelayConfig | None = None
    unmodelled: tuple[tuple[str, str, str], ...] = ()
    source: str | None = None
    info: dict = field(default_factory=dict)  # format, version, counts as the file states them

    def __post_init__(self) -> None:
        obs = np.asarray(self.obstacles, dtype=bool)
        st = np.asarray(self.starts, dtype=np.int64).reshape(-1, 2)
        where = f"{self.source}: " if self.source else ""
        H, W = obs.shape
        if len(st) == 0:
            raise InputError(f"{where}no robots")
        for i, (r, c) in enumerate(st.tolist()):
            if not (0 <= r < H and 0 <= c < W):
                raise InputError(f"{where}robot {i} start ({r}, {c}) is outside the {H}x{W} map")
            if obs[r, c]:
                raise InputError(f"{where}robot {i} start ({r}, {c}) is on an obstacle")
        flat = st[:, 0] * W + st[:, 1]
        if len(np.unique(flat)) != len(flat):
            _, first = np.unique(flat, return_index=True)
            dup = sorted(set(range(len(flat))) - set(first.tolist()))[0]
            raise InputError(f"{where}robot {dup} starts on a cell another robot starts on {tuple(st[dup])}")
        for name, arr in (("obstacles", obs), ("starts", st)):
            arr = np.array(arr, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def team_size(self) -> int:
        return int(len(self.starts))

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.obstacles.shape)


# ------------------------------------------------------------------------------------------- run time
class Dispatcher:
    """Hands tasks to free robots, one episode: ``assign(t, positions, free) -> [(robot, Task), ...]``."""

    def __init__(self, problem: LifelongProblem) -> None:
        self.problem = problem
        s = problem.stream
        self.stream = s
        N = problem.team_size
        self._next_id = 0
        self._comp = _components(problem.obstacles)  # int[H, W], -1 on obstacles
        if s.kind == "component":
            seeds = np.random.SeedSequence(s.seed).spawn(N)  # one generator per robot, seeded from the episode seed
            self._rngs = [np.random.default_rng(q) for q in seeds]
            self._cells: dict[int, np.ndarray] = {}
        elif s.kind == "pickdrop":
            self._rng = np.random.default_rng(s.seed)
        self._counter = [0] * N  # roundrobin: tasks handed to each robot so far
        self._cursor = 0  # list streams: next task index of the queue
        self._pool: list[Task] = []  # revealed, unassigned
        self.revealed = 0

    # -- sources
    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def _component_task(self, robot: int, here: tuple[int, int]) -> Task:
        comp = int(self._comp[here])
        cells = self._cells.get(comp)
        if cells is None:
            cells = self._cells[comp] = np.argwhere(self._comp == comp)
        if len(cells) < 2:
            return None  # a one-cell pocket: nothing to do, ever
        rng = self._rngs[robot]
        while True:  # uniform over the component, never the current cell
            g = tuple(int(v) for v in cells[int(rng.integers(len(cells)))])
            if g != here:
                return Task(self._new_id(), (g,), 0)

    def _pickdrop_task(self, t: int) -> Task:
        s = self.stream
        p = s.picks[int(self._rng.integers(len(s.picks)))]
        d = s.drops[int(self._rng.integers(len(s.drops)))]
        return Task(self._new_id(), (tuple(p), tuple(d)), t)

    def _queue_next(self, t: int) -> Task | None:
        s = self.stream
        if s.kind == "pickdrop":
            return self._pickdrop_task(t)
        k = self._cursor
        if k >= len(s.tasks) and not s.wrap:
            return None
        task = s.tasks[k % len(s.tasks)]
        if task.release > t:
            return None
        self._cursor += 1
        return Task(self._new_id(), task.errands, task.release)

    def _refill(self, t: int) -> None:
        while len(self._pool) < self.stream.reveal:
            task = self._queue_next(t)
            if task is None:
                break
            self._pool.append(task)
            self.revealed += 1

    # -- assignment
    def assign(self, t: int, positions: np.ndarray, free: list[int]) -> list[tuple[int, Task]]:
        """Tasks for the free robots (ascending index) at step t; a robot may get none (nothing revealed)."""
        s = self.stream
        out: list[tuple[int, Task]] = []
        if not free:
            return out
        if s.assignment == "own":
            for i in free:
                self._counter[i] += 1
                if self._counter[i] == 1 and i < len(s.tasks):  # the first goals the placement drew
                    self.revealed += 1
                    out.append((i, Task(self._new_id(), s.tasks[i].errands, 0)))
                    continue
                task = self._component_task(i, (int(positions[i, 0]), int(positions[i, 1])))
                if task is not None:
                    self.revealed += 1
                    out.append((i, task))
            return out
        if s.assignment == "roundrobin":
            N = self.problem.team_size
            for i in free:
                k = self._counter[i] * N + i
                if k >= len(s.tasks) and not s.wrap:
                    continue
                task = s.tasks[k % len(s.tasks)]
                if task.release > t:
                    continue
                self._counter[i] += 1
                self.revealed += 1
                out.append((i, Task(self._new_id(), task.errands, task.release)))
            return out
        self._refill(t)
        if s.assignment == "greedy":
            for i in free:
                if not self._pool:
                    break
                out.append((i, self._pool.pop(0)))
                self._refill(t)
            return out
        # nearest: each free robot takes the nearest revealed task (BFS from the robot's cell)
        H, W = self.problem.shape
        for i in free:
            if not self._pool:
                break
            d = distance_tables(self.problem.obstacles, positions[i][None])[0].reshape(-1)  # int32[H*W]
            first = np.array([task.errands[0][0] * W + task.errands[0][1] for task in self._pool])
            dist = d[first].astype(np.int64)
            dist[dist == UNREACHABLE] = np.iinfo(np.int64).max
            k = int(np.argmin(dist))
            if dist[k] == np.iinfo(np.int64).max:
                continue  # nothing reachable from this robot's component
            out.append((i, self._pool.pop(k)))
            self._refill(t)
        return out


def pool_size(reveal: float, team_size: int) -> int:
    """LoRR 2024+'s revealed pool: numTasksReveal x teamSize tasks (at least one)."""
    return max(1, int(math.ceil(reveal * team_size - 1e-9)))
