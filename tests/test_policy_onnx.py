"""ONNX export: onnxruntime parity per network, dynamic batch axis, self-describing metadata, the CLI command."""

from __future__ import annotations

import os

import numpy as np
import onnx
import pytest
import torch

from tirl_phys.cli import main
from tirl_phys.errors import InputError
from tirl_phys.policy import (
    ActionSelection,
    ObservationSpec,
    OnnxPolicy,
    Policy,
    build_network,
    export_onnx,
    network_names,
    save_checkpoint,
)
from tirl_phys.policy.onnx_export import example_observation

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx")
    out = {}
    for name in network_names():
        net = build_network(name, seed=2)
        pol = Policy.from_network(net, ObservationSpec(border="free", channels=net.in_channels))
        out[name] = (pol, export_onnx(pol, root / f"{name}.onnx"))
    return out


@pytest.mark.parametrize("name", network_names())
def test_onnxruntime_parity_across_batch_sizes(exported, name):
    pol, path = exported[name]
    ort_pol = OnnxPolicy(path)
    for batch in (1, 7, 300):  # one graph, any batch: the batch axis is dynamic
        obs = example_observation(batch, seed=batch)
        diff = np.abs(ort_pol.q_values(obs) - pol.q_values(obs)).max()
        assert diff < 1e-5, f"{name} batch {batch}: max |dQ| {diff}"


def test_graph_interface_and_metadata(exported):
    pol, path = exported["tirl"]
    model = onnx.load(path)
    onnx.checker.check_model(model)
    ins = {i.name: i for i in model.graph.input}
    assert list(ins) == ["field", "prev_action", "position"]
    assert ins["field"].type.tensor_type.elem_type == onnx.TensorProto.BOOL
    assert ins["position"].type.tensor_type.elem_type == onnx.TensorProto.INT64
    dims = ins["field"].type.tensor_type.shape.dim
    assert dims[0].dim_param == "batch" and [d.dim_value for d in dims[1:]] == [6, 9, 9]
    ort_pol = OnnxPolicy(path)
    assert ort_pol.border == "free" and ort_pol.name == "tirl"
    assert ort_pol.metadata["config"]["dim"] == pol.net.config.dim


def test_onnx_policy_selects_actions_like_the_torch_policy(exported):
    pol, path = exported["tirl"]
    obs = example_observation(64, seed=11)
    sel = ActionSelection("softmax", 0.5)
    a = OnnxPolicy(path, selection=sel).act(obs, np.random.default_rng(1))
    b = pol.with_selection(sel).act(obs, np.random.default_rng(1))
    # same Q-values up to ~1e-7 and the same uniforms: identical samples unless a draw sits on a boundary
    assert (a == b).mean() >= 0.98
    np.testing.assert_array_equal(OnnxPolicy(path).act(obs), pol.act(obs))


def test_bad_onnx_files_are_refused(tmp_path, exported):
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(InputError, match="junk.onnx.*onnxruntime"):
        OnnxPolicy(tmp_path / "junk.onnx")
    with pytest.raises(InputError, match="no such file"):
        OnnxPolicy(tmp_path / "none.onnx")
    _, path = exported["res2"]
    model = onnx.load(path)
    del model.metadata_props[:]
    onnx.save(model, tmp_path / "bare.onnx")
    with pytest.raises(InputError, match="metadata"):
        OnnxPolicy(tmp_path / "bare.onnx")


def test_export_from_a_checkpoint_path(tmp_path):
    ckpt = save_checkpoint(
        tmp_path / "p.pt", build_network("tirl_pe", seed=0), selection=ActionSelection("softmax", 2.0)
    )
    out = export_onnx(ckpt, tmp_path / "sub" / "p.onnx")
    ort_pol = OnnxPolicy(out)
    assert ort_pol.selection == ActionSelection("softmax", 2.0) and ort_pol.name == "tirl_pe"
    assert sorted(p.name for p in out.parent.iterdir()) == ["p.onnx"], "no temporary files left behind"
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask  # a plain file's mode, not mkstemp's 0600


def test_failed_export_keeps_the_previous_file(tmp_path, monkeypatch):
    import onnx

    ckpt = save_checkpoint(tmp_path / "p.pt", build_network("res2", seed=0))
    out = export_onnx(ckpt, tmp_path / "p.onnx")
    before = out.read_bytes()

    def broken_check(model):
        raise RuntimeError("injected checker failure")

    monkeypatch.setattr(onnx.checker, "check_model", broken_check)
    with pytest.raises(RuntimeError, match="injected"):
        export_onnx(ckpt, out)
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["p.json", "p.onnx", "p.pt"]


def test_cli_export_onnx(tmp_path, capsys):
    ckpt = save_checkpoint(tmp_path / "p.pt", build_network("tirl", seed=0))
    assert main(["export-onnx", str(ckpt), str(tmp_path / "p.onnx"), "--check-batch", "32"]) == 0
    out = capsys.readouterr().out
    assert "wrote" in out and "parity on 32 observations" in out
    assert OnnxPolicy(tmp_path / "p.onnx").name == "tirl"
    # bad input: one line on stderr, exit 2, nothing written
    (tmp_path / "bad.pt").write_bytes(b"\x00" * 100)
    assert main(["export-onnx", str(tmp_path / "bad.pt"), str(tmp_path / "bad.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.pt" in err and "Traceback" not in err
    assert not (tmp_path / "bad.onnx").exists()
