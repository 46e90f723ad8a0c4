"""The hot loop's shortcuts change nothing: batched physics steps, the adg executor's numpy prefilter of its phase
handlers and its bank of references, ruckig profiles sampled in numpy and the fused controller give the very
numbers (bit for bit) of the plain per-step, per-robot code they replace."""

from __future__ import annotations

import numpy as np
import pytest

from tirl_phys.baselines import GreedyPolicy
from tirl_phys.benchmarks import load_dhc
from tirl_phys.physics.control import Gains, body_command, wheel_command, wheel_speeds
from tirl_phys.physics.executor import make_executor
from tirl_phys.physics.executors import adg as adg_module
from tirl_phys.physics.executors.base import Executor
from tirl_phys.physics.fleet import preset
from tirl_phys.physics.motion import Limits, min_duration, ruckig_trajectory, sample_trajectory
from tirl_phys.plan import Plan
from tirl_phys.rollout import rollout
from tirl_phys.scenario import Scenario

ARRAYS = ("time", "step", "pose", "ref_pose", "qpos", "clearance", "clearance_pair", "obstacle_clearance",
          "obstacle_robot", "tilt", "slip", "track_error", "robot_step", "est_pose", "settle_time")  # fmt: skip


def _same(a, b) -> None:
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.contacts == b.contacts and np.array_equal(a.plan.positions, b.plan.positions)


def _case(robots: int) -> Scenario:
    sc = load_dhc(40, 16)[0]
    return Scenario(sc.obstacles, sc.starts[:robots], sc.goals[:robots], 0.5, "hot")


@pytest.mark.parametrize("kind", ["lockstep", "adg"])
def test_batched_physics_steps_give_the_same_run(kind, monkeypatch):
    sc = _case(6)
    fast = make_executor(kind, sc).run_policy(GreedyPolicy(), seed=0, max_steps=3)
    monkeypatch.setattr(Executor, "_free_steps", lambda ex, limit: 0)  # every step through _physics_step
    plain = make_executor(kind, sc).run_policy(GreedyPolicy(), seed=0, max_steps=3)
    _same(fast, plain)


def test_adg_prefilter_and_reference_bank_give_the_same_run(monkeypatch):
    sc = _case(8)
    fleet = preset("realistic").sample(8, 3)
    plan, _ = rollout(sc, GreedyPolicy(), 6, np.random.default_rng(0))
    plan = Plan(plan.positions, plan.actions)
    fast = make_executor("adg", sc, fleet=fleet).run_plan(plan)

    # the per-robot loop the prefilter replaces: every robot's handler every period, references robot by robot
    monkeypatch.setattr(adg_module.GraphRun, "_due", lambda run, now, est: np.arange(run.N))

    def refs(run, offset, ahead=None):
        ref_now, vel_now = run.hold.copy(), run.zero.copy()
        for i in range(run.N):
            if run.prof[i] is not None:
                ref, vel, t0 = run.prof[i]
                j = int(run.clock[i] - t0 + 1e-9) + offset + (0 if ahead is None else int(ahead[i]))
                j = min(j, len(ref) - 1)
                ref_now[i], vel_now[i] = ref[j], vel[j]
        return ref_now, vel_now

    monkeypatch.setattr(adg_module.GraphRun, "_refs", refs)
    plain = make_executor("adg", sc, fleet=preset("realistic").sample(8, 3)).run_plan(plan)
    _same(fast, plain)
    assert fast.info["adg"] == plain.info["adg"]


def test_profiles_sampled_in_numpy_equal_ruckigs_own_samples():
    rng = np.random.default_rng(0)
    for k in range(40):
        scale = 1.0 if k % 2 else float(rng.uniform(0.6, 1.0))
        lim = Limits(0.5 * scale, 1.0 * scale, 5.0 * scale) if k % 3 else Limits(1.5 * scale, 3.0 * scale, 15 * scale)
        dist = float(rng.choice([0.5, 1.0, 2.0, np.pi / 2, np.pi, rng.uniform(0.05, 3.0)]))
        D = min_duration(dist, lim) * float(rng.choice([1.0, rng.uniform(1.0, 1.8)]))
        traj = ruckig_trajectory(dist, lim, minimum_duration=D)
        t = np.minimum(np.arange(int(np.ceil(D / 0.005)) + 1) * 0.005, traj.duration)
        pos, vel, acc = sample_trajectory(traj, t)
        ref = np.array([np.concatenate(traj.at_time(float(tk))) for tk in t])  # [J, 3]
        assert np.array_equal(pos, ref[:, 0]) and np.array_equal(vel, ref[:, 1]) and np.array_equal(acc, ref[:, 2])


def test_the_fused_wheel_command_is_the_two_step_one():
    rng = np.random.default_rng(1)
    pose = rng.normal(0, 1, (50, 3))
    ref = pose + rng.normal(0, 0.05, (50, 3))
    vel = rng.normal(0, 0.5, (50, 2))
    vel[::3] *= 40  # some beyond the wheel limit: scaled down together
    g = Gains()
    two = wheel_speeds(body_command(pose, ref, vel, g), 0.04, 0.16, 25.0)
    assert np.array_equal(wheel_command(pose, ref, vel, g, 0.04, 0.16, 25.0), two)
    cs = (np.cos(pose[:, 2]), np.sin(pose[:, 2]))
    assert np.array_equal(wheel_command(pose, ref, vel, g, 0.04, 0.16, 25.0, cs), two)


def test_adg_gate_skip_gives_the_same_run(monkeypatch):
    # five robots in a row down a corridor: each one waits at its gate on the one ahead for most of the run
    from tirl_phys.experts import solve
    from tirl_phys.scenario import parse_grid

    sc = Scenario(parse_grid(["............", "#.##.##.##.#"]), [[0, c] for c in range(5)],
                  [[0, c] for c in range(6, 11)], 0.5, "queue")  # fmt: skip
    plan = solve(sc, "lacam")
    calls = {"n": 0}
    dep_met = adg_module.GraphRun._dep_met

    def counted(run, i, k):
        calls["n"] += 1
        return dep_met(run, i, k)

    monkeypatch.setattr(adg_module.GraphRun, "_dep_met", counted)
    fast = make_executor("adg", sc, fleet=preset("realistic").sample(5, 1)).run_plan(plan)
    fast_calls, calls["n"] = calls["n"], 0

    # without the skip: every gate's dependency test runs every period
    on_gate = adg_module.GraphRun._on_gate

    def untouched(run, i, now, est):
        run.blocked[i] = None
        return on_gate(run, i, now, est)

    monkeypatch.setattr(adg_module.GraphRun, "_on_gate", untouched)
    plain = make_executor("adg", sc, fleet=preset("realistic").sample(5, 1)).run_plan(plan)
    _same(fast, plain)
    assert fast.info["adg"] == plain.info["adg"]
    assert fast_calls < calls["n"] / 2  # the skip did the work: most gate tests were not run again
