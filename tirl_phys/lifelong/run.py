"""The lifelong grid run: a solver on one problem for N steps, with CPU per step and the counters of the env."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from .env import BatchLifelongEnv
from .tasks import LifelongProblem


@dataclass(frozen=True)
class LifelongRun:
    """One grid run: per-step counts int[T], the env's counters, CPU seconds per step float[T]."""

    problem: LifelongProblem
    solver: str
    steps: int
    errands_per_step: np.ndarray
    tasks_per_step: np.ndarray
    cpu_per_step: np.ndarray
    idle: np.ndarray  # int[N] steps without a task
    waits: np.ndarray  # int[N] steps a robot with a task stayed put (not held)
    held: np.ndarray  # int[N] steps held by a delay
    heat_waits: np.ndarray  # int[H, W]
    heat_visits: np.ndarray  # int[H, W]
    bounces: int
    delay_events: int
    history: np.ndarray | None  # int[T+1, N, 2] positions when recorded
    events: tuple  # (t, robot, task id, errand index, (r, c), kind) when recorded
    assigned: tuple  # (t, robot, task id, errands) when recorded
    extra: dict

    @property
    def errands_finished(self) -> int:
        return int(self.errands_per_step.sum())

    @property
    def tasks_finished(self) -> int:
        return int(self.tasks_per_step.sum())

    @property
    def throughput(self) -> float:
        """Errands finished per step (POGEMA's goals per step)."""
        return self.errands_finished / max(self.steps, 1)

    @property
    def task_throughput(self) -> float:
        return self.tasks_finished / max(self.steps, 1)

    def summary(self) -> dict:
        return {
            "problem": self.problem.name,
            "solver": self.solver,
            "team_size": self.problem.team_size,
            "steps": self.steps,
            "errands_finished": self.errands_finished,
            "tasks_finished": self.tasks_finished,
            "throughput": round(self.throughput, 4),
            "task_throughput": round(self.task_throughput, 4),
            "cpu_ms_per_step": round(1000 * float(self.cpu_per_step.mean()) if self.steps else 0.0, 3),
            "cpu_s": round(float(self.cpu_per_step.sum()), 3),
            "bounces": self.bounces,
            "idle_steps_mean": round(float(self.idle.mean()), 3),
            "idle_steps_max": int(self.idle.max()),
            "wait_steps_mean": round(float(self.waits.mean()), 3),
            "held_steps": int(self.held.sum()),
            "delay_events": self.delay_events,
            **self.extra,
        }


class GridSession:
    """A lifelong grid run that advances on demand: :meth:`advance` plans k more steps (the physical run extends
    its plan this way while the robots drive), :meth:`result` is the :class:`LifelongRun` of the steps so far."""

    def __init__(self, problem: LifelongProblem, solver, record: bool = False) -> None:
        self.problem, self.solver = problem, solver
        self.env = BatchLifelongEnv([problem], record=record)
        solver.reset(self.env)
        self.cpu: list[float] = []

    @property
    def steps(self) -> int:
        return len(self.cpu)

    def advance(self, k: int, bar=None) -> np.ndarray:
        """Plan and commit ``k`` more grid steps -> the new configurations int[k, N, 2]."""
        env, out = self.env, []
        for _ in range(k):
            c0 = time.process_time()
            a = self.solver.act(env)
            self.cpu.append(time.process_time() - c0)
            env.step(a)
            out.append(env.positions[0].copy())
            if bar is not None:
                bar.update(1)
                if self.steps % 16 == 0:
                    bar.set_postfix(goals_per_step=f"{env.throughput()[0]:.2f}")
        return np.stack(out) if out else np.zeros((0, env.N, 2), dtype=np.int64)

    def result(self) -> LifelongRun:
        env, solver, steps = self.env, self.solver, self.steps
        extra = {}
        for key in ("replans", "fallbacks", "timeouts", "kept", "improved", "warm", "lacam_starts", "plan_cpu"):
            if hasattr(solver, key):
                extra[key] = round(float(getattr(solver, key)), 3) if key == "plan_cpu" else int(getattr(solver, key))
        clock = env.delays[0]
        record = env.record
        return LifelongRun(
            problem=self.problem,
            solver=getattr(solver, "name", type(solver).__name__),
            steps=steps,
            errands_per_step=np.array([e[0] for e in env.errands_per_step], dtype=np.int64),
            tasks_per_step=np.array([e[0] for e in env.tasks_per_step], dtype=np.int64),
            cpu_per_step=np.array(self.cpu),
            idle=env.idle[0].copy(),
            waits=env.waits[0].copy(),
            held=env.held_steps[0].copy(),
            heat_waits=env.heat_waits[0].copy(),
            heat_visits=env.heat_visits[0].copy(),
            bounces=int(env.bounces[0]),
            delay_events=0 if clock is None else clock.events,
            history=np.stack([h[0] for h in env.history]) if record else None,
            events=tuple((t, i, tid, k, cell, kind) for t, b, i, tid, k, cell, kind in env.events),
            assigned=tuple((t, i, tid, e) for t, b, i, tid, e in env.assigned),
            extra=extra,
        )


def run_lifelong(
    problem: LifelongProblem, solver, steps: int, record: bool = False, progress: bool = False, desc: str = "lifelong"
) -> LifelongRun:
    """Run ``solver`` (:mod:`.solvers`) for ``steps`` steps of the lifelong grid env."""
    session = GridSession(problem, solver, record=record)
    bar = tqdm(total=steps, desc=desc, unit="step", disable=not progress, leave=False)
    session.advance(steps, bar if progress else None)
    bar.close()
    return session.result()
