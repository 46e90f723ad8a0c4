"""Issue 18 curve e: the wider and deeper TIRL (tirl_wide ~0.5M, tirl_deep ~2M parameters) run wherever TIRL runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from tirl_phys.policy import ObservationSpec, build_network, load, save_checkpoint
from tirl_phys.policy.action_selection import ActionSelection
from tirl_phys.policy.policy_file import read_checkpoint

torch.set_num_threads(1)


@pytest.mark.parametrize(
    "name, dim, depth, low, high",
    [("tirl_wide", 128, 3, 450_000, 600_000), ("tirl_deep", 192, 5, 1_800_000, 2_100_000)],
)
def test_sizes_are_the_named_ones_and_the_checkpoint_records_them(name, dim, depth, low, high, tmp_path):
    net = build_network(name, seed=0)
    assert (net.config.dim, net.config.depth) == (dim, depth)
    assert low <= net.num_parameters() <= high
    path = save_checkpoint(tmp_path / f"{name}.pt", net, ObservationSpec(), ActionSelection("softmax", 0.3))
    ck = read_checkpoint(path)
    back = ck.network()
    assert back.name == name and back.config == net.config  # the spec records the sizes, not just the name
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), back.state_dict().values(), strict=True))


def test_overrides_keep_the_family_and_a_wrong_size_is_refused(tmp_path):
    from tirl_phys.errors import InputError

    small = build_network("tirl_wide", {"dim": 32, "depth": 1, "heads": 2, "ffn": 64, "head_hidden": 32}, seed=0)
    assert small.name == "tirl_wide" and small.config.dim == 32
    with pytest.raises(InputError, match="divisible"):
        build_network("tirl_deep", {"dim": 100})  # 8 heads do not divide 100


@pytest.fixture(scope="module")
def wide_ckpt(tmp_path_factory):
    net = build_network("tirl_wide", seed=1)
    path = tmp_path_factory.mktemp("wide") / "tirl_wide.pt"
    save_checkpoint(path, net, ObservationSpec(), ActionSelection("softmax", 0.3))
    return path


def test_tirl_wide_onnx_matches_torch(wide_ckpt, tmp_path):
    pytest.importorskip("onnxruntime")
    from tirl_phys.policy.onnx_export import OnnxPolicy, example_observation, export_onnx

    path = export_onnx(load(wide_ckpt), tmp_path / "w.onnx")
    obs = example_observation(32)
    assert np.allclose(load(wide_ckpt).q_values(obs), OnnxPolicy(path).q_values(obs), atol=1e-4)


def test_eval_with_and_without_the_shield_runs_tirl_wide(wide_ckpt, tmp_path, capsys):
    from conftest import run_cli

    for extra in ([], ["--shield", "pibt"]):
        out = tmp_path / f"eval{len(extra)}"
        code, _, err = run_cli(
            capsys, "eval", "--solver", f"policy:{wide_ckpt}", "--suite", "random:12:4:0.2:1", "--cases", "2",
            "--max-steps", "20", "--workers", "1", "--out", out, *extra,
        )  # fmt: skip
        assert code == 0, err
        rep = json.loads((out / "report.json").read_text())
        assert rep["results"][0]["cases"] == 2
