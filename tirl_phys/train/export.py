"""The trained network as a shipped policy checkpoint + model card (tirl_phys.policy's format)."""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path


def export_policy(trainer, path: str | os.PathLike, temperature: float, summary: dict) -> Path:
    """Write ``trainer.net`` with softmax(T=temperature) as its stored action selection and a model card.

    The card records the training config, the command line, the data (demo counts, DAgger relabels) and both
    greedy and sampled validation results (validation set drawn with its own seed, never the DHC test set).
    """
    from ..policy import ActionSelection, ObservationSpec, save_checkpoint  # lazy: the checkpoint writer loads torch

    c = trainer.config
    val = summary["final_validation"]
    card = {
        "training": {
            "config_name": c.name,
            "config": c.to_dict(),
            "command": " ".join(["tirl-phys", *sys.argv[1:]]) if sys.argv[0].endswith("tirl-phys") else None,
            "updates": summary["updates"],
            "exported_update": summary["exported_update"],
            "env_steps": summary["env_steps"],
            "train_seconds": summary["train_seconds"],
            "machine": f"{platform.machine()}, {os.cpu_count()} cores (shared), torch threads "
            f"{trainer.torch.get_num_threads()}, device {trainer.device}",
            "curriculum_stage_reached": summary["stage"],
            "curriculum_log": [v for v in trainer.val_history if "advanced" in v],
        },
        "data": {
            "expert": f"ODrM* eps={c.demo_epsilon}, time limit {c.demo_time_limit} s per instance",
            "base_demos": summary["base_demos"],
            "dagger_demos": summary["dagger_demos"],
            "dagger": (
                f"every {c.dagger_every} updates: {c.dagger_rollouts} softmax(T={c.dagger_temperature:g}) rollouts, "
                f"{c.dagger_states} visited states each relabelled by ODrM* ({c.dagger_time_limit} s limit)"
                if c.dagger_every
                else "off"
            ),
            "expert_samples": summary["expert_samples"],
            "stages": [
                {"sides": list(s.sides), "agents": list(s.agents), "instances": s.demo_instances} for s in c.stages
            ],
        },
        "validation": {
            "note": "own random validation set (seeded, density 0.3), never the DHC test set; "
            "temperature chosen on it, so the sampled figures are optimistic for that set",
            **val,
        },
    }
    return save_checkpoint(
        path,
        trainer.net,
        ObservationSpec(border=c.border, channels=trainer.net.in_channels),
        ActionSelection("softmax", float(temperature)),
        extra={"train_config": c.name, "updates": summary["updates"]},
        card=card,
    )
