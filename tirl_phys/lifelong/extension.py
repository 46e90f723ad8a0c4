"""Plans extended while the robots drive: the ADG executor with a lifelong planner behind it.

RHCR's scheme on the robots: the planner commits a plan of some grid steps, the AGVs drive it through its Action
Dependency Graph (no barrier: each robot starts a move once the robots it depends on have cleared the cell) and,
when the lowest robot (the one furthest behind in plan steps) reaches ``plan length - commit horizon``, the
planner extends the plan by ``extend`` steps from the committed future configuration (the plan's last one) and
the graph gets the new moves appended.  No robot waits for a global barrier: robots ahead keep driving the moves
already committed while the plan grows behind them; a robot stops only when it has driven every committed move
(it then waits at its last cell, counted as *starved* time).

Appending is exact: the graph of a plan prefix is the prefix of the plan's graph (a move's dependencies are on
visits that ended at or before its step), and the new moves' dependencies are computed from the window of the
plan from the lowest robot's step on (every move before that step is done, so a dependency on it is met).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..physics.executors.adg import (
    DELAY,
    DONE,
    GATE,
    IDLE,
    MOVE,
    SETTLE,
    TURN,
    ActionDependencyGraph,
    AdgExecutor,
    GraphRun,
    Move,
    executed_plan,
)
from ..plan import Plan

PHASES = {IDLE: "idle", DELAY: "delay", TURN: "turn", GATE: "gate", MOVE: "move", SETTLE: "settle", DONE: "starved"}

#: extender(k) -> int[k', N, 2] the next configurations (k' <= k), or None when the planner stops
Extender = Callable[[int], "np.ndarray | None"]


def append_moves(graph: ActionDependencyGraph, positions: np.ndarray, s0: int, t_old: int) -> ActionDependencyGraph:
    """``graph`` (of the plan positions[: t_old + 1]) with the moves of steps >= t_old of positions int[T+1, N, 2].

    ``s0`` <= t_old: every move of a step before s0 is done, so the new moves' dependencies are computed on the
    window positions[s0:] alone (a dependency on a visit that ended before s0 is met already)."""
    window = ActionDependencyGraph.from_plan(Plan(positions[s0:]))
    N = positions.shape[1]
    # per robot: how many of its moves lie before s0 (the window's move k is the global move offset + k)
    offset = [sum(1 for mv in graph.moves[i] if mv.step < s0) for i in range(N)]
    base_groups = len(graph.groups)
    group_map: dict[int, int] = {}
    groups = list(graph.groups)
    for g, members in enumerate(window.groups):
        r, k = members[0]
        if s0 + window.moves[r][k].step >= t_old:  # a rotation group of the new steps
            group_map[g] = base_groups + len(group_map)
            groups.append(tuple((r2, offset[r2] + k2) for r2, k2 in members))
    moves = []
    for i in range(N):
        old = graph.moves[i]
        new = []
        for mv in window.moves[i]:
            step = s0 + mv.step
            if step < t_old:
                continue
            deps = tuple((j, offset[j] + L if L >= 0 else -1) for j, L in mv.deps)
            g = group_map.get(mv.group, -1) if mv.group >= 0 else -1
            new.append(Move(i, offset[i] + mv.index, step, mv.src, mv.dst, mv.action, deps, g))
        if new and new[0].index != len(old):
            raise RuntimeError(f"robot {i}: the extension's first move is #{new[0].index}, the graph has {len(old)}")
        moves.append(old + tuple(new))
    return ActionDependencyGraph(tuple(moves), tuple(groups))


class ExtendingGraphRun(GraphRun):
    """A :class:`GraphRun` whose plan grows: checked once per control period (the plan-step update)."""

    def __init__(self, executor: AdgExecutor, positions: np.ndarray, extender: Extender | None, commit: int,
                 extend: int, merge: bool):  # fmt: skip
        graph = ActionDependencyGraph.from_plan(Plan(positions))
        super().__init__(executor, graph, positions[0], merge, plan_mode=True)
        self.positions = [p for p in np.asarray(positions, dtype=np.int64)]  # int[N, 2] per plan step
        self.extender, self.commit, self.extend = extender, int(commit), int(extend)
        self.extensions: list[tuple[float, int, int]] = []  # (sim time, lowest robot's step, new plan length)
        self.starved = np.zeros(self.N)  # s each robot stood with every committed move driven, planner running
        self.phase_s = np.zeros(7)  # robot-seconds spent in each phase (IDLE ... DONE): where the time goes
        self._last = float(executor.data.time)

    @property
    def length(self) -> int:
        return len(self.positions) - 1

    def lowest_step(self) -> int:
        """The plan step of the lowest robot's next move (a robot with no move left counts as the plan's end)."""
        nxt, n = self.nxt, self.n_moves
        steps = self.step_of[np.arange(self.N), np.minimum(nxt, n)]  # [N] (the sentinel column past the last move)
        return int(np.where(nxt < n, steps, self.length).min(initial=self.length))

    def _plan_step(self) -> None:
        super()._plan_step()
        now = float(self.ex.data.time)
        dt = now - self._last
        if self.extender is not None:  # starved while the planner still runs (the end of the run is not starving)
            self.starved += dt * (self.phase == DONE)
        self.phase_s += dt * np.bincount(self.phase, minlength=7)[:7]
        self._last = now
        while self.extender is not None:
            s0 = self.lowest_step()
            if s0 < self.length - self.commit:
                break
            new = self.extender(self.extend)
            if new is None or len(new) == 0:
                self.extender = None  # the planner has stopped: the robots finish what is committed
                break
            self._append(np.asarray(new, dtype=np.int64), s0)

    def _append(self, new: np.ndarray, s0: int) -> None:
        t_old = self.length
        self.positions.extend(new)
        before = self.graph.num_moves
        self.graph = append_moves(self.graph, np.stack(self.positions), s0, t_old)
        self.moves = self.graph.moves
        self._reindex()
        for i in range(self.N):
            add = len(self.moves[i]) - len(self.reached[i])
            self.reached[i].extend([None] * add)
            self.reached_true[i].extend([None] * add)
            if self.phase[i] == DONE and self.nxt[i] < len(self.moves[i]):
                self.phase[i] = IDLE  # it has moves again
        if self.ex._bar is not None:
            self.ex._bar.total += self.graph.num_moves - before
            self.ex._bar.refresh()
        self.extensions.append((float(self.ex.data.time), s0, self.length))

    def _reindex(self) -> None:
        """The GraphRun's per-move tables, rebuilt for the grown graph as GraphRun.__init__ builds them (the plan
        step of each move with a sentinel column, move counts, one past each robot's last step)."""
        moves = self.moves
        if hasattr(self, "step_of"):
            width = max((len(m) for m in moves), default=0) + 1
            step_of = np.full((self.N, width), 1 << 30, dtype=np.int64)
            for i, ms in enumerate(moves):
                step_of[i, : len(ms)] = [mv.step for mv in ms]
            self.step_of = step_of
        if hasattr(self, "n_moves"):
            self.n_moves = np.array([len(m) for m in moves], dtype=np.int64)
        if hasattr(self, "after_last"):
            self.after_last = np.array([m[-1].step + 1 if m else 0 for m in moves], dtype=np.int64)


class ExtendingAdgExecutor(AdgExecutor):
    """The ADG executor for a plan that the lifelong planner extends while the robots drive.

    ``run_extending(positions, extender, commit, extend)``: ``positions`` int[T0+1, N, 2] is the first committed
    plan (from the scenario's start cells); the trace's plan is the whole plan driven, the scenario's goals
    become its last configuration (the audit's "goal" of a lifelong run: the robots finish what was committed)."""

    def run_extending(self, positions: np.ndarray, extender: Extender | None, commit: int, extend: int,
                      progress: bool = False):  # fmt: skip
        first = Plan(np.asarray(positions, dtype=np.int64))
        self._check_plan(first)
        self._reset(progress, ActionDependencyGraph.from_plan(first).num_moves, unit="move")
        run = ExtendingGraphRun(self, first.positions, extender, commit, extend, self.settings.merge)
        self._graph_run = run
        try:
            run.run()
        finally:
            self._graph_run = None
        self.extending_run = run
        full = Plan(np.stack(run.positions), solver=first.solver)
        # the goals of the run: the committed plan's end (the first scenario could not know them)
        self.scenario = dataclasses.replace(self.scenario, goals=full.positions[-1].copy())
        self._check_plan(full)  # every appended step, judged as a whole plan before the trace is written
        graph = run.graph
        T = full.horizon
        executed, believed = executed_plan(full, graph, run)
        info = {
            "solver": full.solver,
            "horizon": T,
            "adg": self._graph_info(graph),
            "extension": {
                "commit_horizon": int(commit),
                "extend_steps": int(extend),
                "first_plan_steps": int(first.horizon),
                "extensions": len(run.extensions),
                "starved_robot_s": round(float(run.starved.sum()), 3),
            },
            "phase_robot_s": {name: round(float(run.phase_s[k]), 3) for k, name in PHASES.items()},
        }
        self.full_plan = full
        return self._finish(executed, "plan", info, believed)


__all__ = ["ExtendingAdgExecutor", "ExtendingGraphRun", "append_moves"]
