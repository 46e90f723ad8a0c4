"""scripts/scaling_study.py: snapshots nearest each milestone are evaluated on own cases; json + png written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tirl_phys.policy import ObservationSpec, build_network, save_checkpoint
from tirl_phys.policy.action_selection import ActionSelection

ROOT = Path(__file__).resolve().parents[1]


def test_scaling_study_smoke(tmp_path):
    run = tmp_path / "run"
    net = build_network("tirl", {"dim": 16, "depth": 1, "heads": 2, "ffn": 32, "head_hidden": 16}, seed=0)
    for u in (2, 4):
        save_checkpoint(
            run / "snapshots" / f"policy_u{u:06d}.pt", net, ObservationSpec(), ActionSelection("softmax", 1)
        )
    rows = [{"update": u, "loss": 1.0, "samples_seen": 1000 * u} for u in (2, 4)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "curves"
    cmd = [sys.executable, str(ROOT / "scripts" / "scaling_study.py"), "--curve", f"tiny={run}"]
    cmd += ["--milestones", "0.002,0.004,0.1", "--settings", "10/2", "--cases", "2", "--out", str(out)]
    cmd += ["--card", f"{tmp_path / 'ship' / 'tiny.pt'}={run / 'snapshots' / 'policy_u000004.pt'}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    data = json.loads((out / "scaling.json").read_text())
    assert [p["samples_seen"] for p in data["points"]] == [2000, 4000]  # 0.1M has no snapshot near it
    p = data["points"][0]
    assert p["curve"] == "tiny" and p["parameters"] == sum(t.numel() for t in net.parameters())
    assert set(p["results"]["10/2"]) == {"solved", "cases", "success", "avg_steps"}
    assert (out / "scaling.png").stat().st_size > 0 and "| tiny |" in res.stdout
    card = json.loads((tmp_path / "ship" / "tiny.json").read_text())  # the shipped snapshot's model card
    assert card["training"]["snapshot_update"] == 4 and card["training"]["samples_seen"] == 4000
    assert card["training"]["curve"] == "tiny" and [q["update"] for q in card["validation"]["points"]] == [2, 4]
