"""Streamed expert data (tirl_phys.train.stream): blocks, de-duplication, labellers, exact resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tirl_phys.errors import InputError
from tirl_phys.rules import STAY
from tirl_phys.train import dataset as ds
from tirl_phys.train import load_config
from tirl_phys.train.stream import SampleStream, block_spec, observation_hash, on_goal, produce_block


def _config(**changes):
    return load_config("stream_tiny").replace(**changes)


def test_block_is_deterministic_fixed_size_unique_and_records_its_labeller():
    spec = dataclasses.replace(block_spec(_config()), block=3)
    a, b = produce_block(spec), produce_block(spec)
    assert len(a["label"]) == spec.size
    for k in ("field", "prev", "position", "label", "hash"):
        assert np.array_equal(a[k], b[k])
    assert len(np.unique(a["hash"])) == spec.size  # de-duplicated inside the block
    assert a["stats"]["labellers"] == {"lacam": sum(a["stats"]["families"].values())}
    assert a["stats"]["solved"] >= 1 and a["stats"]["block"] == 3
    # the wait counts are the block's own stay labels, split by whether the robot stands on its goal
    stay = a["label"] == STAY
    goal = on_goal(a["field"])
    assert a["stats"]["off_goal_waits"] == int((stay & ~goal).sum())
    assert a["stats"]["on_goal_waits"] == int((stay & goal).sum())
    other = produce_block(dataclasses.replace(spec, block=4))
    assert not np.array_equal(other["hash"], a["hash"])


def test_observation_hash_equal_rows_equal_hash_and_prev_matters():
    f = np.random.default_rng(0).integers(0, 256, (4, 61), dtype=np.uint8)
    f[2] = f[0]
    prev = np.array([0, 1, 0, 0], np.uint8)
    h = observation_hash(f, prev)
    assert h[0] == h[2] and len(set(h.tolist())) == 3
    prev[2] = 3
    assert observation_hash(f, prev)[2] != h[0]


def test_stream_serves_in_order_dedups_across_blocks_and_resumes_exactly():
    spec = block_spec(_config())
    s = SampleStream(spec, workers=0)
    got = [s.next_batch(200) for _ in range(6)]  # crosses two block boundaries (512 per block)
    state = s.state_dict()
    tail = [s.next_batch(200) for _ in range(4)]
    assert s.samples_seen == 2000
    served = np.concatenate([s.seen, s.current["hash"]])
    assert len(np.unique(served)) == len(served)  # no observation is served twice
    r = SampleStream(spec, workers=0)
    r.load_state_dict(state)
    again = [r.next_batch(200) for _ in range(4)]
    for x, y in zip(tail, again):
        assert np.array_equal(x.field, y.field) and np.array_equal(x.label, y.label)
    assert len(got) == 6


def test_worker_processes_give_the_same_stream_as_in_process():
    spec = block_spec(_config())
    local = SampleStream(spec, workers=0)
    procs = SampleStream(spec, workers=2, queue_blocks=1)
    try:
        for _ in range(4):
            a, b = local.next_batch(300), procs.next_batch(300)
            assert np.array_equal(a.field, b.field) and np.array_equal(a.position, b.position)
    finally:
        procs.close()


def test_train_resume_continues_the_stream_exactly(tmp_path):
    from tirl_phys.train import Trainer

    c = _config(updates=10, checkpoint_every=5, log_every=5)  # 5 x 128 samples: the resume lands inside block 1
    full = Trainer(c, tmp_path / "full", progress=False, workers=0)
    full.run(stop_after=10)
    part = Trainer(c, tmp_path / "part", progress=False, workers=0)
    part.run(stop_after=5)
    resumed = Trainer(c, tmp_path / "part", progress=False, resume=True, workers=0)
    assert resumed.stream.samples_seen == 5 * c.batch_expert and resumed.stream.offset > 0
    resumed.run(stop_after=5)
    for k, v in full.net.state_dict().items():
        assert np.array_equal(v.numpy(), resumed.net.state_dict()[k].numpy()), k
    assert full.stream.state_dict()["block"] == resumed.stream.state_dict()["block"]
    assert full.stream.offset == resumed.stream.offset


@pytest.mark.parametrize(
    "changes",
    [
        {"demo_expert": "lacam:soon"},
        {"data_source": "tape"},
        {"stream_families": [{"family": "city", "sides": [8, 8], "agents": [2, 2]}]},
        {"stream_families": [{"family": "random", "sides": [8, 8]}]},
        {"stream_families": []},
    ],
)
def test_bad_stream_settings_are_input_errors(changes):
    with pytest.raises(InputError):
        _config(**changes)


def test_lacam_refine_labels_record_the_refining_expert():
    sc = ds.instance_scenario(ds.InstanceSpec(0, 0, 1, (8, 8), (3, 3), (0.1, 0.1), 10.0, 2.0))
    plan, status = ds.solve_expert_detailed(sc, 10.0, 2.0, "lacam:0.05")
    assert status == "solved" and plan.solver == "lacam:0.05"
    assert _config(demo_expert="lacam:0.5").demo_expert == "lacam:0.5"


def test_relabel_round_labels_the_window_where_the_policy_loses_time():
    from tirl_phys.policy import ObservationSpec, Policy, build_network
    from tirl_phys.policy.selection import ActionSelection
    from tirl_phys.train.relabel import relabel_round
    from tirl_phys.train.stream import stream_scenario

    c = _config()
    spec = block_spec(c)
    net = build_network("tirl", c.network_kwargs, seed=0)  # untrained: it wanders, so time is lost
    policy = Policy.from_network(net, ObservationSpec(border="wall")).with_selection(ActionSelection("softmax", 1.0))
    sc, _ = stream_scenario(spec, 0)
    samples, stats = relabel_round(
        policy, [sc], np.random.default_rng(0), "wall", 6, check_every=4, steps=6, max_steps=24
    )
    assert stats["rollouts"] == 1 and stats["windows"] + stats["revisits"] >= 1
    assert stats["samples"] == len(samples) > 0
    assert stats["samples"] % sc.num_agents == 0  # whole joint steps of the expert's plan
    assert stats["waits"] == int((samples.label == STAY).sum())
    assert 0 <= stats["yields"] <= stats["off_goal_waits"] <= stats["waits"]


@pytest.mark.slow
def test_relabels_are_capped_in_the_mix_and_resume_exactly(tmp_path):
    from tirl_phys.train import Trainer

    c = _config(updates=8, checkpoint_every=4, log_every=4, relabel_every=2, relabel_check_every=4, relabel_steps=4)
    # short rollouts: the test is about the bookkeeping; LaCAM's searches here take ~2.6 s and must end by
    # themselves, not at a wall-clock limit (a limit that binds makes the labels depend on the machine's load)
    c = c.replace(env_max_steps=12, relabel_rollouts=1, relabel_time_limit=60.0)
    full = Trainer(c, tmp_path / "full", progress=False, workers=0)
    full.run(stop_after=8)
    assert len(full.relabel_stats) == 4
    assert 0 < full.relabels_seen <= 8 * int(c.relabel_fraction * c.batch_expert)
    assert full.stream.samples_seen + full.relabels_seen == 8 * c.batch_expert
    part = Trainer(c, tmp_path / "part", progress=False, workers=0)
    part.run(stop_after=4)
    resumed = Trainer(c, tmp_path / "part", progress=False, resume=True, workers=0)
    resumed.run(stop_after=4)
    assert resumed.relabels_seen == full.relabels_seen
    for k, v in full.net.state_dict().items():
        assert np.array_equal(v.numpy(), resumed.net.state_dict()[k].numpy()), k
