"""Per-case results: one :class:`CaseRecord` per evaluated episode, one JSON line each."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..judge import INVALID, NO_SOLUTION, SOLVED, TIMEOUT

# how an episode ended: the planner statuses of tirl_phys.judge (solved: all agents on their goals at
# the same time within the step limit; timeout: no plan within the time limit, or killed past it;
# no_solution: the planner reported that none exists or failed for another reason; invalid: the judge
# refused the plan) and the episode ends of a policy or a too-long plan
LIMIT = "limit"  # the step limit was reached
REPEAT = "repeat"  # deterministic policy, joint state repeated: it can never succeed; counted at the limit
OVER_LIMIT = "over-limit"  # planner: valid plan, but longer than the step limit
DEADLOCK = "deadlock"  # physics (ORCA): no progress for the deadlock time; counted at the step limit
ENDS = (SOLVED, LIMIT, REPEAT, TIMEOUT, NO_SOLUTION, INVALID, OVER_LIMIT, DEADLOCK)
_OLD_ENDS = {"no-solution": NO_SOLUTION}  # journals written before the statuses were unified


@dataclass(frozen=True)
class CaseRecord:
    """The outcome of one case in one run and seed.

    ``steps`` is the number of joint steps until all agents stood on their goals at once, or the
    step limit for a failure (DHC's convention).  ``soc`` (sum of costs: each agent's last
    arrival at its goal) only for successes.  ``bounces``: agent-steps in which a move was
    refused by the rules (over the whole episode up to the limit; for an episode stopped on a
    repeated joint state, the repeating cycle is extrapolated exactly to the limit).
    """

    run: str  # "main" | "greedy" (see solvers.py)
    seed: int | None  # None for runs without randomness
    map_size: int | str
    agents: int
    case: int  # index of the case in its setting
    name: str
    success: bool
    steps: int
    limit: int
    soc: int | None
    bounces: int
    end: str
    repeat_at: int | None = None  # REPEAT: the step at which the joint state repeated
    period: int | None = None  # REPEAT: length of the cycle
    wall_s: float | None = None  # planners: seconds spent on this case
    detail: str | None = None  # planners: the reason of a failure

    @property
    def key(self) -> tuple:
        return (self.run, self.seed, self.map_size, self.agents, self.case)

    def to_json(self) -> dict:
        return {"kind": "case", **dataclasses.asdict(self)}

    @classmethod
    def from_json(cls, d: dict) -> CaseRecord:
        fields = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in fields}
        if "end" in kw:
            kw["end"] = _OLD_ENDS.get(kw["end"], kw["end"])
        return cls(**kw)


def sort_key(rec: CaseRecord) -> tuple:
    """Stable report order: run, seed, map, team size, case."""
    ms = rec.map_size
    return (
        rec.run != "main",
        -1 if rec.seed is None else rec.seed,
        (0, ms) if isinstance(ms, int) else (1, ms),
        rec.agents,
        rec.case,
    )
