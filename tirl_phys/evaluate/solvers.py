"""What ``--solver`` names: a learned policy, a planner, or a hand-written baseline.

- ``policy:PATH``: a checkpoint, loaded with :func:`tirl_phys.policy.load` (or an ONNX export,
  ``PATH.onnx``, run by :class:`tirl_phys.policy.OnnxPolicy`); ``selection`` and ``temperature``
  override the action selection stored in it;
- ``odrmstar[:EPS]`` (inflation, default 10), ``cbs``, ``pibt``, ``priority``, ``lacam[:REFINE]`` (seconds of
  LaCAM* refinement after the first solution, default 0) and ``portfolio[:EPS]`` (ODrM*, then
  LaCAM when ODrM* runs out of time): centralized planners from :func:`tirl_phys.experts.solve`,
  run under a per-case time limit;
- ``greedy`` and ``random``: the baselines of :mod:`tirl_phys.baselines`.

A spec is a small frozen value that travels to worker processes (spawn-safe); each process
builds the policy from it once (:func:`build_policy`, cached).

Runs: a solver is evaluated in run ``"main"`` (as configured; with ``seeds`` seeds when it is
stochastic) and, for a stochastic policy, also in run ``"greedy"``: the same network executed
with argmax (the greedy baseline with first-move tie-breaking), as the training probe showed
the two differ a lot in crowds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ..baselines import BASELINES, GreedyPolicy, RandomPolicy
from ..errors import InputError
from ..experts.solver import EXECUTOR_ALIASES, PlannerSpec, parse_planner, planner_syntax
from ..policy_loader import cached_policy, load_policy
from ..shield import ORDERS, SHIELDS, shielded

RUNS = ("main", "greedy")


@dataclass(frozen=True)
class SolverSpec:
    kind: str  # "policy" | "planner" | "baseline"
    name: str  # checkpoint path, planner name or baseline name
    epsilon: float | None = None  # planners: ODrM*'s inflation
    selection: str | None = None  # policies: override of the checkpoint's selection mode
    temperature: float | None = None  # policies: override of the softmax temperature
    refine: float | None = None  # lacam: seconds of LaCAM* refinement after the first solution
    shield: str | None = None  # policies: collision shield ("pibt": CS-PIBT, needs local priority exchange)
    shield_order: str = "policy"  # how shielded robots rank their actions (tirl_phys.shield.ORDERS)

    @property
    def label(self) -> str:
        """The solver as reports name it."""
        if self.kind == "planner":
            return PlannerSpec(self.name, self.epsilon, self.refine).label
        if self.kind == "policy":
            extra = []
            if self.selection:
                extra.append(self.selection)
            if self.temperature is not None:
                extra.append(f"T={self.temperature:g}")
            if self.shield:
                extra.append(
                    f"shield {self.shield}" + ("" if self.shield_order == "policy" else f"/{self.shield_order}")
                )
            return f"policy:{self.name}" + (f" ({', '.join(extra)})" if extra else "")
        return self.name

    @property
    def batched(self) -> bool:
        return self.kind != "planner"


def parse_solver(
    text: str,
    selection: str | None = None,
    temperature: float | None = None,
    shield: str | None = None,
    shield_order: str = "policy",
) -> SolverSpec:
    """Parse ``--solver`` (see the module docstring); bad input is an InputError."""
    text = str(text).strip()
    if (selection is not None or temperature is not None) and not text.startswith("policy:"):
        raise InputError("--selection and --temperature apply to policy:PATH solvers only")
    if shield is not None:
        if not text.startswith("policy:"):
            raise InputError("--shield applies to policy:PATH solvers only")
        if shield not in SHIELDS:
            raise InputError(f"unknown shield {shield!r} (known: {', '.join(SHIELDS)})")
        if shield_order not in ORDERS:
            raise InputError(f"unknown --shield-order {shield_order!r} (known: {', '.join(ORDERS)})")
    elif shield_order != "policy":
        raise InputError("--shield-order needs --shield")
    if text.startswith("policy:"):
        path = text[len("policy:") :]
        if not path:
            raise InputError("policy:PATH needs a checkpoint path")
        if not Path(path).is_file():
            raise InputError(f"checkpoint {path}: no such file")
        if selection is not None and selection not in ("greedy", "softmax"):
            raise InputError(f"--selection must be greedy or softmax, got {selection!r}")
        if temperature is not None and not temperature > 0:
            raise InputError(f"--temperature must be > 0, got {temperature}")
        return SolverSpec(
            "policy", path, selection=selection, temperature=temperature, shield=shield, shield_order=shield_order
        )
    planner = parse_planner(text)
    if planner is not None:
        return SolverSpec("planner", planner.name, epsilon=planner.epsilon, refine=planner.refine)
    if text in BASELINES:
        return SolverSpec("baseline", text)
    if text.partition(":")[0] in EXECUTOR_ALIASES:  # continuous: it has no grid steps to evaluate here
        raise InputError(
            f"{text} runs on the physical AGVs, not on the grid: use tirl-phys eval-physics --solver {text}"
        )
    known = ", ".join(["policy:PATH", *planner_syntax(), *BASELINES])
    raise InputError(f"unknown solver {text!r} (expected one of: {known})")


def is_deterministic(policy) -> bool:
    """Whether the policy's action is a function of its observation (no sampling).

    A policy says so with a ``deterministic`` attribute, or through its action selection
    (``selection.mode == "greedy"``); anything else is treated as stochastic, which only
    costs the early stop of repeating episodes.
    """
    flag = getattr(policy, "deterministic", None)
    if flag is not None:
        return bool(flag)
    sel = getattr(policy, "selection", None)
    return getattr(sel, "mode", sel) == "greedy"


@lru_cache(maxsize=16)
def build_policy(spec: SolverSpec, run: str = "main"):
    """The PolicyLike for ``spec`` in ``run`` ("main" or "greedy"), built once per process."""
    if spec.kind == "baseline":
        if spec.name == "greedy":
            return GreedyPolicy("first" if run == "greedy" else "random")
        if run == "greedy":
            raise ValueError("the random baseline has no greedy run")
        return RandomPolicy()
    if spec.kind == "policy" and spec.shield:
        return shielded(build_policy(dataclasses.replace(spec, shield=None), run), spec.shield, spec.shield_order)
    if spec.kind == "policy":
        base = cached_policy(spec.name)  # a checkpoint (*.pt: torch) or an ONNX export (*.onnx: onnxruntime)
        sel = base.selection
        changes = {}
        if spec.selection is not None:
            changes["mode"] = spec.selection
        if spec.temperature is not None:
            changes["temperature"] = float(spec.temperature)
        if run == "greedy":
            changes["mode"] = "greedy"
        if not changes:
            return base
        sel = dataclasses.replace(sel, **changes)
        return base.with_selection(sel) if hasattr(base, "with_selection") else load_policy(spec.name, sel)
    raise ValueError(f"{spec.label} is a planner, not a policy")


def runs_for(spec: SolverSpec, greedy_too: bool = True) -> tuple[str, ...]:
    """The runs a solver is evaluated in: ("main",) plus "greedy" for a stochastic policy that has one."""
    if spec.kind == "planner" or not greedy_too:
        return ("main",)
    main = build_policy(spec, "main")
    if is_deterministic(main) or (spec.kind == "baseline" and spec.name == "random"):
        return ("main",)
    return RUNS
