"""Benchmark evaluation: success rate and average steps of policies and planners on test suites.

    from tirl_phys.evaluate import evaluate, load_suite, parse_solver, EvalOptions
    report = evaluate(parse_solver("greedy"), load_suite("dhc", agents=[4, 8]), "runs/greedy")

Modules: :mod:`.suites` (dhc, movingai DIR, random:..., maze:..., warehouse:...), :mod:`.solvers` (``--solver`` specs,
policy construction), :mod:`.streams` (per-case random streams: batched == per-case loop),
:mod:`.episodes` (batched policy episodes, planner cases), :mod:`.records` (per-case results),
:mod:`.journal` (DIR/cases.jsonl, resume), :mod:`.runner` (tasks, process pool, Ray),
:mod:`.evaluation` (:func:`evaluate`), :mod:`.report` (report.json / report.md),
:mod:`.plots` (success.png / steps.png), :mod:`.paper` (the paper's Table III, with its source).
"""

from .evaluation import EvalOptions, evaluate
from .records import CaseRecord
from .report import build_report, load_report, write_report
from .solvers import SolverSpec, parse_solver
from .streams import case_rng
from .suites import Setting, Suite, load_suite

__all__ = [
    "CaseRecord",
    "EvalOptions",
    "Setting",
    "SolverSpec",
    "Suite",
    "build_report",
    "case_rng",
    "evaluate",
    "load_report",
    "load_suite",
    "parse_solver",
    "write_report",
]
