"""Trainer options of issue 14: cross-entropy term, position augmentation, warm start, soft target sync, snapshots."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import tiny_config as _cfg

from tirl_phys.errors import InputError
from tirl_phys.policy import load, save_checkpoint
from tirl_phys.train import Trainer, load_config
from tirl_phys.train import dataset as ds

torch.set_num_threads(1)


def test_cross_entropy_term_is_logged_and_added(demos, tmp_path):
    tr = Trainer(_cfg(ce_weight=0.5, alpha=0.0), tmp_path, demos, progress=False)
    tr.run(stop_after=5)
    row = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()][0]
    assert row["ce"] is not None and row["ce"] > 0
    assert row["loss"] == pytest.approx(row["l2_supcon"] + 0.5 * row["ce"], rel=1e-5)
    tr2 = Trainer(_cfg(), tmp_path / "b", demos, progress=False)
    tr2.run(stop_after=5)
    row2 = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()][0]
    assert row2["ce"] is None  # off by default: old configs train exactly as before


def test_position_augmentation_covers_the_whole_range_and_shifts_s_and_next_alike(demos, tmp_path):
    tr = Trainer(_cfg(position_augment=True), tmp_path, demos, progress=False)
    pos = np.array([[0, 0], [9, 9], [3, 7]] * 2000)
    nxt = pos + np.array([1, 0])
    a, b = tr._augment(pos, nxt)
    assert np.array_equal(b - a, nxt - pos)  # one offset per sample for s and s'
    assert a.min() >= 0 and b.max() <= 79
    assert a[:, 0].max() > 70 and a[:, 1].max() > 70  # an 80x80 map's positions are covered
    off = Trainer(_cfg(), tmp_path / "off", demos, progress=False)
    (same,) = off._augment(pos)
    assert same is pos


def test_warm_start_loads_the_weights_and_refuses_another_network(demos, tmp_path):
    src = Trainer(_cfg(), tmp_path / "src", demos, progress=False)
    src.run(stop_after=3)
    ck = save_checkpoint(tmp_path / "init.pt", src.net)
    tr = Trainer(_cfg(init_from=str(ck), seed=5), tmp_path / "warm", demos, progress=False)
    for k, v in src.net.state_dict().items():
        assert torch.equal(v, tr.net.state_dict()[k]) and torch.equal(v, tr.target.state_dict()[k]), k
    with pytest.raises(InputError, match="init_from"):
        Trainer(_cfg(init_from=str(ck), network="res2", network_kwargs={}), tmp_path / "bad", demos, progress=False)


def test_soft_target_sync(demos, tmp_path):
    tr = Trainer(_cfg(target_tau=0.25), tmp_path, demos, progress=False)
    before = {k: v.clone() for k, v in tr.target.state_dict().items()}
    tr.update()
    online = tr.net.state_dict()
    for (k, p), _ in zip(tr.target.named_parameters(), range(100)):
        assert torch.allclose(p, 0.75 * before[k] + 0.25 * online[k], atol=1e-6), k
    with pytest.raises(InputError, match="target_tau"):
        _cfg(target_tau=2.0)


def test_snapshots_are_loadable_policies(demos, tmp_path):
    tr = Trainer(_cfg(snapshot_every=4, val_temperature=0.3), tmp_path, demos, progress=False)
    tr.run(stop_after=8)
    snaps = sorted((tmp_path / "snapshots").glob("policy_u*.pt"))
    assert [p.name for p in snaps] == ["policy_u000004.pt", "policy_u000008.pt"]
    pol = load(snaps[-1])
    assert pol.selection.mode == "softmax" and pol.selection.temperature == 0.3


def test_committed_crowd_config_covers_dhc():
    c = load_config("crowd")
    assert c.keep_idle_fraction == 1.0 and c.ce_weight > 0 and c.position_augment
    sides = [s for st in c.stages for s in st.sides]
    agents = [n for st in c.stages for n in st.agents]
    assert max(sides) >= 80 and 40 in sides and max(agents) >= 64 and c.density[0] <= 0.3 <= c.density[1]
    assert c.dagger_temperature == c.val_temperature  # DAgger at the deployment selection


def test_device_selection(demos, tmp_path, capsys, monkeypatch):
    from tirl_phys.cli import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rc = main(["train", "--config", "tiny", "--out", str(tmp_path / "g"), "--demos", str(demos), "--device", "cuda"])
    assert rc == 2 and "no CUDA device" in capsys.readouterr().err
    with pytest.raises(InputError, match="--device"):
        Trainer(_cfg(), tmp_path / "t", demos, device="tpu", progress=False)
    tr = Trainer(_cfg(), tmp_path / "c", demos, device="cpu", progress=False)
    assert tr.device.type == "cpu" and next(tr.net.parameters()).device.type == "cpu"
    rc = main(
        ["train", "--config", "tiny", "--out", str(tmp_path / "a"), "--demos", str(demos), "--updates", "2"]
        + ["--device", "auto", "--no-progress"]
    )
    assert rc == 0  # auto picks the CPU here


def test_dagger_keeps_jam_states_through_the_fallback(monkeypatch):
    from tirl_phys.generate import random_scenario
    from tirl_phys.validate import TIMEOUT, is_valid

    sc = random_scenario(np.random.default_rng(3), 12, 6, 0.2)
    monkeypatch.setattr(ds, "solve_expert_detailed", lambda *a: (None, TIMEOUT))  # ODrM* "runs out of time"
    d = ds.relabel(sc, sc.starts, 0, 10.0, 5.0, fallback="lacam")
    assert d is not None and is_valid(d.scenario, d.plan) and np.array_equal(d.plan.positions[-1], sc.goals)
    assert ds.relabel(sc, sc.starts, 0, 10.0, 5.0, fallback="") is None  # the old behaviour: dropped
    with pytest.raises(InputError, match="dagger_fallback"):
        _cfg(dagger_fallback="magic")


def test_resume_accepts_a_run_saved_before_a_config_field_existed(demos, tmp_path):
    from tirl_phys.train.checkpoint import load_state, save_state

    cfg = _cfg(updates=20, checkpoint_every=5)
    Trainer(cfg, tmp_path, demos, progress=False).run(stop_after=5)
    st = load_state(tmp_path / "checkpoint.pt")
    del st["config"]["dagger_fallback"]  # as written by an older version
    save_state(tmp_path / "checkpoint.pt", st)
    assert Trainer(cfg, tmp_path, demos, resume=True, progress=False).updates == 5


def test_dagger_relabels_in_worker_processes_equal_one_process():
    from tirl_phys.generate import random_scenario

    rng = np.random.default_rng(8)
    scs = [random_scenario(rng, 10, 4, 0.2) for _ in range(3)]
    jobs = [(sc, sc.starts, 0, 10.0, 5.0, "lacam") for sc in scs]
    one = ds.relabel_many(jobs, 1)
    two = ds.relabel_many(jobs, 2)
    assert [d.plan.positions.tolist() for d in one] == [d.plan.positions.tolist() for d in two]
