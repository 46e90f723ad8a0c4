"""The batched lifelong grid env: the project's step rules (:func:`tirl_phys.rules.step_batch`), goals replaced on
arrival, LoRR's delays, and the counters a fleet planner asks for.

B problems of one map shape, N robots each (like :class:`tirl_phys.grid.env.BatchGridEnv`).  Each step:

1. robots held by a delay (LoRR's ``delayConfig``: sampled after the previous step) are made to stay;
2. the joint action goes through the one step rules (bounces, swaps, vertex conflicts as everywhere else);
3. a robot standing on its current errand cell has finished that errand; after its task's last errand the task
   is finished and the robot is free; free robots get their next task from the problem's :class:`Dispatcher`;
   a robot with no task has its own cell as goal and counts as idle;
4. the counters: errands / tasks finished this step, per-robot idle steps (no task), waits (a robot with a task
   that did not move: the congestion heat map counts them per cell), held steps, bounces (a rules violation by
   the solver: planners must produce none).

``goal_changed`` bool[B, N] says whose goal changed in the last step (observers and planners update only those).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError
from ..observation import BatchObserver
from ..rules import STAY, step_batch
from .tasks import DelayConfig, Dispatcher, LifelongProblem, Task


class DelayClock:
    """LoRR's DelayGenerator: per tick, robots not already held start a delay (bernoulli or poisson events)."""

    def __init__(self, config: DelayConfig, robots: int) -> None:
        self.c = config
        self.n = robots
        self.rng = np.random.default_rng(config.seed)
        self.remaining = np.zeros(robots, dtype=np.int64)
        self.events = 0

    def _duration(self) -> int:
        c = self.c
        if c.min_delay == c.max_delay:
            return c.min_delay
        if c.duration_model == "uniform":
            return int(self.rng.integers(c.min_delay, c.max_delay + 1))
        span = c.max_delay - c.min_delay
        mean, sd = c.min_delay + span * c.gauss_mean_ratio, span * c.gauss_std_ratio
        d = mean if sd <= 0 else self.rng.normal(mean, sd)
        return int(np.clip(round(d), c.min_delay, c.max_delay))

    def tick(self) -> np.ndarray:
        """Advance one tick; bool[N]: the robots held for the next step."""
        self.remaining = np.maximum(self.remaining - 1, 0)
        avail = np.flatnonzero(self.remaining == 0)
        if len(avail):
            if self.c.event_model == "bernoulli":
                chosen = avail[self.rng.random(len(avail)) < self.c.p_delay]
            else:
                k = min(int(self.rng.poisson(self.n * self.c.p_delay)), len(avail))
                chosen = self.rng.permutation(avail)[:k]
            for i in chosen.tolist():
                self.remaining[i] = self._duration()
                self.events += 1
        return self.remaining > 0


class LifelongObserver(BatchObserver):
    """The policy's observations with goals that change.

    :meth:`BatchObserver.retarget` rewrites only the robots whose goal moved, and also refreshes the goals the
    cost-to-go channels of ``tirl_m`` read (an override here once wrote the heuristic bits only, so those
    channels kept the old goal's distances).
    """


class BatchLifelongEnv:
    """B lifelong problems of one map shape (see the module docstring)."""

    def __init__(self, problems: Sequence[LifelongProblem], record: bool = False) -> None:
        if not problems:
            raise InputError("no lifelong problems")
        shapes = {p.shape for p in problems}
        teams = {p.team_size for p in problems}
        if len(shapes) != 1 or len(teams) != 1:
            raise InputError("a batch of lifelong problems needs one map shape and one team size")
        self.problems = list(problems)
        self.obstacles = np.stack([p.obstacles for p in problems])  # bool[B, H, W]
        self.B, self.N = len(problems), problems[0].team_size
        self.shape = problems[0].shape
        self.record = record
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        B, N = self.B, self.N
        H, W = self.shape
        self.t = 0
        self.positions = np.stack([p.starts for p in self.problems]).astype(np.int64)  # [B, N, 2]
        self.goals = self.positions.copy()
        self.prev_actions = np.zeros((B, N), dtype=np.int64)
        self.tasks: list[list[Task | None]] = [[None] * N for _ in range(B)]
        self.errand = np.zeros((B, N), dtype=np.int64)  # index of the current errand of the current task
        self.dispatchers = [Dispatcher(p) for p in self.problems]
        self.delays = [
            DelayClock(p.delay, N) if p.delay is not None and p.delay.p_delay > 0 else None for p in self.problems
        ]
        self.held = np.zeros((B, N), dtype=bool)
        self.errands_done = np.zeros((B, N), dtype=np.int64)
        self.tasks_done = np.zeros((B, N), dtype=np.int64)
        self.idle = np.zeros((B, N), dtype=np.int64)
        self.waits = np.zeros((B, N), dtype=np.int64)
        self.held_steps = np.zeros((B, N), dtype=np.int64)
        self.bounces = np.zeros(B, dtype=np.int64)
        self.heat_waits = np.zeros((B, H, W), dtype=np.int64)
        self.heat_visits = np.zeros((B, H, W), dtype=np.int64)
        self.errands_per_step: list[np.ndarray] = []  # int[B] per step
        self.tasks_per_step: list[np.ndarray] = []
        self.history: list[np.ndarray] = [self.positions.copy()] if self.record else []
        self.events: list[tuple] = []  # (t, b, robot, task id, errand index, (r, c), "errand" | "task")
        self.assigned: list[tuple] = []  # (t, b, robot, task id, errands)
        self.goal_changed = np.ones((B, N), dtype=bool)
        self._assign()
        self._tick_delays()

    def _set_goal(self, b: int, i: int) -> None:
        task = self.tasks[b][i]
        self.goals[b, i] = self.positions[b, i] if task is None else task.errands[int(self.errand[b, i])]
        self.goal_changed[b, i] = True

    def _assign(self) -> None:
        for b in range(self.B):
            free = [i for i in range(self.N) if self.tasks[b][i] is None]
            if not free:
                continue
            for i, task in self.dispatchers[b].assign(self.t, self.positions[b], free):
                self.tasks[b][i] = task
                self.errand[b, i] = 0
                if self.record:
                    self.assigned.append((self.t, b, i, task.id, task.errands))
            for i in free:
                self._set_goal(b, i)
            # a task whose first errand is the robot's own cell is an errand finished at once (next step's check)

    def _tick_delays(self) -> None:
        for b, clock in enumerate(self.delays):
            if clock is not None:
                self.held[b] = clock.tick()

    @property
    def has_task(self) -> np.ndarray:
        """bool[B, N]: robots with a task."""
        return np.array([[t is not None for t in row] for row in self.tasks], dtype=bool)

    # ------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> np.ndarray:
        """Apply int[B, N] actions (held robots stay); returns bool[B, N] bounced (a rules violation)."""
        a = np.array(actions, dtype=np.int64).reshape(self.B, self.N)
        a[self.held] = STAY
        self.held_steps += self.held
        busy = self.has_task
        res = step_batch(self.obstacles, self.positions, self.goals, a)
        stayed = np.all(res.positions == self.positions, axis=-1)
        self.idle += ~busy
        wait = busy & stayed & ~self.held
        self.waits += wait
        bb, ii = np.nonzero(wait)
        pos = res.positions
        np.add.at(self.heat_waits, (bb, pos[bb, ii, 0], pos[bb, ii, 1]), 1)
        bi = np.repeat(np.arange(self.B), self.N)
        np.add.at(self.heat_visits, (bi, pos[..., 0].ravel(), pos[..., 1].ravel()), 1)
        self.bounces += res.bounced.sum(axis=1)
        self.positions = pos
        self.prev_actions = np.where(stayed, STAY, a)
        self.t += 1
        self.goal_changed[:] = False
        arrived = busy & np.all(pos == self.goals, axis=-1)
        e_step = np.zeros(self.B, dtype=np.int64)
        t_step = np.zeros(self.B, dtype=np.int64)
        for b, i in zip(*np.nonzero(arrived)):
            b, i = int(b), int(i)
            task = self.tasks[b][i]
            k = int(self.errand[b, i])
            self.errands_done[b, i] += 1
            e_step[b] += 1
            last = k + 1 == len(task.errands)
            if self.record:
                cell = tuple(int(v) for v in self.goals[b, i])
                self.events.append((self.t, b, i, task.id, k, cell, "task" if last else "errand"))
            if last:
                self.tasks[b][i] = None
                self.tasks_done[b, i] += 1
                t_step[b] += 1
            else:
                self.errand[b, i] = k + 1
            self._set_goal(b, i)
        self.errands_per_step.append(e_step)
        self.tasks_per_step.append(t_step)
        self._assign()
        self._tick_delays()
        if self.record:
            self.history.append(self.positions.copy())
        return res.bounced

    # ----------------------------------------------------------------- counts
    def throughput(self) -> np.ndarray:
        """float[B]: errands finished per step so far (POGEMA's goals reached per step)."""
        return self.errands_done.sum(axis=1) / max(self.t, 1)
