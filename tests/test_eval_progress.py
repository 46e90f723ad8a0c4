"""The eval progress bar counts cases (not episodes), and eval prints a stochastic policy's argmax beside sampled."""

from __future__ import annotations

import re

import pytest
from conftest import run_cli

from tirl_phys.policy import ActionSelection, build_network, save_checkpoint


@pytest.fixture(scope="module")
def sampled_policy(tmp_path_factory):
    path = tmp_path_factory.mktemp("pol") / "softmax.pt"
    return save_checkpoint(path, build_network("tirl", seed=0), selection=ActionSelection("softmax", 1.0))


def test_bar_counts_cases_and_argmax_is_printed(capsys, tmp_path, sampled_policy):
    argv = ["eval", "--solver", f"policy:{sampled_policy}", "--suite", "random:6:2:0.1:0", "--cases", "5"]
    code, out, err = run_cli(capsys, *argv, "--out", tmp_path / "o")
    assert code == 0, err
    counts = re.findall(r"\| (\d+)/(\d+) \[", err)  # tqdm's "n/total" (main + greedy runs: 2 episodes a case)
    assert counts and {total for _, total in counts} == {"5"}, counts
    assert counts[-1] == ("5", "5")
    assert "2 episodes a case" in err
    assert re.search(r"success \d\.\d{3} \(sampled\), argmax \d\.\d{3}", out), out


def test_deterministic_solver_has_no_argmax_column(capsys, tmp_path):
    code, out, err = run_cli(capsys, "eval", "--solver", "cbs", "--suite", "random:6:2:0.1:0", "--cases", "3",
                             "--out", tmp_path / "o")  # fmt: skip
    assert code == 0, err
    assert "argmax" not in out and re.findall(r"\| (\d+)/(\d+) \[", err)[-1] == ("3", "3")
