"""Smoke tests of ``tirl-phys plan``: success output, plan file, exit 1 on failure, exit 2 on bad input."""

import json

import pytest

from tirl_phys import Plan, Scenario
from tirl_phys.cli import main
from tirl_phys.validate import validate

TINY = {"name": "tiny", "grid": ["....", ".#..", "...."], "starts": [[0, 0], [2, 3]], "goals": [[2, 0], [0, 3]]}


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.json"
    p.write_text(json.dumps(TINY))
    return p


@pytest.mark.parametrize("solver", ["odrmstar", "cbs", "pibt", "lacam", "portfolio", "priority"])
def test_plan_prints_the_result_and_writes_a_valid_plan(tiny, tmp_path, capsys, solver):
    out = tmp_path / "plans" / "p.json"
    assert main(["plan", str(tiny), "--solver", solver, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "solved" in text and "sum of costs 4" in text and "makespan 2" in text and " s " in text
    plan = Plan.load(out)
    assert plan.solver == {"portfolio": "odrmstar"}.get(solver, solver)
    assert validate(Scenario.load(tiny), plan) == []


def test_plan_on_a_benchmark_case_with_epsilon(capsys):
    from tirl_phys.benchmarks import data_dir

    case = f"{data_dir() / 'DHC_40x40_4agents.npz'}#3"
    assert main(["plan", case, "--epsilon", "2", "--time-limit", "5"]) == 0
    assert "eps=2" in capsys.readouterr().out


def test_no_solution_exits_1_with_the_reason(tmp_path, capsys):
    p = tmp_path / "corridor.json"
    p.write_text(json.dumps({"grid": ["......"], "starts": [[0, 0], [0, 5]], "goals": [[0, 5], [0, 0]]}))
    out = tmp_path / "never.json"
    assert main(["plan", str(p), "--out", str(out)]) == 1
    text = capsys.readouterr().out
    assert "no_solution" in text and "cannot all reach" in text
    assert not out.exists()


def test_timeout_exits_1_with_the_reason(tmp_path, capsys):
    from tirl_phys.benchmarks import data_dir

    case = f"{data_dir() / 'DHC_40x40_64agents.npz'}#2"
    assert main(["plan", case, "--time-limit", "0.2"]) == 1
    assert "timeout" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["plan", "missing.json"], "no such file"),
        (["plan", "{tiny}", "--epsilon", "0.5"], "epsilon"),
        (["plan", "{tiny}", "--time-limit", "-1"], "time_limit"),
    ],
)
def test_bad_input_exits_2_with_one_line(tiny, capsys, argv, needle):
    argv = [a.replace("{tiny}", str(tiny)) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_unknown_solver_is_a_usage_error(tiny, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan", str(tiny), "--solver", "magic"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "magic" in err and len(err.strip().splitlines()) == 1


def test_bad_scenario_exits_2(tmp_path, capsys):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"grid": ["..", ".."], "starts": [[0, 0]], "goals": [[5, 5]]}))
    assert main(["plan", str(p)]) == 2
    assert "outside" in capsys.readouterr().err
