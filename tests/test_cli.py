"""Smoke tests of the lead-owned commands (check, demo) and of the CLI's error contract."""

import json
import subprocess
import sys

from tirl_phys.benchmarks import data_dir
from tirl_phys.cli import main


def test_check_prints_summary(tmp_path, capsys):
    assert main(["check", f"{data_dir() / 'DHC_40x40_8agents.npz'}#2"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ok ") and "40x40 map, 8 agents" in out


def test_check_bad_file_exit_2_one_line_no_traceback(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"grid": ["..", ".."], "starts": [[0, 0]], "goals": [[0, 5]]}))
    proc = subprocess.run(
        [sys.executable, "-m", "tirl_phys.cli", "check", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(bad) in lines[0] and "agent 0 goal (0, 5) is outside" in lines[0]


def test_usage_error_exit_2(capsys):
    try:
        main(["check"])
    except SystemExit as exc:
        assert exc.code == 2
    assert "error" in capsys.readouterr().err


def test_demo_runs(capsys):
    rc = main(["demo", "--agents", "4", "--case", "1"])
    out = capsys.readouterr().out
    assert rc in (0, 1) and "dhc-40-4#1" in out and "agents on their goals" in out
