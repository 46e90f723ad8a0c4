"""Running an evaluation: tasks, worker processes (or a Ray cluster), the journal, resume.

A *task* is a unit of work a process can do alone:
- policies: one (run, seed, setting) batch -- all its cases stepped together, one network call
  per step (episodes.policy_episodes); ``chunk`` splits a setting into several batches;
- planners: one case.
Per-case seeding (streams.py) makes results independent of how cases are grouped into tasks,
of the number of workers, of Ray and of resuming.

Backends: in-process (``workers=1``), a pool of ``workers`` processes (pebble's ``ProcessPool``
with ``forkserver`` where available, else ``spawn``; every process uses one torch/BLAS thread), or
Ray (``ray_address``: "" = ``ray.init()``'s own discovery, else a cluster address).  The parent
alone writes the journal: in-process, records are appended as cases finish; from a pool or Ray,
when their task ends (with its worker time).  Pool workers stream fractional progress.  In the
pool a planner task that overruns its time limit by far (``hard_limit``) has its worker killed by
pebble and is recorded as a timeout, so a planner bug cannot hang the evaluation.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, wait
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass

from pebble import ProcessExpired, ProcessPool

from ..cluster import ray_map
from . import records as R
from .episodes import planner_case, policy_episodes
from .records import CaseRecord
from .solvers import SolverSpec, build_policy
from .suites import Setting

PROGRESS_PERIOD_S = 0.25  # how often a worker reports fractional progress


@dataclass(frozen=True)
class TaskTime:
    """Seconds a task took in its process: elapsed, and CPU (which other jobs on the machine do not inflate)."""

    wall_s: float
    cpu_s: float


@dataclass(frozen=True, eq=False)
class Task:
    solver: SolverSpec
    run: str
    seed: int | None
    setting: Setting  # restricted to the cases this task evaluates
    max_steps: int
    deterministic: bool = False
    time_limit: float = 10.0

    @property
    def cost(self) -> float:
        """Rough work estimate, for scheduling the biggest tasks first."""
        s = self.setting
        return len(s.cases) * s.agents * self.max_steps

    def describe(self) -> str:
        s = self.setting
        cases = f"case {s.cases[0]}" if len(s.cases) == 1 else f"{len(s.cases)} cases"
        seed = "" if self.seed is None else f" seed {self.seed}"
        return f"{self.solver.label} [{self.run}{seed}] on {s.map_size}/{s.agents} agents, {cases}"


Emit = Callable[[str, object], None]  # (kind, payload): ("record", CaseRecord) | ("progress", float)


def execute(task: Task, emit: Emit) -> TaskTime:
    """Run one task in this process; returns its wall and CPU seconds."""
    t0, c0 = time.perf_counter(), time.process_time()
    s = task.setting
    if task.solver.kind == "planner":
        sp = task.solver
        for sc, k in zip(s.scenarios, s.cases):
            rec = planner_case(
                sc, k, sp.name, sp.epsilon, task.time_limit, task.max_steps, s.map_size, refine=sp.refine
            )
            emit("record", rec)
            emit("progress", 1.0)
        return TaskTime(time.perf_counter() - t0, time.process_time() - c0)
    policy = build_policy(task.solver, task.run)  # once per process (cached); not part of the task's time
    _one_thread()
    t0, c0 = time.perf_counter(), time.process_time()
    pending = [0.0, t0]

    def progress(x: float) -> None:
        pending[0] += x
        now = time.perf_counter()
        if now - pending[1] >= PROGRESS_PERIOD_S:
            emit("progress", pending[0])
            pending[0], pending[1] = 0.0, now

    policy_episodes(
        s.scenarios,
        s.cases,
        policy,
        task.max_steps,
        run=task.run,
        seed=task.seed,
        deterministic=task.deterministic,
        map_size=s.map_size,
        on_record=lambda rec: emit("record", rec),
        on_progress=progress,
    )
    if pending[0]:
        emit("progress", pending[0])
    return TaskTime(time.perf_counter() - t0, time.process_time() - c0)


def _one_thread() -> None:
    import sys

    if "torch" in sys.modules:  # only policies import torch; then one intra-op thread per process
        import torch  # lazy: only where a policy has imported torch already

        if torch.get_num_threads() != 1:
            torch.set_num_threads(1)


# ---------------------------------------------------------------------------------------- backends
class Handler:
    """What the parent does with worker messages (the journal and the progress bar)."""

    def __init__(
        self,
        on_record: Callable[[CaseRecord], None],
        on_progress: Callable[[float], None],
        on_done: Callable[[Task, TaskTime], None],
    ) -> None:
        self.on_record, self.on_progress, self.on_done = on_record, on_progress, on_done


def run_inline(tasks: Sequence[Task], h: Handler) -> None:
    for task in tasks:

        def emit(kind: str, payload) -> None:
            if kind == "record":
                h.on_record(payload)
            else:
                h.on_progress(payload)

        h.on_done(task, execute(task, emit))


_progress = None  # in a pool worker: the queue its tasks report fractional progress on


def _worker_init(progress) -> None:
    global _progress
    os.environ["OMP_NUM_THREADS"] = "1"  # before torch or BLAS is imported in this process
    os.environ["MKL_NUM_THREADS"] = "1"
    _progress = progress


def _pool_execute(tid: int, task: Task) -> tuple[list[CaseRecord], TaskTime]:
    """A pool task: :func:`execute`, its records returned at the end, its progress streamed to the parent."""
    out: list[CaseRecord] = []

    def emit(kind: str, payload) -> None:
        if kind == "record":
            out.append(payload)
        else:
            _progress.put((tid, payload))

    return out, execute(task, emit)


def mp_context():
    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def run_pool(tasks: Sequence[Task], h: Handler, workers: int, hard_limit: float | None = None) -> None:
    """Run tasks on ``workers`` processes (pebble); planner tasks past ``hard_limit`` seconds are killed.

    A killed planner task is recorded as a timeout for each of its cases; a worker that dies or a task
    that raises stops the evaluation with a RuntimeError naming the task.
    """
    ctx = mp_context()
    progress = ctx.Queue()
    shown: dict[int, float] = {}  # task id -> progress reported so far (replaced by whole cases when it ends)

    def drain() -> None:
        while True:
            try:
                tid, x = progress.get_nowait()
            except queue.Empty:
                return
            if tid in shown:  # not a late message of a task already finished
                shown[tid] += x
                h.on_progress(x)

    def finish(tid: int, recs: list[CaseRecord], spent: TaskTime) -> None:
        drain()
        h.on_progress(len(tasks[tid].setting.cases) - shown.pop(tid))  # the task's cases count whole now
        for rec in recs:
            h.on_record(rec)
        h.on_done(tasks[tid], spent)

    pool = ProcessPool(max_workers=max(1, min(workers, len(tasks))), context=ctx, initializer=_worker_init,
                       initargs=(progress,))  # fmt: skip
    try:
        futures = {}
        for tid, task in enumerate(tasks):
            limit = hard_limit if task.solver.kind == "planner" and hard_limit else None
            futures[pool.schedule(_pool_execute, args=(tid, task), timeout=limit)] = tid
            shown[tid] = 0.0
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=PROGRESS_PERIOD_S, return_when=FIRST_COMPLETED)
            drain()
            for fut in sorted(done, key=futures.get):
                tid = futures[fut]
                task = tasks[tid]
                try:
                    recs, spent = fut.result()
                except FutureTimeout:
                    s = task.setting
                    recs = [
                        CaseRecord(
                            "main",
                            None,
                            s.map_size,
                            s.agents,
                            int(k),
                            sc.name,
                            False,
                            task.max_steps,
                            task.max_steps,
                            None,
                            0,
                            R.TIMEOUT,
                            wall_s=round(float(hard_limit), 4),
                            detail=f"killed after {hard_limit:g} s",
                        )  # fmt: skip
                        for sc, k in zip(s.scenarios, s.cases)
                    ]
                    spent = TaskTime(float(hard_limit), float(hard_limit))
                except ProcessExpired as exc:
                    raise RuntimeError(
                        f"an evaluation worker died (exit code {exc.exitcode}) on {task.describe()}"
                    ) from None
                except Exception as exc:
                    trace = getattr(exc, "traceback", None) or traceback.format_exc()
                    raise RuntimeError(f"evaluation worker failed on {task.describe()}:\n{trace}") from None
                finish(tid, recs, spent)
    finally:
        pool.stop()  # kills what still runs (an error or Ctrl-C above); a no-op once all tasks are done
        pool.join()
        progress.close()


def _ray_execute(task: Task) -> tuple[list[CaseRecord], TaskTime]:
    """A Ray task: the same :func:`execute`, its records returned at the end."""
    out: list[CaseRecord] = []
    spent = execute(task, lambda kind, payload: out.append(payload) if kind == "record" else None)
    return out, spent


def run_ray(tasks: Sequence[Task], h: Handler, address: str) -> None:
    """Spread the tasks over a Ray cluster (``address`` "" lets ``ray.init`` find or start one)."""

    def on_result(task: Task, result) -> None:
        recs, spent = result
        for rec in recs:
            h.on_record(rec)
            h.on_progress(1.0)
        h.on_done(task, spent)

    ray_map(_ray_execute, tasks, address, on_result)
