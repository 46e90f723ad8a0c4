"""validate --runs 1000000000 is refused at once with one line (it used to build a billion jobs first)."""

from __future__ import annotations

import tracemalloc

from conftest import run_cli

from tirl_phys.commands.validate import MAX_RUNS
from tirl_phys.resources import REAL3_SCENARIO


def test_a_billion_runs_is_one_line_and_no_memory(capsys, tmp_path):
    tracemalloc.start()
    try:
        argv = ["validate", REAL3_SCENARIO, "--solver", "odrmstar", "--runs", 10**9, "--out", tmp_path / "o"]
        code, out, err = run_cli(capsys, *argv)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "--runs 1000000000" in err and str(MAX_RUNS) in err
    assert not (tmp_path / "o").exists()
    assert peak < 200 * 2**20  # nothing like a job per run was built
