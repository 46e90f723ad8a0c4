"""Renamed modules keep their old import paths: the same module objects, so old code and monkeypatches work."""

from __future__ import annotations

import importlib

import pytest


@pytest.mark.parametrize(
    "old, new",
    [
        ("tirl_phys.validate", "tirl_phys.judge"),  # the plan judge (the README documents tirl_phys.validate)
        ("tirl_phys.policy.checkpoint", "tirl_phys.policy.policy_file"),
        ("tirl_phys.policy.selection", "tirl_phys.policy.action_selection"),
        ("tirl_phys.train.checkpoint", "tirl_phys.train.training_state"),
        ("tirl_phys.train.selection", "tirl_phys.train.model_selection"),
    ],
)
def test_old_path_is_the_new_module(old, new):
    assert importlib.import_module(old) is importlib.import_module(new)


def test_readme_import_of_the_plan_judge():
    from tirl_phys.judge import validate as judge
    from tirl_phys.validate import validate

    assert validate is judge
