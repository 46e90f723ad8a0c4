"""One solver registry (tirl_phys.experts.solver.PLANNERS): every command's --solver reads it."""

from __future__ import annotations

import argparse

import pytest

from tirl_phys.baselines import BASELINES
from tirl_phys.cli import build_parser, commands
from tirl_phys.errors import InputError
from tirl_phys.evaluate import parse_solver
from tirl_phys.experts import solve_detailed
from tirl_phys.experts import solver as registry
from tirl_phys.experts.solver import EXECUTOR_ALIASES, PLANNERS, SOLVERS, parse_planner, planner_syntax
from tirl_phys.scenario import Scenario, parse_grid

#: the commands whose --solver runs a planner's plan (every planner must be accepted there)
PLANNING = ("plan", "simulate", "validate", "reproduce", "eval")


def _lifelong_solvers():
    from tirl_phys.lifelong.solvers import SOLVERS as LIFELONG  # the lifelong planners: their own registry

    return LIFELONG


#: commands whose --solver is free text parsed by a registry, and what its help must name
FREE_SPECS = {"eval": planner_syntax, "eval-physics": lambda: EXECUTOR_ALIASES, "lifelong": _lifelong_solvers}


def _solver_actions() -> dict[str, argparse.Action]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = {}
    for name, p in sub.choices.items():
        for action in p._actions:
            if "--solver" in action.option_strings:
                out[name] = action
    return out


def test_every_solver_choice_list_is_read_from_the_registry():
    actions = _solver_actions()
    assert set(PLANNING) <= set(actions), set(PLANNING) - set(actions)
    known = set(SOLVERS) | set(BASELINES) | set(EXECUTOR_ALIASES)
    for name, action in actions.items():
        if action.choices is None:  # a free spec parsed by a registry (eval: policy:PATH, NAME[:OPTION])
            accepted = FREE_SPECS[name]()
            shown = f"{action.metavar or ''} {action.help}"
            for syntax in accepted:
                assert syntax in shown, (name, syntax)
            continue
        assert set(action.choices) <= known, (name, set(action.choices) - known)
        if name in PLANNING:
            # the registry's order, every planner: a planner added to PLANNERS shows up here without an edit
            assert tuple(action.choices)[: len(SOLVERS)] == SOLVERS, name


def test_simulate_takes_every_planner_the_baselines_and_orca():
    choices = set(_solver_actions()["simulate"].choices)
    assert {"lacam", "pibt", "portfolio", "priority", "odrmstar", "cbs", "greedy", "random", "orca"} <= choices
    assert "orca" in _solver_actions()["validate"].choices  # ORCA stays a --solver alias


def test_command_help_texts_name_every_planner():
    for name in ("simulate", "eval"):
        for planner in PLANNERS:
            assert planner in commands()[name].help, (name, planner)


def test_option_syntax():
    assert parse_planner("lacam:2").refine == 2.0
    assert parse_planner("lacam").refine is None
    assert parse_planner("odrmstar").epsilon == registry.DEFAULT_EPSILON
    assert parse_planner("portfolio:3").epsilon == 3.0
    assert parse_planner("odrmstar:1.5").label == "odrmstar:1.5"
    assert parse_planner("cbs").label == "cbs"
    assert parse_planner("greedy") is None
    with pytest.raises(InputError, match="cbs takes no parameter"):
        parse_planner("cbs:3")
    with pytest.raises(InputError, match="inflation must be >= 1"):
        parse_planner("odrmstar:0.5")
    with pytest.raises(InputError, match="REFINE needs a number"):
        parse_planner("lacam:x")
    # eval's parser goes through the same table
    spec = parse_solver("lacam:2")
    assert (spec.kind, spec.name, spec.refine, spec.label) == ("planner", "lacam", 2.0, "lacam:2")
    with pytest.raises(InputError, match="eval-physics --solver orca"):
        parse_solver("orca")


def test_solve_dispatches_through_the_registry(monkeypatch):
    sc = Scenario(parse_grid(["..."]), [[0, 0]], [[0, 2]], 0.5, "line")
    seen = []

    def fake(scenario, request):
        seen.append(request)
        return solve_detailed(scenario, "cbs")

    entry = registry.Planner("fake", "a test planner", "EPS", True, fake)
    monkeypatch.setitem(PLANNERS, "fake", entry)
    res = solve_detailed(sc, "fake", epsilon=2.0, time_limit=1.0)
    assert res.plan is not None and seen[0].epsilon == 2.0 and seen[0].time_limit == 1.0
    assert parse_planner("fake:3").epsilon == 3.0
    with pytest.raises(InputError, match="unknown solver 'nope'"):
        solve_detailed(sc, "nope")


def test_a_planner_added_to_the_registry_appears_in_every_choice_list(monkeypatch):
    """The choice lists are computed from PLANNERS, not typed: a new entry shows up in every planning command."""
    import importlib

    modules = [
        importlib.import_module(f"tirl_phys.commands.{m}")
        for m in ("plan", "simulate", "validate", "reproduce", "eval")
    ]
    entry = registry.Planner("fake", "a test planner", None, True, lambda s, r: None)
    monkeypatch.setitem(PLANNERS, "fake", entry)
    monkeypatch.setattr(registry, "SOLVERS", (*registry.SOLVERS, "fake"))
    try:
        for m in modules:
            importlib.reload(m)
        actions = _solver_actions()
        for name in PLANNING:
            shown = actions[name].choices if actions[name].choices is not None else actions[name].help
            assert "fake" in shown, name
    finally:
        monkeypatch.undo()
        for m in modules:
            importlib.reload(m)
    assert "fake" not in _solver_actions()["simulate"].choices
