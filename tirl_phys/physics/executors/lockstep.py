"""The ``lockstep`` executor: closed-loop execution of a grid policy (or a Plan) in global lockstep phases.

One decision step, as on real robots:
1. read every robot's pose from MuJoCo and map it to its cell (frames.world_to_cell); a robot
   farther than ``cell_tolerance`` from a cell centre stops the run (recorded as the trace's failure);
2. policy mode: build the grid observations with the policy's border, ask the policy
   (``policy.act(obs.flat(), rng)``), apply the shared step rules (``rules.step_batch``) to decide who
   moves (:class:`.base.GridExecutor`); plan mode: the plan's next cells are the targets (executed
   literally, so an illegal plan really collides and the audit sees it);
3. motion, in lockstep phases shared by all robots of the step: an in-place turn for every mover whose
   heading must change (all turns stretched to the slowest one with ruckig's ``minimum_duration``),
   then one straight cell move (one ruckig profile, identical for every mover, so followers keep their
   spacing), then a hold until every robot is within the settle tolerances or ``step_timeout``;
4. repeat until all robots are on their goals or the step limit.

On an imperfect fleet the same phases run, but each robot with its own (scaled) limits and start skew.
"""

from __future__ import annotations

import numpy as np

from ...frames import ACTION_HEADING, cell_to_world
from ...plan import Plan
from ...rules import action_between
from ..control import tracking_errors, wrap_angle
from ..motion import Limits, lockstep_duration, min_duration, profile
from ..trace import PhysicsTrace
from .base import GridExecutor, _scaled


class LockstepExecutor(GridExecutor):
    """Every robot's turn, move and hold in phases shared by the whole fleet (a global barrier per step)."""

    kind = "lockstep"

    def run_plan(self, plan: Plan, progress: bool = False) -> PhysicsTrace:
        """Execute ``plan`` (from its first cells, which must be the scenario's starts) the same way."""
        self._check_plan(plan)
        self._reset(progress, plan.horizon)
        cells = self._localise()
        history, truth, actions = [cells], [self._true_cells()], []  # believed (the executor's) / true (verdict)
        for t in range(plan.horizon):
            if self._failure:
                break
            off = np.flatnonzero(np.any(cells != plan.positions[t], axis=-1))
            if len(off):
                i = int(off[0])
                self._failure = (
                    f"step {t}: robot {i} is on cell {tuple(cells[i].tolist())}, "
                    f"the plan has it on {tuple(plan.positions[t, i].tolist())}"
                )
                break
            self._execute_step(cells, plan.positions[t + 1])
            cells = self._localise()
            history.append(cells)
            truth.append(self._true_cells())
            actions.append(plan.actions[t])
        executed = Plan(np.array(truth), np.array(actions, dtype=np.int64).reshape(-1, self._N), plan.solver, plan.info)
        return self._finish(executed, "plan", {"solver": plan.solver, "horizon": plan.horizon}, np.array(history))

    def _step_geometry(self, cells: np.ndarray, target: np.ndarray) -> tuple:
        """One step's motion: (movers bool[N], start / end centres float[N, 2], start yaw float[N], turn float[N]
        in exact multiples of pi/2, drive direction float[N]: -1 where a robot backs instead of turning round)."""
        cfg, sc = self.config, self.scenario
        a = action_between(cells, target)  # [N], 0 for stayers
        movers = a > 0
        xy0 = cell_to_world(cells, sc.shape, sc.cell_size)  # [N, 2]
        xy1 = cell_to_world(target, sc.shape, sc.cell_size)
        yaw0 = self._yaw.copy()
        heading = np.where(movers, ACTION_HEADING[np.where(movers, a, 1)], yaw0)
        delta = np.where(movers, wrap_angle(heading - yaw0), 0.0)  # {0, +-pi/2, -pi}
        direction = np.ones(self._N)
        if cfg.allow_reverse:
            back = movers & (np.abs(delta) > 0.75 * np.pi)
            delta[back] = 0.0
            direction[back] = -1.0
        delta = np.round(delta / (np.pi / 2)) * (np.pi / 2)  # exact multiples: few distinct cached profiles
        return movers, xy0, xy1, yaw0, delta, direction

    # ------------------------------------------------------------------ motion
    def _execute_step(self, cells: np.ndarray, target: np.ndarray) -> None:
        if self.fleet is not None:
            self._execute_step_fleet(cells, target)
            return
        cfg, sc = self.config, self.scenario
        self._step_start.append(float(self.data.time))
        movers, xy0, xy1, yaw0, delta, direction = self._step_geometry(cells, target)
        dt = cfg.sim_dt
        if np.any(delta != 0):
            lim = cfg.angular_limits()
            D = lockstep_duration(delta, lim)
            J = int(np.ceil(D / dt - 1e-9)) + 1
            yaw_off = np.zeros((J, self._N))
            omega = np.zeros((J, self._N))
            for mag in np.unique(np.abs(delta[delta != 0])):
                p = profile(float(mag), lim, D, dt)
                cols = np.flatnonzero(np.abs(delta) == mag)
                sign = np.sign(delta[cols])
                yaw_off[:, cols] = p.pos[:, None] * sign
                omega[:, cols] = p.vel[:, None] * sign
            ref = np.empty((J, self._N, 3))
            ref[:, :, :2] = xy0
            ref[:, :, 2] = yaw0 + yaw_off
            vel = np.zeros((J, self._N, 2))
            vel[:, :, 1] = omega
            self._track(ref, vel)
            yaw0 = yaw0 + delta
        if movers.any():
            lim = cfg.linear_limits()
            p = profile(sc.cell_size, lim, min_duration(sc.cell_size, lim), dt)
            u = (xy1 - xy0) / sc.cell_size  # [N, 2], zero for stayers
            ref = np.empty((p.num_samples, self._N, 3))
            ref[:, :, :2] = xy0 + u * p.pos[:, None, None]
            ref[:, :, 2] = yaw0
            vel = np.zeros((p.num_samples, self._N, 2))
            vel[:, :, 0] = p.vel[:, None] * (direction * movers)
            self._track(ref, vel)
        self._yaw = wrap_angle(yaw0)
        self._hold(np.concatenate([xy1, self._yaw[:, None]], axis=1))
        self._step_done()

    def _execute_step_fleet(self, cells: np.ndarray, target: np.ndarray) -> None:
        """The lockstep step on an imperfect fleet, executor unaware: the same phases, but each robot runs its own
        (scaled) limits and starts each phase after its own start skew (plus a pause, with its probability)."""
        cfg, sc, fl = self.config, self.scenario, self.fleet
        self._step_start.append(float(self.data.time))
        movers, xy0, xy1, yaw0, delta, direction = self._step_geometry(cells, target)
        dt = cfg.sim_dt
        paused = np.zeros(self._N, dtype=bool)

        def phase(who: np.ndarray, amount: np.ndarray, lim: Limits) -> tuple[np.ndarray, np.ndarray]:
            """Per-robot progress / rate float[J, N] of one phase (0 for robots not in it)."""
            D = lockstep_duration(amount[who], lim)  # the phase length the executor plans with
            delays, pause = fl.delays(self._events_rng, who)
            pause = np.where(paused[who], 0.0, pause)  # a robot pauses at most once per step
            self._pauses += int(np.count_nonzero(pause))
            paused[who] = True
            profs, starts = [], []
            for k, i in enumerate(who):
                li = _scaled(lim, float(fl.limit_scale[i]))
                mag = abs(float(amount[i]))
                profs.append(profile(mag, li, max(D, min_duration(mag, li)), dt))
                starts.append(int(round((delays[k] + pause[k]) / dt)))
            J = max(s0 + p.num_samples for s0, p in zip(starts, profs))
            pos, rate = np.zeros((J, self._N)), np.zeros((J, self._N))
            for i, s0, p in zip(who, starts, profs):
                sign = np.sign(amount[i])
                pos[s0 : s0 + p.num_samples, i] = p.pos * sign
                pos[s0 + p.num_samples :, i] = p.pos[-1] * sign
                rate[s0 : s0 + p.num_samples, i] = p.vel * sign
            return pos, rate

        turners = np.flatnonzero(delta != 0)
        if len(turners):
            yaw_off, omega = phase(turners, delta, cfg.angular_limits())
            ref = np.empty(yaw_off.shape + (3,))
            ref[:, :, :2] = xy0
            ref[:, :, 2] = yaw0 + yaw_off
            vel = np.zeros(yaw_off.shape + (2,))
            vel[:, :, 1] = omega
            self._track(ref, vel)
            yaw0 = yaw0 + delta
        who = np.flatnonzero(movers)
        if len(who):
            travel, speed = phase(who, np.full(self._N, sc.cell_size), cfg.linear_limits())
            u = (xy1 - xy0) / sc.cell_size
            ref = np.empty(travel.shape + (3,))
            ref[:, :, :2] = xy0 + u * travel[:, :, None]
            ref[:, :, 2] = yaw0
            vel = np.zeros(travel.shape + (2,))
            vel[:, :, 0] = speed * direction
            self._track(ref, vel)
        self._yaw = wrap_angle(yaw0)
        self._hold(np.concatenate([xy1, self._yaw[:, None]], axis=1))
        self._step_done()

    def _hold(self, final: np.ndarray) -> None:
        """Hold the step's final poses until every robot has settled or the step timeout; logs the settle time."""
        cfg = self.config
        zero = np.zeros((self._N, 2))
        t0 = float(self.data.time)
        while True:
            ex, ey, eth = tracking_errors(self._sensed(), final)
            elapsed = float(self.data.time) - t0
            if (np.hypot(ex, ey).max() < cfg.settle_position and np.abs(eth).max() < cfg.settle_heading) or (
                elapsed >= cfg.step_timeout - 1e-9
            ):
                break
            self._command(final, zero)
            self._steps(cfg.substeps, lambda s: final)
        self._settle.append(elapsed)
