"""The one way a command, the evaluator or the physics campaign opens a policy file.

    from tirl_phys.policy_loader import load_policy, cached_policy
    policy = load_policy("policies/tirl.pt", threads=1)      # a PolicyLike; InputError naming a bad file

``*.pt`` is a checkpoint (:func:`tirl_phys.policy.load`, torch), ``*.onnx`` an export
(:class:`tirl_phys.policy.OnnxPolicy`, onnxruntime, no torch).  ``selection`` overrides the action
selection stored in the file.  ``threads=1`` sets torch's thread count first: one decision is a tiny
batch, where extra threads only contend (10x slower on a busy 2-core machine than one thread).

:func:`cached_policy` opens a file once per process (worker processes run many jobs on the same
policy); a rewritten file (other size or modification time) is opened again.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from . import policy as _policy  # its names resolve lazily: importing this module does not import torch
from .errors import InputError
from .policy.base import PolicyLike


def _existing(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.is_file():
        raise InputError(f"policy file {p} not found")
    return p


def _open(p: Path, selection, threads: int | None) -> PolicyLike:
    if p.suffix.lower() == ".onnx":
        return _policy.OnnxPolicy(p, selection)
    if threads is not None:
        import torch  # lazy: torch only where a checkpoint is opened (an ONNX run never imports it)

        torch.set_num_threads(int(threads))
    return _policy.load(p, selection)


def load_policy(path: str | os.PathLike, selection=None, *, threads: int | None = None) -> PolicyLike:
    """The policy in ``path`` (``.pt`` or ``.onnx``), opened now; InputError naming a missing or bad file."""
    return _open(_existing(path), selection, threads)


def cached_policy(path: str | os.PathLike, selection=None, *, threads: int | None = None) -> PolicyLike:
    """:func:`load_policy`, opened once per process and file version (the same object on every call)."""
    p = _existing(path)
    st = p.stat()
    return _cached(str(p), selection, threads, st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=16)
def _cached(path: str, selection, threads: int | None, _size: int, _mtime_ns: int) -> PolicyLike:
    return _open(Path(path), selection, threads)
