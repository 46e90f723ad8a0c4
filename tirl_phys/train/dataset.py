"""Expert demonstrations: ODrM* plans on random scenarios, stored compactly, observations rebuilt on demand.

On disk a demo set is a folder of ``.npz`` shards, one per (curriculum stage,
block of ``demo_shard_size`` instances), plus ``index.json`` with the counts.
A shard holds scenarios (packed obstacle bits, starts, goals) and the plans'
positions (int16), never observations: 40x40/64-agent instances have ~6k
agent-steps each, and an observation is 486 bits, so rebuilding them with the
vectorised :class:`~tirl_phys.observation.BatchObserver` when training starts
is cheaper than storing them.  A shard is written atomically once all its
instances are done, so an interrupted generation resumes at the first missing
shard.  Instances whose ODrM* call times out are skipped and counted, as
PRIMAL/TIRL do.

Instance k of stage s is drawn from ``SeedSequence([seed, s, k])``: the set is
the same whatever the number of workers or interruptions.
"""

from __future__ import annotations

import io
import json
import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..atomic import write_bytes_atomic, write_text_atomic
from ..cluster import ray_connect, ray_map
from ..errors import InputError, ScenarioError
from ..generate import random_scenario
from ..observation import CHANNELS, FOV, BatchObserver, cost_to_go, motion, outranking
from ..plan import Plan
from ..rules import NUM_ACTIONS, STAY
from ..scenario import Scenario
from ..validate import ERROR, INVALID, NO_SOLUTION, SOLVED, TIMEOUT, is_valid
from .config import TrainConfig

FIELD_BITS = CHANNELS * FOV * FOV  # 486 bits -> 61 bytes packed (567 -> 71 with tirl_p's right-of-way channel)


def field_bits(channels: int = CHANNELS) -> int:
    return channels * FOV * FOV


UNPLACEABLE = "unplaceable"  # the random draw could not place the agents: no instance
# an instance's outcome (the planner statuses of tirl_phys.validate); a shard stores the index in this tuple
STATUS = (SOLVED, TIMEOUT, UNPLACEABLE, INVALID, ERROR, NO_SOLUTION)


@dataclass(frozen=True)
class Demo:
    """One expert demonstration: a scenario, the expert's plan from its starts, and the curriculum stage."""

    scenario: Scenario
    plan: Plan
    stage: int


@dataclass(frozen=True)
class InstanceSpec:
    """What a worker needs to draw and solve one instance (picklable, no config object)."""

    seed: int
    stage: int
    index: int
    sides: tuple[int, int]
    agents: tuple[int, int]
    density: tuple[float, float]
    epsilon: float
    time_limit: float
    expert: str = "odrmstar"


def instance_scenario(spec: InstanceSpec) -> Scenario:
    """The random scenario of an instance (deterministic in its seed, stage and index)."""
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, spec.stage, spec.index]))
    side = int(rng.integers(spec.sides[0], spec.sides[1] + 1))
    n = int(rng.integers(spec.agents[0], spec.agents[1] + 1))
    density = float(rng.uniform(*spec.density))
    return random_scenario(rng, side, n, density, name=f"demo-s{spec.stage}-{spec.index}")


def solve_expert(scenario: Scenario, epsilon: float, time_limit: float) -> Plan | None:
    """ODrM* plan (trimmed after the last arrival), or None on timeout / no solution."""
    return solve_expert_detailed(scenario, epsilon, time_limit)[0]


def solve_expert_detailed(
    scenario: Scenario, epsilon: float, time_limit: float, expert: str = "odrmstar"
) -> tuple[Plan | None, str]:
    """(plan or None, status) of the expert on ``scenario``.

    ``expert`` "priority": prioritised planning in index order (:mod:`tirl_phys.experts.priority`), and ODrM*
    with the same limit where the index order finds no plan (the plan's ``solver`` says which one labelled it).
    """
    from ..experts import solve_detailed  # lazy: the planners are heavy to import; keeps `import tirl_phys.train` light

    if expert == "lacam" or expert.startswith("lacam:"):
        # LaCAM (its first solution: PIBT's speed on easy instances) or LaCAM* refining for REFINE seconds
        # (MAPF-GPT's labeller is LaCAM3 with its refiner); no ODrM* behind it: LaCAM is complete
        from ..experts.lacam import solve_lacam  # lazy: as above

        refine = float(expert.split(":", 1)[1]) if ":" in expert else 0.0
        res = solve_lacam(scenario, time_limit=time_limit, refine=refine)
        if res.plan is None:
            return None, res.status
        plan = res.plan.trimmed()
        return Plan(plan.positions, plan.actions, solver=expert, info=plan.info), SOLVED
    if expert == "priority":
        from ..experts.priority import solve_priority  # lazy: as above

        res = solve_priority(scenario, time_limit=time_limit)
        if res.plan is not None:
            return res.plan.trimmed(), SOLVED
    res = solve_detailed(scenario, solver="odrmstar", epsilon=epsilon, time_limit=time_limit)
    if res.plan is None:
        return None, res.status
    return res.plan.trimmed(), SOLVED


def solve_instance(spec: InstanceSpec) -> dict:
    """Worker entry: draw, solve, check; returns plain arrays (small to pickle)."""
    t0 = time.perf_counter()
    try:
        sc = instance_scenario(spec)
    except ScenarioError:
        return {"index": spec.index, "status": UNPLACEABLE, "time": 0.0}
    try:
        plan, status = solve_expert_detailed(sc, spec.epsilon, spec.time_limit, spec.expert)
    except Exception as exc:  # a solver bug must not kill a long generation; it is counted and reported
        return {"index": spec.index, "status": ERROR, "time": time.perf_counter() - t0, "error": repr(exc)[:200]}
    dt = time.perf_counter() - t0
    if plan is None:
        return {"index": spec.index, "status": status, "time": dt}
    if not is_valid(sc, plan):
        return {"index": spec.index, "status": INVALID, "time": dt}
    return {
        "index": spec.index,
        "status": SOLVED,
        "time": dt,
        "obstacles": sc.obstacles,
        "starts": sc.starts,
        "goals": sc.goals,
        "positions": plan.positions,
        "labeller": plan.solver,
    }


# ---------------------------------------------------------------- shards
def _atomic_savez(path: Path, **arrays) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


def write_shard(path: Path, stage: int, results: Sequence[dict]) -> None:
    """results: solve_instance outputs of one block (any status)."""
    results = sorted(results, key=lambda r: r["index"])
    ok = [r for r in results if r["status"] == SOLVED]
    meta = np.array(
        [
            [
                r["index"],
                STATUS.index(r["status"]),
                *(r["obstacles"].shape if r["status"] == SOLVED else (0, 0)),
                len(r["starts"]) if r["status"] == SOLVED else 0,
                len(r["positions"]) - 1 if r["status"] == SOLVED else -1,
            ]
            for r in results
        ],
        dtype=np.int64,
    ).reshape(-1, 6)  # index, status (index into STATUS), H, W, N, T
    cat = np.concatenate
    _atomic_savez(
        path,
        stage=np.int64(stage),
        meta=meta,
        time=np.array([r["time"] for r in results], dtype=np.float32),
        obstacle_bits=np.packbits(cat([r["obstacles"].ravel() for r in ok])) if ok else np.zeros(0, np.uint8),
        starts=cat([r["starts"] for r in ok]).astype(np.int16) if ok else np.zeros((0, 2), np.int16),
        goals=cat([r["goals"] for r in ok]).astype(np.int16) if ok else np.zeros((0, 2), np.int16),
        positions=cat([r["positions"].reshape(-1, 2) for r in ok]).astype(np.int16)
        if ok
        else np.zeros((0, 2), np.int16),
        # which planner labelled each solved instance (shards written before it existed: all ODrM*)
        labeller=np.array([r.get("labeller", "odrmstar") for r in ok], dtype="U16"),
    )


def read_shard(path: Path) -> tuple[list[Demo], np.ndarray, np.ndarray]:
    """(solved demos, meta int[K, 6], solve times float[K]); a damaged shard is an InputError naming it."""
    try:
        with np.load(path) as z:
            stage = int(z["stage"])
            meta, times = z["meta"], z["time"]
            obst = np.unpackbits(z["obstacle_bits"]).astype(bool)
            starts, goals, positions = z["starts"], z["goals"], z["positions"]
            labeller = z["labeller"].tolist() if "labeller" in z.files else None
    except Exception as exc:
        raise InputError(
            f"{path}: unreadable demo shard ({type(exc).__name__}: {exc}); delete it to regenerate"
        ) from None
    demos = []
    o = a = p = k = 0
    for index, status, H, W, N, T in meta.tolist():
        if STATUS[status] != SOLVED:
            continue
        solver = labeller[k] if labeller is not None else "odrmstar"
        k += 1
        sc = Scenario(
            obst[o : o + H * W].reshape(H, W),
            starts[a : a + N].astype(np.int64),
            goals[a : a + N].astype(np.int64),
            1.0,
            f"demo-s{stage}-{index}",
        )
        plan = Plan(positions[p : p + (T + 1) * N].astype(np.int64).reshape(T + 1, N, 2), solver=solver)
        demos.append(Demo(sc, plan, stage))
        o, a, p = o + H * W, a + N, p + (T + 1) * N
    return demos, meta, times


def shard_path(root: Path, stage: int, block: int) -> Path:
    return Path(root) / f"stage{stage}_shard{block:04d}.npz"


def instance_specs(config: TrainConfig, stage: int) -> list[InstanceSpec]:
    st = config.stages[stage]
    return [
        InstanceSpec(
            config.seed,
            stage,
            k,
            st.sides,
            st.agents,
            config.density,
            config.demo_epsilon,
            config.demo_time_limit,
            config.demo_expert,
        )
        for k in range(st.demo_instances)
    ]


def _worker_init() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"


def generate_demos(
    config: TrainConfig,
    root: str | os.PathLike,
    workers: int | None = None,
    progress: bool = True,
    ray_address: str | None = None,
) -> dict:
    """Solve every stage's demo instances into shards under ``root`` (resumable); returns the counts (index.json).

    ``ray_address`` (None: local, ``workers`` processes) spreads the instances over a Ray cluster instead
    ("" = ``ray.init``'s own discovery, else its address; it stays connected for the process); the shards are
    the same either way.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    workers = config.demo_workers if workers is None else workers
    todo: list[tuple[int, int, list[InstanceSpec]]] = []
    for s in range(len(config.stages)):
        specs = instance_specs(config, s)
        for b in range(0, len(specs), config.demo_shard_size):
            if not shard_path(root, s, b // config.demo_shard_size).exists():
                todo.append((s, b // config.demo_shard_size, specs[b : b + config.demo_shard_size]))
    total = sum(len(t[2]) for t in todo)
    counts = {k: 0 for k in STATUS}
    if total:
        flat = [spec for _, _, specs in todo for spec in specs]
        if ray_address is not None:
            # before the progress bar, so an unreachable address is one line; connected for the process
            # (Ray's exit handler ends it), so later calls here and in the trainer reuse the connection
            ray_connect(ray_address)
        bar = tqdm(total=total, desc="ODrM* demos", unit="inst", disable=not progress, dynamic_ncols=True)

        def count(r: dict) -> None:
            counts[r["status"]] += 1
            bar.update(1)
            bar.set_postfix(solved=counts["solved"], timeout=counts["timeout"])

        if ray_address is not None:
            try:
                _demos_on_ray(flat, {(s, b): specs for s, b, specs in todo}, root, ray_address, count)
            finally:
                bar.close()
            return write_index(config, root)
        pool = mp.get_context("spawn").Pool(workers, initializer=_worker_init) if workers > 1 else None
        results = pool.imap(solve_instance, flat) if pool else map(solve_instance, flat)
        try:
            for s, block, specs in todo:
                got = []
                for _ in specs:
                    r = next(results)
                    got.append(r)
                    count(r)
                write_shard(shard_path(root, s, block), s, got)
        finally:
            bar.close()
            if pool:
                pool.terminate()
    return write_index(config, root)


def _demos_on_ray(
    flat: list[InstanceSpec], blocks: dict[tuple[int, int], list[InstanceSpec]], root: Path, address: str, count
) -> None:
    """The instances of the missing shards (``blocks``: (stage, block) -> its instances) on Ray.

    A shard is written (atomically) once its block is complete.  Results arrive in any order;
    :func:`write_shard` sorts a block by instance index, so each shard holds exactly what the local path
    writes for it (the solve times aside).
    """
    block_of = {(spec.stage, spec.index): key for key, specs in blocks.items() for spec in specs}
    size = {key: len(specs) for key, specs in blocks.items()}
    got: dict[tuple[int, int], list[dict]] = {key: [] for key in blocks}

    def on_result(spec: InstanceSpec, r: dict) -> None:
        key = block_of[(spec.stage, spec.index)]
        got[key].append(r)
        count(r)
        if len(got[key]) == size[key]:
            write_shard(shard_path(root, *key), key[0], got.pop(key))

    ray_map(solve_instance, flat, address, on_result)


def write_index(config: TrainConfig, root: Path) -> dict:
    """Counts over all shards present (so resumed generations report the whole set)."""

    per_stage = []
    for s in range(len(config.stages)):
        c = {k: 0 for k in STATUS}
        c.update(samples=0, solve_time_s=0.0)
        for path in sorted(Path(root).glob(f"stage{s}_shard*.npz")):
            _, meta, times = read_shard(path)
            for st in meta[:, 1]:
                c[STATUS[st]] += 1
            ok = meta[:, 1] == STATUS.index(SOLVED)
            c["samples"] += int((meta[ok, 4] * meta[ok, 5]).sum())
            c["solve_time_s"] = round(c["solve_time_s"] + float(times.sum()), 2)
        per_stage.append(c)
    index = {"config": config.name, "seed": config.seed, "epsilon": config.demo_epsilon, "stages": per_stage}
    write_text_atomic(Path(root) / "index.json", json.dumps(index, indent=1) + "\n")
    return index


def load_demos(root: str | os.PathLike, stages: int | None = None) -> list[Demo]:
    """All solved demos under ``root`` in a deterministic order (stage, shard, instance)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such demo folder (generate it with `tirl-phys demos`)")
    demos: list[Demo] = []
    for path in sorted(root.glob("stage*_shard*.npz")):
        d, _, _ = read_shard(path)
        demos.extend(x for x in d if stages is None or x.stage < stages)
    return demos


def relabel(
    scenario: Scenario,
    positions: np.ndarray,
    stage: int,
    epsilon: float,
    time_limit: float,
    fallback: str = "lacam",
    expert: str = "odrmstar",
) -> Demo | None:
    """DAgger: the expert's plan from a joint state the learner visited (same map and goals), or None.

    The demos' ``expert`` first (ODrM*, or the index order then ODrM*); where it runs out of time (the jam
    states the learner most needs labels for) the ``fallback`` planner ("lacam": complete, fast in crowds;
    "" = drop the state) gets the same limit.
    """
    sc = scenario.with_agents(np.asarray(positions, dtype=np.int64), scenario.goals, name=f"{scenario.name}-dagger")
    plan, status = solve_expert_detailed(sc, epsilon, time_limit, expert)
    if plan is None and status == TIMEOUT and fallback:
        from ..experts import solve_detailed  # lazy: the planners are heavy to import

        res = solve_detailed(sc, solver=fallback, time_limit=time_limit)
        plan = res.plan.trimmed() if res.plan is not None else None
    if plan is None or plan.horizon == 0 or not is_valid(sc, plan):
        return None
    return Demo(sc, plan, stage)


def _relabel_job(job: tuple) -> Demo | None:
    return relabel(*job)


def _relabel_numbered(item: tuple[int, tuple]) -> Demo | None:
    return relabel(*item[1])


def relabel_many(jobs: Sequence[tuple], workers: int = 1, ray_address: str | None = None) -> list[Demo | None]:
    """:func:`relabel` over argument tuples, in order; ``workers`` > 1 spreads them over processes.

    ``ray_address`` (not None) spreads them over a Ray cluster instead ("" = ``ray.init``'s own discovery; it
    stays connected for the process).
    The same result every way (each relabel is a deterministic function of its arguments) unless a search
    hits its wall-clock limit, which a loaded machine reaches sooner.
    """
    jobs = list(jobs)
    if ray_address is not None and jobs:
        ray_connect(ray_address)  # connected for the process: DAgger rounds must not restart Ray
        out: list[Demo | None] = [None] * len(jobs)

        def on_result(item: tuple[int, tuple], demo: Demo | None) -> None:
            out[item[0]] = demo

        ray_map(_relabel_numbered, list(enumerate(jobs)), ray_address, on_result)
        return out
    if workers <= 1 or len(jobs) <= 1:
        return [relabel(*j) for j in jobs]
    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_worker_init) as pool:
        return pool.map(_relabel_job, jobs, chunksize=1)


# ---------------------------------------------------------------- expert samples
@dataclass
class ExpertSamples:
    """Expert-labelled agent states, observations packed: 61 bytes (71 with the right-of-way channel) + a few.

    field uint8[M, 61 or 71] (np.packbits of bool[C, 9, 9], C = 6, or 7 for tirl_p); prev uint8[M];
    position int16[M, 2]; label uint8[M]; stage uint8[M].
    """

    field: np.ndarray
    prev: np.ndarray
    position: np.ndarray
    label: np.ndarray
    stage: np.ndarray

    def __len__(self) -> int:
        return len(self.label)

    @classmethod
    def empty(cls, channels: int = CHANNELS) -> ExpertSamples:
        return cls(
            np.zeros((0, (field_bits(channels) + 7) // 8), np.uint8),
            np.zeros(0, np.uint8),
            np.zeros((0, 2), np.int16),
            np.zeros(0, np.uint8),
            np.zeros(0, np.uint8),
        )

    def extend(self, other: ExpertSamples) -> None:
        for name in ("field", "prev", "position", "label", "stage"):
            setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))

    def stage_counts(self, num_stages: int) -> np.ndarray:
        return np.bincount(self.stage, minlength=num_stages)


def pack_fields(field: np.ndarray, rank: np.ndarray | None = None, *extra: np.ndarray) -> np.ndarray:
    """bool[M, 6, 9, 9] (+ rank bool[M, 9, 9] for the 7-channel input, or tirl_m's motion and ctg bool[M, 4, 9, 9]
    as ``extra``) -> packed uint8[M, 61, 71 or 142]."""
    flat = np.asarray(field).reshape(len(field), -1)
    more = ([rank] if rank is not None else []) + list(extra)
    if more:
        flat = np.concatenate([flat] + [np.asarray(a).reshape(len(a), -1) for a in more], axis=1)  # [M, C * 81]
    return np.packbits(flat, axis=1)


def observation_extras(obs, channels: int) -> list[np.ndarray]:
    """The optional channels a ``channels``-channel network reads, from a flat Observation (rank, or motion + ctg)."""
    if channels == CHANNELS + 1:
        return [obs.rank]
    if channels == CHANNELS + 8:
        return [obs.motion, obs.ctg]
    return []


def demo_samples(
    demo: Demo, border: str, keep_idle: float, rng: np.random.Generator, channels: int = CHANNELS
) -> ExpertSamples:
    """Every (time, agent) of a demo as an expert sample; "idle on goal" samples thinned to ``keep_idle``.

    ``channels`` 7 appends the right-of-way channel (robots in view with a lower index) to each field; 14 the motion
    channels (the move each robot made into the state: the plan's previous step, none at t = 0) and the cost-to-go
    window (tirl_m).
    """
    sc, plan = demo.scenario, demo.plan
    T, N = plan.horizon, sc.num_agents
    pos = plan.positions[:T]  # [T, N, 2]: states at which an action was taken
    obs = BatchObserver(border)
    obs.reset(sc.obstacles[None], sc.goals[None])  # static layers once; then one cheap gather per time step
    field = np.concatenate([obs(pos[t][None])[0] for t in range(T)]).reshape(T * N, FIELD_BITS)  # bool[T*N, 486]
    extra = []
    if channels == CHANNELS + 1:
        extra = [outranking(pos).reshape(T * N, FOV * FOV)]  # bool[T*N, 81]
    elif channels == CHANNELS + 8:
        before = np.concatenate([pos[:1], pos[:-1]])  # [T, N, 2]: the frame before each state (t = 0: no move)
        extra = [
            motion(pos, before).reshape(T * N, -1),  # bool[T*N, 324]
            np.concatenate([cost_to_go(obs, pos[t][None])[0] for t in range(T)]).reshape(T * N, -1),
        ]
    prev = np.concatenate([np.full((1, N), STAY), plan.actions[:-1]]).reshape(-1)  # [T*N]
    label = plan.actions.reshape(-1)
    idle = (label == STAY) & np.all(pos == sc.goals[None], axis=-1).reshape(-1)
    keep = ~idle | (rng.random(T * N) < keep_idle)
    return ExpertSamples(
        pack_fields(field[keep], None, *(e[keep] for e in extra)),
        prev[keep].astype(np.uint8),
        pos.reshape(-1, 2)[keep].astype(np.int16),
        label[keep].astype(np.uint8),
        np.full(int(keep.sum()), demo.stage, np.uint8),
    )


def build_samples(
    demos: Sequence[Demo],
    border: str,
    keep_idle: float,
    seed: int,
    progress: bool = True,
    channels: int = CHANNELS,
) -> ExpertSamples:
    """Rebuild the observations of all demos (deterministic in ``seed``)."""

    rng = np.random.default_rng(seed)
    bar = tqdm(demos, desc="expert samples", disable=not progress)
    parts = [demo_samples(d, border, keep_idle, rng, channels) for d in bar]
    out = ExpertSamples.empty(channels)
    if parts:
        out = ExpertSamples(*(np.concatenate([getattr(p, n) for p in parts]) for n in ExpertSamples.__annotations__))
    return out


def unpack_fields(packed: np.ndarray, channels: int = CHANNELS) -> np.ndarray:
    """uint8[B, 61, 71 or 142] -> bool[B, C, 9, 9] (C = 6, 7 with the right-of-way channel, 14 for tirl_m)."""
    return np.unpackbits(packed, axis=1, count=field_bits(channels)).view(bool).reshape(-1, channels, FOV, FOV)


def onehot(actions: np.ndarray) -> np.ndarray:
    return np.eye(NUM_ACTIONS, dtype=bool)[np.asarray(actions, dtype=np.int64)]
