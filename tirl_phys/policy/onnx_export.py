"""ONNX export of a policy network, and :class:`OnnxPolicy`, the same policy run by onnxruntime.

The graph takes the observation exactly as the grid backend builds it, with a dynamic batch axis:

    field        bool[batch, 6, 9, 9]
    prev_action  bool[batch, 5]
    position     int64[batch, 2]      ([row, col] in cells; normalised inside the graph)
    -> q_values  float32[batch, 5]    (0 stay, 1 up, 2 down, 3 left, 4 right)

so an embedded board only needs onnxruntime and the observation code.  The checkpoint's
header (network, config, observation spec incl. border padding, action selection, project
version) travels in the model's metadata under the key ``tirl_phys``; ``OnnxPolicy`` reads it
and selects actions with the same code as the torch policy.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..atomic import atomic_path
from ..errors import InputError
from ..observation import CHANNELS, FOV, Observation
from ..rules import NUM_ACTIONS
from .action_selection import ActionSelection, select_actions
from .policy_file import ObservationSpec

INPUT_NAMES = ("field", "prev_action", "position")
OUTPUT_NAME = "q_values"
METADATA_KEY = "tirl_phys"
DEFAULT_OPSET = 17


def _as_policy(policy_or_path: Any):
    from .inference import Policy, load  # lazy: inference loads torch

    if isinstance(policy_or_path, Policy):
        return policy_or_path
    if isinstance(policy_or_path, (str, os.PathLike)):
        return load(policy_or_path)
    raise TypeError(f"export_onnx takes a Policy or a checkpoint path, got {type(policy_or_path).__name__}")


def example_observation(batch: int, seed: int = 0, size: int = 40) -> Observation:
    """Random but well-formed observations (sparse agents/obstacles, one-hot actions) for tracing and checks."""
    rng = np.random.default_rng(seed)
    field = rng.random((batch, CHANNELS, FOV, FOV)) < np.array([0.1, 0.3, 0.3, 0.3, 0.3, 0.3])[:, None, None]
    prev = np.eye(NUM_ACTIONS, dtype=bool)[rng.integers(0, NUM_ACTIONS, batch)]
    pos = rng.integers(0, size, (batch, 2)).astype(np.int64)
    rank = field[:, 0] & (rng.random((batch, FOV, FOV)) < 0.5)  # some of the robots in view outrank the observer
    move = rng.integers(0, 5, (batch, FOV, FOV))  # robots in view: 0 stayed, 1..4 moved that way
    motion = (field[:, 0, None] & (move[:, None] == np.arange(1, 5)[None, :, None, None])).astype(bool)
    ctg = rng.random((batch, 4, FOV, FOV)) < 0.3
    ctg[:, 0] &= ctg[:, 1]  # thermometer: rel <= -3 implies rel <= -1, rel >= 3 implies rel >= 1
    ctg[:, 3] &= ctg[:, 2]
    ctg[:, 2] &= ~ctg[:, 1]
    return Observation(field, prev, pos, rank, motion, ctg)


def export_onnx(policy_or_path: Any, out: str | os.PathLike, opset: int = DEFAULT_OPSET) -> Path:
    """Export a :class:`Policy` (or a checkpoint path) to ``out`` (written atomically); returns the path."""
    import onnx  # lazy: onnx is an optional export dependency
    import torch  # lazy: torch only for the export
    from torch import nn  # lazy: as above

    policy = _as_policy(policy_or_path)
    net = policy.net

    class _Graph(nn.Module):
        # casts live inside the graph so the runtime feeds the observation arrays unconverted
        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, field, prev_action, position):
            return self.net(field.float(), prev_action.float(), position.float())

    from .inference import check_observation  # lazy: inference loads torch

    _, ex_field, ex_prev, ex_pos = check_observation(example_observation(2), channels=net.in_channels)
    args = (torch.from_numpy(ex_field), torch.from_numpy(ex_prev), torch.from_numpy(ex_pos))
    out = Path(out)
    was_training = net.training
    net.eval()
    try:
        with atomic_path(out) as tmp, warnings.catch_warnings(), torch.no_grad():
            # the TorchScript exporter needs no onnxscript; its deprecation notice is not the user's concern
            warnings.simplefilter("ignore")
            torch.onnx.export(
                _Graph(),
                args,
                str(tmp),
                input_names=list(INPUT_NAMES),
                output_names=[OUTPUT_NAME],
                dynamic_axes={n: {0: "batch"} for n in (*INPUT_NAMES, OUTPUT_NAME)},
                opset_version=opset,
                dynamo=False,
            )
            model = onnx.load(tmp)
            header = dict(policy.metadata)
            header.pop("path", None)
            header.pop("extra", None)
            header.update(
                network=net.name,
                config=dataclasses.asdict(net.config),
                observation=policy.spec.to_dict(),
                selection=policy.selection.to_dict(),
            )
            header.setdefault("project_version", _project_version())
            entry = model.metadata_props.add()
            entry.key = METADATA_KEY
            entry.value = json.dumps(header, sort_keys=True)
            model.producer_name = "tirl_phys"
            model.doc_string = f"tirl_phys policy {net.name}: observation -> Q-values (stay, up, down, left, right)"
            onnx.checker.check_model(model)
            onnx.save(model, tmp)  # atomic_path renames it onto out, with a plain file's mode (mkstemp's is 0600)
    finally:
        if was_training:
            net.train()
    return out


def _project_version() -> str:
    return __version__


class OnnxPolicy:
    """Runs an exported policy with onnxruntime; same ``border`` / ``q_values`` / ``act`` as :class:`Policy`."""

    def __init__(self, path: str | os.PathLike, selection: ActionSelection | None = None, threads: int = 1) -> None:
        import onnxruntime as ort  # lazy: onnxruntime is an optional dependency

        path = Path(path)
        src = f"ONNX policy {path}"
        if not path.is_file():
            raise InputError(f"{src}: no such file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(os.fspath(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"{src}: cannot be loaded by onnxruntime ({msg})") from None
        names = tuple(i.name for i in self.session.get_inputs())
        if names != INPUT_NAMES:
            raise InputError(f"{src}: inputs are {list(names)}, expected {list(INPUT_NAMES)} (not a tirl_phys export)")
        raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        if raw is None:
            raise InputError(f"{src}: no {METADATA_KEY!r} metadata (not exported by tirl_phys.policy.export_onnx)")
        try:
            self.metadata = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise InputError(f"{src}: metadata is not valid JSON ({exc})") from None
        self.spec = ObservationSpec.from_dict(self.metadata.get("observation"), src)
        self.selection = selection or ActionSelection.from_dict(self.metadata.get("selection", {}), src)
        self.name = str(self.metadata.get("network", "?"))
        self._rng = np.random.default_rng(self.selection.seed)

    @property
    def border(self) -> str:
        return self.spec.border

    @property
    def deterministic(self) -> bool:
        return self.selection.mode == "greedy"

    def q_values(self, obs: Observation) -> np.ndarray:
        from .inference import check_observation  # lazy: inference loads torch

        lead, field, prev, pos = check_observation(obs, channels=self.spec.channels)
        feeds = {
            "field": np.ascontiguousarray(field, dtype=bool),
            "prev_action": np.ascontiguousarray(prev, dtype=bool),
            "position": np.ascontiguousarray(pos, dtype=np.int64),
        }
        (q,) = self.session.run([OUTPUT_NAME], feeds)
        return q.reshape(lead + (NUM_ACTIONS,))

    def act(self, obs: Observation, rng: np.random.Generator | None = None) -> np.ndarray:
        return select_actions(self.q_values(obs), self.selection, self._rng if rng is None else rng)

    def __repr__(self) -> str:
        return f"OnnxPolicy({self.name}, border={self.border!r}, selection={self.selection})"
