"""The paper's published benchmark figures (TIRL Table III), kept as data with their source.

``paper_table3.json`` (beside this module) holds the average steps over successful episodes of
ODrM* (eps = 10) and TIRL on the DHC test set.  TIRL gives success rates only in figures, so
there are none to compare against numerically; reports say so.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources


@lru_cache(maxsize=1)
def table3() -> dict:
    """The raw JSON (source, metric, notes, ``average_steps[solver][map side] = [per team size]``)."""
    return json.loads((resources.files(__package__) / "paper_table3.json").read_text())


def paper_steps(map_size, agents: int) -> dict[str, float]:
    """{solver: average steps} that Table III gives for one DHC setting ({} if it gives none)."""
    t = table3()
    if agents not in t["agents"]:
        return {}
    k = t["agents"].index(agents)
    out = {}
    for solver, by_size in t["average_steps"].items():
        row = by_size.get(str(map_size))
        if row is not None:
            out[solver] = float(row[k])
    return out


def paper_solvers() -> list[str]:
    return list(table3()["average_steps"])
