"""Generated-scenario specs (random:/maze:/warehouse:): eval's suites and one case for check, plan and simulate."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.benchmarks.specs import is_generated, parse_generated, resolve_scenario
from tirl_phys.errors import InputError
from tirl_phys.evaluate.suites import load_suite


def _same(a, b) -> bool:
    return (
        np.array_equal(a.obstacles, b.obstacles)
        and np.array_equal(a.starts, b.starts)
        and np.array_equal(a.goals, b.goals)
        and a.name == b.name
    )


@pytest.mark.parametrize("spec", ["random:10:3:0.2:4", "maze:9:2:1", "warehouse:13:3:2"])
def test_case_k_is_case_k_of_the_eval_suite(spec):
    suite = load_suite(spec, cases=3)
    for k in range(3):
        assert _same(resolve_scenario(f"{spec}#{k}"), suite.settings[0].scenarios[k])
    assert _same(resolve_scenario(spec), suite.settings[0].scenarios[0])  # no #K: case 0


def test_parse_and_bad_specs():
    g = parse_generated("random:8,16:2,4:0.1:3")
    assert (g.family, g.sizes, g.agents, g.density, g.seed) == ("random", (8, 16), (2, 4), 0.1, 3)
    assert is_generated("maze:9:2:0") and not is_generated("maze.json") and not is_generated("C:/x.json")
    for text, msg in [
        ("random:8,16:2:0.1:3", "one SIZE and one AGENTS"),
        ("random:8:2:0.1:3#x", "case index 'x'"),
        ("maze:8:2:0", "odd and >= 5"),
        ("random:8:2:1.5:0", r"DENSITY must lie in \[0, 1\)"),
        ("warehouse:13:2", "warehouse:SIZE:AGENTS:SEED"),
    ]:
        with pytest.raises(InputError, match=msg):
            resolve_scenario(text)
    assert resolve_scenario("random:8:4:0.1:3", agents=2).num_agents == 2


def test_check_and_plan_take_a_spec(capsys):
    code, out, _ = run_cli(capsys, "check", "random:8:2:0.1:3#1")
    assert code == 0 and out.startswith("ok random-8-2#1: 8x8 map, 2 agents")
    code, out, _ = run_cli(capsys, "plan", "maze:9:2:0", "--solver", "lacam")
    assert code == 0 and "maze-9-2#0: solved" in out
    code, _, err = run_cli(capsys, "check", "random:8,10:2:0.1:3")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "one SIZE and one AGENTS" in err


def test_simulate_takes_a_spec_and_any_planner(capsys, tmp_path):
    code, out, err = run_cli(
        capsys, "simulate", "random:6:2:0.1:0", "--solver", "lacam", "--out", tmp_path / "o", "--no-progress"
    )
    assert code == 0, err
    assert out.startswith("CLEAN: 2 robots") and (tmp_path / "o" / "audit.json").is_file()
