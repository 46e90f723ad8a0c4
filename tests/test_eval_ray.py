"""--ray: the same work on a (local) Ray cluster gives exactly the local results.

Every Ray test lives in this module and shares one cluster: Ray is started once per test process
(restarting it in one process can crash the interpreter at exit, ray-project/ray#31145) and stopped
when the module ends, so its background threads do not bill CPU time to later tests.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.errors import InputError
from tirl_phys.evaluate import EvalOptions, evaluate, load_suite, parse_solver
from tirl_phys.evaluate.report import without_timing as strip_timing
from tirl_phys.physics.campaign import Case, Job, run_campaign, without_timing
from tirl_phys.physics.fleet import preset
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario, parse_grid

ray = pytest.importorskip("ray", reason="Ray is the optional extra 'ray' (pip install 'tirl_phys[ray]')")


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield
    ray.shutdown()


@pytest.mark.slow
def test_ray_equals_local_for_a_policy_and_a_planner(tmp_path, local_ray):
    suite = load_suite("random:12:3,5:0.2:3", cases=5)
    opts = EvalOptions(max_steps=40, seeds=2, chunk=2, progress=False)
    local = evaluate(parse_solver("greedy"), suite, tmp_path / "local", opts)
    on_ray = evaluate(parse_solver("greedy"), suite, tmp_path / "ray", dataclasses.replace(opts, ray_address=""))
    assert strip_timing(on_ray) == strip_timing(local)
    pytest.importorskip("tirl_phys.experts")
    small = load_suite("random:10:3:0.1:2", cases=3)
    popts = EvalOptions(time_limit=5, progress=False)
    a = evaluate(parse_solver("odrmstar"), small, tmp_path / "plan-local", popts)
    b = evaluate(
        parse_solver("odrmstar"),
        small,
        tmp_path / "plan-ray",
        EvalOptions(time_limit=5, progress=False, ray_address=""),
    )
    assert strip_timing(a) == strip_timing(b)
    assert a["results"][0]["success_rate"] == 1.0


@pytest.mark.slow
def test_validation_campaign_on_ray_gives_the_local_results_case_by_case(tmp_path, local_ray):
    sc = Scenario(parse_grid(["...", "..."]), [[0, 0], [1, 2]], [[0, 2], [1, 0]], 0.5, "ray")
    plan = Plan(np.array([[[0, 0], [1, 2]], [[0, 1], [1, 1]], [[0, 2], [1, 0]]]))
    case = Case("ray", sc, plan)
    jobs = [Job(case, ex, s, preset("harsh")) for ex in ("adg", "lockstep") for s in (0, 1)]
    local = run_campaign(jobs, tmp_path / "local", {"t": 1}, progress=False)
    remote = run_campaign(jobs, tmp_path / "ray", {"t": 1}, ray_address="", progress=False)
    assert [without_timing(r) for r in local] == [without_timing(r) for r in remote]


def _tiny_demo_config():
    from tirl_phys.train import load_config

    # two stages, shards of 3 over 4 instances: a full and a partial block per stage, as the local path writes them
    stages = (
        {"sides": (6, 7), "agents": (2, 3), "demo_instances": 4},
        {"sides": (7, 8), "agents": (3, 4), "demo_instances": 4},
    )
    return load_config("tiny").replace(stages=stages, demo_shard_size=3, demo_time_limit=5.0)


def _shard_arrays(root):
    out = {}
    for path in sorted(root.glob("stage*_shard*.npz")):
        with np.load(path) as z:
            out[path.name] = {k: z[k] for k in z.files if k != "time"}  # everything but the solve times
    return out


@pytest.mark.slow
def test_demos_on_ray_equal_the_local_demos_shard_by_shard(tmp_path, local_ray, capsys):
    from tirl_phys.train import dataset as ds

    cfg = _tiny_demo_config()
    local = ds.generate_demos(cfg, tmp_path / "local", workers=2, progress=False)
    on_ray = ds.generate_demos(cfg, tmp_path / "ray", progress=False, ray_address="")
    strip = [{k: v for k, v in c.items() if k != "solve_time_s"} for c in local["stages"]]
    assert [{k: v for k, v in c.items() if k != "solve_time_s"} for c in on_ray["stages"]] == strip
    a, b = _shard_arrays(tmp_path / "local"), _shard_arrays(tmp_path / "ray")
    assert sorted(a) == sorted(b) == [f"stage{s}_shard000{k}.npz" for s in (0, 1) for k in (0, 1)]
    for name in a:
        assert sorted(a[name]) == sorted(b[name])
        for key in a[name]:
            assert a[name][key].dtype == b[name][key].dtype and np.array_equal(a[name][key], b[name][key]), (name, key)
    assert sum(c["solved"] for c in local["stages"]) > 0
    # the CLI: `demos --ray` on the running cluster resumes a partly generated set to the same shards
    cli = tmp_path / "cli"
    cli.mkdir()
    (cli / "stage0_shard0000.npz").write_bytes((tmp_path / "local" / "stage0_shard0000.npz").read_bytes())
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps(cfg.to_dict()))
    code, out, err = run_cli(capsys, "demos", "--config", cfg_file, "--out", cli, "--ray", "--no-progress")
    assert code == 0, err
    assert "stage 1 " in out
    c = _shard_arrays(cli)
    assert sorted(c) == sorted(a)
    assert all(np.array_equal(c[n][k], a[n][k]) for n in a for k in a[n])


@pytest.mark.slow
def test_dagger_relabels_on_ray_equal_the_local_relabels(local_ray):
    from tirl_phys.generate import random_scenario
    from tirl_phys.train import dataset as ds

    rng = np.random.default_rng(8)
    scs = [random_scenario(rng, 10, 4, 0.2) for _ in range(4)]
    jobs = [(sc, sc.starts, 0, 10.0, 5.0, "lacam") for sc in scs]
    jobs.append((scs[0], scs[0].goals, 0, 10.0, 5.0, "lacam"))  # already at the goals: no relabel (None), in place
    local = ds.relabel_many(jobs, 1)
    remote = ds.relabel_many(jobs, 2, ray_address="")
    assert local[-1] is None and remote[-1] is None
    assert [d is None for d in remote] == [d is None for d in local]
    for a, b in zip(local[:-1], remote[:-1], strict=True):
        assert a.stage == b.stage and a.scenario.name == b.scenario.name
        assert np.array_equal(a.plan.positions, b.plan.positions)
        assert np.array_equal(a.scenario.starts, b.scenario.starts)
    assert ds.relabel_many([], 1, ray_address="") == []


def test_an_unreachable_ray_address_is_one_line_exit_2_at_once(tmp_path, capsys, monkeypatch):
    import time

    from tirl_phys import cluster

    monkeypatch.setattr(ray, "is_initialized", lambda: False)  # as in a fresh process, whatever ran before here
    monkeypatch.setattr(ray, "init", lambda *a, **k: pytest.fail("ray.init reached for an address nobody serves"))
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"--ray 127\.0\.0\.1:1: cannot connect to a Ray cluster"):
        cluster.ray_connect("127.0.0.1:1")
    code, out, err = run_cli(capsys, "demos", "--config", "tiny", "--out", tmp_path, "--ray", "127.0.0.1:1")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "cannot connect to a Ray cluster" in err
    assert time.perf_counter() - t0 < 10
    assert not list(tmp_path.glob("*.npz"))


@pytest.mark.slow
def test_a_training_run_on_ray_equals_the_local_run(tmp_path, local_ray):
    import torch

    from tirl_phys.train import Trainer
    from tirl_phys.train.checkpoint import load_state

    cfg = _tiny_demo_config().replace(
        stages=({"sides": (8, 9), "agents": (2, 3), "demo_instances": 4},),
        updates=40,
        dagger_every=10,
        dagger_rollouts=2,
        dagger_states=2,
        val_every=100,
        checkpoint_every=20,
    )
    torch.set_num_threads(1)
    a = Trainer(cfg, tmp_path / "local", progress=False)
    a.run(stop_after=20)
    b = Trainer(cfg, tmp_path / "ray", progress=False, ray_address="")
    b.run(stop_after=20)
    assert len(a.dagger_demos) > 0
    assert [d.plan.positions.tolist() for d in a.dagger_demos] == [d.plan.positions.tolist() for d in b.dagger_demos]
    da, db = (_shard_arrays(tmp_path / run / "demos") for run in ("local", "ray"))
    assert da.keys() == db.keys() and all(np.array_equal(da[n][k], db[n][k]) for n in da for k in da[n])
    for name in ("field", "prev", "position", "label", "stage"):
        assert np.array_equal(getattr(a.samples, name), getattr(b.samples, name)), name
    sa, sb = (load_state(tmp_path / run / "checkpoint.pt") for run in ("local", "ray"))
    assert sa.keys() == sb.keys() and sa["config"] == sb["config"]  # the option is not saved
    for k, v in sa["net"].items():
        assert torch.equal(v, sb["net"][k]), k
