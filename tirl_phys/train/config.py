"""Training configuration: frozen dataclasses with working defaults, loaded from JSON.

A config is named ("paper", "cpu_budget", "session", "tiny": the JSON files in
``tirl_phys/train/configs/``) or given as a path.  It is saved inside every
training checkpoint and shipped policy, so a run can always be traced back to
the exact settings that produced it.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from .family_mix import DEFAULT_MIX, parse_mix

CONFIG_DIR = Path(__file__).with_name("configs")
#: the experts demos can come from: ODrM* (the paper's), or prioritised planning in index order (labels that give
#: way by index, for tirl_p; ODrM* where the index order finds no plan)
DEMO_EXPERTS = ("odrmstar", "priority", "lacam")  # and "lacam:REFINE" (LaCAM* refining for REFINE seconds)
DATA_SOURCES = ("demos", "stream")


def _default_mix() -> tuple:
    return tuple(dict(m) for m in DEFAULT_MIX)


@dataclass(frozen=True)
class StageConfig:
    """One curriculum stage: the scenarios demos are generated on and the learner is trained/validated on."""

    #: map sides drawn uniformly from [lo, hi] (square maps)
    sides: tuple[int, int] = (15, 20)
    #: team sizes drawn uniformly from [lo, hi]
    agents: tuple[int, int] = (2, 8)
    #: number of random instances solved by ODrM* for this stage's expert demonstrations
    demo_instances: int = 100
    #: validation (sampled-action) success at which the curriculum moves on to the next stage
    advance_success: float = 0.9
    #: the curriculum also moves on after this many updates at the stage (0 = never forced); keeps crowds in budget
    max_updates: int = 0
    #: validation scenarios of this stage: side and team size (fixed; drawn with the validation seed)
    val_side: int = 20
    val_agents: int = 8

    def __post_init__(self) -> None:
        object.__setattr__(self, "sides", tuple(int(v) for v in self.sides))
        object.__setattr__(self, "agents", tuple(int(v) for v in self.agents))
        for name in ("sides", "agents"):
            lo, hi = getattr(self, name)
            if not (1 <= lo <= hi):
                raise InputError(f"stage {name} must be [lo, hi] with 1 <= lo <= hi, got [{lo}, {hi}]")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (besides the demo files and the device)."""

    #: config name (recorded in checkpoints and model cards)
    name: str = "default"
    #: master seed: demos, environments, exploration, network init and sampling all derive from it
    seed: int = 0
    #: network registry name ("tirl", "tirl_pe", "res2"); the CLI's --network overrides it
    network: str = "tirl"
    #: keyword overrides for the network's config dataclass (e.g. {"dim": 64, "depth": 2})
    network_kwargs: dict = field(default_factory=dict)
    #: observation border padding the policy is trained with ("wall" or "free")
    border: str = "wall"
    #: obstacle density range [lo, hi] of training scenarios (the DHC test set uses 0.3)
    density: tuple[float, float] = (0.2, 0.4)
    #: curriculum stages, easiest first
    stages: tuple[StageConfig, ...] = (StageConfig(),)

    # ---- expert demonstrations (ODrM*)
    #: the expert that labels demos and DAgger states: "odrmstar" (the paper's), or "priority" (prioritised
    #: planning in index order, ODrM* where that order finds no plan: labels that give way by index, for tirl_p)
    demo_expert: str = "odrmstar"
    #: ODrM* inflation
    demo_epsilon: float = 10.0
    #: ODrM* wall-clock limit per instance (s); instances that time out are skipped and counted
    demo_time_limit: float = 5.0
    #: worker processes that solve demo instances
    demo_workers: int = 2
    #: instances per shard file (a shard is written atomically when complete; resume skips finished shards)
    demo_shard_size: int = 50
    #: fraction of "already on goal and staying" expert samples kept.  1.0 (keep all): thinning them taught
    #: robots to leave their goal (the learning diagnosis: 300-400 goal departures per 40x40/64 episode);
    #: the session configs of the first shipped policies used 0.3
    keep_idle_fraction: float = 1.0
    #: expert samples only from stages <= the current curriculum stage (False: all stages from the start)
    expert_follows_curriculum: bool = False

    # ---- streamed expert data (tirl_phys.train.stream): fresh instances, each sample seen about once
    #: "demos" (the stored ODrM* demo shards, replayed) or "stream" (worker processes label fresh instances of
    #: the stream_families mix into blocks while the learner trains; no demo shards)
    data_source: str = "demos"
    #: the stream's map-family mix: dicts {family: random|maze|warehouse, weight, sides [lo, hi], agents [lo, hi],
    #: density [lo, hi] (random only)}
    stream_families: tuple = field(default_factory=_default_mix)
    #: samples per block (one block holds tens of instances, so a minibatch mixes many)
    stream_block: int = 65536
    #: blocks each worker may hold ready (bounded queue: memory stays flat when the producers run ahead)
    stream_queue: int = 2
    #: producer processes (0 = make blocks in the learner's process)
    stream_workers: int = 1
    #: drop observations (field + previous action) already seen in the stream
    stream_dedup: bool = True

    # ---- on-policy relabels where the policy loses time (DDG; tirl_phys.train.relabel), stream runs only
    #: every this many updates roll the policy out and relabel the windows where it loses time (0 = off)
    relabel_every: int = 0
    #: rollouts per round (scenarios drawn from the stream's mix)
    relabel_rollouts: int = 2
    #: steps between LaCAM checks of the remaining cost (k)
    relabel_check_every: int = 16
    #: steps of the expert's joint plan labelled from the chosen state
    relabel_steps: int = 32
    #: LaCAM time limit per check (s)
    relabel_time_limit: float = 2.0
    #: softmax temperature of the rollouts (the deployment selection)
    relabel_temperature: float = 0.3
    #: largest share of an expert minibatch taken from the relabels (MAPF-GPT-DDG: 25%)
    relabel_fraction: float = 0.25

    # ---- optimisation
    #: total gradient updates
    updates: int = 2000
    #: agent transitions per update for the DDQN term
    batch_rl: int = 256
    #: expert-labelled states per update for the contrastive imitation term
    batch_expert: int = 512
    lr: float = 1e-3
    weight_decay: float = 1e-4
    #: linear warm-up of the learning rate (updates), then cosine decay to lr_min_ratio * lr
    lr_warmup: int = 100
    lr_min_ratio: float = 0.1
    grad_clip: float = 1.0
    #: weight of the Double DQN loss (L1)
    alpha: float = 1.0
    #: weight of the supervised contrastive imitation loss (L2)
    beta: float = 1.0
    #: contrastive temperature tau (0 < tau < 0.2, paper)
    tau: float = 0.1
    gamma: float = 0.99
    #: hard target-network sync period (updates); ignored when target_tau > 0
    target_every: int = 200
    #: soft (Polyak) target sync: target <- (1 - target_tau) * target + target_tau * online after every update
    #: (0 = the hard sync every target_every updates)
    target_tau: float = 0.0
    #: weight of a per-state cross-entropy term on the expert action (Q-values as logits) beside L2; it holds the
    #: per-state action that the contrastive loss only ranks (the loss probes: robust to warmer sampling)
    ce_weight: float = 0.0
    #: shift every training position by a random offset so positions cover the whole [0, pos_scale) range of
    #: 80x80 maps, not only the trained sides' (the policy is local: its absolute position must not matter)
    position_augment: bool = False
    #: start from the weights of this policy checkpoint (same network); "" = fresh initialisation
    init_from: str = ""
    #: export a policy snapshot (snapshots/policy_uNNNNNN.pt, softmax at val_temperature) every this many
    #: updates for model selection on an own validation set (0 = off)
    snapshot_every: int = 0

    # ---- experience collection (DDQN)
    #: n-step returns for the DDQN term: target = sum_{k<n} gamma^k r_{t+k} + gamma^n Q(s_{t+n}) (cut at the
    #: episode's end).  1 = the paper's one-step target.  Longer returns carry the value of a wait that lets a
    #: neighbour pass (its pay-off comes several steps later) without relying on a bootstrapped guess
    n_step: int = 1
    #: action selection while collecting: 0 = epsilon-greedy (the paper's); > 0 = softmax sampling at this
    #: temperature, the deployment selection (greedy rollouts deadlock in crowds and teach nothing about them)
    collect_temperature: float = 0.0
    #: scenarios stepped together by the batched env
    env_batch: int = 4
    #: env steps between updates (each step adds env_batch * N transitions)
    env_steps_per_update: int = 1
    #: episode step limit during collection (0 = the benchmark default 256/386)
    env_max_steps: int = 0
    replay_capacity: int = 100_000
    #: updates use the DDQN term only once the replay holds this many transitions
    learning_starts: int = 2000
    #: epsilon-greedy exploration, linear from start to end over decay updates
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay: int = 1000

    # ---- DAgger-style relabelling
    #: every this many updates roll out the learner (softmax sampling) and relabel visited states with ODrM* (0 = off)
    dagger_every: int = 0
    #: rollouts per DAgger round (scenarios of the current stage)
    dagger_rollouts: int = 4
    #: visited joint states relabelled per rollout
    dagger_states: int = 2
    #: ODrM* time limit per relabelled state (s)
    dagger_time_limit: float = 1.0
    #: softmax temperature of the rollouts (set it to the deployment temperature, val_temperature)
    dagger_temperature: float = 1.0
    #: planner that relabels a visited state where ODrM* times out ("lacam"; "" drops such jam states)
    dagger_fallback: str = "lacam"

    # ---- validation, checkpoints, logs
    val_every: int = 500
    val_cases: int = 16
    #: the validation set's own seed (never the DHC test set)
    val_seed: int = 12345
    #: softmax temperature of the sampled validation during training
    val_temperature: float = 1.0
    #: final validation (temperature selection): side, team sizes, cases per team size
    final_side: int = 40
    final_agents: tuple[int, ...] = (8, 32, 64)
    final_cases: int = 16
    #: candidate temperatures; the best mean sampled success on the final validation set is shipped
    temperatures: tuple[float, ...] = (0.5, 1.0, 1.5)
    #: export the weights of the best last-stage validation (sampled success, then fewer steps), not the last ones
    export_best: bool = True
    checkpoint_every: int = 500
    log_every: int = 50

    def __post_init__(self) -> None:
        object.__setattr__(self, "density", tuple(float(v) for v in self.density))
        object.__setattr__(
            self, "stages", tuple(s if isinstance(s, StageConfig) else StageConfig(**s) for s in self.stages)
        )
        object.__setattr__(self, "final_agents", tuple(int(v) for v in self.final_agents))
        object.__setattr__(self, "temperatures", tuple(float(v) for v in self.temperatures))
        object.__setattr__(self, "network_kwargs", dict(self.network_kwargs))
        if not self.stages:
            raise InputError("config needs at least one curriculum stage")
        if not 0 < self.tau < 1:
            raise InputError(f"tau must be in (0, 1), got {self.tau}")
        if self.border not in ("wall", "free"):
            raise InputError(f"border must be 'wall' or 'free', got {self.border!r}")
        if not 0.0 <= self.target_tau <= 1.0:
            raise InputError(f"target_tau must be in [0, 1], got {self.target_tau}")
        if self.dagger_fallback not in ("", "lacam", "portfolio", "pibt"):
            raise InputError(f"dagger_fallback must be '', lacam, portfolio or pibt, got {self.dagger_fallback!r}")
        if self.demo_expert not in DEMO_EXPERTS and not _is_lacam_refine(self.demo_expert):
            raise InputError(
                f"demo_expert must be one of {', '.join(DEMO_EXPERTS)} or lacam:REFINE (seconds), "
                f"got {self.demo_expert!r}"
            )
        if self.data_source not in DATA_SOURCES:
            raise InputError(f"data_source must be one of {', '.join(DATA_SOURCES)}, got {self.data_source!r}")
        object.__setattr__(self, "stream_families", tuple(dict(m) for m in self.stream_families))
        try:
            parse_mix(self.stream_families)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        if self.stream_block < 1 or self.stream_queue < 1 or self.stream_workers < 0:
            raise InputError("stream_block and stream_queue must be >= 1, stream_workers >= 0")
        if not (isinstance(self.n_step, int) and self.n_step >= 1):
            raise InputError(f"n_step must be an integer >= 1, got {self.n_step!r}")
        if self.collect_temperature < 0:
            raise InputError(f"collect_temperature must be >= 0, got {self.collect_temperature}")
        if self.ce_weight < 0:
            raise InputError(f"ce_weight must be >= 0, got {self.ce_weight}")
        if self.updates < 1 or self.checkpoint_every < 1:
            raise InputError("updates and checkpoint_every must be positive")

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, d: dict, source: str = "config") -> TrainConfig:
        if not isinstance(d, dict):
            raise InputError(f"{source}: expected a JSON object")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError(f"{source}: unknown key(s) {', '.join(unknown)}")
        stage_keys = {f.name for f in dataclasses.fields(StageConfig)}
        for k, st in enumerate(d.get("stages", [])):
            bad = sorted(set(st) - stage_keys) if isinstance(st, dict) else ["<not an object>"]
            if bad:
                raise InputError(f"{source}: stage {k}: unknown key(s) {', '.join(bad)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise InputError(f"{source}: {exc}") from None


def _is_lacam_refine(expert: str) -> bool:
    if not expert.startswith("lacam:"):
        return False
    try:
        return float(expert.split(":", 1)[1]) >= 0
    except ValueError:
        return False


def available_configs() -> list[str]:
    return sorted(p.stem for p in CONFIG_DIR.glob("*.json"))


def load_config(name_or_path: str) -> TrainConfig:
    """A committed config by name ("session") or a JSON file path."""
    p = Path(name_or_path)
    if not p.suffix and not p.exists():
        p = CONFIG_DIR / f"{name_or_path}.json"
        if not p.exists():
            raise InputError(f"unknown config {name_or_path!r}; committed configs: {', '.join(available_configs())}")
    if not p.exists():
        raise InputError(f"{p}: no such config file")
    try:
        d = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    d.setdefault("name", p.stem)
    return TrainConfig.from_dict(d, source=str(p))
