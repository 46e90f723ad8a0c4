"""Trainer: a tiny-budget run beats a random policy; resume is exact; corrupted checkpoints are refused; CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from tirl_phys.cli import main
from tirl_phys.errors import InputError
from tirl_phys.generate import random_suite
from tirl_phys.grid import BatchGridEnv
from tirl_phys.policy import load
from tirl_phys.train import Trainer, load_config
from tirl_phys.train.trainer import CHECKPOINT, METRICS
from tirl_phys.validate import is_valid

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_run(demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    tr = Trainer(load_config("tiny"), out, demos, progress=False)
    summary = tr.run()
    return tr, summary, out


def _random_success(scenarios, seed: int) -> float:
    env = BatchGridEnv(scenarios)
    rng = np.random.default_rng(seed)
    while env.active.any():
        env.step(rng.integers(0, 5, (env.batch_size, env.num_agents)))
    return float(env.done.mean())


@pytest.mark.slow
def test_tiny_training_beats_random_policy(tiny_run):
    tr, summary, out = tiny_run
    assert summary["updates"] == 300
    fixed = random_suite(777, 10, 4, 0.3, 32)  # a fixed tiny set, not the validation set
    rand = np.mean([_random_success(fixed, s) for s in range(3)])
    T = summary["final_validation"]["temperature"]
    learned = np.mean([tr.success(fixed, T, s)[0] for s in range(3)])
    greedy = tr.success(fixed, None, 0)[0]
    assert learned > rand + 0.25, (learned, greedy, rand)


@pytest.mark.slow
def test_outputs_of_a_run(tiny_run):
    tr, summary, out = tiny_run
    for name in ("checkpoint.pt", "metrics.jsonl", "metrics.csv", "validation.csv", "loss.png", "validation.png"):
        assert (out / name).is_file(), name
    rows = [json.loads(x) for x in (out / METRICS).read_text().splitlines()]
    assert [r["update"] for r in rows if "loss" in r] == list(range(25, 301, 25))
    assert [r["update"] for r in rows if "val_greedy" in r] == [100, 200, 300]
    # the shipped policy carries the temperature chosen on validation, and a model card with both results
    pol = load(out / "policy.pt")
    T = summary["final_validation"]["temperature"]
    assert pol.selection.mode == "softmax" and pol.selection.temperature == T
    card = json.loads((out / "policy.json").read_text())
    agents = card["validation"]["agents"]["4"]
    assert "greedy" in agents and f"T={T:g}" in agents
    assert card["training"]["config_name"] == "tiny"
    # the exported weights are the trained ones
    obs = BatchGridEnv(random_suite(1, 10, 4, 0.3, 2)).observe().flat()
    assert np.allclose(pol.q_values(obs), tr.policy.q_values(obs), atol=1e-5)


def test_resume_continues_exactly(demos, tmp_path):
    # updates > 120 so neither run reaches the (slow, irrelevant here) final validation
    cfg = load_config("tiny").replace(updates=500, checkpoint_every=60, val_every=60, log_every=10, learning_starts=100)
    a_dir, b_dir = tmp_path / "a", tmp_path / "b"
    a = Trainer(cfg, a_dir, demos, progress=False)
    a.run(stop_after=60)  # "interrupted" right after the checkpoint at 60
    shutil.copytree(a_dir, b_dir)
    a.run(stop_after=60)  # the uninterrupted run goes on in the same process
    b = Trainer(cfg, b_dir, demos, resume=True, progress=False)
    assert b.updates == 60
    b.run(stop_after=60)

    def rows(d):
        out = []
        for x in (d / METRICS).read_text().splitlines():
            r = json.loads(x)
            r.pop("train_seconds", None)
            out.append(r)
        return out

    ra, rb = rows(a_dir), rows(b_dir)
    assert any(r["update"] > 60 and r.get("l1_ddqn") is not None for r in ra)  # both loss terms were active
    assert ra == rb
    for k, v in a.net.state_dict().items():
        assert torch.equal(v, b.net.state_dict()[k]), k


def test_corrupted_checkpoint_is_refused(demos, tmp_path):
    cfg = load_config("tiny").replace(updates=20, checkpoint_every=10, val_every=10)
    Trainer(cfg, tmp_path, demos, progress=False).run(stop_after=10)
    p = tmp_path / CHECKPOINT
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x55
    p.write_bytes(bytes(data))
    with pytest.raises(InputError, match="corrupted"):
        Trainer(cfg, tmp_path, demos, resume=True, progress=False)


def test_fresh_run_refuses_to_overwrite_and_config_mismatch(demos, tmp_path):
    cfg = load_config("tiny").replace(updates=10, checkpoint_every=10, val_every=10)
    Trainer(cfg, tmp_path, demos, progress=False).run(stop_after=10)
    with pytest.raises(InputError, match="--resume"):
        Trainer(cfg, tmp_path, demos, progress=False)
    with pytest.raises(InputError, match="different config"):
        Trainer(cfg.replace(lr=0.5), tmp_path, demos, resume=True, progress=False)


def test_cli_train_and_demos(demos, tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(
        ["train", "--config", "tiny", "--out", str(out), "--demos", str(demos), "--updates", "30", "--no-progress"]
        + ["--workers", "1"]
    )
    assert rc == 0
    assert "shipped temperature" in capsys.readouterr().out
    assert (out / "policy.pt").is_file()
    rc = main(["demos", "--config", "tiny", "--out", str(demos), "--no-progress"])  # resumes: nothing to do
    assert rc == 0 and "stage 0" in capsys.readouterr().out


def test_cli_bad_input_exits_2(demos, tmp_path, capsys):
    assert main(["train", "--config", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown config" in capsys.readouterr().err
    assert main(["train", "--config", "tiny", "--out", str(tmp_path / "x"), "--resume"]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert main(["train", "--config", "tiny", "--out", str(tmp_path), "--network", "zzz"]) == 2
    assert "unknown network" in capsys.readouterr().err
    assert main(["train", "--config", "tiny", "--out", str(tmp_path / "w"), "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    ck = tmp_path / "c" / CHECKPOINT
    ck.parent.mkdir()
    ck.write_bytes(b"junk")
    assert main(["train", "--config", "tiny", "--out", str(ck.parent), "--demos", str(demos), "--resume"]) == 2
    assert "not a tirl-phys training checkpoint" in capsys.readouterr().err


def test_dagger_relabels_and_resume_rebuilds_samples(demos, tmp_path):
    cfg = load_config("tiny").replace(updates=500, dagger_every=10, dagger_rollouts=2, dagger_states=2, val_every=100)
    a = Trainer(cfg.replace(checkpoint_every=20), tmp_path, demos, progress=False)
    base = len(a.samples)
    a.run(stop_after=20)
    assert len(a.dagger_demos) > 0 and len(a.samples) > base
    for d in a.dagger_demos:  # relabels start where the learner was, on the same map and goals, and are valid
        assert is_valid(d.scenario, d.plan)
    b = Trainer(cfg.replace(checkpoint_every=20), tmp_path, demos, resume=True, progress=False)
    for name in ("field", "prev", "position", "label", "stage"):
        assert np.array_equal(getattr(a.samples, name), getattr(b.samples, name)), name


@pytest.mark.slow
def test_sigkill_loses_at_most_one_checkpoint_interval(demos, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tirl_phys.cli", "train", "--config", "tiny", "--out", str(out)]
    cmd += ["--demos", str(demos), "--no-progress"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = out / METRICS
    deadline = time.time() + 300
    while time.time() < deadline:  # kill it mid-interval, after the first checkpoint (update 100)
        rows = [json.loads(x) for x in metrics.read_text().splitlines()] if metrics.exists() else []
        if any(r.get("update", 0) >= 150 for r in rows):
            break
        time.sleep(0.2)
    p.send_signal(signal.SIGKILL)
    p.wait()
    b = Trainer(load_config("tiny"), out, demos, resume=True, progress=False)
    assert b.updates in (100, 200)  # the last checkpoint before the kill
    b.run()
    ref = tmp_path / "ref"
    Trainer(load_config("tiny"), ref, demos, progress=False).run()

    def rows(d):
        return [
            {k: v for k, v in json.loads(x).items() if k != "train_seconds"}
            for x in (d / METRICS).read_text().splitlines()
        ]

    assert rows(out) == rows(ref)
