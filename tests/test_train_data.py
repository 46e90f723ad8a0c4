"""Training data pipeline: configs, demo shards (ODrM*), rebuilt observations, replay buffer, checkpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tirl_phys.errors import InputError
from tirl_phys.observation import observe
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario
from tirl_phys.train import ReplayBuffer, TrainConfig, available_configs, load_config
from tirl_phys.train import dataset as ds
from tirl_phys.train.checkpoint import load_state, save_state
from tirl_phys.validate import is_valid, rule_replay, validate


def test_committed_configs_load():
    names = available_configs()
    for required in ("paper", "cpu_budget", "session", "tiny"):
        assert required in names
    for n in names:
        c = load_config(n)
        assert c.name == n
        assert TrainConfig.from_dict(c.to_dict()) == c  # JSON round trip


def test_config_errors_are_clear(tmp_path):
    with pytest.raises(InputError, match="unknown config 'nope'"):
        load_config("nope")
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"updatez": 3}))
    with pytest.raises(InputError, match="unknown key.*updatez"):
        load_config(str(p))
    p.write_text("{")
    with pytest.raises(InputError, match="invalid JSON"):
        load_config(str(p))
    p.write_text(json.dumps({"stages": [{"sides": [10, 5]}]}))
    with pytest.raises(InputError, match="sides"):
        load_config(str(p))


def _corridor() -> Scenario:
    # 3x5 free map: two agents pass each other using the middle row
    obst = np.zeros((3, 5), dtype=bool)
    return Scenario(obst, np.array([[0, 0], [0, 4]]), np.array([[0, 4], [0, 0]]), 1.0, "corridor")


def test_expert_demo_is_valid_and_samples_match_observer():
    sc = _corridor()
    plan = ds.solve_expert(sc, 10.0, 5.0)
    assert plan is not None and is_valid(sc, plan)
    demo = ds.Demo(sc, plan, 0)
    s = ds.demo_samples(demo, "wall", keep_idle=1.0, rng=np.random.default_rng(0))
    T, N = plan.horizon, sc.num_agents
    assert len(s) == T * N
    fields = ds.unpack_fields(s.field).reshape(T, N, 6, 9, 9)
    for t in range(T):
        assert np.array_equal(fields[t], observe(sc.obstacles, plan.positions[t], sc.goals, "wall"))
    assert np.array_equal(s.label.reshape(T, N), plan.actions)
    assert np.array_equal(s.prev.reshape(T, N)[1:], plan.actions[:-1])
    assert np.all(s.prev.reshape(T, N)[0] == 0)


def test_invalid_plan_is_detected(monkeypatch):
    sc = _corridor()
    # both agents walk along row 0 THROUGH each other (a swap at t=2->3) and end on their goals: only the
    # judge's conflict checks and the rule replay can refuse it, not the end-on-goal check
    pos = np.array(
        [[[0, 0], [0, 4]], [[0, 1], [0, 3]], [[0, 2], [0, 3]], [[0, 3], [0, 2]], [[0, 4], [0, 1]], [[0, 4], [0, 0]]]
    )
    plan = Plan(pos)
    assert np.array_equal(plan.positions[-1], sc.goals)
    assert not is_valid(sc, plan)
    assert [(v.kind, v.time) for v in validate(sc, plan)] == [("swap_conflict", 3)]
    steps, differs, bounced = rule_replay(plan.positions, plan.actions, sc.obstacles, sc.goals)
    assert (steps[differs.any(axis=1)] == 2).all() and differs[list(steps).index(2)].all()  # the rules bounce both
    # the demo generator refuses such an expert plan instead of training on it
    monkeypatch.setattr(ds, "instance_scenario", lambda spec: sc)
    monkeypatch.setattr(ds, "solve_expert_detailed", lambda sc_, eps, limit, expert="odrmstar": (plan, ds.SOLVED))
    spec = ds.InstanceSpec(0, 0, 0, (5, 5), (2, 2), (0.0, 0.0), 10.0, 1.0)
    assert ds.solve_instance(spec)["status"] == ds.INVALID


def test_shards_round_trip_and_resume(tmp_path):
    cfg = load_config("tiny").replace(
        stages=({"sides": (6, 7), "agents": (2, 3), "demo_instances": 5},), demo_shard_size=3, demo_workers=1
    )
    idx = ds.generate_demos(cfg, tmp_path, progress=False)
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["stage0_shard0000.npz", "stage0_shard0001.npz"]
    counts = idx["stages"][0]
    assert sum(counts[k] for k in ds.STATUS) == 5
    demos = ds.load_demos(tmp_path)
    assert len(demos) == counts["solved"] > 0
    for d in demos:  # what is read back is exactly what the instance seed draws and a valid plan for it
        k = int(d.scenario.name.rsplit("-", 1)[1])
        ref = ds.instance_scenario(ds.instance_specs(cfg, 0)[k])
        for name in ("obstacles", "starts", "goals"):
            assert np.array_equal(getattr(d.scenario, name), getattr(ref, name))
        assert is_valid(d.scenario, d.plan)
    # resume: finished shards are not recomputed (mtime unchanged) and the counts are the same
    mt = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.npz")}
    assert ds.generate_demos(cfg, tmp_path, progress=False) == idx
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.npz")} == mt
    # a damaged shard is refused with its name
    (tmp_path / "stage0_shard0001.npz").write_bytes(b"garbage")
    with pytest.raises(InputError, match="stage0_shard0001.npz: unreadable demo shard"):
        ds.load_demos(tmp_path)


def test_timeouts_are_skipped_and_counted(tmp_path, monkeypatch):
    monkeypatch.setattr(ds, "solve_expert_detailed", lambda sc, eps, limit, expert="odrmstar": (None, ds.TIMEOUT))
    cfg = load_config("tiny").replace(stages=({"sides": (6, 6), "agents": (2, 2), "demo_instances": 4},))
    idx = ds.generate_demos(cfg.replace(demo_workers=1), tmp_path, progress=False)
    assert idx["stages"][0]["timeout"] == 4 and idx["stages"][0]["solved"] == 0
    assert ds.load_demos(tmp_path) == []


def _transitions(rng, n):
    return dict(
        field=rng.integers(0, 256, (n, 61), dtype=np.uint8),
        prev=rng.integers(0, 5, n).astype(np.uint8),
        position=rng.integers(0, 40, (n, 2)).astype(np.int16),
        action=rng.integers(0, 5, n).astype(np.uint8),
        reward=rng.normal(size=n).astype(np.float32),
        next_field=rng.integers(0, 256, (n, 61), dtype=np.uint8),
        next_position=rng.integers(0, 40, (n, 2)).astype(np.int16),
        done=(rng.random(n) < 0.1).astype(np.float32),
    )


def test_replay_ring_and_state_round_trip():
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(10)
    first = _transitions(rng, 7)
    buf.add(**first)
    assert len(buf) == 7 and buf.cursor == 7
    second = _transitions(rng, 6)
    buf.add(**second)
    assert len(buf) == 10 and buf.cursor == 3 and buf.added == 13
    # slots 0-2 hold the newest three transitions, 3-6 the old ones that survived
    assert np.array_equal(buf.arrays["field"][:3], second["field"][3:])
    assert np.array_equal(buf.arrays["field"][3:7], first["field"][3:])
    clone = ReplayBuffer.from_state_dict(buf.state_dict())
    a, b = buf.sample(np.random.default_rng(5), 32), clone.sample(np.random.default_rng(5), 32)
    for k in vars(a):
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True)  # discount: NaN = not given


def test_checkpoint_corruption_is_refused(tmp_path):
    p = tmp_path / "state.pt"
    save_state(p, {"updates": 3, "x": np.arange(5)})
    assert load_state(p)["updates"] == 3
    data = bytearray(p.read_bytes())
    data[-10] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(InputError, match="corrupted"):
        load_state(p)
    p.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(InputError, match="corrupted"):
        load_state(p)
    p.write_bytes(b"hello")
    with pytest.raises(InputError, match="not a tirl-phys training checkpoint"):
        load_state(p)
    with pytest.raises(InputError, match="no such checkpoint"):
        load_state(tmp_path / "missing.pt")


def test_curriculum_advances_on_success_or_when_forced():
    from tirl_phys.train.config import StageConfig
    from tirl_phys.train.curriculum import Curriculum, stage_batch

    cur = Curriculum(
        (StageConfig(advance_success=0.8, max_updates=100), StageConfig(advance_success=0.9), StageConfig())
    )
    assert cur.update(50, 0.5) is None and cur.stage == 0
    assert cur.update(60, 0.85) == "success" and (cur.stage, cur.stage_start) == (1, 60)
    assert cur.update(1000, 0.1) is None  # stage 1 has no update cap
    assert cur.update(1100, 0.95) == "success" and cur.last
    assert cur.update(2000, 1.0) is None  # the last stage is never left
    capped = Curriculum((StageConfig(advance_success=0.99, max_updates=100), StageConfig()))
    assert capped.update(99, 0.0) is None
    assert capped.update(100, 0.0) == "forced"
    clone = Curriculum(capped.stages)
    clone.load_state_dict(capped.state_dict())
    assert (clone.stage, clone.stage_start) == (1, 100)
    # a stage batch shares one side and team size, drawn from the stage's ranges
    st = StageConfig(sides=(8, 12), agents=(2, 5))
    scs = stage_batch(st, np.random.default_rng(3), 4, (0.1, 0.3))
    assert len(scs) == 4 and len({sc.shape for sc in scs}) == 1 and len({sc.num_agents for sc in scs}) == 1
    assert 8 <= scs[0].shape[0] <= 12 and 2 <= scs[0].num_agents <= 5
