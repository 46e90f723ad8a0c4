"""Checkpoints: exact round trip, model cards, and every kind of bad file refused with one clear InputError."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

import tirl_phys
from tirl_phys.errors import InputError
from tirl_phys.policy import (
    ActionSelection,
    ObservationSpec,
    Policy,
    build_network,
    load,
    network_names,
    read_checkpoint,
    save_checkpoint,
    write_model_card,
)
from tirl_phys.policy.inference import check_observation
from tirl_phys.policy.onnx_export import example_observation

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "tirl.pt"
    net = build_network("tirl", seed=3)
    save_checkpoint(path, net, ObservationSpec(border="free"), ActionSelection("softmax", 1.5), extra={"step": 7})
    return path, net


def _raw(path):
    return torch.load(path, weights_only=True)


def _rewrite(src, dst, mutate):
    raw = _raw(src)
    mutate(raw)
    torch.save(raw, dst)
    return dst


@pytest.mark.parametrize("name", network_names())
def test_round_trip_gives_identical_q_values(tmp_path, name):
    net = build_network(name, seed=1)
    path = save_checkpoint(tmp_path / f"{name}.pt", net)
    pol = load(path)
    obs = example_observation(33, seed=2)
    _, field, prev, pos = check_observation(obs, channels=net.in_channels)  # tirl_p / tirl_m read their channels
    with torch.no_grad():
        want = net(
            torch.from_numpy(field).float(),
            torch.from_numpy(prev).float(),
            torch.from_numpy(pos).float(),
        ).numpy()
    np.testing.assert_array_equal(Policy.from_network(pol.net).q_values(obs), want)  # bit-identical weights
    np.testing.assert_allclose(pol.q_values(obs), want, rtol=0, atol=1e-6)  # the loaded policy runs a trace
    assert pol.net.name == name and pol.net.config == net.config


def test_header_spec_selection_and_version(ckpt):
    path, net = ckpt
    ck = read_checkpoint(path)
    assert ck.network_name == "tirl" and ck.config == net.config
    assert ck.spec == ObservationSpec(border="free") and ck.spec.actions == ("stay", "up", "down", "left", "right")
    assert ck.selection == ActionSelection("softmax", 1.5)
    assert ck.project_version == tirl_phys.__version__
    assert ck.num_parameters == net.num_parameters() and ck.extra == {"step": 7}
    pol = load(path)
    assert pol.border == "free" and pol.selection == ActionSelection("softmax", 1.5)
    assert load(path, selection=ActionSelection()).selection.mode == "greedy"


def test_atomic_save_leaves_no_temporary_files(ckpt):
    path, _ = ckpt
    assert sorted(p.name for p in path.parent.iterdir()) == ["tirl.json", "tirl.pt"]


@pytest.mark.parametrize("stage", ["write", "rename"])
def test_a_save_that_fails_midway_keeps_the_old_checkpoint(tmp_path, monkeypatch, stage):
    """A crash while the new file is written (disk full after half the bytes) or renamed: the old one survives.

    A writer that opened the target itself would have truncated it already, whatever happens next.
    """
    import builtins

    import tirl_phys.atomic as atomic

    path = tmp_path / "p.pt"
    save_checkpoint(path, build_network("res2", seed=0))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real_open = builtins.open

    class HalfWritten:
        """A file that takes half of what it is given, then reports a full disk."""

        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            self.f.write(data[: len(data) // 2])
            raise OSError(28, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

    def failing_open(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        return HalfWritten(f) if "w" in mode and str(file).endswith((".pt", ".tmp", ".json")) else f

    if stage == "write":
        monkeypatch.setattr(builtins, "open", failing_open)
    else:
        monkeypatch.setattr(atomic.os, "replace", lambda *a: (_ for _ in ()).throw(OSError(5, "I/O error")))
    with pytest.raises(OSError):
        save_checkpoint(path, build_network("res2", seed=1), card={"note": "the new one"})
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # old bytes, no temporary files
    assert load(path).name == "res2"  # and it still loads


def test_model_card(ckpt, tmp_path):
    path, net = ckpt
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["network"] == "tirl" and card["num_parameters"] == net.num_parameters()
    assert card["config"]["dim"] == net.config.dim and card["observation"]["border"] == "free"
    assert card["checkpoint"] == "tirl.pt" and card["project_version"] == tirl_phys.__version__
    # the trainer and the evaluator add their parts; existing fields survive
    local = save_checkpoint(tmp_path / "p.pt", net, card={"training_command": "tirl-phys train x", "data": "demos"})
    write_model_card(local, metrics={"success_40x40_16": np.float32(0.5)})
    card = json.loads((tmp_path / "p.json").read_text())
    assert card["training_command"] == "tirl-phys train x" and card["data"] == "demos"
    assert card["metrics"] == {"success_40x40_16": 0.5}
    with pytest.raises(TypeError, match="not JSON-serialisable"):
        write_model_card(local, metrics=object())
    assert json.loads((tmp_path / "p.json").read_text())["metrics"] == {"success_40x40_16": 0.5}


def _refused(path, *fragments):
    with pytest.raises(InputError) as err:
        load(path)
    msg = str(err.value)
    assert str(path) in msg and "\n" not in msg
    for f in fragments:
        assert f in msg, msg
    return msg


def test_missing_empty_truncated_and_foreign_files(ckpt, tmp_path):
    path, _ = ckpt
    _refused(tmp_path / "nope.pt", "no such file")
    (tmp_path / "empty.pt").write_bytes(b"")
    _refused(tmp_path / "empty.pt", "empty")
    (tmp_path / "cut.pt").write_bytes(path.read_bytes()[: os.path.getsize(path) // 2])
    _refused(tmp_path / "cut.pt", "truncated")
    _refused(path.with_suffix(".json"), "not a tirl_phys policy checkpoint")
    _refused(tmp_path, "directory")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    _refused(tmp_path / "other.pt", "format tag")
    torch.save(torch.nn.Linear(2, 2), tmp_path / "module.pt")
    _refused(tmp_path / "module.pt", "non-weight object", "refused")


def test_corrupted_weights_are_detected(ckpt, tmp_path):
    path, _ = ckpt

    def flip(raw):
        raw["state_dict"]["head.2.bias"][0] += 1e-3  # silent bit rot: the file still loads

    _refused(_rewrite(path, tmp_path / "rot.pt", flip), "corrupted", "checksum")

    def nan(raw):
        raw["state_dict"]["head.2.bias"][0] = float("nan")
        raw.pop("weights_sha256")

    _refused(_rewrite(path, tmp_path / "nan.pt", nan), "head.2.bias", "NaN")


@pytest.mark.parametrize(
    ("mutate", "fragments"),
    [
        (lambda r: r.update(format_version=99), ("format version 99", "newer")),
        (lambda r: r.update(network="gpt"), ("unknown network 'gpt'",)),
        (lambda r: r["config"].update(dim=48), ("weights do not match", "shape")),
        (lambda r: r["config"].update(colour="red"), ("unknown field", "colour")),
        (lambda r: r["config"].update(heads=5), ("divisible by heads",)),
        (lambda r: r["observation"].update(actions=["up", "down", "left", "right", "stay"]), ("action numbering",)),
        (lambda r: r["observation"].update(fov=11), ("11x11",)),
        (lambda r: r["observation"].update(border="mirror"), ("border 'mirror'",)),
        (lambda r: r["selection"].update(mode="epsilon"), ("action selection", "epsilon")),
        (lambda r: r["selection"].update(temperature=-1), ("temperature",)),
        (lambda r: r["state_dict"].pop("ln_f.weight"), ("missing ln_f.weight",)),
        (lambda r: r["state_dict"].update(extra_w=torch.zeros(1)), ("unexpected extra_w",)),
    ],
)
def test_incompatible_checkpoints(ckpt, tmp_path, mutate, fragments):
    path, _ = ckpt

    def m(raw):
        mutate(raw)
        raw.pop("weights_sha256")  # isolate the fault under test from the checksum

    _refused(_rewrite(path, tmp_path / "bad.pt", m), *fragments)
