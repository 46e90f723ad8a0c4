"""Training-state checkpoints: one file, written atomically, checksummed, refused when damaged.

Layout: ``MAGIC`` + 32-byte BLAKE2b digest of the payload + payload (``torch.save``
of the state dict).  A truncated or bit-flipped file fails the digest and is
refused with an :class:`~tirl_phys.errors.InputError` naming it, instead of
unpickling garbage or resuming from half a state.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

from ..atomic import write_bytes_atomic
from ..errors import InputError
from ..policy.policy_file import TRAINING_STATE_MAGIC as MAGIC  # the policy loader recognises (and refuses) it

_DIGEST = 32


def save_state(path: str | os.PathLike, state: dict) -> int:
    """Write ``state`` (torch-serialisable) to ``path`` via a temporary file + rename; returns the size in bytes."""
    import torch  # lazy: torch only when a state is saved or loaded

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    torch.save(state, buf)
    payload = buf.getvalue()
    digest = hashlib.blake2b(payload, digest_size=_DIGEST).digest()
    write_bytes_atomic(path, MAGIC + digest + payload, fsync=True)
    return len(payload) + len(MAGIC) + _DIGEST


def load_state(path: str | os.PathLike) -> dict:
    """Read a checkpoint written by :func:`save_state`; InputError if missing, foreign or corrupted."""
    import torch  # lazy: as above

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such checkpoint")
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise InputError(f"{path}: not a tirl-phys training checkpoint (bad header)")
    digest, payload = data[len(MAGIC) : len(MAGIC) + _DIGEST], data[len(MAGIC) + _DIGEST :]
    if hashlib.blake2b(payload, digest_size=_DIGEST).digest() != digest:
        raise InputError(f"{path}: checkpoint is corrupted (checksum mismatch; truncated or modified file)")
    try:
        state = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=False)
    except Exception as exc:
        raise InputError(f"{path}: checkpoint cannot be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict) or "updates" not in state:
        raise InputError(f"{path}: checkpoint holds no training state")
    return state
