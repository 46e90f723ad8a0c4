"""The ``adg`` executor: an Action Dependency Graph (Hoenig et al., RA-L 2019) run by per-robot state machines.

The graph (:class:`ActionDependencyGraph`, from a :class:`~tirl_phys.plan.Plan`): one node per cell move of
each robot (waits are dropped: there is no global clock).  Type-1 order: each robot runs its own moves in
plan order (an in-place turn, when the heading changes, belongs to the move it precedes).  Type-2 edges:
robot i's move into cell c waits for robot j's move out of c whenever j occupies c earlier in the plan
(only j's latest such visit: its earlier ones precede it in j's own order).  A follow cycle inside one
plan step (DHC allows 2x2 rotations) would be a cycle of such edges; its moves form a *group* that starts
together instead, with one common duration (the slowest member's), as the lockstep executor would.

Execution (:class:`AdgExecutor`): no barrier.  Per control period every robot advances its own machine

    idle -> delay (start skew / pause) -> turn -> gate -> move -> settle -> idle ...

and leaves ``gate`` only when each dependency is met: robot j has started its move out of c, is past c's
centre along that move, and its (estimated) footprint is ``safety_distance`` clear of the disc that robot
i's footprint sweeps when turning on c (radius = its circumradius), so neither the move into c nor a turn
there can touch j.  A robot turning holds only the robots that depend on it.  A robot whose next moves
continue straight, whose dependencies are already met and that draws no pause may merge them into one
ruckig profile over several cells (``merge``), instead of stopping at every cell centre.

A robot has settled after a move when its along-track and heading errors are within the settle tolerances
(``settle_position``, ``settle_heading``) or at ``step_timeout``; the cross-track error is left to the next
move, since a standing differential-drive robot cannot remove it in place (with odometry noise a few mm of
it would otherwise make most moves wait out the timeout).

Policies keep synchronous decisions: all robots observe, decide and the shared step rules resolve
conflicts; the step's motion is then the one-step graph of (cells, targets), dependency-gated the same
way, and the next decision comes when every robot has finished (and settled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...frames import ACTION_HEADING, cell_to_world, world_to_cell
from ...plan import Plan
from ...rules import action_between
from ..control import wrap_angle
from ..motion import min_duration, profile
from .base import GridExecutor, _scaled


@dataclass(frozen=True)
class Move:
    """Robot ``robot``'s ``index``-th move: plan step ``step`` from cell ``src`` to ``dst`` (action 1-4).

    ``deps``: (robot j, j's move index) that must have cleared ``dst`` first (index -1: j stays on ``dst``
    for good, only in an illegal plan, and the move can never start); ``group``: rotation-cycle group
    id (-1: none)."""

    robot: int
    index: int
    step: int
    src: tuple[int, int]
    dst: tuple[int, int]
    action: int
    deps: tuple[tuple[int, int], ...]
    group: int = -1


@dataclass(frozen=True)
class ActionDependencyGraph:
    """``moves[i]``: robot i's moves in order; ``groups[g]``: the (robot, move index) of rotation group g."""

    moves: tuple[tuple[Move, ...], ...]
    groups: tuple[tuple[tuple[int, int], ...], ...]

    @property
    def num_moves(self) -> int:
        return sum(len(m) for m in self.moves)

    @property
    def num_edges(self) -> int:
        return sum(len(mv.deps) for ms in self.moves for mv in ms)

    def sequences(self) -> list[list[tuple[int, int]]]:
        """Per robot, the cells it visits in order (start cell first): what the plan asks of it, waits removed."""
        return [[ms[0].src] + [mv.dst for mv in ms] if ms else [] for ms in self.moves]

    @classmethod
    def from_plan(cls, plan: Plan) -> ActionDependencyGraph:
        pos = plan.positions  # [T+1, N, 2]
        T, N = plan.horizon, plan.num_agents
        acts = action_between(pos[:-1], pos[1:]) if T else np.zeros((0, N), dtype=np.int64)  # [T, N]
        # per robot: moves (t, src, dst) and per cell visits (robot, first t, last t, enter idx, leave idx)
        raw: list[list[tuple]] = [[] for _ in range(N)]
        visits: dict[tuple[int, int], list[tuple[int, int, int, int]]] = {}  # cell -> [(robot, t0, t1, leave)]
        for i in range(N):
            t0 = 0
            for t in range(T):
                if acts[t, i] > 0:
                    src, dst = tuple(pos[t, i].tolist()), tuple(pos[t + 1, i].tolist())
                    visits.setdefault(src, []).append((i, t0, t, len(raw[i])))
                    raw[i].append((t, src, dst, int(acts[t, i])))
                    t0 = t + 1
            visits.setdefault(tuple(pos[T, i].tolist()), []).append((i, t0, T, -1))
        deps: list[list[list[tuple[int, int]]]] = [[[] for _ in r] for r in raw]
        follows: dict[int, dict[int, tuple[int, int]]] = {}  # step -> {follower robot: (leader, leader move)}
        for i in range(N):
            for k, (t, _src, dst, _a) in enumerate(raw[i]):
                latest: dict[int, tuple[int, int]] = {}  # j -> (last t at dst, leave move index)
                for j, v0, v1, leave in visits.get(dst, ()):
                    if j == i:
                        continue
                    if leave < 0 and v0 <= t + 1:
                        latest[j] = (v1, -1)  # j stays on dst for good: an illegal plan, i can never enter
                    elif v1 <= t and (j not in latest or (latest[j][1] >= 0 and v1 > latest[j][0])):
                        latest[j] = (v1, leave)
                for j, (v1, leave) in sorted(latest.items()):
                    deps[i][k].append((j, leave))
                    if v1 == t:  # j leaves dst in the very step i enters it: a follow
                        follows.setdefault(t, {})[i] = (j, leave)
        # rotation cycles: follow chains of one step that close on themselves
        group_of: dict[tuple[int, int], int] = {}
        groups: list[tuple[tuple[int, int], ...]] = []
        for t, f in sorted(follows.items()):
            done: set[int] = set()
            for start in f:
                path, i = [], start
                while i in f and i not in done and i not in path:
                    path.append(i)
                    i = f[i][0]
                if i in path:
                    cyc = path[path.index(i) :]
                    members = tuple(sorted((r, next(k for k, m in enumerate(raw[r]) if m[0] == t)) for r in cyc))
                    for m in members:
                        group_of[m] = len(groups)
                    groups.append(members)
                done.update(path)
        moves = []
        for i in range(N):
            ms = []
            for k, (t, src, dst, a) in enumerate(raw[i]):
                g = group_of.get((i, k), -1)
                # inside a group the members start together: their mutual edges become the group's sync
                d = tuple(e for e in deps[i][k] if g < 0 or group_of.get(e, -2) != g)
                ms.append(Move(i, k, t, src, dst, a, d, g))
            moves.append(tuple(ms))
        return cls(tuple(moves), tuple(groups))


@dataclass(frozen=True)
class AdgSettings:
    """safety_distance (m): clearance a leader must have from the disc a follower sweeps in the shared cell
    before the follower may start into it (covers tracking and localisation error); merge: straight runs in
    one profile; deadlock_timeout (s): no robot progressing this long (an illegal plan) stops the run."""

    safety_distance: float = 0.03
    merge: bool = True
    deadlock_timeout: float = 30.0


IDLE, DELAY, TURN, GATE, MOVE, SETTLE, DONE = range(7)


class AdgExecutor(GridExecutor):
    """Executes plans through their Action Dependency Graph and policies with dependency-gated steps."""

    kind = "adg"

    def __init__(self, scenario, config=None, agv=None, fleet=None, settings: AdgSettings | None = None):
        super().__init__(scenario, config, agv, fleet)
        self.settings = settings or AdgSettings()

    # ------------------------------------------------------------------ plan mode
    def run_plan(self, plan: Plan, progress: bool = False):
        self._check_plan(plan)
        graph = ActionDependencyGraph.from_plan(plan)
        self._reset(progress, graph.num_moves)
        self._merge_saved = 0.0
        self._merged = 0
        reached = self._run_graph(graph, plan.positions[0], self.settings.merge, plan_mode=True)
        # the executed cell sequence, on the plan's own step axis: cells reached by each move, measured
        N, T = self._N, plan.horizon
        positions = np.repeat(plan.positions[:1], T + 1, axis=0).copy()
        for i in range(N):
            cell = plan.positions[0, i]
            last_t = 0
            for mv, got in zip(graph.moves[i], reached[i]):
                positions[last_t : mv.step + 1, i] = cell
                if got is None:
                    break
                cell = np.array(got)
                last_t = mv.step + 1
            positions[last_t:, i] = cell
        acts = (
            plan.actions
            if np.array_equal(positions, plan.positions)
            else np.maximum(action_between(positions[:-1], positions[1:]), 0)
        )
        executed = Plan(positions, np.asarray(acts, dtype=np.int64).reshape(T, N), plan.solver, plan.info)
        info = {
            "solver": plan.solver,
            "horizon": plan.horizon,
            "adg": {
                "moves": graph.num_moves,
                "edges": graph.num_edges,
                "rotation_groups": len(graph.groups),
                "merged_moves": self._merged,
                "merge_time_saved_s": round(self._merge_saved, 4),
                "sequences_equal": [
                    [list(c) for c in s] == [list(map(int, c)) for c in _dedup(positions[:, i])]
                    for i, s in enumerate(graph.sequences())
                ],
            },
        }
        return self._finish(executed, "plan", info)

    # ------------------------------------------------------------------ policy mode: one gated step
    def _execute_step(self, cells: np.ndarray, target: np.ndarray) -> None:
        self._step_start.append(float(self.data.time))
        step_plan = Plan(np.stack([cells, target]).astype(np.int64))
        graph = ActionDependencyGraph.from_plan(step_plan)
        n_settle = len(self._settle)
        self._run_graph(graph, cells, merge=False, plan_mode=False)
        # one settle figure per decision step (the slowest robot): the lockstep trace's meaning
        per_robot = self._settle[n_settle:]
        del self._settle[n_settle:]
        self._settle.append(max(per_robot, default=0.0))
        self._step_done()

    # ------------------------------------------------------------------ the engine
    def _run_graph(self, graph: ActionDependencyGraph, cells: np.ndarray, merge: bool, plan_mode: bool) -> list[list]:
        """Run every robot through its moves; returns per robot the cell each move reached (None: not done)."""
        cfg, sc, fl, st = self.config, self.scenario, self.fleet, self.settings
        N, dt, sub = self._N, cfg.sim_dt, cfg.substeps  # profiles are sampled every physics step
        c = sc.cell_size
        lin, ang = cfg.linear_limits(), cfg.angular_limits()
        scale = fl.limit_scale if fl is not None else np.ones(N)
        lin_i = [_scaled(lin, float(k)) for k in scale]
        ang_i = [_scaled(ang, float(k)) for k in scale]
        moves = graph.moves
        reached: list[list] = [[None] * len(m) for m in moves]
        nxt = np.zeros(N, dtype=np.int64)  # next move to start (during a move: its first move)
        run_end = np.full(N, -1, dtype=np.int64)  # last move covered by the current profile
        phase = np.full(N, IDLE)
        until = np.zeros(N)
        yaw = self._yaw.copy()
        home = cell_to_world(np.asarray(cells), sc.shape, c)
        hold = np.concatenate([home, yaw[:, None]], axis=1)  # [N, 3] reference while not moving
        prof: list = [None] * N  # (ref float[J, 3], vel float[J, 2], start clock)
        gate_ok: set[tuple[int, int]] = set()  # latched dependencies (robot, move) whose deps are met
        radius = self.agv.circumradius
        hl, hw = self.agv.half_length, self.agv.half_width
        tick = 0
        # each robot's reference time in physics steps: it runs slower while a safety function limits the robot
        # and stops while it is stopped (a stopped robot is a delayed one); without a safety layer: sub per tick
        clock = np.zeros(N)
        layer = self.safety if self.safety is not None and self.safety.enabled else None
        last_progress = float(self.data.time)
        settle_t0 = np.zeros(N)

        def dep_met(i: int, k: int) -> bool:
            if (i, k) in gate_ok:
                return True
            mv = moves[i][k]
            centre = cell_to_world(np.array(mv.dst), sc.shape, c)
            est = self._sensed()
            for j, L in mv.deps:
                if L < 0:
                    return False  # j never leaves (illegal plan): the deadlock check reports it
                if nxt[j] > L:
                    continue  # j finished the move out of c (and settled beyond it)
                if not (phase[j] in (MOVE, SETTLE) and nxt[j] <= L <= run_end[j]):
                    return False
                lm = moves[j][L]
                u = cell_to_world(np.array(lm.dst), sc.shape, c) - centre  # j's direction of travel
                rel = est[j, :2] - centre
                if rel @ u <= 0:
                    return False  # not yet past c's centre
                # distance from j's footprint to the disc robot i sweeps on c
                cth, sth = math.cos(est[j, 2]), math.sin(est[j, 2])
                lx, ly = -(cth * rel[0] + sth * rel[1]), sth * rel[0] - cth * rel[1]  # c's centre in j's frame
                gap = math.hypot(max(abs(lx) - hl, 0.0), max(abs(ly) - hw, 0.0)) - radius
                if gap < st.safety_distance:
                    return False
            gate_ok.add((i, k))
            return True

        def group_ready(g: int) -> bool:
            return all(phase[r] == GATE and nxt[r] == k and dep_met(r, k) for r, k in graph.groups[g])

        def start_move(i: int, k0: int, k1: int, duration: float | None = None) -> None:
            nonlocal tick
            mv0, mv1 = moves[i][k0], moves[i][k1]
            a0 = cell_to_world(np.array(mv0.src), sc.shape, c)
            a1 = cell_to_world(np.array(mv1.dst), sc.shape, c)
            dist = (k1 - k0 + 1) * c
            heading = ACTION_HEADING[mv0.action]
            direction = 1.0 if abs(wrap_angle(heading - yaw[i])) < 0.75 * math.pi else -1.0
            D = max(min_duration(dist, lin_i[i]), duration or 0.0)
            p = profile(dist, lin_i[i], D, dt)
            u = (a1 - a0) / dist
            ref = np.empty((p.num_samples, 3))
            ref[:, :2] = a0 + u * p.pos[:, None]
            ref[:, 2] = yaw[i]
            vel = np.zeros((p.num_samples, 2))
            vel[:, 0] = p.vel * direction
            prof[i] = (ref, vel, clock[i])
            run_end[i] = k1
            phase[i] = MOVE
            if k1 > k0:
                self._merged += k1 - k0
                single = min_duration(c, lin_i[i])
                self._merge_saved += (k1 - k0 + 1) * single - D

        def start_turn_or_gate(i: int) -> None:
            mv = moves[i][nxt[i]]
            heading = ACTION_HEADING[mv.action]
            delta = wrap_angle(heading - yaw[i])
            if cfg.allow_reverse and abs(delta) > 0.75 * math.pi:
                delta = 0.0
            delta = round(delta / (math.pi / 2)) * (math.pi / 2)
            if delta == 0:
                phase[i] = GATE
                return
            p = profile(abs(delta), ang_i[i], min_duration(abs(delta), ang_i[i]), dt)
            ref = np.repeat(hold[i][None], p.num_samples, axis=0)
            ref[:, 2] = yaw[i] + math.copysign(1.0, delta) * p.pos
            vel = np.zeros((p.num_samples, 2))
            vel[:, 1] = math.copysign(1.0, delta) * p.vel
            prof[i] = (ref, vel, clock[i])
            yaw[i] = wrap_angle(yaw[i] + delta)
            phase[i] = TURN

        drawn: dict[int, tuple] = {}  # a delay drawn while merging, kept for the move it belongs to

        def pauses_next(i: int) -> bool:
            """Draw the next move's delays now: a pause ends the merged run (it is applied there)."""
            d = fl.delays(self._events_rng, [i])
            if d[1][0] > 0:
                drawn[i] = d
                return True
            return False

        zero = np.zeros((N, 2))

        def refs(offset: int, ahead: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
            """Every robot's reference pose / velocity ``offset`` (+ ``ahead[i]``) physics steps into this period."""
            ref_now, vel_now = hold.copy(), zero.copy()
            for i in range(N):
                if prof[i] is not None:
                    ref, vel, t0 = prof[i]
                    j = min(int(clock[i] - t0 + 1e-9) + offset + (0 if ahead is None else int(ahead[i])), len(ref) - 1)
                    ref_now[i] = ref[j]
                    vel_now[i] = vel[j]
            return ref_now, vel_now

        while True:
            now = float(self.data.time)
            est = self._sensed()
            progressed = False
            for i in range(N):
                for _ in range(4):  # a few transitions per period (idle -> turn -> gate -> move)
                    ph = phase[i]
                    if ph == IDLE:
                        if nxt[i] >= len(moves[i]):
                            phase[i] = DONE
                            break
                        if fl is not None:
                            skew, pause = drawn.pop(i, None) or fl.delays(self._events_rng, [i])
                            self._pauses += int(pause[0] > 0)
                            until[i] = now + float(skew[0] + pause[0])
                            phase[i] = DELAY
                        else:
                            start_turn_or_gate(i)
                        progressed = True
                    elif ph == DELAY:
                        if now + 1e-9 < until[i]:
                            break
                        start_turn_or_gate(i)
                    elif ph == TURN:
                        ref, _, t0 = prof[i]
                        if int(clock[i] - t0 + 1e-9) < len(ref) - 1:
                            break
                        hold[i] = ref[-1]
                        prof[i] = None
                        phase[i] = GATE
                    elif ph == GATE:
                        k = int(nxt[i])
                        mv = moves[i][k]
                        if mv.group >= 0:
                            if not group_ready(mv.group):
                                break
                            members = graph.groups[mv.group]
                            D = max(min_duration(c, lin_i[r]) for r, _ in members)
                            for r, kk in members:
                                start_move(r, kk, kk, D)
                            if layer is not None:  # the group moves as one: members mute each other, stop together
                                layer.coordinate([r for r, _ in members], mv.group)
                            progressed = True
                            break
                        if not dep_met(i, k):
                            break
                        k1 = k
                        if merge:
                            while (
                                k1 + 1 < len(moves[i])
                                and moves[i][k1 + 1].action == mv.action
                                and moves[i][k1 + 1].group < 0
                                and dep_met(i, k1 + 1)
                                and (fl is None or not pauses_next(i))
                            ):
                                k1 += 1
                        start_move(i, k, k1)
                        progressed = True
                    elif ph == MOVE:
                        ref, _, t0 = prof[i]
                        if int(clock[i] - t0 + 1e-9) < len(ref) - 1:
                            break
                        hold[i] = ref[-1]
                        prof[i] = None
                        phase[i] = SETTLE
                        if layer is not None:
                            layer.release(i)
                        settle_t0[i] = now
                    elif ph == SETTLE:
                        e = est[i]
                        # along-track and heading: the cross-track error of a standing diff-drive robot cannot
                        # be driven out in place (non-holonomic); the next move removes it
                        dx, dy = hold[i, 0] - e[0], hold[i, 1] - e[1]
                        along = abs(math.cos(e[2]) * dx + math.sin(e[2]) * dy)
                        eth = abs(float(wrap_angle(hold[i, 2] - e[2])))
                        waited = now - settle_t0[i]
                        if not (along < cfg.settle_position and eth < cfg.settle_heading) and (
                            waited < cfg.step_timeout - 1e-9
                        ):
                            break
                        self._settle.append(waited)
                        if waited >= cfg.step_timeout - 1e-9:
                            self._unsettled_moves.append((int(self._step), i))
                        cell, off = world_to_cell(e[None, :2], sc.shape, c)
                        got = tuple(int(v) for v in cell[0])
                        if off[0] > cfg.cell_tolerance and not self._failure:
                            self._failure = (
                                f"robot {i} is {off[0]:.3f} m from the centre of cell {got} after its move "
                                f"{int(run_end[i])} (tolerance {cfg.cell_tolerance:g} m)"
                            )
                        for k in range(int(nxt[i]), int(run_end[i]) + 1):
                            reached[i][k] = moves[i][k].dst if k < run_end[i] else got
                        nxt[i] = run_end[i] + 1
                        phase[i] = IDLE
                        progressed = True
                        if plan_mode and self._bar is not None:
                            self._bar.update(int(run_end[i]) + 1 - int(self._done_moves[i]))
                        self._done_moves[i] = int(run_end[i]) + 1
                    else:  # DONE
                        break
            if progressed or (layer is not None and layer.holding()):  # held by a safety function: delayed
                last_progress = now
            if plan_mode:
                steps = [moves[i][nxt[i]].step if nxt[i] < len(moves[i]) else 1 << 30 for i in range(N)]
                s_min = min(steps)
                self._step = int(s_min) if s_min < (1 << 30) else max((m[-1].step + 1 for m in moves if m), default=0)
            if np.all(phase == DONE) or self._failure:
                break
            if now - last_progress > st.deadlock_timeout:
                waiting = [i for i in range(N) if phase[i] == GATE]
                if waiting:
                    i = waiting[0]
                    mv = moves[i][nxt[i]]
                    blockers = [j for j, L in mv.deps if L < 0 or not (nxt[j] > L)]
                    who = f"robot {blockers[0]}" if blockers else f"its rotation group {mv.group}"
                    self._failure = (
                        f"deadlock: robot {i} has waited {st.deadlock_timeout:g} s to enter cell {mv.dst} "
                        f"(plan step {mv.step}) for {who}"
                    )
                else:
                    self._failure = f"no robot progressed for {st.deadlock_timeout:g} s"
                break
            # references of this control period
            ref_now, vel_now = refs(0)
            self._command(ref_now, vel_now, refs(0, layer.ahead()) if layer is not None else None)
            for s in range(1, sub + 1):
                # the reference is only needed at the physics step that records a sample
                due = float(self.data.time) + cfg.sim_dt >= self._next_record - 1e-9
                self._physics_step(refs(s)[0] if due else ref_now)
            tick += 1
            clock += sub if layer is None else sub * layer.rate
        self._yaw = yaw
        return reached

    def _reset(self, progress: bool, total: int) -> None:
        super()._reset(progress, total)
        self._unsettled_moves: list[tuple[int, int]] = []
        self._done_moves = np.zeros(self._N, dtype=np.int64)
        self._merge_saved = 0.0
        self._merged = 0

    def _finish(self, plan, mode, info):
        info = dict(info)
        adg = dict(info.get("adg", {}))
        adg.setdefault("merged_moves", self._merged)
        adg.setdefault("merge_time_saved_s", round(self._merge_saved, 4))
        adg["unsettled_moves"] = [list(m) for m in self._unsettled_moves]
        adg["safety_distance"] = self.settings.safety_distance
        info["adg"] = adg
        trace = super()._finish(plan, mode, info)
        if mode == "plan":
            # per-move settle records: the unsettled ones are the moves that timed out
            unsettled = [k for k, s in enumerate(self._settle) if s >= self.config.step_timeout - 1e-9]
            trace.info["unsettled_steps"] = unsettled
        return trace


def _dedup(cells: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive duplicates removed: int[T+1, 2] -> the cells visited in order."""
    out: list[tuple[int, int]] = []
    for c in cells.tolist():
        if not out or tuple(c) != out[-1]:
            out.append(tuple(c))
    return out


__all__ = ["ActionDependencyGraph", "AdgExecutor", "AdgSettings", "Move"]
