"""Model and temperature selection on an own validation set, with an explicit order (no float ties).

A candidate (a checkpoint at one softmax temperature, or greedy) is scored on the same validation
cases per team size.  Candidates are ranked by, in this order:

1. the number of solved cases summed over all team sizes (an integer: two candidates that solve
   the same cases tie exactly, never by float rounding of a mean rate);
2. the number solved at the largest team size (crowds are where policies differ);
3. the mean over team sizes of the average steps of solved cases (lower first; a team size
   without successes counts as the step limit);
4. the candidate listed first (callers list temperatures from cold to warm: less noise wins).

The validation set must be the caller's own (seeded generator cases), never the DHC test set.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Outcome:
    """One candidate on the validation cases of one team size."""

    solved: int
    cases: int
    #: mean steps over solved cases (None when nothing was solved)
    steps: float | None
    #: step limit of these cases (what an unsolved team size counts as in the steps criterion)
    limit: int

    @property
    def rate(self) -> float:
        return self.solved / self.cases if self.cases else 0.0


def rank_key(outcomes: Mapping[int, Outcome]) -> tuple:
    """Sort key (smaller is better) of one candidate's outcomes per team size."""
    if not outcomes:
        raise ValueError("a candidate needs at least one team size")
    total = sum(o.solved for o in outcomes.values())
    largest = outcomes[max(outcomes)].solved
    steps = sum((o.steps if o.steps is not None else float(o.limit)) for o in outcomes.values()) / len(outcomes)
    return (-total, -largest, round(steps, 6))


def choose(candidates: Sequence[tuple[object, Mapping[int, Outcome]]]) -> object:
    """The best candidate's label among ``(label, outcomes per team size)`` pairs, by the module's order.

    All candidates must cover the same team sizes with the same numbers of cases.
    """
    if not candidates:
        raise ValueError("no candidates to choose from")
    first = {n: o.cases for n, o in candidates[0][1].items()}
    for label, oc in candidates:
        if {n: o.cases for n, o in oc.items()} != first:
            raise ValueError(f"candidate {label!r} was validated on other cases than {candidates[0][0]!r}")
    best = min(range(len(candidates)), key=lambda i: (rank_key(candidates[i][1]), i))
    return candidates[best][0]
