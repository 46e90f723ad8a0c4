"""Every scripts/bench_*.py runs with tiny arguments and prints parseable JSON: a broken bench fails CI.

The figures themselves are not asserted (performance is the bench's job, not a timed test's); what is
asserted is that each script runs to the end, exits 0, and that its --json output has the rows the
tiny arguments ask for.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "scripts"

#: script -> (tiny arguments, check of the parsed JSON); every bench_*.py must have an entry
TINY: dict[str, tuple[list[str], object]] = {
    "bench_cli.py": (["--runs", "1"], lambda d: len(d) >= 1),
    "bench_eval.py": (
        ["--cases", "1", "--workers", "1", "--sizes", "40", "--agents", "4"],
        lambda d: {r["run"] for r in d["rows"]} == {"main", "greedy"} and d["cases"] == 1,
    ),
    "bench_experts.py": (
        ["--cases", "1", "--sizes", "40", "--agents", "4", "--time-limit", "2"],
        lambda d: len(d["rows"]) == 1,
    ),
    "bench_grid.py": (
        ["--sizes", "40", "--agents", "4", "--batches", "1,2", "--steps", "3"],
        lambda d: (
            [(r["agents"], r["batch"]) for r in d] == [(4, 1), (4, 2)] and all(r["agent_steps_per_s"] > 0 for r in d)
        ),
    ),
    # --json PATH: this bench writes its JSON to a file
    "bench_lifelong.py": (
        ["--seeds", "0", "--steps", "4", "--lorr-steps", "3", "--agents", "4", "--solvers", "pibt"],
        lambda d: len(d) >= 2 and all("cpu_ms_per_step" in r for r in d),
    ),
    "bench_physics.py": (["--robots", "3", "--steps", "1"], lambda d: d[0]["robots"] == 3 and d[0]["rtf"] > 0),
    # tirl_p (7 channels: the right-of-way channel) beside a 6-channel network: the bench once crashed on it
    "bench_policy.py": (
        ["--networks", "tirl,tirl_p", "--batches", "1,2", "--seconds", "0.01"],
        lambda d: (
            {(r["network"], r["backend"], r["batch"]) for r in d["rows"]}
            == {(n, b, k) for n in ("tirl", "tirl_p") for b in ("torch", "onnxruntime") for k in (1, 2)}
        ),
    ),
    "bench_render.py": (["--frames", "2", "--width", "64", "--height", "48"], lambda d: len(d["rows"]) >= 1),
    "bench_safety.py": (["--robots", "3", "--steps", "1"], lambda d: d["rows"][0]["robots"] == 3),
    "bench_scale.py": (
        ["--robots", "4", "--size", "24", "--steps", "2"],
        lambda d: (
            d["rows"][0]["robots"] == 4 and d["rows"][0]["rtf"] > 0 and d["rows"][0]["audit"] in ("CLEAN", "MARGIN")
        ),
    ),
    "bench_train.py": (["--skip-demos", "--networks", "tirl", "--updates", "1"], lambda d: len(d["rows"]) == 2),
    "bench_vda5050.py": (["--agents", "4", "--duration", "3"], lambda d: d["vehicles"] == 4),
    "bench_validate.py": (
        ["--only", "real3_odrm", "--runs", "1"],
        lambda d: d["real3_odrm"]["summary"]["adg"]["runs"] == 1,
    ),
}
SLOW = {"bench_eval.py", "bench_train.py", "bench_validate.py", "bench_policy.py", "bench_vda5050.py"}
JSON_TO_FILE = {"bench_lifelong.py"}


def test_every_bench_script_has_a_smoke_run():
    assert sorted(p.name for p in SCRIPTS.glob("bench_*.py")) == sorted(TINY)


@pytest.mark.parametrize(
    "script", [pytest.param(s, marks=pytest.mark.slow) if s in SLOW else s for s in sorted(TINY)]
)  # fmt: skip
def test_bench_script_runs_with_tiny_arguments(script, tmp_path):
    args, check = TINY[script]
    if script == "bench_validate.py":
        args = [*args, "--reports", str(tmp_path / "reports")]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    target = tmp_path / "bench.json"
    json_args = ["--json", str(target)] if script in JSON_TO_FILE else ["--json"]
    out = subprocess.run(
        [sys.executable, str(SCRIPTS / script), *args, *json_args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    data = json.loads(target.read_text() if script in JSON_TO_FILE else out.stdout)
    assert check(data), out.stdout[-3000:]


@pytest.mark.slow
def test_bench_scale_baseline_compares_two_trees_in_one_run(tmp_path):
    """--baseline REF: bench_physics and bench_grid on a worktree of REF and on this checkout, with ratios."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    args = ["--robots", "4", "--size", "24", "--steps", "1", "--baseline", "HEAD", "--physics-args",
            "--robots 3 --steps 1", "--grid-args", "--sizes 40 --agents 4 --batches 1 --steps 3", "--json"]  # fmt: skip
    out = subprocess.run([sys.executable, str(SCRIPTS / "bench_scale.py"), *args], capture_output=True, text=True,
                         env=env, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    base = json.loads(out.stdout)["baseline"]
    assert len(base["commit"]) == 40 and [r["robots"] for r in base["physics"]] == [3]
    assert len(base["grid"]) == 1 and all(r["ratio"] > 0 for r in base["physics"] + base["grid"])
    listed = subprocess.run(["git", "-C", str(REPO), "worktree", "list"], capture_output=True, text=True).stdout
    assert "tirl_phys_baseline_" not in listed  # the worktree is removed again
