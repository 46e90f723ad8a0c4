"""A grid plan as VDA 5050 orders with a release horizon: robots only hold what they may enter.

:class:`OrderBook` turns a :class:`~tirl_phys.plan.Plan` into one order per robot: its cells (waits removed)
as nodes ``r{row}c{col}`` (sequenceIds 0, 2, 4, ...; edges 1, 3, ...) in the map frame of
:mod:`tirl_phys.frames`.  Which nodes are *released* (the base) follows the plan's Action Dependency Graph
(:class:`~tirl_phys.physics.executors.ActionDependencyGraph`, the ``adg`` executor's): robot i's move into cell c
is released once every robot j that occupies c earlier in the plan has *traversed the node after c* (its
state's ``lastNodeSequenceId``), so i never holds a cell another robot still has to leave; a rotation cycle's
moves are released together.  Everything else is the horizon (``released: false``), sent so a vehicle
knows its path, and released by order updates (orderUpdateId + 1, the stitching node first) as the
vehicles report progress.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np

from ..physics.executors import ActionDependencyGraph
from ..plan import Plan
from ..scenario import Scenario
from .messages import DEFAULT_MANUFACTURER, Headers, order_graph, order_message, outgoing
from .schema import check

DEVIATION = 0.05  # m: allowedDeviationXY of the nodes (a robot's estimate within it has traversed the node)


@dataclass(frozen=True)
class Release:
    """What releases robot ``robot``'s node ``sequence_id``: every (serial, lastNodeSequenceId >= value)."""

    robot: int
    sequence_id: int
    needs: tuple[tuple[int, int], ...]  # (robot j, j's node sequenceId j must have traversed)
    group: int = -1


class OrderBook:
    """Per-robot orders of a plan and their release state (``progress``: nodes each robot traversed)."""

    def __init__(self, scenario: Scenario, plan: Plan, serials, manufacturer: str = DEFAULT_MANUFACTURER,
                 version: str = "2.1.0", order_prefix: str | None = None, deviation: float = DEVIATION):  # fmt: skip
        self.scenario, self.plan = scenario, plan
        self.serials = tuple(serials)
        self.manufacturer, self.version, self.deviation = manufacturer, version, deviation
        self.graph = ActionDependencyGraph.from_plan(plan)
        N = plan.num_agents
        starts = plan.positions[0]
        self.paths = [
            [tuple(int(v) for v in starts[i])] + [tuple(int(v) for v in mv.dst) for mv in self.graph.moves[i]]
            for i in range(N)
        ]
        prefix = order_prefix if order_prefix is not None else f"{scenario.name}-{int(time.time() * 1000)}"
        self.order_ids = [f"{prefix}-{s}" for s in self.serials]
        self.headers = [Headers() for _ in range(N)]
        self.released = np.zeros(N, dtype=np.int64)  # moves released per robot
        self.progress = np.zeros(N, dtype=np.int64)  # moves completed (from lastNodeSequenceId)
        self.update_ids = np.zeros(N, dtype=np.int64)
        self._stitch = np.zeros(N, dtype=np.int64)  # path index of each robot's last sent base node
        # robot j -> the robots with a move waiting for j (and the members of their groups): who a report of j
        # may release
        self._waiting_on: list[set[int]] = [set() for _ in range(N)]
        for i, ms in enumerate(self.graph.moves):
            for mv in ms:
                for j, _ in mv.deps:
                    self._waiting_on[j].add(i)
                    if mv.group >= 0:
                        self._waiting_on[j].update(r for r, _ in self.graph.groups[mv.group])
        self._advance()

    # ------------------------------------------------------------------ release logic
    def releases(self) -> list[Release]:
        """Every node's release condition (the ADG in VDA 5050 terms: other vehicles' lastNodeSequenceId)."""
        out = []
        for i, moves in enumerate(self.graph.moves):
            for mv in moves:
                needs = tuple((j, 2 * (L + 1)) for j, L in mv.deps if L >= 0)
                out.append(Release(i, 2 * (mv.index + 1), needs, mv.group))
        return out

    def _dep_met(self, i: int, k: int) -> bool:
        return all(L >= 0 and self.progress[j] >= L + 1 for j, L in self.graph.moves[i][k].deps)

    def _advance(self, candidates=None) -> list[int]:
        """Release the moves whose dependencies are met (of ``candidates``, default every robot); the robots
        whose base grew.  Releasing changes no progress, so one pass per robot suffices; a rotation group is
        released when its last member becomes ready."""
        moves, grown = self.graph.moves, set()
        for i in range(len(moves)) if candidates is None else sorted(candidates):
            while int(self.released[i]) < len(moves[i]):
                k = int(self.released[i])
                mv = moves[i][k]
                if mv.group >= 0:
                    members = self.graph.groups[mv.group]
                    if not all(self.released[r] == kk and self._dep_met(r, kk) for r, kk in members):
                        break
                    for r, _ in members:
                        self.released[r] += 1
                        grown.add(r)
                    # a member other than i may continue now: its next moves are looked at below
                    grown.update(self._advance({r for r, _ in members if r != i}))
                elif self._dep_met(i, k):
                    self.released[i] += 1
                    grown.add(i)
                else:
                    break
        return sorted(grown)

    def report(self, i: int, last_node_sequence_id: int) -> list[int]:
        """Robot ``i`` has traversed node ``last_node_sequence_id``: the robots whose base grew as a result."""
        done = last_node_sequence_id // 2
        if done <= self.progress[i]:
            return []
        self.progress[i] = min(done, len(self.graph.moves[i]))
        return self._advance(self._waiting_on[i])

    def finished(self) -> bool:
        return all(int(self.progress[i]) >= len(m) for i, m in enumerate(self.graph.moves))

    # ------------------------------------------------------------------ messages
    def order(self, i: int, update: bool = False) -> dict:
        """Robot ``i``'s order (wire form, validated): the first one, or with ``update`` the next order update
        (from the stitching node: the last node the previous base ended on)."""
        sc = self.scenario
        path = self.paths[i]
        released_nodes = int(self.released[i]) + 1
        if update:
            self.update_ids[i] += 1
            first = int(self._stitch[i])
        else:
            first = 0
        cells = path[first:]
        nodes, edges = order_graph(cells, 2 * first, released_nodes - first, sc.shape, sc.cell_size, sc.name,
                                   self.deviation)  # fmt: skip
        header = self.headers[i].header("order", self.manufacturer, self.serials[i], self.version)
        msg = order_message(header, self.order_ids[i], int(self.update_ids[i]), nodes, edges)
        self._stitch[i] = released_nodes - 1
        return check(outgoing(msg, "order", self.version), "order", self.version, self.serials[i])

    def export(self) -> dict:
        """Every robot's first order and the release conditions of the rest (``export-vda5050``)."""
        releases = []
        for r in self.releases():
            cell = self.paths[r.robot][r.sequence_id // 2]
            after = [{"serialNumber": self.serials[j], "lastNodeSequenceId": q} for j, q in r.needs]
            releases.append({"serialNumber": self.serials[r.robot], "orderId": self.order_ids[r.robot],
                             "sequenceId": r.sequence_id, "nodeId": f"r{cell[0]}c{cell[1]}", "after": after,
                             "group": r.group})  # fmt: skip
        return {"orders": {s: self.order(i) for i, s in enumerate(self.serials)}, "releases": releases}


def dumps(message: dict) -> str:
    return json.dumps(message, indent=1) + "\n"
