"""Learned decentralized policies: TIRL networks and ablations, losses, checkpoints, inference, ONNX.

    from tirl_phys.policy import load, ActionSelection
    policy = load("policies/tirl.pt", selection=ActionSelection("softmax", temperature=1.0))
    actions = policy.act(obs.flat(), rng)          # int[B], the rules' numbering

Modules: :mod:`.networks` (registry ``NETWORKS``: "tirl", "tirl_p", "tirl_m", "tirl_wide", "tirl_deep",
"tirl_pe", "res2", "dhc_cnn"), :mod:`.memory_rule` (the own-memory decoding rule),
:mod:`.losses` (Double DQN + supervised contrastive imitation), :mod:`.policy_file`
(self-describing files + model cards), :mod:`.action_selection` (greedy / softmax),
:mod:`.inference` (:class:`Policy`, :func:`load`), :mod:`.onnx_export` (export + :class:`OnnxPolicy`),
:mod:`.base` (:class:`PolicyLike`).

Names are resolved lazily so ``import tirl_phys.policy.base`` (the protocol) does not import torch.
"""

from __future__ import annotations

import importlib
from typing import Any

from .base import PolicyLike

_LAZY = {
    "ActionSelection": ".action_selection",
    "select_actions": ".action_selection",
    "NETWORKS": ".networks",
    "TirlConfig": ".networks",
    "TirlWideConfig": ".networks",
    "TirlDeepConfig": ".networks",
    "Res2Config": ".networks",
    "DhcCnnConfig": ".networks",
    "QNetwork": ".networks",
    "build_network": ".networks",
    "network_names": ".networks",
    "ObservationSpec": ".policy_file",
    "Checkpoint": ".policy_file",
    "save_checkpoint": ".policy_file",
    "read_checkpoint": ".policy_file",
    "write_model_card": ".policy_file",
    "model_card_path": ".policy_file",
    "Policy": ".inference",
    "load": ".inference",
    "ddqn_loss": ".losses",
    "supcon_imitation_loss": ".losses",
    "combined": ".losses",
    "export_onnx": ".onnx_export",
    "OnnxPolicy": ".onnx_export",
}

__all__ = ["PolicyLike", *_LAZY]


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(mod, __name__), name)
    globals()[name] = value  # cache: later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
