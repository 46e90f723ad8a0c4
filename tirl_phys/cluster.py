"""Spreading independent work over local processes or a Ray cluster: the one place for both.

Used by the physics evaluation (ORCA runs), the physics validation campaign (fleet runs) and, for Ray,
the grid evaluation runner (whose local pool is pebble's, for per-task time limits) and training's expert
demos and DAgger relabels.  Ray is the optional extra ``ray``; it is imported only here and only when asked for.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any

from .errors import InputError


def local_map(
    fn: Callable[[Any], Any], items: Iterable[Any], workers: int, on_result: Callable[[Any, Any], None]
) -> None:
    """Run ``fn(item)`` for every item and call ``on_result(item, result)`` as each ends.

    ``workers`` <= 1 runs in this process, in order; otherwise a pool of ``workers`` spawned
    processes (spawn, not fork: the parent may hold MuJoCo, torch or GL state that a fork would copy).
    """
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        for item in items:
            on_result(item, fn(item))
        return
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(fn, item): item for item in items}
        for fut in as_completed(futures):
            on_result(futures[fut], fut.result())


def ray_connect(address: str) -> bool:
    """Initialise Ray for ``address`` ("" = ``ray.init``'s own discovery, else the cluster's address) unless it is.

    True where this call initialised it (the caller shuts it down, or leaves it to Ray's exit handler: a
    caller that maps many times, like the trainer's DAgger rounds, connects once, since restarting Ray in one
    process can crash the interpreter at exit); False where it was already initialised.  A missing Ray or an
    unreachable cluster is an InputError (one line, exit 2).
    """
    try:
        import ray  # lazy: Ray is an optional extra (pip install 'tirl_phys[ray]'), only for --ray
    except ImportError:
        raise InputError("--ray needs Ray: pip install 'tirl_phys[ray]' (or 'ray[default]')") from None
    if ray.is_initialized():
        return False
    _probe(address)
    try:
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False, configure_logging=False)
    except Exception as exc:  # noqa: BLE001 - any connection failure is the user's address
        raise InputError(f"--ray {address or '(auto)'}: cannot connect to a Ray cluster ({exc})") from None
    return True


def _probe(address: str, timeout: float = 5.0) -> None:
    """InputError unless something answers at a "HOST:PORT" (or "ray://HOST:PORT") address.

    Ray itself retries an unreachable cluster for many minutes; "" and names like "auto" are left to it.
    """
    import socket

    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise InputError(f"--ray {address}: cannot connect to a Ray cluster (nothing answers there: {exc})") from None


def ray_map(
    fn: Callable[[Any], Any], items: Iterable[Any], address: str, on_result: Callable[[Any, Any], None]
) -> None:
    """Run ``fn(item)`` for every item on Ray (one CPU each) and call ``on_result(item, result)`` as each ends.

    ``address`` "" lets ``ray.init`` find or start a cluster; otherwise it is the cluster's address.
    A cluster already initialised by the caller is used as it is and left running; one started here
    is shut down when the work ends (also on an error).
    """
    started = ray_connect(address)
    import ray  # lazy: the optional extra, present once ray_connect succeeded

    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = {remote.remote(item): item for item in items}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                on_result(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()
