"""Imitative reinforcement learning (TIRL): Double DQN on agent transitions + contrastive imitation of ODrM*.

One update, top to bottom (read :meth:`Trainer.update`):

1. collect ``env_steps_per_update`` steps of the batched grid env with the
   online network, epsilon-greedy per robot (parameter sharing: every robot's
   step is one transition in the replay buffer);
2. L1 = Double DQN loss on a replay minibatch (target network synced every
   ``target_every`` updates);
3. L2 = supervised contrastive imitation loss on a minibatch of expert-labelled
   states (ODrM* demos, plus DAgger relabels of states the learner visited);
4. step AdamW on alpha * L1 + beta * L2.

Every ``val_every`` updates the greedy and the softmax-sampled success on the
current stage's fixed validation set are measured and the curriculum may
advance; every ``checkpoint_every`` updates the whole state (weights,
optimizer, target net, replay buffer, env, curriculum, RNG states, counters,
DAgger demos) is written atomically, so ``resume`` continues exactly.
At the end the sampling temperature is chosen on a final validation set and
the shipped policy checkpoint carries it.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import random
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..atomic import atomic_path, write_text_atomic
from ..cluster import ray_connect
from ..errors import InputError
from ..generate import random_suite
from ..grid import BatchGridEnv
from ..plan import Plan
from ..policy.action_selection import ActionSelection, select_actions
from ..rollout import RepeatDetector, decide
from ..rules import NUM_ACTIONS
from ..scenario import Scenario
from . import dataset as ds
from .config import TrainConfig
from .curriculum import Curriculum, stage_batch
from .model_selection import Outcome, choose
from .relabel import relabel_round
from .replay import ReplayBuffer
from .stream import SampleStream, block_spec, stream_scenario
from .training_state import load_state, save_state

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"


def _scenario_state(sc: Scenario) -> dict:
    return {"obstacles": sc.obstacles, "starts": sc.starts, "goals": sc.goals, "name": sc.name}


def _scenario_from_state(d: dict) -> Scenario:
    return Scenario(d["obstacles"], d["starts"], d["goals"], 1.0, d["name"])


class Trainer:
    """A training run in ``out_dir``; ``Trainer(...).run()`` trains to ``config.updates`` and exports the policy."""

    def __init__(
        self,
        config: TrainConfig,
        out_dir: str | os.PathLike,
        demos_dir: str | os.PathLike | None = None,
        device: str = "cpu",
        resume: bool = False,
        progress: bool = True,
        ray_address: str | None = None,
        workers: int | None = None,
    ) -> None:
        import torch  # lazy: torch only when training

        from .. import policy as pol  # lazy: tirl_phys.policy loads torch

        self.torch = torch
        self.config = config
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.demos_dir = Path(demos_dir) if demos_dir else self.out / "demos"
        if str(device).startswith("cuda") and not torch.cuda.is_available():
            raise InputError("--device cuda: no CUDA device is available (this torch build or machine has no GPU)")
        if str(device) not in ("cpu",) and not str(device).startswith("cuda"):
            raise InputError(f"--device must be cpu, cuda or auto, got {device!r}")
        self.device = torch.device(device)
        self.progress = progress
        # where demos and DAgger relabels run: run-time choices like the device, never in the config or
        # checkpoints, since the results do not depend on them (None: local processes; else a Ray cluster)
        self.ray_address = ray_address
        self.workers = int(workers) if workers else config.demo_workers
        ckpt_path = self.out / CHECKPOINT
        if not resume and ckpt_path.exists():
            raise InputError(f"{ckpt_path} exists: pass --resume to continue that run, or choose another --out")
        state = load_state(ckpt_path) if resume else None
        if state is not None:
            # the total number of updates may change on resume (extend or shorten a run: the cosine LR schedule
            # is stretched from there); anything else must match
            # through from_dict: a run saved before a config field existed compares with that field's default
            saved = TrainConfig.from_dict(state["config"], source=str(ckpt_path)).to_dict()
            saved = {k: v for k, v in saved.items() if k != "updates"}
            if saved != {k: v for k, v in config.to_dict().items() if k != "updates"}:
                raise InputError(f"{ckpt_path}: the run was started with a different config; resume with the same one")
            state["config"] = config.to_dict()

        # --- seeds (explicit; every stream saved in checkpoints)
        random.seed(config.seed)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(np.random.SeedSequence([config.seed, 1]))

        # --- networks and optimiser
        self.net = pol.build_network(config.network, config.network_kwargs, seed=config.seed).to(self.device)
        self.net.eval()  # train mode only inside update(): collection and validation act in eval mode
        self.channels = self.net.in_channels  # 6, or 7 with the right-of-way channel (tirl_p)
        self.target = copy.deepcopy(self.net).eval()
        for p in self.target.parameters():
            p.requires_grad_(False)
        if config.init_from and state is None:
            self._init_from(config.init_from)
        self.opt = torch.optim.AdamW(self.net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
        # inference (collection, validation, DAgger) goes through the same Policy a checkpoint loads into
        self.policy = pol.Policy.from_network(
            self.net, pol.ObservationSpec(border=config.border, channels=self.net.in_channels)
        )

        # --- data
        self.replay = ReplayBuffer(config.replay_capacity, ds.field_bits(self.channels))
        self.curriculum = Curriculum.from_config(config)
        if ray_address is not None:
            # once for the run (left to Ray's exit handler): the demos and every DAgger round use this connection
            ray_connect(ray_address)
        self.stream = None
        self.dagger_demos: list[ds.Demo] = []
        self._dagger_round_sizes: list[int] = []
        if config.data_source == "stream":
            # fresh instances labelled by producer processes while the learner trains (tirl_phys.train.stream);
            # the number of producers is a run-time choice (--workers): blocks are the same whatever it is

            self.stream = SampleStream(
                block_spec(config, self.channels),
                workers=int(workers) if workers is not None else config.stream_workers,
                queue_blocks=config.stream_queue,
                dedup=config.stream_dedup,
            )
            self.demos = []
            self.samples = ds.ExpertSamples.empty(self.channels)
        else:
            if not any(self.demos_dir.glob("stage*_shard*.npz")) or state is None:
                # resumable: finished shards are skipped, so this is cheap when the demos already exist
                ds.generate_demos(
                    config, self.demos_dir, workers=self.workers, progress=progress, ray_address=ray_address
                )
            self.demos = ds.load_demos(self.demos_dir, stages=len(config.stages))
            if not self.demos:
                raise InputError(f"{self.demos_dir}: no solved demonstrations (all instances timed out?)")
            self.samples = ds.build_samples(
                self.demos, config.border, config.keep_idle_fraction, config.seed, progress, self.channels
            )
        # on-policy relabels (DDG, tirl_phys.train.relabel): samples not yet served, consumed once like the stream
        self.relabel_pool = ds.ExpertSamples.empty(self.channels)
        self.relabel_served = 0  # served samples of the current pool
        self.relabels_seen = 0  # relabelled samples served over the run
        self.relabel_stats: list[dict] = []

        # --- counters
        self.updates = 0
        self.env_steps = 0
        self.episodes = 0
        self.episode_successes = 0
        self.train_seconds = 0.0
        self.val_history: list[dict] = []
        self._acc: dict[str, list[float]] = {}
        self.env: BatchGridEnv | None = None
        self._pending: list[dict] = []  # n-step: the steps of the running episode batch, flushed when it ends
        self.best: dict | None = None  # best last-stage validation: {"score", "update", "net"}
        if state is not None:
            self._load(state)
        else:
            self._new_env()
        self.val_sets = [
            random_suite(config.val_seed + s, st.val_side, st.val_agents, 0.3, config.val_cases)
            for s, st in enumerate(config.stages)
        ]

    def _init_from(self, path: str) -> None:
        """Warm start: the weights of a policy checkpoint of the same network (online and target)."""
        from ..policy.policy_file import read_checkpoint  # lazy: policy_file reads torch checkpoints

        ck = read_checkpoint(path)
        src = ck.network()
        if src.name != self.net.name:
            raise InputError(f"init_from {path}: a {src.name} network, the config trains {self.net.name}")
        try:
            self.net.load_state_dict(src.state_dict())
        except RuntimeError as exc:
            raise InputError(f"init_from {path}: the weights do not fit the configured network ({exc})") from None
        self.target.load_state_dict(self.net.state_dict())

    # ------------------------------------------------------------------ network io
    def _tensors(self, field: np.ndarray, prev: np.ndarray, position: np.ndarray):
        """bool[B,6,9,9], int[B], int[B,2] -> the network's input tensors (float, on the device)."""
        t = self.torch
        f = t.from_numpy(np.ascontiguousarray(field, dtype=np.float32)).to(self.device)  # [B, 6, 9, 9]
        p = t.from_numpy(ds.onehot(prev).astype(np.float32)).to(self.device)  # [B, 5]
        x = t.from_numpy(np.asarray(position, dtype=np.float32)).to(self.device)  # [B, 2]
        return f, p, x

    def _q(self, net, field, prev, position):
        return net(*self._tensors(field, prev, position))  # [B, 5]

    def _augment(self, *positions: np.ndarray) -> tuple[np.ndarray, ...]:
        """Shift positions int[B, 2] by one random offset per sample (shared by s and s') into [0, pos_scale).

        Trained sides stop at 40 while the benchmark reaches 80: without this the position input of an 80x80
        map lies outside everything the network saw.  Identity when ``position_augment`` is off.
        """
        if not self.config.position_augment:
            return positions
        scale = int(getattr(self.net.config, "pos_scale", 80))
        top = np.max(np.stack([np.asarray(p) for p in positions]), axis=0)  # [B, 2] largest coordinate
        room = np.maximum(scale - 1 - top, 0)  # [B, 2]
        off = np.floor(self.rng.random(room.shape) * (room + 1)).astype(np.int64)  # [B, 2] uniform in 0..room
        return tuple(np.asarray(p, dtype=np.int64) + off for p in positions)

    # ------------------------------------------------------------------ schedules
    def epsilon(self) -> float:
        c = self.config
        frac = min(1.0, self.updates / max(1, c.eps_decay))
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def learning_rate(self) -> float:
        c = self.config
        if self.updates < c.lr_warmup:
            return c.lr * (self.updates + 1) / c.lr_warmup
        frac = (self.updates - c.lr_warmup) / max(1, c.updates - c.lr_warmup)
        return c.lr * (c.lr_min_ratio + (1 - c.lr_min_ratio) * 0.5 * (1 + math.cos(math.pi * min(1.0, frac))))

    # ------------------------------------------------------------------ collection
    def _new_env(self) -> None:
        c = self.config
        scs = stage_batch(self.curriculum.current, self.rng, c.env_batch, c.density)
        self.env = BatchGridEnv(scs, max_steps=c.env_max_steps or None, border=c.border)

    def collect(self) -> None:
        """One env step of every running scenario; transitions into the replay buffer (n-step: per episode batch)."""
        c = self.config
        env = self.env
        B, N = env.batch_size, env.num_agents
        act = env.active  # [B]
        obs = env.observe()
        flat = obs.flat()
        q = self.policy.q_values(flat).reshape(B, N, NUM_ACTIONS)
        if c.collect_temperature > 0:  # the deployment selection
            actions = select_actions(q, ActionSelection("softmax", c.collect_temperature), self.rng)  # [B, N]
        else:
            actions = np.argmax(q, axis=-1)  # [B, N]
            explore = self.rng.random((B, N)) < self.epsilon()
            actions = np.where(explore, self.rng.integers(0, NUM_ACTIONS, (B, N)), actions)
        nobs, rewards, done, _ = env.step(actions)
        m = np.repeat(act, N)  # agents of scenarios that were running
        nflat = nobs.flat()
        step = dict(
            field=self._pack(flat, m),
            prev=np.argmax(flat.prev_action[m], axis=-1).astype(np.uint8),
            position=flat.position[m].astype(np.int16),
            action=actions.reshape(-1)[m].astype(np.uint8),
            reward=rewards.reshape(-1)[m],
            next_field=self._pack(nflat, m),
            next_position=nflat.position[m].astype(np.int16),
            done=np.repeat(done, N)[m].astype(np.float32),
            discount=np.full(int(m.sum()), c.gamma, np.float32),
        )
        if c.n_step == 1:
            self.replay.add(**step)
        else:
            step["slot"] = np.flatnonzero(m)  # which of the B*N robots each row is
            step["last"] = np.repeat(~env.active, N)[m]  # the robot's episode ended with this step
            self._pending.append(step)
        self.env_steps += int(act.sum())
        if not env.active.any():
            self.episodes += B
            self.episode_successes += int(env.done.sum())
            if c.n_step > 1:
                self._flush_pending()
            self._new_env()

    def _flush_pending(self) -> None:
        """n-step transitions of the finished episode batch into the replay buffer (then forget the steps).

        Row (t, robot): R = sum_{k=0}^{e-t} gamma^k r_{t+k} with e = min(t + n - 1, the robot's last step);
        next state = the one after step e; done = the episode terminated at e; bootstrap discount gamma^(e-t+1).
        """
        c = self.config
        steps, self._pending = self._pending, []
        if not steps:
            return
        T, M = len(steps), self.env.batch_size * self.env.num_agents
        row = np.full((T, M), -1, dtype=np.int64)  # row of (t, robot) in steps[t], -1 if not running
        reward = np.zeros((T, M), np.float32)
        last = np.zeros((T, M), bool)
        for t, st in enumerate(steps):
            row[t, st["slot"]] = np.arange(len(st["slot"]))
            reward[t, st["slot"]] = st["reward"]
            last[t, st["slot"]] = st["last"]
        for t, st in enumerate(steps):
            slot = st["slot"]  # [R]
            ret = np.zeros(len(slot), np.float32)
            end = np.full(len(slot), t, dtype=np.int64)  # e per row
            open_ = np.ones(len(slot), bool)  # the window is still inside the episode
            for k in range(c.n_step):
                if t + k >= T:
                    break
                ret[open_] += np.float32(c.gamma**k) * reward[t + k, slot[open_]]
                end[open_] = t + k
                open_ &= ~last[t + k, slot]
            rows = row[end, slot]  # row of step e of each robot
            nxt = [steps[e] for e in end.tolist()]
            self.replay.add(
                field=st["field"],
                prev=st["prev"],
                position=st["position"],
                action=st["action"],
                reward=ret,
                next_field=np.stack([s["next_field"][r] for s, r in zip(nxt, rows.tolist())]),
                next_position=np.stack([s["next_position"][r] for s, r in zip(nxt, rows.tolist())]),
                done=np.array([s["done"][r] for s, r in zip(nxt, rows.tolist())], np.float32),
                discount=(c.gamma ** (end - t + 1)).astype(np.float32),
            )

    def _pack(self, flat, m: np.ndarray) -> np.ndarray:
        """Packed input fields of ``flat[m]`` (with the right-of-way channel where the net takes it)."""
        return ds.pack_fields(flat.field[m], None, *(e[m] for e in ds.observation_extras(flat, self.channels)))

    # ------------------------------------------------------------------ losses
    def losses(self):
        """(total, L1 or None, L2, expert accuracy) for one update's minibatches."""
        from ..policy import ddqn_loss, supcon_imitation_loss  # lazy: the losses load torch

        t, c = self.torch, self.config
        l1 = None
        if c.alpha > 0 and len(self.replay) >= max(c.learning_starts, c.batch_rl):
            b = self.replay.sample(self.rng, c.batch_rl)
            pos, npos = self._augment(b.position, b.next_position)
            q = self._q(self.net, ds.unpack_fields(b.field, self.channels), b.prev, pos)  # [B, 5]
            with t.no_grad():
                nprev = b.action
                q_next_online = self._q(self.net, ds.unpack_fields(b.next_field, self.channels), nprev, npos)
                q_next_target = self._q(self.target, ds.unpack_fields(b.next_field, self.channels), nprev, npos)
            l1 = ddqn_loss(
                q,
                t.from_numpy(b.action.astype(np.int64)).to(self.device),
                t.from_numpy(b.reward).to(self.device),
                q_next_online,
                q_next_target,
                t.from_numpy(b.done).to(self.device),
                gamma=c.gamma if c.n_step == 1 else t.from_numpy(b.discount).to(self.device),
            )
        efield, eprev, eposition, elabel = self._expert_batch(c.batch_expert)
        (epos,) = self._augment(eposition)
        qe = self._q(self.net, ds.unpack_fields(efield, self.channels), eprev, epos)  # [B, 5]
        labels = t.from_numpy(elabel.astype(np.int64)).to(self.device)
        l2 = supcon_imitation_loss(qe, labels, tau=c.tau)
        acc = float((qe.argmax(-1) == labels).float().mean())
        total = c.beta * l2 + (c.alpha * l1 if l1 is not None else 0.0)
        lce = None
        if c.ce_weight > 0:
            # per-state action loss: the contrastive term ranks states against each other, this one fixes each
            # state's own top action (Q-values as logits)
            lce = t.nn.functional.cross_entropy(qe, labels)
            total = total + c.ce_weight * lce
        self._last_ce = lce
        return total, l1, l2, acc

    def _expert_batch(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(packed field, prev, position, label) of n expert samples.

        Stored demos: drawn at random (with replacement) from all samples.  Stream: the next samples of the
        stream, with up to ``relabel_fraction`` of the batch taken (in order, once) from the on-policy relabels.
        """
        c = self.config
        if self.stream is None:
            limit = len(self.samples)
            if c.expert_follows_curriculum:
                limit = int(self.samples.stage_counts(len(c.stages))[: self.curriculum.stage + 1].sum()) or limit
            idx = self.rng.integers(0, limit, n)
            s = self.samples
            return s.field[idx], s.prev[idx], s.position[idx], s.label[idx]
        r = min(int(c.relabel_fraction * n), len(self.relabel_pool) - self.relabel_served)
        b = self.stream.next_batch(n - r)
        if r <= 0:
            return b.field, b.prev, b.position, b.label
        sl = slice(self.relabel_served, self.relabel_served + r)
        self.relabel_served += r
        self.relabels_seen += r
        p = self.relabel_pool
        cat = np.concatenate
        return (
            cat([b.field, p.field[sl]]),
            cat([b.prev, p.prev[sl]]),
            cat([b.position, p.position[sl]]),
            cat([b.label, p.label[sl]]),
        )

    def update(self) -> dict:
        """One training update (collection + losses + optimiser step); returns its scalars."""
        c = self.config
        for _ in range(c.env_steps_per_update):
            self.collect()
        lr = self.learning_rate()
        for g in self.opt.param_groups:
            g["lr"] = lr
        self.net.train()
        total, l1, l2, acc = self.losses()
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        gnorm = float(self.torch.nn.utils.clip_grad_norm_(self.net.parameters(), c.grad_clip))
        self.opt.step()
        self.net.eval()
        self.updates += 1
        if c.target_tau > 0:
            with self.torch.no_grad():  # soft sync: the target trails the online net smoothly
                for pt, po in zip(self.target.parameters(), self.net.parameters()):
                    pt.mul_(1.0 - c.target_tau).add_(po.detach(), alpha=c.target_tau)
        elif self.updates % c.target_every == 0:
            self.target.load_state_dict(self.net.state_dict())
        lce = getattr(self, "_last_ce", None)
        return {
            "ce": float(lce.detach()) if lce is not None else float("nan"),
            "loss": float(total.detach()),
            "l1_ddqn": float(l1.detach()) if l1 is not None else float("nan"),
            "l2_supcon": float(l2.detach()),
            "expert_acc": acc,
            "grad_norm": gnorm,
            "lr": lr,
        }

    # ------------------------------------------------------------------ validation
    def success(self, scenarios: list[Scenario], temperature: float | None, seed: int) -> tuple[float, float | None]:
        """(success rate, mean steps over successes) of the current network; None temperature = greedy argmax.

        Greedy episodes that are stuck (:class:`~tirl_phys.rollout.RepeatDetector`: the joint state repeats)
        are stopped: a deterministic policy can never leave that cycle.
        """
        env = BatchGridEnv(scenarios, border=self.config.border)
        B, N = env.batch_size, env.num_agents
        rng = np.random.default_rng(seed)
        sel = ActionSelection("greedy") if temperature is None else ActionSelection("softmax", temperature)
        policy = self.policy.with_selection(sel)
        stuck = RepeatDetector(B) if policy.deterministic else None
        for b in range(B) if stuck is not None else ():
            stuck.visit(b, env.positions[b], env.prev_actions[b], 0)
        while env.active.any():
            env.step(decide(policy, env.observe().flat(), rng, B * N).reshape(B, N))
            if stuck is not None:
                for b in np.flatnonzero(env.active):
                    if stuck.visit(b, env.positions[b], env.prev_actions[b], int(env.steps[b])) is not None:
                        env.stop(np.arange(B) == b)
        ok = env.done
        steps = float(env.steps[ok].mean()) if ok.any() else None  # JSON-safe: no successes, no mean
        return float(ok.mean()), steps

    def validate(self) -> dict:
        s = self.curriculum.stage
        scs = self.val_sets[s]
        g, gs = self.success(scs, None, self.config.val_seed)
        p, ps = self.success(scs, self.config.val_temperature, self.config.val_seed)
        rec = {"update": self.updates, "stage": s, "val_greedy": g, "val_greedy_steps": gs}
        rec.update(val_sampled=p, val_sampled_steps=ps, val_temperature=self.config.val_temperature)
        if self.curriculum.last and self.config.export_best:
            # model selection on the validation set (never the DHC test set): the exported weights are the best
            # last-stage validation seen (ties go to the later update), so late-training drift cannot ship
            score = (p, -(ps or 1e9))
            if self.best is None or tuple(self.best["score"]) <= score:
                self.best = {"score": score, "update": self.updates, "net": copy.deepcopy(self.net.state_dict())}
                rec["best"] = True
        moved = self.curriculum.update(self.updates, p)
        if moved:
            rec["advanced"] = moved
            rec["new_stage"] = self.curriculum.stage
            self._new_env()
        self.val_history.append(rec)
        return rec

    def final_validation(self) -> dict:
        """Greedy and per-temperature sampled success on the final validation set; picks the temperature."""
        c = self.config
        res: dict = {"side": c.final_side, "cases": c.final_cases, "seed": c.val_seed + 1000, "agents": {}}
        means = {T: [] for T in c.temperatures}
        outcomes: dict[float, dict[int, Outcome]] = {T: {} for T in c.temperatures}
        greedy = []
        limit = 256 if c.final_side <= 40 else 386  # BatchGridEnv's default step limit for the side
        for n in c.final_agents:
            scs = random_suite(c.val_seed + 1000 + n, c.final_side, n, 0.3, c.final_cases)
            row = {"greedy": self.success(scs, None, c.val_seed)}
            greedy.append(row["greedy"][0])
            for T in c.temperatures:
                row[f"T={T:g}"] = self.success(scs, T, c.val_seed)
                means[T].append(row[f"T={T:g}"][0])
                rate, steps = row[f"T={T:g}"]
                outcomes[T][n] = Outcome(round(rate * len(scs)), len(scs), steps, limit)
            res["agents"][str(n)] = {k: {"success": v[0], "steps": v[1]} for k, v in row.items()}
        # explicit order (train/model_selection.py): solved cases, then solved at the largest team, then fewer steps,
        # then the colder temperature; no tie is broken by float rounding
        best = choose([(T, outcomes[T]) for T in sorted(c.temperatures)])
        res["mean_success"] = {"greedy": float(np.mean(greedy))} | {f"T={T:g}": float(np.mean(means[T])) for T in means}
        res["temperature"] = best
        return res

    # ------------------------------------------------------------------ DAgger
    def dagger(self) -> int:
        """Roll out the learner (softmax sampling) on current-stage scenarios; relabel visited states with ODrM*.

        The relabels run in ``workers`` processes (the same pool size as the demos), or on the Ray
        cluster of ``ray_address``.
        """
        c = self.config
        scs = stage_batch(self.curriculum.current, self.rng, c.dagger_rollouts, c.density)
        env = BatchGridEnv(scs, border=c.border)
        B, N = env.batch_size, env.num_agents
        visited = [env.positions.copy()]
        policy = self.policy.with_selection(ActionSelection("softmax", c.dagger_temperature))
        while env.active.any():
            env.step(decide(policy, env.observe().flat(), self.rng, B * N).reshape(B, N))
            visited.append(env.positions.copy())
        jobs = []
        for b in range(B):
            T = int(env.steps[b])
            for t in self.rng.integers(1, max(2, T + 1), c.dagger_states):
                pos = visited[min(int(t), T)][b]
                if np.all(pos == scs[b].goals):
                    continue
                jobs.append(
                    (
                        scs[b],
                        pos,
                        self.curriculum.stage,
                        c.demo_epsilon,
                        c.dagger_time_limit,
                        c.dagger_fallback,
                        c.demo_expert,
                    )
                )
        new = [d for d in ds.relabel_many(jobs, self.workers, self.ray_address) if d is not None]
        self._add_dagger(new)
        return len(new)

    def relabel(self) -> dict:
        """One DDG round (:mod:`tirl_phys.train.relabel`): roll out at the deployment selection on scenarios of the
        stream's mix, label the windows where the expert's remaining makespan grew most (and revisited states),
        and queue the samples (served once each, at most ``relabel_fraction`` of an expert minibatch)."""
        import dataclasses

        c = self.config
        # scenarios from a block index range the stream itself never reaches (2**40 + round)
        rnd = len(self.relabel_stats)
        spec = dataclasses.replace(self.stream.spec, block=(1 << 40) + rnd)
        first, _ = stream_scenario(spec, 0)
        scs = [first]
        j = 1
        while len(scs) < c.relabel_rollouts and j < 64:  # one batched env: same map shape and team size
            sc, _ = stream_scenario(spec, j)
            j += 1
            if sc.shape == first.shape and sc.num_agents == first.num_agents:
                scs.append(sc)
        policy = self.policy.with_selection(ActionSelection("softmax", c.relabel_temperature))
        samples, stats = relabel_round(
            policy,
            scs,
            self.rng,
            c.border,
            self.channels,
            check_every=c.relabel_check_every,
            steps=c.relabel_steps,
            time_limit=c.relabel_time_limit,
            max_steps=c.env_max_steps or None,
        )
        # drop what was already served from the pool, then queue the new samples
        p = self.relabel_pool
        rest = {k: getattr(p, k)[self.relabel_served :] for k in ds.ExpertSamples.__annotations__}
        self.relabel_pool = ds.ExpertSamples(
            **{k: np.concatenate([rest[k], getattr(samples, k)]) for k in ds.ExpertSamples.__annotations__}
        )
        self.relabel_served = 0
        stats = dict(stats, round=rnd, update=self.updates, side=int(first.shape[0]), agents=first.num_agents)
        self.relabel_stats.append(stats)
        return stats

    def _add_dagger(self, demos: list[ds.Demo]) -> None:
        if not demos:
            return
        self.dagger_demos.extend(demos)
        seed = self.config.seed + 7919 * len(self.dagger_demos)
        c = self.config
        self.samples.extend(ds.build_samples(demos, c.border, c.keep_idle_fraction, seed, False, self.channels))
        if self.config.expert_follows_curriculum:  # keep samples sorted by stage for prefix sampling
            order = np.argsort(self.samples.stage, kind="stable")
            for name in ("field", "prev", "position", "label", "stage"):
                setattr(self.samples, name, getattr(self.samples, name)[order])

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        env = self.env
        return {
            "config": self.config.to_dict(),
            "updates": self.updates,
            "env_steps": self.env_steps,
            "episodes": self.episodes,
            "episode_successes": self.episode_successes,
            "train_seconds": self.train_seconds,
            "val_history": self.val_history,
            "net": self.net.state_dict(),
            "target": self.target.state_dict(),
            "opt": self.opt.state_dict(),
            "replay": self.replay.state_dict(),
            "curriculum": self.curriculum.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_rng": self.torch.get_rng_state(),
            "python_rng": random.getstate(),
            "acc": self._acc,
            "best": self.best,
            "env": {
                "scenarios": [_scenario_state(sc) for sc in env.scenarios],
                "max_steps": env.max_steps,
                **{
                    k: getattr(env, k).copy()
                    for k in ("positions", "prev_positions", "prev_actions", "steps", "done", "truncated")
                },
            },
            "pending": [dict(st) for st in self._pending],
            "dagger_round_sizes": list(self._dagger_round_sizes),
            "stream": self.stream.state_dict() if self.stream is not None else None,
            "relabel_pool": {k: getattr(self.relabel_pool, k) for k in ds.ExpertSamples.__annotations__},
            "relabel_served": self.relabel_served,
            "relabels_seen": self.relabels_seen,
            "relabel_stats": list(self.relabel_stats),
            "dagger_demos": [
                {"scenario": _scenario_state(d.scenario), "positions": d.plan.positions, "stage": d.stage}
                for d in self.dagger_demos
            ],
        }

    def _load(self, s: dict) -> None:
        self.updates, self.env_steps = int(s["updates"]), int(s["env_steps"])
        self.episodes, self.episode_successes = int(s["episodes"]), int(s["episode_successes"])
        self.train_seconds, self.val_history = float(s["train_seconds"]), list(s["val_history"])
        self.net.load_state_dict(s["net"])
        self.target.load_state_dict(s["target"])
        self.opt.load_state_dict(s["opt"])
        self.replay = ReplayBuffer.from_state_dict(s["replay"])
        self.curriculum.load_state_dict(s["curriculum"])
        self._pending = [dict(st) for st in s.get("pending", [])]
        self._acc = {k: list(v) for k, v in s["acc"].items()}
        self.best = s["best"]
        e = s["env"]
        self.env = BatchGridEnv([_scenario_from_state(d) for d in e["scenarios"]], e["max_steps"], self.config.border)
        for k in ("positions", "prev_actions", "steps", "done", "truncated"):
            setattr(self.env, k, e[k].copy())
        self.env.prev_positions = e.get("prev_positions", e["positions"]).copy()  # runs saved before tirl_m

        dag = [
            ds.Demo(_scenario_from_state(d["scenario"]), Plan(d["positions"]), int(d["stage"]))
            for d in s["dagger_demos"]
        ]
        # expert samples grow round by round with per-round seeds: replay the rounds to rebuild them exactly
        k = 0
        for n in s["dagger_round_sizes"]:
            self._add_dagger(dag[k : k + n])
            self._dagger_round_sizes.append(n)
            k += n
        if self.stream is not None:
            self.stream.load_state_dict(s["stream"])
        if s.get("relabel_pool") is not None:
            self.relabel_pool = ds.ExpertSamples(**{k: np.asarray(v) for k, v in s["relabel_pool"].items()})
            # checkpoints written before relabel accounting lack the counters: they start at zero
            self.relabel_served = int(s.get("relabel_served", 0))
            self.relabels_seen = int(s.get("relabels_seen", 0))
            self.relabel_stats = list(s.get("relabel_stats", []))
        # RNG streams last: nothing above may draw from them
        self.rng.bit_generator.state = s["rng"]
        self.torch.set_rng_state(s["torch_rng"])
        random.setstate(s["python_rng"])

    def save_checkpoint(self) -> None:
        save_state(self.out / CHECKPOINT, self.state_dict())

    # ------------------------------------------------------------------ logs
    def _log(self, rec: dict) -> None:
        with open(self.out / METRICS, "a") as f:
            f.write(json.dumps(rec) + "\n")

    def _truncate_log(self) -> None:
        """After a resume, drop log lines written after the checkpoint (they will be produced again)."""
        p = self.out / METRICS
        if not p.exists():
            return
        keep = [
            ln for ln in p.read_text().splitlines() if ln.strip() and json.loads(ln).get("update", 0) <= self.updates
        ]

        write_text_atomic(p, "".join(ln + "\n" for ln in keep))

    def write_reports(self) -> None:
        """metrics.csv and the plots (loss curve as in the paper's Fig. 5, validation success vs updates)."""
        write_reports(self.out)

    # ------------------------------------------------------------------ main loop
    def run(self, stop_after: int | None = None) -> dict:
        """Train until ``config.updates`` (or ``stop_after`` more updates, for tests); export the policy at the end."""

        c = self.config
        self._truncate_log()
        end = c.updates if stop_after is None else min(c.updates, self.updates + stop_after)
        bar = tqdm(
            total=c.updates, initial=self.updates, desc=f"train {c.network}", unit="upd", disable=not self.progress
        )
        t_last = time.perf_counter()
        while self.updates < end:
            rec = self.update()
            for k, v in rec.items():
                self._acc.setdefault(k, []).append(v)
            if self.updates % c.log_every == 0:
                now = time.perf_counter()
                self.train_seconds += now - t_last
                t_last = now
                row = {"update": self.updates, "stage": self.curriculum.stage}
                row.update(
                    {k: float(np.nanmean(v)) if not all(map(math.isnan, v)) else None for k, v in self._acc.items()}
                )
                row.update(
                    eps=self.epsilon(), replay=len(self.replay), env_steps=self.env_steps, episodes=self.episodes
                )
                row.update(train_seconds=round(self.train_seconds, 1))
                if self.stream is not None:
                    st = self.stream
                    row.update(
                        samples_seen=st.samples_seen + self.relabels_seen,
                        relabels_seen=self.relabels_seen,
                        stream_blocks=len(st.block_stats),
                        stream_produced=st.produced,
                        stream_produce_cpu_s=round(st.produce_cpu_s, 1),
                        stream_starved_s=round(st.starved_s, 1),
                    )
                self._acc = {}
                self._log(row)
                bar.set_postfix(loss=f"{row['loss']:.3f}", acc=f"{row['expert_acc']:.2f}", stage=row["stage"])
            if c.relabel_every and self.stream is not None and self.updates % c.relabel_every == 0:
                st = self.relabel()
                self._log({"update": self.updates, **{f"relabel_{k}": v for k, v in st.items()}})
            if c.dagger_every and self.updates % c.dagger_every == 0:
                n = self.dagger()
                self._dagger_round_sizes.append(n)
                self._log({"update": self.updates, "dagger_relabels": n, "expert_samples": len(self.samples)})
            if self.updates % c.val_every == 0 or self.updates == c.updates:
                v = self.validate()
                self._log(v)
                bar.write(
                    f"[{self.updates}] stage {v['stage']}: greedy {v['val_greedy']:.2f}, "
                    f"T={v['val_temperature']:g} {v['val_sampled']:.2f}"
                    + (f" -> stage {v['new_stage']}" if "advanced" in v else "")
                )
            if c.snapshot_every and self.updates % c.snapshot_every == 0:
                self.snapshot()
            if self.updates % c.checkpoint_every == 0 or self.updates == end:
                self.train_seconds += time.perf_counter() - t_last
                t_last = time.perf_counter()
                self.save_checkpoint()
                self.write_reports()
            bar.update(1)
        bar.close()
        if self.stream is not None:
            self.stream.close()  # producers end with the chunk; a later run() restarts them where the stream is
        if self.updates >= c.updates:
            return self.finish()
        return {"updates": self.updates}

    def snapshot(self) -> Path:
        """The current weights as a policy checkpoint (softmax at val_temperature) for external model selection."""
        from ..policy import ActionSelection, ObservationSpec, save_checkpoint  # lazy: loads torch

        path = self.out / "snapshots" / f"policy_u{self.updates:06d}.pt"
        return save_checkpoint(
            path,
            self.net,
            ObservationSpec(border=self.config.border, channels=self.net.in_channels),
            ActionSelection("softmax", float(self.config.val_temperature)),
            extra={"train_config": self.config.name, "updates": self.updates},
            card={"training": {"config_name": self.config.name, "snapshot_update": self.updates}},
        )

    def finish(self) -> dict:
        """Final validation (temperature choice) and the exported policy + summary."""
        from .export import export_policy  # lazy: export loads torch via tirl_phys.policy

        exported = self.updates
        if self.best is not None:
            self.net.load_state_dict(self.best["net"])
            exported = self.best["update"]
        final = self.final_validation()
        summary = {
            "exported_update": exported,
            "config": self.config.name,
            "network": self.config.network,
            "updates": self.updates,
            "env_steps": self.env_steps,
            "train_seconds": round(self.train_seconds, 1),
            "expert_samples": len(self.samples),
            "base_demos": len(self.demos),
            "stream": self.stream.summary() if self.stream is not None else None,
            "dagger_demos": len(self.dagger_demos),
            "stage": self.curriculum.stage,
            "final_validation": final,
        }
        export_policy(self, self.out / "policy.pt", final["temperature"], summary)

        write_text_atomic(self.out / "summary.json", json.dumps(summary, indent=1) + "\n")
        self.write_reports()
        return summary


def write_reports(out: str | os.PathLike) -> None:
    """metrics.csv plus loss.png and validation.png from metrics.jsonl."""
    out = Path(out)
    p = out / METRICS
    if not p.exists():
        return
    rows = [json.loads(ln) for ln in p.read_text().splitlines() if ln.strip()]
    train = [r for r in rows if "loss" in r]
    val = [r for r in rows if "val_greedy" in r]
    for name, table in (("metrics.csv", train), ("validation.csv", val)):
        if table or name == "metrics.csv":  # metrics.csv always exists once metrics do
            keys = list(dict.fromkeys(k for r in table for k in r))
            with atomic_path(out / name) as tmp, open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=keys)
                w.writeheader()
                w.writerows(table)
    import matplotlib  # lazy: matplotlib is optional, only for plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above

    if train:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        u = [r["update"] for r in train]
        for k, lab in (
            ("loss", "total  alpha*L1 + beta*L2 (+ ce_weight*CE)"),
            ("l1_ddqn", "L1 Double DQN"),
            ("l2_supcon", "L2 contrastive"),
            ("ce", "cross-entropy (ce_weight)"),
        ):
            ax.plot(u, [r.get(k) if r.get(k) is not None else np.nan for r in train], label=lab, lw=1)
        ax.set_xlabel("updates")
        ax.set_ylabel("loss")
        ax.set_title("training loss")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        with atomic_path(out / "loss.png", suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
    if val:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        u = [r["update"] for r in val]
        ax.plot(u, [r["val_greedy"] for r in val], "o-", label="greedy (argmax)", ms=3)
        ax.plot(u, [r["val_sampled"] for r in val], "s-", label=f"softmax T={val[-1]['val_temperature']:g}", ms=3)
        for r in val:
            if "advanced" in r:
                ax.axvline(r["update"], color="grey", ls=":", lw=1)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("updates")
        ax.set_ylabel("validation success (current stage)")
        ax.set_title("validation success (dotted: curriculum advances)")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        with atomic_path(out / "validation.png", suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
