"""One VDA 5050 vehicle's order logic (section 6.6 of the 2.1.0 text), free of MQTT and physics.

:class:`VehicleLogic` holds what the standard's ``state`` reports: the order and update ids, the remaining
``nodeStates`` / ``edgeStates`` (base and horizon), ``lastNodeId`` / ``lastNodeSequenceId``, the action states
and the errors.  ``receive_order`` follows figure 8: a new order is taken only when the vehicle is not executing
one and stands within the first node's deviation range; an update of the running order only when its first
node is the stitching node (the last base node, by nodeId and sequenceId); a lower orderUpdateId is refused
(``orderUpdateError``), an equal one ignored.  Anything the vehicle cannot drive is refused before it touches
the buffer: malformed (``validationError``, from the schema), nodes off the map, on an obstacle or on another
map, unsupported actions or a broken graph (``orderError`` with the fields as references), edges through an
obstacle or a first node out of reach (``noRouteError``).  Such a warning is reported until an order is taken.

The physics side asks :meth:`route` for the released nodes ahead and calls :meth:`traverse` as the robot
passes each one (node actions then finish; the edge before it is left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario

#: node / edge actions the simulated vehicle performs (both finish when the robot has traversed the node)
NODE_ACTIONS = ("finePositioning", "logReport")
MAX_INSTANT_STATES = 32  # instant action states reported (the most recent)
DEFAULT_DEVIATION = 0.05  # m: a node with allowedDeviationXY 0 (or none) counts as reached within this


@dataclass(frozen=True)
class RouteNode:
    """A released node ahead of the robot: sequenceId, nodeId, position (m), traversal radius (m)."""

    sequence_id: int
    node_id: str
    xy: tuple[float, float]
    deviation: float
    theta: float | None = None


class OrderRejected(Exception):
    """An order (or update) the vehicle does not take: ``error`` is the state's error entry."""

    def __init__(self, error: dict):
        super().__init__(error.get("errorDescription", error["errorType"]))
        self.error = error


def error(kind: str, description: str, refs: dict | None = None, level: str = "WARNING") -> dict:
    return {
        "errorType": kind,
        "errorReferences": [{"referenceKey": k, "referenceValue": str(v)} for k, v in (refs or {}).items()],
        "errorDescription": description,
        "errorLevel": level,
    }


class VehicleLogic:
    """Order buffer, node/edge/action states and errors of one vehicle on ``scenario``'s map (``map_id``)."""

    def __init__(self, serial: str, scenario: Scenario, map_id: str):
        self.serial = serial
        self.scenario = scenario
        self.map_id = map_id
        self.order_id = ""
        self.update_id = 0
        self.nodes: list[dict] = []  # nodeStates: nodes still to traverse (base then horizon), sequence order
        self.edges: list[dict] = []
        self.last_node_id = ""
        self.last_node_seq = 0
        self.action_states: dict[str, dict] = {}  # order actions (node / edge), insertion order
        self.instant_states: dict[str, dict] = {}
        self.errors: list[dict] = []
        self.paused = False
        self.cancelling: str | None = None  # actionId of a cancelOrder waiting for the robot to stand still
        self.cancelled = False  # the order was cancelled: a further cancelOrder finds no order
        self.traversed: list[tuple[int, str]] = []  # (sequenceId, nodeId) in the order they were passed
        self.changed = True  # an event since the last state message
        self.revision = 0  # counts the orders and updates taken (the route may have changed)

    # ------------------------------------------------------------------ queries
    def executing(self) -> bool:
        """Figure 8 (3): nodes left (base or horizon) or an order action neither FINISHED nor FAILED."""
        return bool(self.nodes) or any(
            a["actionStatus"] not in ("FINISHED", "FAILED") for a in self.action_states.values()
        )

    def route(self) -> list[RouteNode]:
        """The released nodes ahead, in sequence order (stops at the first unreleased one)."""
        out = []
        for n in self.nodes:
            if not n["released"]:
                break
            p = n["nodePosition"]
            dev = float(p.get("allowedDeviationXY") or 0.0) or DEFAULT_DEVIATION
            out.append(RouteNode(n["sequenceId"], n["nodeId"], (float(p["x"]), float(p["y"])), dev, p.get("theta")))
        return out

    def has_horizon(self) -> bool:
        return any(not n["released"] for n in self.nodes)

    # ------------------------------------------------------------------ orders
    def reject(self, err: dict) -> None:
        """Report ``err`` (replacing an earlier order warning of the same type); the buffer is not touched."""
        self.errors = [e for e in self.errors if e["errorType"] != err["errorType"]] + [err]
        self.changed = True

    def receive_order(self, order: dict, xy: np.ndarray) -> bool:
        """Take ``order`` (canonical, schema-valid) or refuse it (OrderRejected, also recorded in ``errors``).

        ``xy``: where the robot believes it is (m).  Returns False for a duplicate (same id and update id)."""
        try:
            return self._receive(order, np.asarray(xy, dtype=np.float64))
        except OrderRejected as exc:
            self.reject(exc.error)
            raise

    def _receive(self, order: dict, xy: np.ndarray) -> bool:
        oid, uid = order["orderId"], int(order["orderUpdateId"])
        refs = {"orderId": oid, "orderUpdateId": uid, "headerId": order["headerId"], "topic": "order"}
        nodes = sorted(order["nodes"], key=lambda n: n["sequenceId"])
        edges = sorted(order["edges"], key=lambda e: e["sequenceId"])
        self._check_graph(nodes, edges, refs)
        first = nodes[0]
        if oid == self.order_id and not self.cancelled:
            if uid < self.update_id:
                raise OrderRejected(
                    error("orderUpdateError", f"orderUpdateId {uid} is older than {self.update_id}", refs)
                )
            if uid == self.update_id:
                return False  # a resend (section 6.6.4.3): ignored
            if self.executing():
                stitch = next((n for n in reversed(self.nodes) if n["released"]), None)
                want = (
                    (stitch["nodeId"], stitch["sequenceId"])
                    if stitch is not None
                    else (self.last_node_id, self.last_node_seq)
                )
            else:
                want = (self.last_node_id, self.last_node_seq)
            if (first["nodeId"], first["sequenceId"]) != want:
                raise OrderRejected(
                    error(
                        "orderUpdateError",
                        f"the update's first node {first['nodeId']} (sequenceId {first['sequenceId']}) is not the "
                        f"stitching node {want[0]} (sequenceId {want[1]})",
                        {**refs, "nodeId": first["nodeId"]},
                    )
                )
            # the horizon is replaced; the stitching node keeps its first contents
            self.nodes = [n for n in self.nodes if n["released"]]
            self.edges = [e for e in self.edges if e["released"]]
            self.nodes += [self._state_node(n) for n in nodes if n["sequenceId"] > want[1]]
            self.edges += [self._state_edge(e) for e in edges if e["sequenceId"] > want[1]]
            self._add_actions(nodes[1:], edges)
        else:
            if self.executing():
                raise OrderRejected(
                    error(
                        "orderError",
                        f"new order {oid} while order {self.order_id} is still running (cancel it first)",
                        refs,
                    )
                )
            p = first["nodePosition"]
            dev = float(p.get("allowedDeviationXY") or 0.0) or DEFAULT_DEVIATION
            dist = math.hypot(float(p["x"]) - xy[0], float(p["y"]) - xy[1])
            if dist > dev:
                raise OrderRejected(
                    error(
                        "noRouteError",
                        f"the first node {first['nodeId']} is {dist:.3f} m from the vehicle (deviation {dev:g} m)",
                        {**refs, "nodeId": first["nodeId"]},
                    )
                )
            self.order_id, self.cancelled = oid, False
            self.action_states = {}
            self.nodes = [self._state_node(n) for n in nodes[1:]]
            self.edges = [self._state_edge(e) for e in edges]
            self._add_actions(nodes, edges)
            # the first node is trivially reached: traversed now (its actions finish)
            self.last_node_id, self.last_node_seq = first["nodeId"], first["sequenceId"]
            self.traversed.append((first["sequenceId"], first["nodeId"]))
            self._finish(a["actionId"] for a in first["actions"])
        self.update_id = uid
        self.revision += 1
        self.errors = [e for e in self.errors if e["errorType"] not in ORDER_ERRORS]
        self.changed = True
        return True

    def _check_graph(self, nodes: list[dict], edges: list[dict], refs: dict) -> None:
        sc = self.scenario
        if not nodes:
            raise OrderRejected(error("orderError", "the order has no nodes", {**refs, "field": "nodes"}))
        if len(edges) != len(nodes) - 1:
            raise OrderRejected(
                error("orderError", f"{len(nodes)} nodes need {len(nodes) - 1} edges, got {len(edges)}", refs)
            )
        s0 = nodes[0]["sequenceId"]
        if s0 % 2:
            raise OrderRejected(error("orderError", f"node sequenceIds are even, got {s0}", refs))
        base = True
        for k, n in enumerate(nodes):
            where = {**refs, "nodeId": n["nodeId"], "sequenceId": n["sequenceId"]}
            if n["sequenceId"] != s0 + 2 * k:
                raise OrderRejected(error("orderError", f"node {n['nodeId']}: sequenceId out of order", where))
            if n["released"] and not base:
                raise OrderRejected(error("orderError", f"released node {n['nodeId']} after the horizon", where))
            base = base and n["released"]
            if k == 0 and not n["released"]:
                raise OrderRejected(error("orderError", "the first node is not released", where))
            p = n.get("nodePosition")
            if p is None:
                raise OrderRejected(
                    error("orderError", f"node {n['nodeId']} has no nodePosition (this vehicle needs one)", where)
                )
            if p["mapId"] != self.map_id:
                raise OrderRejected(
                    error("orderError", f"node {n['nodeId']} is on map {p['mapId']!r}, not {self.map_id!r}", where)
                )
            if not self._free(float(p["x"]), float(p["y"])):
                raise OrderRejected(
                    error(
                        "orderError",
                        f"node {n['nodeId']} at ({p['x']:g}, {p['y']:g}) m is off the map or on an obstacle "
                        f"({sc.shape[0]}x{sc.shape[1]} cells of {sc.cell_size:g} m)",
                        {**where, "field": "nodePosition"},
                    )
                )
            for a in n["actions"]:
                if a["actionType"] not in NODE_ACTIONS:
                    raise OrderRejected(
                        error(
                            "orderError",
                            f"action {a['actionType']} is not supported on node {n['nodeId']}",
                            {**where, "actionId": a["actionId"]},
                        )  # fmt: skip
                    )
        for k, e in enumerate(edges):
            a, b = nodes[k], nodes[k + 1]
            where = {**refs, "edgeId": e["edgeId"], "sequenceId": e["sequenceId"]}
            if (
                e["sequenceId"] != a["sequenceId"] + 1
                or e["startNodeId"] != a["nodeId"]
                or (e["endNodeId"] != b["nodeId"])
            ):
                raise OrderRejected(
                    error("orderError", f"edge {e['edgeId']} does not join {a['nodeId']} and {b['nodeId']}", where)
                )
            if e["released"] != b["released"]:
                raise OrderRejected(error("orderError", f"edge {e['edgeId']}: released differs from its end", where))
            for act in e["actions"]:
                if act["actionType"] not in NODE_ACTIONS:
                    raise OrderRejected(
                        error(
                            "orderError",
                            f"action {act['actionType']} is not supported on edge {e['edgeId']}",
                            {**where, "actionId": act["actionId"]},
                        )  # fmt: skip
                    )
        bad = self._blocked_edges(nodes)
        if bad:
            e = edges[bad[0]]
            where = {**refs, "edgeId": e["edgeId"], "sequenceId": e["sequenceId"]}
            raise OrderRejected(
                error("noRouteError", f"edge {e['edgeId']} crosses an obstacle or leaves the map", where)
            )

    def _free(self, x: float, y: float) -> bool:
        return bool(self._free_points(np.array([[x, y]], dtype=np.float64))[0])

    def _free_points(self, pts: np.ndarray) -> np.ndarray:
        """Which points float[K, 2] (m) lie on the map and on a free cell -> bool[K]."""
        sc = self.scenario
        H, W = sc.shape
        c = sc.cell_size
        inside = (pts[:, 0] >= 0) & (pts[:, 0] < W * c) & (pts[:, 1] >= 0) & (pts[:, 1] < H * c)
        col = np.clip(np.floor(pts[:, 0] / c).astype(np.int64), 0, W - 1)
        row = np.clip(H - 1 - np.floor(pts[:, 1] / c).astype(np.int64), 0, H - 1)
        return inside & ~sc.obstacles[row, col].astype(bool)

    def _blocked_edges(self, nodes: list[dict]) -> list[int]:
        """Indices of the straight edges between consecutive nodes that leave free cells (sampled every tenth of a
        cell, all edges at once)."""
        if len(nodes) < 2:
            return []
        p = np.array([[n["nodePosition"]["x"], n["nodePosition"]["y"]] for n in nodes], dtype=np.float64)  # [K, 2]
        a, b = p[:-1], p[1:]
        n = max(2, int(math.ceil(float(np.hypot(*(b - a).T).max()) / (0.1 * self.scenario.cell_size))) + 1)
        t = np.linspace(0.0, 1.0, n)[None, :, None]
        pts = a[:, None] + (b - a)[:, None] * t  # [K-1, n, 2]
        ok = self._free_points(pts.reshape(-1, 2)).reshape(len(a), n).all(axis=1)
        return np.flatnonzero(~ok).tolist()

    @staticmethod
    def _state_node(n: dict) -> dict:
        s = {k: n[k] for k in ("nodeId", "sequenceId", "released")}
        p = n["nodePosition"]
        s["nodePosition"] = {k: p[k] for k in ("x", "y", "theta", "mapId", "allowedDeviationXY") if k in p}
        if "nodeDescription" in n:
            s["nodeDescription"] = n["nodeDescription"]
        # what the state reports of it, built once (the state goes out on every event)
        s["_public"] = {k: v for k, v in s.items() if k != "nodePosition"} | {
            "nodePosition": {k: v for k, v in s["nodePosition"].items() if k != "allowedDeviationXY"}
        }
        s["_actions"] = [a["actionId"] for a in n["actions"]]
        return s

    @staticmethod
    def _state_edge(e: dict) -> dict:
        s = {k: e[k] for k in ("edgeId", "sequenceId", "released")}
        s["_public"] = dict(s)
        s["_actions"] = [a["actionId"] for a in e["actions"]]
        return s

    def _add_actions(self, nodes: list[dict], edges: list[dict]) -> None:
        for item in [*nodes, *edges]:
            for a in item["actions"]:
                self.action_states.setdefault(
                    a["actionId"], {"actionId": a["actionId"], "actionType": a["actionType"], "actionStatus": "WAITING"}
                )

    def _finish(self, action_ids) -> None:
        for a in action_ids:
            if a in self.action_states and self.action_states[a]["actionStatus"] != "FAILED":
                self.action_states[a]["actionStatus"] = "FINISHED"

    def traverse(self, seq: int) -> None:
        """The robot passed node ``seq``: it leaves the node and edge states, its actions finish."""
        node = next(n for n in self.nodes if n["sequenceId"] == seq)
        for e in self.edges:
            if e["sequenceId"] < seq:
                self._finish(e["_actions"])
        self._finish(node["_actions"])
        self.nodes = [n for n in self.nodes if n["sequenceId"] > seq]
        self.edges = [e for e in self.edges if e["sequenceId"] > seq]
        self.last_node_id, self.last_node_seq = node["nodeId"], seq
        self.traversed.append((seq, node["nodeId"]))
        self.changed = True

    # ------------------------------------------------------------------ instant actions
    def instant(self, action: dict, state: str, description: str = "") -> None:
        s = {"actionId": action["actionId"], "actionType": action["actionType"], "actionStatus": state}
        if description:
            s["resultDescription"] = description
        self.instant_states[action["actionId"]] = s
        while len(self.instant_states) > MAX_INSTANT_STATES:  # the oldest finished ones go first
            del self.instant_states[next(iter(self.instant_states))]
        self.changed = True

    def start_cancel(self, action: dict) -> bool:
        """cancelOrder: False (FAILED + noOrderToCancel) without an order; else RUNNING until the robot stands."""
        if not self.order_id or self.cancelled:
            self.instant(action, "FAILED", "no order to cancel")
            self.reject(error("noOrderToCancel", "cancelOrder without an order", {"actionId": action["actionId"]}))
            return False
        self.instant(action, "RUNNING")
        self.cancelling = action["actionId"]
        for a in self.action_states.values():  # scheduled and running order actions are cancelled
            if a["actionStatus"] not in ("FINISHED", "FAILED"):
                a["actionStatus"] = "FAILED"
                a["resultDescription"] = "cancelled by cancelOrder"
        self.nodes, self.edges = [], []
        self.changed = True
        return True

    def finish_cancel(self) -> None:
        """The robot stands still: the cancelOrder is FINISHED (orderId and orderUpdateId are kept)."""
        if self.cancelling is not None:
            self.instant_states[self.cancelling]["actionStatus"] = "FINISHED"
            self.cancelling = None
            self.cancelled = True
            self.changed = True

    # ------------------------------------------------------------------ state
    def order_part(self) -> dict:
        """The order fields of the state message (canonical layout)."""
        return {
            "orderId": self.order_id,
            "orderUpdateId": self.update_id,
            "lastNodeId": self.last_node_id,
            "lastNodeSequenceId": self.last_node_seq,
            "nodeStates": [n["_public"] for n in self.nodes],
            "edgeStates": [e["_public"] for e in self.edges],
            "actionStates": list(self.action_states.values()),
            "instantActionStates": list(self.instant_states.values()),
            "paused": self.paused,
            "errors": list(self.errors),
        }


ORDER_ERRORS = ("validationError", "orderError", "noRouteError", "orderUpdateError", "noOrderToCancel")
