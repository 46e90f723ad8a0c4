"""scripts/demo_large.py: a DHC 40x40 case executed by AGVs (slow: minutes of simulated time)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "demo_large.py"


@pytest.mark.slow
def test_demo_large_runs_an_expert_plan_cleanly(tmp_path):
    out = tmp_path / "demo"
    cmd = [sys.executable, str(SCRIPT), "--agents", "4", "--no-video", "--json", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    figures = json.loads(res.stdout)
    assert figures["ok"] and figures["robots"] == 4 and figures["contacts_robot_robot"] == 0
    assert figures["sim_time_s"] > 0 and figures["real_time_factor"] > 0
    assert (out / "audit.json").is_file() and (out / "plan.json").is_file()


def test_demo_large_rejects_a_bad_case(tmp_path):
    res = subprocess.run(
        [sys.executable, str(SCRIPT), "--case", "999", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 2 and "--case must be in 0..199" in res.stderr and "Traceback" not in res.stderr
