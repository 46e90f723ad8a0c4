"""Self-describing policy checkpoints and their model cards.

A checkpoint (``*.pt``, written with ``torch.save``, read with ``weights_only=True`` so
loading never runs pickled code) is one dict:

    format          "tirl_phys.policy"          (tag: refuses foreign files)
    format_version  1                           (refuses files from a newer tirl_phys)
    network         registry name ("tirl", "tirl_pe", "res2", "dhc_cnn")
    config          the network's config dataclass as a dict
    observation     ObservationSpec: border padding, fov 9, channels 6, action numbering
    selection       ActionSelection: greedy / softmax(T)
    project_version tirl_phys.__version__ that wrote it; torch_version likewise
    num_parameters  parameter count
    weights_sha256  digest of the weights (catches corruption the zip container does not)
    state_dict      the weights
    extra           free-form dict from the trainer (e.g. step, optimiser settings)

Writes are atomic (temporary file + ``os.replace``).  The model card is a JSON file with the
same stem (``policy.pt`` -> ``policy.json``): architecture, parameter count, observation
spec, plus whatever the trainer/evaluator records (training command, data, metrics).
Every problem with a file is one :class:`~tirl_phys.errors.InputError` naming the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import __version__
from ..atomic import write_bytes_atomic, write_text_atomic
from ..errors import InputError
from ..observation import BORDERS, CHANNELS, CTG_CHANNELS, FOV, MOTION_CHANNELS, RANK_CHANNEL
from ..rules import ACTION_NAMES
from .action_selection import ActionSelection
from .networks import NETWORKS, QNetwork, build_network, config_dict, make_config

FORMAT = "tirl_phys.policy"
#: first bytes of a training-state checkpoint (tirl_phys.train.training_state): a run, not a policy
TRAINING_STATE_MAGIC = b"TIRL-TRAIN-STATE-1\n"
FORMAT_VERSION = 1
CARD_FORMAT = "tirl_phys.model_card"
CHANNEL_NAMES = ("agents", "obstacles", "heuristic_up", "heuristic_down", "heuristic_left", "heuristic_right")
#: the layouts a network may be trained on: the observation, or it plus the right-of-way channel (tirl_p)
#: (tirl_m: + the last move of the robots in view and the own cost-to-go window)
LAYOUTS = {
    CHANNELS: CHANNEL_NAMES,
    CHANNELS + 1: CHANNEL_NAMES + (RANK_CHANNEL,),
    CHANNELS + 8: CHANNEL_NAMES + MOTION_CHANNELS + CTG_CHANNELS,
}


@dataclass(frozen=True)
class ObservationSpec:
    """What the network was trained to see; a policy only runs on observations built the same way."""

    border: str = "wall"  # padding outside the map: "wall" (project default) or "free" (DHC)
    fov: int = FOV
    channels: int = CHANNELS
    actions: tuple[str, ...] = ACTION_NAMES  # Q-value index -> action name

    def __post_init__(self) -> None:
        if self.border not in BORDERS:
            raise ValueError(f"observation border must be one of {BORDERS}, got {self.border!r}")
        if self.channels not in LAYOUTS:
            raise ValueError(f"observation channels must be one of {sorted(LAYOUTS)}, got {self.channels!r}")
        object.__setattr__(self, "actions", tuple(self.actions))

    @property
    def channel_names(self) -> tuple[str, ...]:
        return LAYOUTS[self.channels]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["actions"] = list(self.actions)
        d["channel_names"] = list(self.channel_names)
        return d

    @classmethod
    def from_dict(cls, d: Any, source: str) -> ObservationSpec:
        """Parse and check compatibility with this project's observations and action numbering."""
        if not isinstance(d, dict):
            raise InputError(f"{source}: observation spec is missing or not a mapping")
        border = d.get("border")
        if border not in BORDERS:
            raise InputError(f"{source}: observation border {border!r} is not one of {', '.join(BORDERS)}")
        if d.get("fov") != FOV or d.get("channels") not in LAYOUTS:
            raise InputError(
                f"{source}: trained on a {d.get('fov')}x{d.get('fov')} view with {d.get('channels')} channels; "
                f"this project observes {FOV}x{FOV} with {' or '.join(map(str, LAYOUTS))}"
            )
        channels = d["channels"]
        actions = tuple(d.get("actions") or ())
        if actions != ACTION_NAMES:
            raise InputError(
                f"{source}: action numbering {list(actions)} differs from the project's {list(ACTION_NAMES)}"
            )
        names = d.get("channel_names")
        if names is not None and tuple(names) != LAYOUTS[channels]:
            raise InputError(
                f"{source}: channel layout {list(names)} differs from the project's {list(LAYOUTS[channels])}"
            )
        return cls(border=border, channels=channels)


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint as read from disk, validated; ``network()`` rebuilds the module with its weights."""

    path: Path
    network_name: str
    config: Any  # the network's config dataclass
    spec: ObservationSpec
    selection: ActionSelection
    project_version: str
    num_parameters: int
    state_dict: dict[str, torch.Tensor]
    extra: dict[str, Any]

    def network(self) -> QNetwork:
        net = build_network(self.network_name, self.config)
        net.load_state_dict(self.state_dict)  # shapes/keys were checked by read_checkpoint
        return net.eval()

    def header(self) -> dict[str, Any]:
        """Everything but the weights, JSON-ready (what the model card repeats)."""
        return {
            "network": self.network_name,
            "description": NETWORKS[self.network_name].description,
            "config": dataclasses.asdict(self.config),
            "num_parameters": self.num_parameters,
            "observation": self.spec.to_dict(),
            "selection": self.selection.to_dict(),
            "project_version": self.project_version,
        }


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """sha256 over (name, dtype, shape, bytes) of every tensor, in name order."""
    h = hashlib.sha256()
    for name in sorted(state_dict):
        t = state_dict[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def model_card_path(path: str | os.PathLike) -> Path:
    """``policy.pt`` -> ``policy.json`` (same stem, beside it)."""
    return Path(path).with_suffix(".json")


def save_checkpoint(
    path: str | os.PathLike,
    net: QNetwork,
    spec: ObservationSpec | None = None,
    selection: ActionSelection | None = None,
    extra: dict[str, Any] | None = None,
    card: dict[str, Any] | None = None,
) -> Path:
    """Write ``net`` (a registry network) atomically to ``path`` and its model card beside it.

    ``card``: fields for the model card (training command, data, metrics, ...), merged into an
    existing card.  Returns the checkpoint path.
    """
    if not isinstance(net, QNetwork) or net.name not in NETWORKS:
        raise TypeError(f"save_checkpoint needs a registry network (tirl_phys.policy.networks), got {type(net)}")
    spec = spec or ObservationSpec(channels=net.in_channels)
    if spec.channels != net.in_channels:
        raise ValueError(f"network {net.name!r} takes {net.in_channels} channels, the spec says {spec.channels}")
    selection = selection or ActionSelection()
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "network": net.name,
        "config": config_dict(net),
        "observation": spec.to_dict(),
        "selection": selection.to_dict(),
        "project_version": __version__,
        "torch_version": str(torch.__version__),  # TorchVersion is not a plain str: weights_only refuses it
        "num_parameters": net.num_parameters(),
        "weights_sha256": weights_digest(state),
        "state_dict": state,
        "extra": dict(extra or {}),
    }
    path = Path(path)
    buf = io.BytesIO()
    torch.save(payload, buf)
    write_bytes_atomic(path, buf.getvalue(), fsync=True)
    write_model_card(path, **(card or {}))
    return path


def read_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Read and validate a checkpoint; any problem is an InputError naming the file and the fault."""
    path = Path(path)
    src = f"checkpoint {path}"
    if not path.exists():
        raise InputError(f"{src}: no such file")
    if path.is_dir():
        raise InputError(f"{src}: is a directory, not a checkpoint file")
    if path.stat().st_size == 0:
        raise InputError(f"{src}: file is empty")
    with open(path, "rb") as f:
        if f.read(len(TRAINING_STATE_MAGIC)) == TRAINING_STATE_MAGIC:
            exported = path.parent / "policy.pt"
            hint = (
                f"use {exported}"
                if exported.is_file()
                else "run `tirl-phys train --resume` to the end to export policy.pt"
            )
            raise InputError(
                f"{src}: this is a training-state checkpoint (a run to resume), not a policy; {hint} "
                "(the policy a run exports)"
            )
    raw = _torch_load(path, src)
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise InputError(f"{src}: not a tirl_phys policy checkpoint (format tag {FORMAT!r} missing)")
    ver = raw.get("format_version")
    if not isinstance(ver, int) or isinstance(ver, bool):
        raise InputError(f"{src}: format version missing or not an integer")
    if ver > FORMAT_VERSION:
        raise InputError(
            f"{src}: format version {ver} is newer than this tirl_phys {__version__} reads ({FORMAT_VERSION}); upgrade"
        )
    if ver < 1:
        raise InputError(f"{src}: format version {ver} is not supported")
    name = raw.get("network")
    if name not in NETWORKS:
        raise InputError(f"{src}: unknown network {name!r} (known: {', '.join(NETWORKS)})")
    cfg_raw = raw.get("config")
    if not isinstance(cfg_raw, dict):
        raise InputError(f"{src}: network config missing or not a mapping")
    try:
        config = make_config(name, cfg_raw)
    except InputError as exc:
        raise InputError(f"{src}: {exc}") from None
    spec = ObservationSpec.from_dict(raw.get("observation"), src)
    if spec.channels != NETWORKS[name].cls.in_channels:
        raise InputError(
            f"{src}: network {name!r} takes {NETWORKS[name].cls.in_channels} channels, its observation spec says "
            f"{spec.channels}"
        )
    selection = ActionSelection.from_dict(raw.get("selection", {}), f"{src}: action selection")
    state = raw.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError(f"{src}: weights (state_dict) missing or not a mapping of tensors")
    digest = raw.get("weights_sha256")
    if digest is not None and digest != weights_digest(state):
        raise InputError(f"{src}: weights are corrupted (sha256 checksum mismatch)")
    _check_weights(src, name, config, state)
    extra = raw.get("extra") if isinstance(raw.get("extra"), dict) else {}
    return Checkpoint(
        path=path,
        network_name=name,
        config=config,
        spec=spec,
        selection=selection,
        project_version=str(raw.get("project_version", "unknown")),
        num_parameters=sum(int(v.numel()) for v in state.values()),
        state_dict=state,
        extra=extra,
    )


def _torch_load(path: Path, src: str) -> Any:
    """torch.load(weights_only=True) with its failure modes turned into one short, specific message."""
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as f:
            head = f.read(4)
        if head == b"PK\x03\x04":  # a zip that lost its end (central directory): cut off while copying/writing
            raise InputError(f"{src}: file is truncated (incomplete zip archive)")
        raise InputError(f"{src}: not a tirl_phys policy checkpoint (not a torch zip archive; wrong file?)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for bad files
        text = str(exc)
        m = re.search(r"Unsupported global: GLOBAL ([\w.]+)", text)
        if m:  # weights_only refuses arbitrary objects: never unpickle code from a checkpoint
            raise InputError(
                f"{src}: holds a non-weight object ({m.group(1)}); refused, not a tirl_phys checkpoint"
            ) from None
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()] or [type(exc).__name__]
        first = lines[0] if len(lines[0]) <= 160 else lines[0][:157] + "..."
        raise InputError(f"{src}: corrupted, cannot be read ({type(exc).__name__}: {first})") from None


def _check_weights(src: str, name: str, config: Any, state: dict[str, torch.Tensor]) -> None:
    """Keys, shapes and values of ``state`` against a fresh network of the stated architecture."""
    with torch.device("meta"):  # shapes only: no memory, no init cost
        ref = {k: v.shape for k, v in build_network(name, config).state_dict().items()}
    missing = sorted(set(ref) - set(state))
    unexpected = sorted(set(state) - set(ref))
    wrong = [k for k in sorted(set(ref) & set(state)) if tuple(state[k].shape) != tuple(ref[k])]
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"missing {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}")
        if unexpected:
            parts.append(f"unexpected {', '.join(unexpected[:4])}{' ...' if len(unexpected) > 4 else ''}")
        for k in wrong[:3]:
            parts.append(f"{k} has shape {list(state[k].shape)}, expected {list(ref[k])}")
        raise InputError(f"{src}: weights do not match network {name!r} {config}: {'; '.join(parts)}")
    for k, v in state.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise InputError(f"{src}: weight {k} contains NaN or infinity")


def _jsonable(x: Any) -> Any:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return dataclasses.asdict(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (Path, os.PathLike)):
        return os.fspath(x)
    if isinstance(x, (set, frozenset, tuple)):
        return list(x)
    raise TypeError(f"model card field of type {type(x).__name__} is not JSON-serialisable")


def write_model_card(path: str | os.PathLike, **fields: Any) -> Path:
    """Create or update the model card beside checkpoint ``path`` (``.pt`` -> ``.json``), atomically.

    The architecture part (network, config, parameter count, observation spec, selection,
    project version) is taken from the checkpoint when it exists; ``fields`` (e.g.
    ``training_command``, ``data``, ``metrics``) are merged over an existing card, so the
    trainer and the evaluator can each add their part.  Returns the card's path.
    """
    path = Path(path)
    card_path = model_card_path(path)
    card: dict[str, Any] = {}
    if card_path.exists():
        try:
            card = json.loads(card_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"model card {card_path}: cannot be read as JSON ({exc})") from None
        if not isinstance(card, dict):
            raise InputError(f"model card {card_path}: not a JSON object")
    ckpt_path = path if path.suffix != ".json" else None
    if ckpt_path is not None and ckpt_path.exists():
        ck = read_checkpoint(ckpt_path)
        card.update(ck.header())
        card["checkpoint"] = ckpt_path.name
        card["weights_sha256"] = weights_digest(ck.state_dict)
    card["format"] = CARD_FORMAT
    card.update(fields)
    text = json.dumps(card, indent=2, sort_keys=False, default=_jsonable, allow_nan=False) + "\n"
    write_text_atomic(card_path, text)
    return card_path
