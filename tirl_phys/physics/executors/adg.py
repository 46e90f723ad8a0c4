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
#: phases in which a robot is on its way (the deadlock detector's "moving"), indexed by phase
_MOVING = np.array([False, True, True, False, True, True, False])


class AdgExecutor(GridExecutor):
    """Executes plans through their Action Dependency Graph and policies with dependency-gated steps."""

    kind = "adg"
    #: a conflicting plan only waits (a deadlock, never a collision); a plan through an obstacle cell (made for
    #: another map) is refused before any robot moves
    refuses = ("obstacle",)

    def __init__(self, scenario, config=None, agv=None, fleet=None, settings: AdgSettings | None = None):
        super().__init__(scenario, config, agv, fleet)
        self.settings = settings or AdgSettings()
        self._graph_run: GraphRun | None = None  # the graph being executed (its robots' steps for the trace)

    # ------------------------------------------------------------------ plan mode
    def run_plan(self, plan: Plan, progress: bool = False):
        self._check_plan(plan)
        graph = ActionDependencyGraph.from_plan(plan)
        self._reset(progress, graph.num_moves, unit="move")
        self._merge_saved = 0.0
        self._merged = 0
        run = self._run_graph(graph, plan.positions[0], self.settings.merge, plan_mode=True)
        executed, believed = executed_plan(plan, graph, run)
        info = {
            "solver": plan.solver,
            "horizon": plan.horizon,
            "adg": {
                **self._graph_info(graph),
                "sequences_equal": [
                    [list(c) for c in s] == [list(map(int, c)) for c in _dedup(executed.positions[:, i])]
                    for i, s in enumerate(graph.sequences())
                ],
            },
        }
        return self._finish(executed, "plan", info, believed)

    def _graph_info(self, graph: ActionDependencyGraph) -> dict:
        """The graph's size and what merging straight runs saved: the ``adg`` block of a plan run's info."""
        return {
            "moves": graph.num_moves,
            "edges": graph.num_edges,
            "rotation_groups": len(graph.groups),
            "merged_moves": self._merged,
            "merge_time_saved_s": round(self._merge_saved, 4),
        }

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
    def _run_graph(self, graph: ActionDependencyGraph, cells: np.ndarray, merge: bool, plan_mode: bool) -> GraphRun:
        """Run every robot through its moves -> the finished :class:`GraphRun` (``reached``, ``reached_true``)."""
        self._graph_run = GraphRun(self, graph, cells, merge, plan_mode)
        try:
            self._graph_run.run()
            return self._graph_run
        finally:
            self._graph_run = None

    def _robot_steps(self) -> np.ndarray:
        run = getattr(self, "_graph_run", None)
        if run is None or not run.plan_mode:
            return super()._robot_steps()  # policy mode: the decision step is every robot's step
        return run.robot_steps()

    def _reset(self, progress: bool, total: int, unit: str = "step", estimate: bool = False) -> None:
        super()._reset(progress, total, unit, estimate)
        self._unsettled_moves: list[tuple[int, int]] = []
        self._done_moves = np.zeros(self._N, dtype=np.int64)
        self._merge_saved = 0.0
        self._merged = 0

    def _finish(self, plan, mode, info, estimated=None):
        info = dict(info)
        adg = dict(info.get("adg", {}))
        adg.setdefault("merged_moves", self._merged)
        adg.setdefault("merge_time_saved_s", round(self._merge_saved, 4))
        adg["unsettled_moves"] = [list(m) for m in self._unsettled_moves]
        adg["safety_distance"] = self.settings.safety_distance
        info["adg"] = adg
        trace = super()._finish(plan, mode, info, estimated)
        if mode == "plan":
            # per-move settle records: the unsettled ones are the moves that timed out
            unsettled = [k for k, s in enumerate(self._settle) if s >= self.config.step_timeout - 1e-9]
            trace.info["unsettled_steps"] = unsettled
        return trace


class GraphRun:
    """One execution of an :class:`ActionDependencyGraph` by ``executor``'s robots: the per-robot state
    machines (idle -> delay -> turn -> gate -> move -> settle), one handler per phase, and the control loop.

    Each handler ``_on_<phase>(i, now, est)`` returns (go on, progressed): go on is False when robot i must
    wait in its phase for this control period; progressed when it changed its state in a way that counts
    as progress for the deadlock detector."""

    def __init__(self, executor: AdgExecutor, graph: ActionDependencyGraph, cells: np.ndarray, merge: bool,
                 plan_mode: bool):  # fmt: skip
        ex = self.ex = executor
        cfg, sc, fl = ex.config, ex.scenario, ex.fleet
        self.cfg, self.sc, self.fl, self.st = cfg, sc, fl, ex.settings
        self.graph, self.moves, self.merge, self.plan_mode = graph, graph.moves, merge, plan_mode
        N = self.N = ex._N
        self.dt, self.sub = cfg.sim_dt, cfg.substeps  # profiles are sampled every physics step
        self.c = sc.cell_size
        lin, ang = cfg.linear_limits(), cfg.angular_limits()
        scale = fl.limit_scale if fl is not None else np.ones(N)
        self.lin_i = [_scaled(lin, float(k)) for k in scale]
        self.ang_i = [_scaled(ang, float(k)) for k in scale]
        # per robot, the cell each move reached (None: not done): as believed (the estimate) and as it truly was
        self.reached: list[list] = [[None] * len(m) for m in self.moves]
        self.reached_true: list[list] = [[None] * len(m) for m in self.moves]
        self.nxt = np.zeros(N, dtype=np.int64)  # next move to start (during a move: its first move)
        self.run_end = np.full(N, -1, dtype=np.int64)  # last move covered by the current profile
        self.phase = np.full(N, IDLE)
        self.until = np.zeros(N)
        self.yaw = ex._yaw.copy()
        home = cell_to_world(np.asarray(cells), sc.shape, self.c)
        self.hold = np.concatenate([home, self.yaw[:, None]], axis=1)  # [N, 3] reference while not moving
        self.prof: list = [None] * N  # (ref float[J, 3], vel float[J, 2], start clock)
        # the same profiles for numpy over all robots: each one's rows in one bank of references / velocities
        self.p_on = np.zeros(N, dtype=bool)  # robot i follows a profile
        self.p_t0 = np.zeros(N)  # its start clock
        self.p_last = np.zeros(N, dtype=np.int64)  # its last sample index (len - 1)
        self.p_off = np.zeros(N, dtype=np.int64)  # its first row in the bank
        self.bank_ref, self.bank_vel, self.bank_n = np.zeros((1024, 3)), np.zeros((1024, 2)), 0
        # per robot, the plan step of each move, then a sentinel (past the last move): _plan_step, robot_steps
        width = max((len(m) for m in self.moves), default=0) + 1
        self.step_of = np.full((N, width), 1 << 30, dtype=np.int64)
        for i, ms in enumerate(self.moves):
            self.step_of[i, : len(ms)] = [mv.step for mv in ms]
        self.n_moves = np.array([len(m) for m in self.moves], dtype=np.int64)
        self.after_last = np.array([m[-1].step + 1 if m else 0 for m in self.moves], dtype=np.int64)
        self.centres = cell_to_world(np.indices(sc.shape).transpose(1, 2, 0), sc.shape, self.c)  # [H, W, 2]
        self.gate_ok: set[tuple[int, int]] = set()  # latched dependencies (robot, move) whose deps are met
        # robot i waiting at a gate on a robot j's progress: (move k, j, j's phase, next move, run end) when j's
        # state failed the test; until j's state changes the test fails again (it reads nothing else of j before)
        self.blocked: list[tuple | None] = [None] * N
        self._why = -1  # the robot whose state failed the last _dep_met (-1: a pose test, or met)
        self.radius = ex.agv.circumradius
        self.hl, self.hw = ex.agv.half_length, ex.agv.half_width
        self.tick = 0
        # each robot's reference time in physics steps: it runs slower while a safety function limits the robot
        # and stands still while it is stopped (a stopped robot is a delayed one); without a safety layer it is
        # sub per control period for every robot (tick * sub)
        self.clock = np.zeros(N)
        self.layer = ex.safety if ex.safety is not None and ex.safety.enabled else None
        self.last_progress = float(ex.data.time)
        self.settle_t0 = np.zeros(N)
        self.drawn: dict[int, tuple] = {}  # a delay drawn while merging, kept for the move it belongs to
        self.zero = np.zeros((N, 2))
        self.handlers = (self._on_idle, self._on_delay, self._on_turn, self._on_gate, self._on_move,
                         self._on_settle, self._on_done)  # fmt: skip

    # ------------------------------------------------------------------ the loop
    def run(self) -> list[list]:
        ex, phase = self.ex, self.phase
        while True:
            now = float(ex.data.time)
            est = ex._sensed()
            progressed = False
            for i in self._due(now, est):
                for _ in range(4):  # a few transitions per period (idle -> turn -> gate -> move)
                    go, p = self.handlers[phase[i]](i, now, est)
                    progressed = progressed or p
                    if not go:
                        break
            # progress is motion along the plan: a robot turning, moving or settling, or delayed (a start skew, a
            # pause, held by a safety function), is on its way; only robots that all wait at gates are deadlocked
            moving = bool(_MOVING[phase].any())
            if progressed or moving or (self.layer is not None and self.layer.holding()):
                self.last_progress = now
            if self.plan_mode:
                self._plan_step()
            if np.all(phase == DONE) or ex._failure:
                break
            if now - self.last_progress > self.st.deadlock_timeout:
                ex._failure = self._deadlock_text()
                break
            self._period()
        ex._yaw = self.yaw
        return self.reached

    def _due(self, now: float, est: np.ndarray) -> np.ndarray:
        """The robots whose phase handler can do anything this period, in robot order: every robot idle or at a
        gate (a gate depends on the others), and those whose delay is over, whose profile has played out or that
        may have settled (a superset of the settle test, which the handler makes exactly); every other handler
        would return at once without a change, so skipping it changes nothing."""
        phase, cfg = self.phase, self.cfg
        due = (phase == IDLE) | (phase == GATE)
        due |= (phase == DELAY) & ~(now + 1e-9 < self.until)
        due |= ((phase == TURN) | (phase == MOVE)) & self._profiles_done()
        settling = np.flatnonzero(phase == SETTLE)
        if len(settling):
            e, hold = est[settling], self.hold[settling]
            dx, dy = hold[:, 0] - e[:, 0], hold[:, 1] - e[:, 1]
            along = np.abs(np.cos(e[:, 2]) * dx + np.sin(e[:, 2]) * dy)
            eth = np.abs(wrap_angle(hold[:, 2] - e[:, 2]))
            slack = 1e-9  # the handler's scalar math may round differently: admit the borderline ones too
            near = (along < cfg.settle_position + slack) & (eth < cfg.settle_heading + slack)
            due[settling] = near | (now - self.settle_t0[settling] >= cfg.step_timeout - 1e-9 - slack)
        return np.flatnonzero(due)

    def _profiles_done(self) -> np.ndarray:
        """bool[N]: the robot's turn or move profile has played out (``_profile_done`` for every robot at once)."""
        return self.p_on & (self._profile_index(slice(None)) >= self.p_last)

    def robot_steps(self) -> np.ndarray:
        """int[N]: the plan step of the move each robot is executing (in a merged run, of the cell it crosses), or
        about to start; past its last move, one more than its last step."""
        N = self.N
        k = np.minimum(self.nxt, self.n_moves)  # the sentinel column past the last move
        end = self.run_end
        settle = (self.phase == SETTLE) & (k < self.n_moves)
        k = np.where(settle, end, k)
        for i in np.flatnonzero((self.phase == MOVE) & (end > k) & (k < self.n_moves)):
            ref, _, t0 = self.prof[i]  # a merged straight run: the cell it is crossing
            j = min(int(self.clock[i] - t0 + 1e-9), len(ref) - 1)
            k[i] += min(int(math.hypot(*(ref[j, :2] - ref[0, :2])) / self.c), int(end[i]) - int(k[i]))
        out = self.step_of[np.arange(N), k]
        return np.where(self.nxt >= self.n_moves, self.after_last, out)

    def _set_profile(self, i: int, ref: np.ndarray, vel: np.ndarray) -> None:
        """Robot i follows ``ref`` float[J, 3] / ``vel`` float[J, 2] from its clock now (also into the bank)."""
        self.prof[i] = (ref, vel, self.clock[i])
        J = len(ref)
        if self.bank_n + J > len(self.bank_ref):
            self._compact(J)
        n = self.bank_n
        self.bank_ref[n : n + J] = ref
        self.bank_vel[n : n + J] = vel
        self.p_on[i], self.p_t0[i], self.p_last[i], self.p_off[i] = True, self.clock[i], J - 1, n
        self.bank_n = n + J

    def _compact(self, extra: int) -> None:
        """Make room for ``extra`` rows: keep only the profiles in use, in a bank twice their size or more."""
        on = np.flatnonzero(self.p_on)
        rows = sum(int(self.p_last[i]) + 1 for i in on)
        size = max(2 * (rows + extra), 1024)
        ref, vel = np.zeros((size, 3)), np.zeros((size, 2))
        n = 0
        for i in on:
            a, J = int(self.p_off[i]), int(self.p_last[i]) + 1
            ref[n : n + J], vel[n : n + J] = self.bank_ref[a : a + J], self.bank_vel[a : a + J]
            self.p_off[i] = n
            n += J
        self.bank_ref, self.bank_vel, self.bank_n = ref, vel, n

    def _clear_profile(self, i: int) -> None:
        self.prof[i] = None
        self.p_on[i] = False

    def _period(self) -> None:
        """One control period: command this period's references, then its physics steps."""
        ex, cfg = self.ex, self.cfg
        if self.layer is None:
            ref_now, vel_now = self._refs(0)
            ex._command(ref_now, vel_now)
        else:  # the command is for the reference one nominal actuation delay ahead (both in one pass)
            ref_now, vel_now, ahead = self._refs_ahead(self.layer.ahead())
            ex._command(ref_now, vel_now, ahead)

        def ref_at(s: int) -> np.ndarray:
            # the reference is only needed at the physics step that records a sample
            due = float(ex.data.time) + cfg.sim_dt >= ex._next_record - 1e-9
            return self._refs(s + 1)[0] if due else ref_now

        ex._steps(self.sub, ref_at)
        self.tick += 1
        self.clock += self.sub if self.layer is None else self.sub * self.layer.rate

    def _refs(self, offset: int) -> tuple[np.ndarray, np.ndarray]:
        """Every robot's reference pose / velocity ``offset`` physics steps into this period."""
        on = np.flatnonzero(self.p_on)
        return self._refs_at(on, self._profile_index(on) + offset)

    def _refs_ahead(self, ahead: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """The references now and ``ahead[i]`` physics steps later, from one index pass over the robots."""
        on = np.flatnonzero(self.p_on)
        j = self._profile_index(on)
        return (*self._refs_at(on, j), self._refs_at(on, j + ahead[on].astype(np.int64)))

    def _profile_index(self, on: np.ndarray | slice) -> np.ndarray:
        """int[...]: the sample of their profiles the robots ``on`` (indices, or a slice) are at now (int():
        truncation)."""
        return (self.clock[on] - self.p_t0[on] + 1e-9).astype(np.int64)

    def _refs_at(self, on: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """References float[N, 3] / velocities float[N, 2]: sample j (clipped to the last) of the profiles of the
        robots ``on``, the hold pose at rest for every other robot."""
        ref, vel = self.hold.copy(), self.zero.copy()
        if len(on):
            rows = self.p_off[on] + np.minimum(j, self.p_last[on])
            ref[on], vel[on] = self.bank_ref[rows], self.bank_vel[rows]
        return ref, vel

    def _plan_step(self) -> None:
        """Plan mode: the trace's step is the lowest plan step any robot has still to start."""
        s_min = int(self.step_of[np.arange(self.N), np.minimum(self.nxt, self.n_moves)].min(initial=1 << 30))
        self.ex._step = s_min if s_min < (1 << 30) else int(self.after_last.max(initial=0))

    def _deadlock_text(self) -> str:
        st, moves, nxt = self.st, self.moves, self.nxt
        waiting = [i for i in range(self.N) if self.phase[i] == GATE]
        if not waiting:
            return f"no robot progressed for {st.deadlock_timeout:g} s"
        i = waiting[0]
        mv = moves[i][nxt[i]]
        blockers = [j for j, L in mv.deps if L < 0 or not (nxt[j] > L)]
        who = f"robot {blockers[0]}" if blockers else f"its rotation group {mv.group}"
        return (
            f"deadlock: robot {i} has waited {st.deadlock_timeout:g} s to enter cell {mv.dst} "
            f"(plan step {mv.step}) for {who}"
        )

    # ------------------------------------------------------------------ dependencies
    def _dep_met(self, i: int, k: int) -> bool:
        self._why = -1
        if (i, k) in self.gate_ok:
            return True
        moves, nxt, phase, run_end = self.moves, self.nxt, self.phase, self.run_end
        mv = moves[i][k]
        centre = self.centres[mv.dst]  # cell_to_world(mv.dst), from the table
        est = self.ex._sensed()
        for j, L in mv.deps:
            if L < 0:
                self._why = j
                return False  # j never leaves (illegal plan): the deadlock check reports it
            if nxt[j] > L:
                continue  # j finished the move out of c (and settled beyond it)
            if not (phase[j] in (MOVE, SETTLE) and nxt[j] <= L <= run_end[j]):
                self._why = j
                return False
            lm = moves[j][L]
            u = self.centres[lm.dst] - centre  # j's direction of travel
            rel = est[j, :2] - centre
            if rel @ u <= 0:
                return False  # not yet past c's centre
            # distance from j's footprint to the disc robot i sweeps on c
            cth, sth = math.cos(est[j, 2]), math.sin(est[j, 2])
            lx, ly = -(cth * rel[0] + sth * rel[1]), sth * rel[0] - cth * rel[1]  # c's centre in j's frame
            gap = math.hypot(max(abs(lx) - self.hl, 0.0), max(abs(ly) - self.hw, 0.0)) - self.radius
            if gap < self.st.safety_distance:
                return False
        self.gate_ok.add((i, k))
        return True

    def _group_ready(self, g: int) -> bool:
        return all(self.phase[r] == GATE and self.nxt[r] == k and self._dep_met(r, k) for r, k in self.graph.groups[g])

    def _pauses_next(self, i: int) -> bool:
        """Draw the next move's delays now: a pause ends the merged run (it is applied there)."""
        d = self.fl.delays(self.ex._events_rng, [i])
        if d[1][0] > 0:
            self.drawn[i] = d
            return True
        return False

    # ------------------------------------------------------------------ motions
    def _start_move(self, i: int, k0: int, k1: int, duration: float | None = None) -> None:
        sc, c, ex = self.sc, self.c, self.ex
        mv0, mv1 = self.moves[i][k0], self.moves[i][k1]
        a0 = cell_to_world(np.array(mv0.src), sc.shape, c)
        a1 = cell_to_world(np.array(mv1.dst), sc.shape, c)
        dist = (k1 - k0 + 1) * c
        heading = ACTION_HEADING[mv0.action]
        direction = 1.0 if abs(wrap_angle(heading - self.yaw[i])) < 0.75 * math.pi else -1.0
        D = max(min_duration(dist, self.lin_i[i]), duration or 0.0)
        p = profile(dist, self.lin_i[i], D, self.dt)
        u = (a1 - a0) / dist
        ref = np.empty((p.num_samples, 3))
        ref[:, :2] = a0 + u * p.pos[:, None]
        ref[:, 2] = self.yaw[i]
        vel = np.zeros((p.num_samples, 2))
        vel[:, 0] = p.vel * direction
        self._set_profile(i, ref, vel)
        self.run_end[i] = k1
        self.phase[i] = MOVE
        if k1 > k0:
            ex._merged += k1 - k0
            single = min_duration(c, self.lin_i[i])
            ex._merge_saved += (k1 - k0 + 1) * single - D

    def _start_turn_or_gate(self, i: int) -> None:
        mv = self.moves[i][self.nxt[i]]
        yaw = self.yaw
        heading = ACTION_HEADING[mv.action]
        delta = wrap_angle(heading - yaw[i])
        if self.cfg.allow_reverse and abs(delta) > 0.75 * math.pi:
            delta = 0.0
        delta = round(delta / (math.pi / 2)) * (math.pi / 2)
        if delta == 0:
            self.phase[i] = GATE
            return
        lim = self.ang_i[i]
        p = profile(abs(delta), lim, min_duration(abs(delta), lim), self.dt)
        ref = np.repeat(self.hold[i][None], p.num_samples, axis=0)
        ref[:, 2] = yaw[i] + math.copysign(1.0, delta) * p.pos
        vel = np.zeros((p.num_samples, 2))
        vel[:, 1] = math.copysign(1.0, delta) * p.vel
        self._set_profile(i, ref, vel)
        yaw[i] = wrap_angle(yaw[i] + delta)
        self.phase[i] = TURN

    def _profile_done(self, i: int) -> bool:
        ref, _, t0 = self.prof[i]
        return int(self.clock[i] - t0 + 1e-9) >= len(ref) - 1

    # ------------------------------------------------------------------ one handler per phase
    def _on_idle(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        if self.nxt[i] >= len(self.moves[i]):
            self.phase[i] = DONE
            return False, False
        if self.fl is not None:
            skew, pause = self.drawn.pop(i, None) or self.fl.delays(self.ex._events_rng, [i])
            self.ex._pauses += int(pause[0] > 0)
            self.until[i] = now + float(skew[0] + pause[0])
            self.phase[i] = DELAY
        else:
            self._start_turn_or_gate(i)
        return True, True

    def _on_delay(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        if now + 1e-9 < self.until[i]:
            return False, False
        self._start_turn_or_gate(i)
        return True, False

    def _end_profile(self, i: int, then: int) -> bool:
        """Robot i's turn or move profile has played out: hold its last pose and go on to phase ``then``."""
        if not self._profile_done(i):
            return False
        self.hold[i] = self.prof[i][0][-1]
        self._clear_profile(i)
        self.phase[i] = then
        return True

    def _on_turn(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        return self._end_profile(i, GATE), False

    def _on_gate(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        k = int(self.nxt[i])
        b = self.blocked[i]
        if b is not None and b[0] == k:
            j = b[1]
            if self.phase[j] == b[2] and self.nxt[j] == b[3] and self.run_end[j] == b[4]:
                return False, False  # what failed the test last time is as it was: it fails again
        moves = self.moves[i]
        mv = moves[k]
        if mv.group >= 0:
            if not self._group_ready(mv.group):
                return False, False
            members = self.graph.groups[mv.group]
            D = max(min_duration(self.c, self.lin_i[r]) for r, _ in members)
            for r, kk in members:
                self._start_move(r, kk, kk, D)
            if self.layer is not None:  # the group moves as one: members mute each other and stop together
                self.layer.coordinate([r for r, _ in members], mv.group)
            return False, True
        if not self._dep_met(i, k):
            j = self._why
            self.blocked[i] = None if j < 0 else (k, j, self.phase[j], self.nxt[j], self.run_end[j])
            return False, False
        k1 = k
        if self.merge:
            while (
                k1 + 1 < len(moves)
                and moves[k1 + 1].action == mv.action
                and moves[k1 + 1].group < 0
                and self._dep_met(i, k1 + 1)
                and (self.fl is None or not self._pauses_next(i))
            ):
                k1 += 1
        self._start_move(i, k, k1)
        return True, True

    def _on_move(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        if not self._end_profile(i, SETTLE):
            return False, False
        if self.layer is not None:
            self.layer.release(i)
        self.settle_t0[i] = now
        return True, False

    def _on_settle(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        ex, cfg, sc = self.ex, self.cfg, self.sc
        e, hold = est[i], self.hold
        # along-track and heading: the cross-track error of a standing diff-drive robot cannot
        # be driven out in place (non-holonomic); the next move removes it
        dx, dy = hold[i, 0] - e[0], hold[i, 1] - e[1]
        along = abs(math.cos(e[2]) * dx + math.sin(e[2]) * dy)
        eth = abs(float(wrap_angle(hold[i, 2] - e[2])))
        waited = now - self.settle_t0[i]
        if not (along < cfg.settle_position and eth < cfg.settle_heading) and (waited < cfg.step_timeout - 1e-9):
            return False, False
        ex._settle.append(waited)
        if waited >= cfg.step_timeout - 1e-9:
            ex._unsettled_moves.append((int(ex._step), i))
        cell, off = world_to_cell(e[None, :2], sc.shape, self.c)
        got = tuple(int(v) for v in cell[0])
        end = int(self.run_end[i])
        if off[0] > cfg.cell_tolerance and not ex._failure:
            ex._failure = (
                f"robot {i} is {off[0]:.3f} m from the centre of cell {got} after its move "
                f"{end} (tolerance {cfg.cell_tolerance:g} m)"
            )
        truth = tuple(int(v) for v in world_to_cell(ex._pose()[i : i + 1, :2], sc.shape, self.c)[0][0])
        for k in range(int(self.nxt[i]), end + 1):
            self.reached[i][k] = self.moves[i][k].dst if k < end else got
            self.reached_true[i][k] = self.moves[i][k].dst if k < end else truth
        self.nxt[i] = end + 1
        self.phase[i] = IDLE
        if self.plan_mode and ex._bar is not None:
            ex._advance_bar(end + 1 - int(ex._done_moves[i]))
        ex._done_moves[i] = end + 1
        return True, True

    def _on_done(self, i: int, now: float, est: np.ndarray) -> tuple[bool, bool]:
        return False, False


def executed_plan(plan: Plan, graph: ActionDependencyGraph, run) -> tuple[Plan, np.ndarray]:
    """(the plan the robots truly drove, the cells int[T+1, N, 2] their localisation believed) of a graph run.

    The true cells give the verdict; the believed ones are what the dependency gates saw.
    """
    T, N = plan.horizon, plan.num_agents
    positions = _on_plan_axis(plan, graph, run.reached_true)
    believed = _on_plan_axis(plan, graph, run.reached)
    acts = (
        plan.actions
        if np.array_equal(positions, plan.positions)
        else np.maximum(action_between(positions[:-1], positions[1:]), 0)
    )
    return Plan(positions, np.asarray(acts, dtype=np.int64).reshape(T, N), plan.solver, plan.info), believed


def _on_plan_axis(plan: Plan, graph: ActionDependencyGraph, reached: list[list]) -> np.ndarray:
    """The cells int[T+1, N, 2] reached by each robot's moves (None: not done), on the plan's own step axis."""
    N, T = plan.num_agents, plan.horizon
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
    return positions


def _dedup(cells: np.ndarray) -> list[tuple[int, int]]:
    """Consecutive duplicates removed: int[T+1, 2] -> the cells visited in order."""
    out: list[tuple[int, int]] = []
    for c in cells.tolist():
        if not out or tuple(c) != out[-1]:
            out.append(tuple(c))
    return out


__all__ = ["ActionDependencyGraph", "AdgExecutor", "AdgSettings", "GraphRun", "Move"]
