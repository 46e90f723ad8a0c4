"""Lifelong solvers: windowed PIBT, rolling-horizon LaCAM (RHCR's scheme), windowed LNS and a learned policy.

Each solver decides one joint action per step for every problem of a :class:`BatchLifelongEnv`
(``reset(env)``, then ``act(env) -> int[B, N]``); the env applies the step rules, so every step is judged by
them (planners must cause no bounce; the env counts any).

- ``pibt``: PIBT with a one-step window (PIBT is lifelong by nature: it plans one step to the current goals and
  commits it).  :func:`tirl_phys.experts.pibt.assign` is the core; distances come from the one BFS cache; an
  agent's priority drops back to its tie-break when it reaches an errand (PIBT's rule), robots held by a delay
  may only stay.
- ``lacam:W:H``: rolling-horizon LaCAM: every H steps plan all robots with :func:`tirl_phys.experts.lacam.solve_lacam`
  to their current targets (the goal, or for a goal farther than W steps the cell W steps along a shortest path
  towards it: conflicts are resolved only inside the window, as RHCR does; W=0 plans to the goals themselves),
  commit the first H steps, replan.  Two robots with one target (POGEMA's goals may coincide; an idle robot's
  goal is its cell): the nearer keeps it, the other is sent to the nearest cell no one targets.  When LaCAM
  finds no plan within its time limit, or a delay holds a robot the plan moves, that step is a PIBT step and
  the next one replans (``keep=True`` instead goes on along the last plan found, still a valid joint plan from
  there: measured worse on the validation seeds, see docs/lifelong.md).
- ``lns:W:I`` / ``lacam-lns:W:I``: windowed LNS (:mod:`.lns`; the latter also starts each window from LaCAM's plan).
- ``policy``: a learned policy (any PolicyLike: ``tirl-phys`` checkpoints, optionally under the PIBT shield)
  closed loop on observations whose heuristic channels follow each robot's current goal; nothing retrained.
  The shield's priorities drop back to the tie-break on arrival, as PIBT's.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from ..errors import InputError
from ..experts.lacam import solve_lacam
from ..observation import make_observation
from ..rollout import decide, new_decision_state
from ..scenario import Scenario
from . import lns
from .env import BatchLifelongEnv, LifelongObserver
from .pibt_core import PibtCore, _actions, _changed, _flat

SOLVERS = ("pibt", "lacam", "lns", "lacam-lns")
DEFAULT_WINDOW = 0  # LaCAM plans to the goals themselves (docs/lifelong.md)
DEFAULT_HORIZON = 1  # replan every step: 3.90 vs 3.83 goals/step at H = 2 on pogema-lifelong:17-21:64:0
LACAM_TIME_LIMIT = 0.3  # CPU s per replan; past it the step is a PIBT step (and the next step replans)


class PibtSolver:
    """Windowed PIBT (window 1, commit 1)."""

    name = "pibt"

    def __init__(self, seed: int = 0) -> None:
        self.seed = seed

    def reset(self, env: BatchLifelongEnv) -> None:
        self.cores = [PibtCore(env.obstacles[b], env.N, self.seed + b) for b in range(env.B)]

    def act(self, env: BatchLifelongEnv) -> np.ndarray:
        W = env.shape[1]
        out = np.zeros((env.B, env.N), dtype=np.int64)
        for b, core in enumerate(self.cores):
            ch = _changed(env, b, core.goal)
            core.set_goals(ch, env.goals[b, ch])
            cur = _flat(env.positions[b], W)
            out[b] = _actions(cur, core.step(cur, env.held[b].tolist()), W)
        return out


def distinct_targets(obstacles: np.ndarray, cur: np.ndarray, want: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """int[N, 2] targets, pairwise distinct, each in its robot's component: robots nearer their wanted cell keep it,
    the others take the nearest cell (BFS from the wanted cell) that no one targets yet."""
    H, W = obstacles.shape
    N = len(cur)
    out = want.copy()
    taken: set[int] = set()
    order = np.argsort(dist, kind="stable")
    free = ~obstacles
    for i in order.tolist():
        w = int(want[i, 0]) * W + int(want[i, 1])
        if w not in taken:
            taken.add(w)
            continue
        seen = {w}
        q = deque([w])
        while q:
            u = q.popleft()
            if u not in taken:
                break
            r, c = divmod(u, W)
            for v, ok in ((u - W, r > 0), (u + W, r < H - 1), (u - 1, c > 0), (u + 1, c < W - 1)):
                if ok and v not in seen and free.flat[v]:
                    seen.add(v)
                    q.append(v)
        else:
            raise InputError(f"no free target cell left for robot {i}")
        taken.add(u)
        out[i] = divmod(u, W)
    assert len({int(r) * W + int(c) for r, c in out}) == N
    return out


class LacamSolver:
    """Rolling-horizon LaCAM (RHCR's scheme with LaCAM): window W, commit horizon H."""

    def __init__(
        self,
        window: int = DEFAULT_WINDOW,
        horizon: int = DEFAULT_HORIZON,
        time_limit: float = LACAM_TIME_LIMIT,
        seed: int = 0,
        keep: bool = False,
    ) -> None:
        if window < 0 or horizon < 1 or (window and horizon > window):
            raise InputError(f"lacam:W:H needs W >= 0 (0: no window), H >= 1 and H <= W, got W={window}, H={horizon}")
        self.window, self.horizon, self.time_limit, self.seed = window, horizon, time_limit, seed
        # keep: a replan past its limit goes on along the last plan found instead of a PIBT step.  Off: on the
        # validation seeds it was worse (pogema-lifelong:17-21:64:1: 1.57 vs 2.98 goals/step; seed 7 1.45 without)
        self.keep = keep
        self.name = f"lacam:{window}:{horizon}"

    def reset(self, env: BatchLifelongEnv) -> None:
        self.cores = [PibtCore(env.obstacles[b], env.N, self.seed + b) for b in range(env.B)]
        self.buffers: list[list[list[int]]] = [[] for _ in range(env.B)]
        self.rests: list[list[list[int]]] = [[] for _ in range(env.B)]  # the last plan's steps past the commit
        self.replans = 0
        self.fallbacks = 0
        self.kept = 0
        self.timeouts = 0
        self.plan_cpu = 0.0

    def _targets(self, b: int, env: BatchLifelongEnv) -> np.ndarray:
        core = self.cores[b]
        W = env.shape[1]
        cur = _flat(env.positions[b], W)
        want = env.goals[b].copy()
        d = np.array([core.dist[i][c] for i, c in enumerate(cur)], dtype=np.int64)
        if self.window:
            for i in np.flatnonzero(d > self.window).tolist():
                u, di = cur[i], core.dist[i]
                for _ in range(self.window):  # walk W steps down the BFS gradient
                    u = next(v for v in core.nbrs[u] if di[v] < di[u])
                want[i] = divmod(u, W)
            d = np.minimum(d, self.window)
        return distinct_targets(env.obstacles[b], env.positions[b], want, d)

    def _plan(self, b: int, env: BatchLifelongEnv) -> list[list[int]] | None:
        targets = self._targets(b, env)
        sc = Scenario(env.obstacles[b], env.positions[b], targets, name="rolling-horizon")
        c0 = time.process_time()
        res = solve_lacam(
            sc, time_limit=self.time_limit, clock="cpu", seed=self.seed + self.replans, priorities=self.cores[b].prio
        )  # the robots' running PIBT priorities (aging kept)
        self.plan_cpu += time.process_time() - c0
        self.replans += 1
        if res.plan is None:
            self.timeouts += 1
            rest = self.rests[b]
            if self.keep and rest:  # the last plan is still a valid joint plan from here (we followed it)
                self.kept += 1
                return [rest.pop(0)]
            return None
        W = env.shape[1]
        pos = np.asarray(res.plan.positions, dtype=np.int64)  # [T+1, N, 2]
        steps = [(p[:, 0] * W + p[:, 1]).tolist() for p in pos[1:]]
        self.rests[b] = steps[self.horizon :]
        return steps[: self.horizon] or [(pos[0][:, 0] * W + pos[0][:, 1]).tolist()]

    def act(self, env: BatchLifelongEnv) -> np.ndarray:
        W = env.shape[1]
        out = np.zeros((env.B, env.N), dtype=np.int64)
        for b, core in enumerate(self.cores):
            ch = _changed(env, b, core.goal)
            core.set_goals(ch, env.goals[b, ch])
            cur = _flat(env.positions[b], W)
            core.age(cur)
            buf = self.buffers[b]
            if not buf:
                plan = self._plan(b, env)
                if plan is not None:
                    buf.extend(plan)
            held = env.held[b].tolist()
            nxt = buf.pop(0) if buf else None
            if nxt is None or any(h and n != c for h, n, c in zip(held, nxt, cur)):
                self.fallbacks += 1
                buf.clear()  # the plan no longer holds: PIBT this step, replan at the next
                self.rests[b].clear()
                nxt = core.step(cur, held, age=False)
            out[b] = _actions(cur, nxt, W)
        return out


class PolicySolver:
    """A learned policy (PolicyLike), goals replaced on arrival; a shielded policy's priorities reset on arrival."""

    def __init__(self, policy, seed: int = 0) -> None:
        self.policy = policy
        self.seed = seed
        self.name = f"policy:{getattr(policy, 'name', type(policy).__name__)}"

    def reset(self, env: BatchLifelongEnv) -> None:
        self.observer = LifelongObserver(getattr(self.policy, "border", "wall"))
        self.observer.reset(env.obstacles, env.goals)
        self.state = new_decision_state(self.policy, env.B, env.N)
        self.rng = np.random.default_rng(self.seed)
        self._goals = env.goals.copy()

    def act(self, env: BatchLifelongEnv) -> np.ndarray:
        for b in range(env.B):
            ch = np.flatnonzero(env.goal_changed[b] | np.any(env.goals[b] != self._goals[b], axis=-1))
            self.observer.retarget(env.obstacles[b], b, ch, env.goals[b, ch])
            if self.state is not None and len(ch):
                tie = self.state.tie[b, ch]
                ok = ~np.isnan(tie)
                self.state.priorities[b, ch[ok]] = tie[ok]  # PIBT's rule: back to the tie-break on arrival
        self._goals = env.goals.copy()
        obs = make_observation(self.observer, env.positions, env.prev_actions).flat()
        joint = None
        if self.state is not None:
            joint = (env.positions, env.goals, env.obstacles, self.state, np.arange(env.B))
        return decide(self.policy, obs, self.rng, env.B * env.N, joint).reshape(env.B, env.N)


def _two_ints(spec: str, name: str, rest: str, default: tuple[int, int], second: str) -> tuple[int, int]:
    """``NAME`` or ``NAME:W:<second>`` -> (W, second); InputError naming the spec when malformed."""
    parts = rest.split(":") if rest else []
    if len(parts) not in (0, 2):
        raise InputError(f"--solver {spec}: expected {name} or {name}:W:{second}")
    try:
        return (int(parts[0]), int(parts[1])) if parts else default
    except ValueError:
        raise InputError(f"--solver {spec}: W and {second} must be integers") from None


def make_solver(spec: str, seed: int = 0):
    """``pibt``, ``lacam[:W:H]``, ``lns[:W:I]`` or ``lacam-lns[:W:I]`` -> a solver; InputError on a malformed spec."""
    name, _, rest = spec.partition(":")
    if name == "pibt" and not rest:
        return PibtSolver(seed)
    if name in ("lns", "lacam-lns"):
        w, it = _two_ints(spec, name, rest, (lns.DEFAULT_WINDOW, lns.DEFAULT_ITERATIONS), "I")
        lacam = LacamSolver(0, 1, seed=seed) if name == "lacam-lns" else None
        return lns.LnsSolver(w, it, seed=seed, lacam=lacam)
    if name == "lacam":
        w, h = _two_ints(spec, name, rest, (DEFAULT_WINDOW, DEFAULT_HORIZON), "H")
        return LacamSolver(w, h, seed=seed)
    known = "pibt, lacam[:W:H], lns[:W:I], lacam-lns[:W:I], or --policy CKPT"
    raise InputError(f"--solver {spec}: unknown lifelong solver (known: {known})")


__all__ = ["SOLVERS", "LacamSolver", "PibtCore", "PibtSolver", "PolicySolver", "distinct_targets", "make_solver"]
