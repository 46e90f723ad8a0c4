"""A learned policy ready to drive robots: numpy observations in, actions out.

``Policy`` satisfies :class:`~tirl_phys.policy.base.PolicyLike`.  It takes the grid
backend's :class:`~tirl_phys.observation.Observation` directly (flat ``[B, ...]``, or any
leading axes, which are kept), runs the network under ``torch.inference_mode`` and picks
actions with its :class:`ActionSelection`.

Speed (see scripts/bench_policy.py): the bool field is converted to float once, straight
into a reused input buffer (no per-call allocation of the big input); big batches run in
cache-sized chunks (``INFERENCE_CHUNK``); loaded checkpoints run a TorchScript trace (no Python
module dispatch per op: halves a single robot's decision time); the network's last
block computes only the [action] token; attention on CPU writes its 10-key softmax out
(torch's kernels are slow for rows that short; see ``networks.attention``).  The caller chooses torch's thread count
(``torch.set_num_threads``); the policy never changes global state.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np
import torch

from ..observation import CHANNELS, FOV, Observation
from ..rules import NUM_ACTIONS
from .action_selection import ActionSelection, select_actions
from .networks import QNetwork
from .policy_file import ObservationSpec, read_checkpoint

# Large batches run in chunks of this many robots: the activations of a chunk (~10 tokens x 256
# floats each) stay in cache and the allocator reuses their memory, where one 4096-robot pass
# allocates ~40 MB per layer and pays page faults (measured ~60 vs ~35 us per robot, 1 thread).
INFERENCE_CHUNK = 512


def check_observation(
    obs: Observation, rank: bool = False, channels: int | None = None
) -> tuple[tuple[int, ...], np.ndarray, np.ndarray, np.ndarray]:
    """Leading shape + flat field [B,C,9,9], prev_action [B,5], position [B,2]; ValueError if malformed.

    ``channels`` (the network's input channels; ``rank`` True = 7): 6 the view; 7 appends the right-of-way channel
    (tirl_p) from ``obs.rank``; 14 appends the motion and cost-to-go channels (tirl_m) from ``obs.motion`` and
    ``obs.ctg``.  Only the channels the network takes are read, so only they are computed (they are lazy).
    """
    channels = channels if channels is not None else (CHANNELS + 1 if rank else CHANNELS)
    field = np.asarray(obs.field)
    if field.ndim < 4 or field.shape[-3:] != (CHANNELS, FOV, FOV):
        raise ValueError(f"observation field must be [..., {CHANNELS}, {FOV}, {FOV}], got {list(field.shape)}")
    lead = field.shape[:-3]
    prev = np.asarray(obs.prev_action)
    pos = np.asarray(obs.position)
    if prev.shape != lead + (NUM_ACTIONS,) or pos.shape != lead + (2,):
        raise ValueError(
            f"observation parts disagree: field {list(field.shape)}, prev_action {list(prev.shape)}, "
            f"position {list(pos.shape)}"
        )
    B = int(np.prod(lead))
    field = field.reshape(B, CHANNELS, FOV, FOV)
    if channels == CHANNELS + 1:
        if obs.rank is None or np.shape(obs.rank) != lead + (FOV, FOV):
            got = None if obs.rank is None else list(np.shape(obs.rank))
            raise ValueError(
                f"this network needs the right-of-way channel: observation rank must be {list(lead) + [FOV, FOV]}, "
                f"got {got}"
            )
        field = np.concatenate([field, np.asarray(obs.rank).reshape(B, 1, FOV, FOV)], axis=1)  # [B, 7, 9, 9]
    elif channels == CHANNELS + 8:
        parts = [field]
        for name in ("motion", "ctg"):
            v = getattr(obs, name)
            if v is None or np.shape(v) != lead + (4, FOV, FOV):
                got = None if v is None else list(np.shape(v))
                raise ValueError(
                    f"this network needs the {name} channels: observation {name} must be "
                    f"{list(lead) + [4, FOV, FOV]}, got {got}"
                )
            parts.append(np.asarray(v).reshape(B, 4, FOV, FOV))
        field = np.concatenate(parts, axis=1)  # [B, 14, 9, 9]
    elif channels != CHANNELS:
        raise ValueError(f"no observation layout with {channels} channels")
    return lead, field, prev.reshape(B, NUM_ACTIONS), pos.reshape(B, 2)


class Policy:
    """A network + observation spec + action selection.  ``border`` tells callers how to pad observations."""

    def __init__(
        self,
        net: QNetwork,
        spec: ObservationSpec | None = None,
        selection: ActionSelection | None = None,
        metadata: dict[str, Any] | None = None,
        frozen: bool = False,
    ) -> None:
        self.net = net
        self.spec = spec or ObservationSpec(channels=net.in_channels)
        if self.spec.channels != net.in_channels:
            raise ValueError(
                f"network {net.name!r} takes {net.in_channels} channels, the spec says {self.spec.channels}"
            )
        self.selection = selection or ActionSelection()
        self.metadata = dict(metadata or {})
        self._rng = np.random.default_rng(self.selection.seed)
        self.chunk = INFERENCE_CHUNK
        self._field_buf = torch.empty(0, net.in_channels, FOV, FOV)  # grows to the largest batch seen
        #: frozen policies (loaded checkpoints: fixed weights) run a traced graph, live ones the module
        self.frozen = frozen
        self._forward = _trace(net) if frozen else net

    @classmethod
    def from_network(
        cls, net: QNetwork, spec: ObservationSpec | None = None, selection: ActionSelection | None = None
    ) -> Policy:
        """Wrap a live network (shared, not copied): the trainer evaluates while it trains."""
        return cls(net, spec, selection)

    @property
    def border(self) -> str:
        return self.spec.border

    @property
    def name(self) -> str:
        return self.net.name

    @property
    def deterministic(self) -> bool:
        """Whether the action is a function of the observation (greedy): evaluators may stop repeating episodes."""
        return self.selection.mode == "greedy"

    def with_selection(self, selection: ActionSelection) -> Policy:
        """The same network (shared) with another action selection."""
        other = Policy(self.net, self.spec, selection, self.metadata)
        other.frozen, other._forward = self.frozen, self._forward
        return other

    def _field(self, field: np.ndarray) -> torch.Tensor:
        B = field.shape[0]
        if self._field_buf.shape[0] < B:
            self._field_buf = torch.empty(B, self.net.in_channels, FOV, FOV)
        buf = self._field_buf[:B]
        src = torch.from_numpy(np.ascontiguousarray(field))
        buf.copy_(src)  # bool/uint8 -> float32 in one pass, into reused memory
        return buf

    def q_values(self, obs: Observation) -> np.ndarray:
        """float32[..., 5] Q-values for every robot in ``obs`` (leading axes kept)."""
        lead, field, prev, pos = check_observation(obs, channels=self.net.in_channels)
        with torch.inference_mode():
            f = self._field(field)
            p = torch.from_numpy(np.ascontiguousarray(prev)).to(torch.float32)
            x = torch.from_numpy(np.ascontiguousarray(pos)).to(torch.float32)
            was_training = self.net.training
            if was_training:
                self.net.eval()
            try:
                dev = next(self.net.parameters()).device  # a trainer's live network may sit on a GPU
                if dev.type != "cpu":
                    q = self.net(f.to(dev), p.to(dev), x.to(dev)).float().cpu()  # [B, 5]
                elif f.shape[0] <= self.chunk:
                    q = self._forward(f, p, x)  # [B, 5]
                else:
                    q = torch.empty(f.shape[0], NUM_ACTIONS)  # [B, 5]
                    for i in range(0, f.shape[0], self.chunk):
                        j = i + self.chunk
                        q[i:j] = self._forward(f[i:j], p[i:j], x[i:j])
            finally:
                if was_training:
                    self.net.train()
            return q.numpy().reshape(lead + (NUM_ACTIONS,))

    def act(self, obs: Observation, rng: np.random.Generator | None = None) -> np.ndarray:
        """int64[...] actions (the rules' numbering); softmax draws from ``rng`` (or the policy's seeded one)."""
        return select_actions(self.q_values(obs), self.selection, self._rng if rng is None else rng)

    def __repr__(self) -> str:
        return f"Policy({self.net.name}, border={self.border!r}, selection={self.selection})"


def load(path: str | os.PathLike, selection: ActionSelection | None = None) -> Policy:
    """Load a checkpoint as a :class:`Policy`; ``selection`` overrides the stored action selection.

    Any problem with the file is one :class:`~tirl_phys.errors.InputError` naming it.
    """
    ck = read_checkpoint(path)
    meta = ck.header() | {"path": os.fspath(ck.path), "extra": ck.extra}
    return Policy(ck.network(), ck.spec, selection or ck.selection, meta, frozen=True)


def _trace(net: QNetwork):
    """The network as a TorchScript trace (CPU), or the module itself if tracing is unavailable.

    A trace replays the recorded ops without Python-level module dispatch: at batch 1, where
    per-op overhead is the whole cost, it halves the time of a decision (~450 -> ~250 us, one
    thread).  The batch axis stays dynamic (sizes are read from the input at run time).  The
    trace shares the module's parameter tensors (in-place weight updates show) but bakes in its
    control flow (eval mode, CPU): hence only for loaded checkpoints, not a trainer's live network.
    """
    if next(net.parameters()).device.type != "cpu":
        return net
    example = (torch.zeros(2, net.in_channels, FOV, FOV), torch.zeros(2, NUM_ACTIONS), torch.zeros(2, 2))
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # TorchScript's deprecation notice
            return torch.jit.trace(net.eval(), example, check_trace=False)
    except Exception:  # tracing is an optimisation only: fall back to the eager module
        return net
