"""tirl_phys.policy_loader: the one way commands, the evaluator and the physics campaign open a policy file."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from tirl_phys.errors import InputError
from tirl_phys.policy import ActionSelection, build_network, save_checkpoint
from tirl_phys.policy_loader import cached_policy, load_policy


@pytest.fixture()
def checkpoint(tmp_path):
    return save_checkpoint(tmp_path / "p.pt", build_network("tirl", seed=0), selection=ActionSelection("greedy"))


def test_missing_file_is_one_input_error_naming_it(tmp_path):
    for opener in (load_policy, cached_policy):
        with pytest.raises(InputError, match=r"policy file .*nope\.pt not found"):
            opener(tmp_path / "nope.pt")


def test_selection_override_and_threads(checkpoint):
    before = torch.get_num_threads()
    try:
        pol = load_policy(checkpoint, ActionSelection("softmax", temperature=0.5), threads=1)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert pol.selection.mode == "softmax" and pol.selection.temperature == 0.5
    assert load_policy(checkpoint).selection.mode == "greedy"


def test_cached_is_one_object_per_file_version(checkpoint):
    a = cached_policy(checkpoint)
    assert cached_policy(str(checkpoint)) is a
    assert load_policy(checkpoint) is not a  # load_policy always opens the file
    save_checkpoint(checkpoint, build_network("tirl", seed=1))  # rewritten: another version
    st = checkpoint.stat()
    os.utime(checkpoint, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    b = cached_policy(checkpoint)
    assert b is not a
    p_a = [t.detach().numpy() for t in a.net.parameters()]
    p_b = [t.detach().numpy() for t in b.net.parameters()]
    assert not all(np.array_equal(x, y) for x, y in zip(p_a, p_b))
