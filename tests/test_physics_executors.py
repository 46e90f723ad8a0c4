"""The executors package: one registry that the CLI, the campaign and the old import paths read."""

from __future__ import annotations

import json

import pytest
from conftest import run_cli

from tirl_phys.cli import build_parser
from tirl_phys.experts.solver import EXECUTOR_ALIASES
from tirl_phys.physics import executors
from tirl_phys.physics.campaign import make_job_executor
from tirl_phys.physics.executors import DEFAULT_EXECUTOR, EXECUTORS, REGISTRY, help_text, make_executor
from tirl_phys.scenario import Scenario, parse_grid

LANE = Scenario(parse_grid(["...."]), [[0, 0]], [[0, 2]], 0.5, "lane")


def test_every_entry_names_its_class_and_says_what_it_is():
    assert EXECUTORS == tuple(REGISTRY) == ("lockstep", "adg", "orca")
    assert DEFAULT_EXECUTOR in REGISTRY
    for name, info in REGISTRY.items():
        assert info.name == name and info.cls.kind == name
        assert issubclass(info.cls, executors.Executor)
        assert info.description and "\n" not in info.description
        assert issubclass(info.cls, executors.GridExecutor) == info.follows_plan
        ex = make_executor(name, LANE)
        assert type(ex) is info.cls and type(make_job_executor(name, LANE, None)) is info.cls


def test_solver_aliases_name_executors_that_find_their_own_paths():
    for alias in EXECUTOR_ALIASES:
        assert alias in REGISTRY and not REGISTRY[alias].follows_plan


def _executor_help(command: str) -> str:
    parser = build_parser(command)
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return next(a for a in sub._actions if "--executor" in a.option_strings).help


@pytest.mark.parametrize("command", ["simulate", "validate", "reproduce"])
def test_cli_executor_help_lists_the_registry(command):
    text = _executor_help(command)
    assert help_text() in text and f"default {DEFAULT_EXECUTOR}" in text
    for info in REGISTRY.values():
        assert info.description in text


def test_old_import_paths_are_the_same_objects():
    from tirl_phys.physics import adg, executor, orca_executor

    assert executor.Executor is executors.LockstepExecutor  # the old name of the lockstep executor
    assert executor.make_executor is make_executor and executor.EXECUTORS is EXECUTORS
    assert executor.ExecutorConfig is executors.ExecutorConfig
    assert adg.AdgExecutor is executors.AdgExecutor and adg.ActionDependencyGraph is executors.ActionDependencyGraph
    assert orca_executor.OrcaExecutor is executors.OrcaExecutor and orca_executor.OrcaConfig is executors.OrcaConfig


def test_executor_orca_is_solver_orca(tmp_path, capsys):
    path = tmp_path / "lane.json"
    path.write_text(json.dumps({"grid": ["...."], "starts": [[0, 0]], "goals": [[0, 2]]}))
    runs = {}
    for name, flag in (("solver", ["--solver", "orca"]), ("executor", ["--executor", "orca"])):
        code, out, _ = run_cli(capsys, "simulate", path, *flag, "--out", tmp_path / name, "--no-progress")
        assert code == 0, out
        assert "ORCA: success" in out
        runs[name] = json.loads((tmp_path / name / "audit.json").read_text())
    assert runs["solver"]["mode"] == runs["executor"]["mode"] == "orca"
    for key in ("verdict", "clearance", "contacts", "tracking"):
        assert runs["solver"][key] == runs["executor"][key], key


def test_orca_refuses_a_plan_and_grid_executors_need_one(tmp_path, capsys):
    path = tmp_path / "lane.json"
    path.write_text(json.dumps({"grid": ["...."], "starts": [[0, 0]], "goals": [[0, 2]]}))
    code, _, err = run_cli(capsys, "simulate", path, "--executor", "orca", "--solver", "odrmstar", "--out", tmp_path)
    assert code == 2 and err.count("\n") == 1 and "finds its own paths" in err
    with pytest.raises(SystemExit) as exc:
        run_cli(capsys, "simulate", path, "--executor", "lockstep", "--out", tmp_path / "o")
    assert exc.value.code == 2
    assert "--policy --solver --plan is required" in capsys.readouterr().err
