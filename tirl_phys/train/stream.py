"""Streamed expert data: worker processes draw fresh instances, label them and hand fixed-size sample blocks over.

MAPF-GPT's recipe on our grid world: every training sample comes from a fresh instance and is seen about once,
instead of a few hundred instances replayed many times.  One block, top to bottom (:func:`produce_block`):

1. instance ``j`` of block ``k`` is drawn from ``SeedSequence([seed, STREAM_TAG, k, j])``: a map family by the
   mix's weights (DHC-style random maps, small dense maps, mazes, warehouses), a side, a team size, a map;
2. the expert (``demo_expert``: ODrM*, the index order, LaCAM or LaCAM* with REFINE seconds) plans it; instances
   it cannot solve in time are skipped and counted, as PRIMAL/TIRL/MAPF-GPT do;
3. every (time, robot) of the plan becomes a sample; on-goal waits are thinned to ``keep_idle_fraction``, every
   off-goal wait is kept (the rare, needed class);
4. observations are hashed (the packed field and the previous action, not the absolute position: the policy is
   local) and duplicates inside the block are dropped; the block is shuffled with its own seed and cut at exactly
   ``stream_block`` samples.

The learner (:class:`SampleStream`) takes blocks in index order from per-worker bounded queues (worker ``w`` makes
blocks ``w, w + W, ...``: order and memory are bounded whatever the workers' speeds), drops observations whose hash
it has seen in an earlier block (global de-duplication, a sorted uint64 array), and serves minibatches from the
block in order, so each sample is used once.  Its position (block, offset, the hashes before the block) is part of
the training checkpoint: a resumed run regenerates the block it stopped in (blocks are deterministic in their
index) and continues at the same sample.  A solver that hits its wall-clock limit on a loaded machine can change a
block; the tests use instances far inside the limit.

Generator seeds of the stream never coincide with the held-out evaluation sets: those draw from
``SeedSequence(seed).spawn(...)`` children or ``default_rng(int)``, the stream from four-word entropy lists with
the ``STREAM_TAG`` word.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
import time
from dataclasses import dataclass

import numpy as np

from ..benchmarks.families import family_map
from ..errors import ScenarioError
from ..generate import place_agents, random_map
from ..observation import CHANNELS
from ..rules import STAY
from ..scenario import Scenario
from ..validate import is_valid
from . import dataset as ds
from .family_mix import DEFAULT_MIX, FAMILY_NAMES, FamilySpec, parse_mix  # noqa: F401  (re-exported)

STREAM_TAG = 0x57AE  # entropy word that keeps the stream's generator seeds apart from every evaluation seed
MAX_TRIES = 4096  # instances per block at most (an expert that never solves anything must not hang the learner)


@dataclass(frozen=True)
class BlockSpec:
    """What a worker needs to make one block (picklable)."""

    seed: int
    block: int
    size: int
    mix: tuple[FamilySpec, ...]
    expert: str
    epsilon: float
    time_limit: float
    keep_idle: float
    border: str
    channels: int


def stream_scenario(spec: BlockSpec, j: int) -> tuple[Scenario, str]:
    """Instance ``j`` of a block: (scenario, family label); ScenarioError when the agents cannot be placed."""

    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, STREAM_TAG, spec.block, j]))
    w = np.array([m.weight for m in spec.mix])
    fam = spec.mix[int(rng.choice(len(w), p=w / w.sum()))]
    side = int(rng.integers(fam.sides[0], fam.sides[1] + 1))
    n = int(rng.integers(fam.agents[0], fam.agents[1] + 1))
    if fam.family == "random":
        obst = random_map(rng, side, float(rng.uniform(*fam.density)))
    else:
        if fam.family == "maze" and side % 2 == 0:
            side += 1  # mazes have odd sides (cells on the odd coordinates)
        obst = family_map(fam.family, rng, side)
    starts, goals = place_agents(rng, obst, n)
    label = f"{fam.family}{side}"
    return Scenario(obst, starts, goals, 1.0, f"stream-b{spec.block}-{j}-{label}"), fam.family


def observation_hash(field: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """uint64[M]: a hash of each packed field uint8[M, F] with its previous action uint8[M] (FNV-like mixing)."""
    M, F = field.shape
    width = (F + 1 + 7) // 8 * 8
    buf = np.zeros((M, width), np.uint8)
    buf[:, :F] = field
    buf[:, F] = prev
    words = buf.view(np.uint64)  # [M, width / 8]
    h = np.full(M, 0xCBF29CE484222325, np.uint64)
    with np.errstate(over="ignore"):
        for k in range(words.shape[1]):
            h = (h ^ words[:, k]) * np.uint64(0x100000001B3)
            h ^= h >> np.uint64(29)
    return h


def produce_block(spec: BlockSpec) -> dict:
    """Draw, label, sample, de-duplicate and shuffle one block (deterministic in ``spec`` unless a solver times out).

    Returns arrays field/prev/position/label/hash (``spec.size`` rows, fewer only if MAX_TRIES instances did not
    fill it) and the block's stats: instances drawn/solved/timed out, which expert labelled how many samples,
    family counts, off-goal and on-goal waits kept, CPU seconds.
    """
    t0 = time.process_time()
    parts: list[ds.ExpertSamples] = []
    hashes: list[np.ndarray] = []
    seen: set[int] = set()
    have = 0
    stats = {"block": spec.block, "instances": 0, "solved": 0, "unsolved": 0, "unplaceable": 0}
    stats.update(labellers={}, families={}, off_goal_waits=0, on_goal_waits=0, duplicates=0)
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, STREAM_TAG, spec.block, 1 << 30]))
    j = 0
    while have < spec.size and j < MAX_TRIES:
        try:
            sc, fam = stream_scenario(spec, j)
        except ScenarioError:
            stats["unplaceable"] += 1
            j += 1
            continue
        j += 1
        stats["instances"] += 1
        plan, status = ds.solve_expert_detailed(sc, spec.epsilon, spec.time_limit, spec.expert)
        if plan is None or plan.horizon == 0 or not is_valid(sc, plan):
            stats["unsolved"] += 1
            continue
        stats["solved"] += 1
        s = ds.demo_samples(ds.Demo(sc, plan, 0), spec.border, spec.keep_idle, rng, spec.channels)
        h = observation_hash(s.field, s.prev)
        # first occurrence inside the block (np.unique's index) and not seen in an earlier instance of it
        _, first = np.unique(h, return_index=True)
        keep = np.zeros(len(h), bool)
        keep[first] = True
        keep &= np.array([int(x) not in seen for x in h.tolist()], bool) if seen else True
        stats["duplicates"] += int(len(h) - keep.sum())
        seen.update(int(x) for x in h[keep].tolist())
        s = _take(s, keep)
        parts.append(s)
        hashes.append(h[keep])
        have += len(s)
        who = plan.solver or spec.expert
        stats["labellers"][who] = stats["labellers"].get(who, 0) + len(s)
        stats["families"][fam] = stats["families"].get(fam, 0) + len(s)
    out = _concat(parts, spec.channels)
    h = np.concatenate(hashes) if hashes else np.zeros(0, np.uint64)
    order = rng.permutation(len(h))[: spec.size]  # shuffled, then cut at the block size
    stay = out.label[order] == STAY
    goal = on_goal(out.field[order], spec.channels)
    stats["off_goal_waits"] = int((stay & ~goal).sum())
    stats["on_goal_waits"] = int((stay & goal).sum())
    stats["cpu_s"] = round(time.process_time() - t0, 3)
    return {
        "field": out.field[order],
        "prev": out.prev[order],
        "position": out.position[order],
        "label": out.label[order],
        "hash": h[order],
        "stats": stats,
    }


def on_goal(field: np.ndarray, channels: int = CHANNELS) -> np.ndarray:
    """bool[M]: the robot stands on its goal (packed fields uint8[M, F]).

    No heuristic bit at the centre cell means no neighbour is closer to the goal: the goal itself (or a cell cut
    off from it, which a solved instance never has).
    """
    f = ds.unpack_fields(field, channels)  # bool[M, C, 9, 9]
    return ~f[:, 2:6, 4, 4].any(axis=1)


def _take(s: ds.ExpertSamples, keep: np.ndarray) -> ds.ExpertSamples:
    return ds.ExpertSamples(s.field[keep], s.prev[keep], s.position[keep], s.label[keep], s.stage[keep])


def _concat(parts: list[ds.ExpertSamples], channels: int) -> ds.ExpertSamples:
    if not parts:
        return ds.ExpertSamples.empty(channels)
    return ds.ExpertSamples(*(np.concatenate([getattr(p, n) for p in parts]) for n in ds.ExpertSamples.__annotations__))


def _worker(spec0: BlockSpec, first: int, step: int, q) -> None:
    """Worker loop: blocks first, first + step, ... into its own bounded queue (blocks while the queue is full)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    k = first
    while True:
        q.put(produce_block(_with_block(spec0, k)))
        k += step


def _with_block(spec: BlockSpec, k: int) -> BlockSpec:
    import dataclasses

    return dataclasses.replace(spec, block=k)


@dataclass
class StreamBatch:
    """One minibatch of streamed expert samples (packed fields, as :class:`~tirl_phys.train.dataset.ExpertSamples`)."""

    field: np.ndarray
    prev: np.ndarray
    position: np.ndarray
    label: np.ndarray


class SampleStream:
    """The learner's side: ordered blocks from ``workers`` processes, global de-duplication, minibatches in order.

    ``workers`` 0 makes blocks in the learner's own process (tests, and a machine with one core).
    """

    def __init__(self, spec: BlockSpec, workers: int = 1, queue_blocks: int = 2, dedup: bool = True) -> None:
        self.spec = spec
        self.workers = int(workers)
        self.queue_blocks = max(1, int(queue_blocks))
        self.dedup = dedup
        self.block = -1  # index of the block being served
        self.offset = 0  # next sample inside it
        self.seen = np.zeros(0, np.uint64)  # sorted hashes of every sample served before the current block
        self.current: dict | None = None
        self.samples_seen = 0
        self.starved_s = 0.0  # learner time spent waiting for a block
        self.produced = 0  # samples in the blocks received
        self.produce_cpu_s = 0.0  # producers' CPU seconds for them
        self.block_stats: list[dict] = []
        self._procs: list = []
        self._queues: list = []
        self._started_at = -1

    # ---------------------------------------------------------------- processes
    def _start(self, first_block: int) -> None:
        self.close()
        self._started_at = first_block
        if self.workers <= 0:
            return
        ctx = mp.get_context("spawn")
        for w in range(self.workers):
            q = ctx.Queue(maxsize=self.queue_blocks)
            p = ctx.Process(target=_worker, args=(self.spec, first_block + w, self.workers, q), daemon=True)
            p.start()
            self._queues.append(q)
            self._procs.append(p)

    def close(self) -> None:
        for p in self._procs:
            p.terminate()
        for p in self._procs:
            p.join(timeout=5)
        for q in self._queues:
            q.close()
            q.cancel_join_thread()
        self._procs, self._queues = [], []

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def _fetch(self, k: int) -> dict:
        if not self._procs:
            return produce_block(_with_block(self.spec, k))
        q = self._queues[(k - self._started_at) % self.workers]
        t0 = time.perf_counter()
        while True:
            try:
                blk = q.get(timeout=5.0)
                break
            except queue_mod.Empty:
                dead = [p for p in self._procs if not p.is_alive()]
                if dead:
                    raise RuntimeError(f"stream worker died (exit code {dead[0].exitcode})") from None
        self.starved_s += time.perf_counter() - t0
        if blk["stats"]["block"] != k:
            raise RuntimeError(f"stream out of order: expected block {k}, got {blk['stats']['block']}")
        return blk

    def _open(self, k: int, offset: int = 0) -> None:
        """Make block k current (de-duplicated against ``seen``) and fold its hashes into ``seen`` afterwards."""
        if self.current is not None and self.dedup:
            self.seen = np.union1d(self.seen, self.current["hash"])
        if not self._procs and self.workers > 0 or (self._procs and k < self._started_at):
            self._start(k)
        blk = self._fetch(k)
        self.produced += len(blk["hash"])
        self.produce_cpu_s += float(blk["stats"]["cpu_s"])
        if self.dedup and len(self.seen):
            i = np.searchsorted(self.seen, blk["hash"])
            new = self.seen[np.minimum(i, len(self.seen) - 1)] != blk["hash"]
            if not new.all():
                blk = {k2: (v[new] if isinstance(v, np.ndarray) else v) for k2, v in blk.items()}
                blk["stats"] = dict(blk["stats"], cross_block_duplicates=int((~new).sum()))
        self.block_stats.append(blk["stats"])
        self.current = blk
        self.block = k
        self.offset = offset

    def next_batch(self, size: int) -> StreamBatch:
        """The next ``size`` samples of the stream (crossing into the next block where this one ends)."""
        if self.current is None:
            self._open(self.block + 1 if self.block >= 0 else 0)
        parts = []
        need = size
        while need > 0:
            n = len(self.current["hash"])
            if self.offset >= n:
                self._open(self.block + 1)
                continue
            take = min(need, n - self.offset)
            sl = slice(self.offset, self.offset + take)
            parts.append({k: self.current[k][sl] for k in ("field", "prev", "position", "label")})
            self.offset += take
            need -= take
        self.samples_seen += size
        cat = {k: np.concatenate([p[k] for p in parts]) if len(parts) > 1 else parts[0][k] for k in parts[0]}
        return StreamBatch(cat["field"], cat["prev"], cat["position"], cat["label"])

    # ---------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict:
        """Position in the stream: the block being served, the offset in it, the hashes served before it."""
        return {
            "block": self.block,
            "offset": self.offset,
            "seen": self.seen.copy(),
            "samples_seen": self.samples_seen,
            "starved_s": self.starved_s,
            "produced": self.produced,
            "produce_cpu_s": self.produce_cpu_s,
            "block_stats": list(self.block_stats),
        }

    def load_state_dict(self, s: dict) -> None:
        self.close()
        self.seen = np.asarray(s["seen"], np.uint64)
        self.samples_seen = int(s["samples_seen"])
        self.starved_s = float(s["starved_s"])
        self.block_stats = list(s["block_stats"])
        produced, cpu = int(s["produced"]), float(s["produce_cpu_s"])
        self.current = None
        if int(s["block"]) >= 0:
            self.block_stats.pop()  # re-opened below: its stats come again
            self._open(int(s["block"]), int(s["offset"]))
        self.produced, self.produce_cpu_s = produced, cpu

    def summary(self) -> dict:
        """Counts for logs and model cards: samples served/produced, unique, waits, labellers, families."""
        lab: dict[str, int] = {}
        fam: dict[str, int] = {}
        for st in self.block_stats:
            for k, v in st["labellers"].items():
                lab[k] = lab.get(k, 0) + v
            for k, v in st["families"].items():
                fam[k] = fam.get(k, 0) + v
        tot = lambda key: int(sum(st.get(key, 0) for st in self.block_stats))  # noqa: E731
        return {
            "samples_seen": self.samples_seen,
            "blocks": len(self.block_stats),
            "produced": self.produced,
            "unique_seen_before_block": int(len(self.seen)),
            "produce_cpu_s": round(self.produce_cpu_s, 1),
            "starved_s": round(self.starved_s, 1),
            "instances": tot("instances"),
            "unsolved": tot("unsolved"),
            "duplicates_in_block": tot("duplicates"),
            "duplicates_across_blocks": tot("cross_block_duplicates"),
            "off_goal_waits": tot("off_goal_waits"),
            "on_goal_waits": tot("on_goal_waits"),
            "labellers": lab,
            "families": fam,
        }


def block_spec(config, channels: int = CHANNELS) -> BlockSpec:
    """The stream's BlockSpec from a TrainConfig."""
    return BlockSpec(
        seed=int(config.seed),
        block=0,
        size=int(config.stream_block),
        mix=parse_mix(config.stream_families),
        expert=config.demo_expert,
        epsilon=float(config.demo_epsilon),
        time_limit=float(config.demo_time_limit),
        keep_idle=float(config.keep_idle_fraction),
        border=config.border,
        channels=int(channels),
    )
