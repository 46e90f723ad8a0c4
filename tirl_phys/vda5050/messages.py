"""VDA 5050 messages: topics, headers, builders of orders and instant actions, and the version adapter.

Inside the package every message has the 2.1.0 layout (the *canonical* form, the version most deployed fleet
managers and vehicles speak); :func:`outgoing` turns a canonical message into the wire form of the chosen
version and :func:`incoming` a received one back, so the vehicle and master logic exist once.  3.0.0 renames
fields (``agvPosition`` -> ``mobileRobotPosition``, ``positionInitialized`` -> ``localized``,
``batteryState`` -> ``powerSupply``, ``*Description`` -> ``*Descriptor``, ``maxSpeed`` -> ``maximumSpeed``,
``eStop`` -> ``activeEmergencyStop``, ``CONNECTIONBROKEN`` -> ``CONNECTION_BROKEN``), reports instant actions
in their own ``instantActionStates``, makes ``allowedDeviationXY`` an ellipse and drops the edges' node ids
(an edge joins consecutive nodes); the canonical form carries ``instantActionStates`` and
``referenceStateHeaderId`` too, and :func:`outgoing` folds them away for 2.1.0.

Map frame: the one of :mod:`tirl_phys.frames` (x along columns, y up, metres; ``mapId`` the scenario's name).
"""

from __future__ import annotations

import copy
import time
from datetime import datetime, timezone

import numpy as np

from ..frames import cell_to_world
from .schema import check_version

INTERFACE = "uagv"
DEFAULT_MANUFACTURER = "tirl_phys"
INSTANT_ACTIONS = ("cancelOrder", "startPause", "stopPause", "initPosition", "factsheetRequest", "stateRequest")


def timestamp(t: float | None = None) -> str:
    """ISO 8601 UTC with milliseconds, as the standard writes it: ``2026-12-21T12:00:00.123Z``."""
    t = time.time() if t is None else t
    return datetime.fromtimestamp(t, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def parse_timestamp(text: str) -> float:
    """Seconds since the epoch of a VDA 5050 timestamp (with or without the Z / milliseconds)."""
    text = text.replace("Z", "+00:00")
    dt = datetime.fromisoformat(text)
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=timezone.utc)
    return dt.timestamp()


def major(version: str) -> str:
    return "v" + check_version(version).split(".")[0]


def topic(manufacturer: str, serial: str, name: str, version: str = "2.1.0") -> str:
    """``uagv/v2/{manufacturer}/{serial}/{name}`` (the local-broker topic levels of section 6.3)."""
    return f"{INTERFACE}/{major(version)}/{manufacturer}/{serial}/{name}"


def split_topic(text: str) -> tuple[str, str, str]:
    """(manufacturer, serial, topic name) of ``uagv/vN/M/S/name``; ValueError otherwise."""
    parts = text.split("/")
    if len(parts) != 5 or parts[0] != INTERFACE:
        raise ValueError(f"not a VDA 5050 topic: {text!r}")
    return parts[2], parts[3], parts[4]


class Headers:
    """headerId per topic, incremented by one with each message sent (section 6.4)."""

    def __init__(self) -> None:
        self._next: dict[str, int] = {}

    def last(self, name: str) -> int:
        """The headerId of the last message of topic ``name`` (0 before the first)."""
        return max(self._next.get(name, 0) - 1, 0)

    def header(self, name: str, manufacturer: str, serial: str, version: str = "2.1.0") -> dict:
        n = self._next.get(name, 0)
        self._next[name] = n + 1
        return {
            "headerId": n,
            "timestamp": timestamp(),
            "version": version,
            "manufacturer": manufacturer,
            "serialNumber": serial,
        }


# ---------------------------------------------------------------------------------------------- order building
def node_id(cell) -> str:
    """The node of a cell: ``r{row}c{col}`` (ids name the place; sequenceIds tell repeated visits apart)."""
    return f"r{int(cell[0])}c{int(cell[1])}"


def edge_id(a, b) -> str:
    return f"{node_id(a)}-{node_id(b)}"


def node(cell, sequence_id: int, released: bool, shape, cell_size: float, map_id: str, deviation: float) -> dict:
    x, y = cell_to_world(np.asarray(cell), shape, cell_size)
    return {
        "nodeId": node_id(cell),
        "sequenceId": int(sequence_id),
        "released": bool(released),
        "nodePosition": {
            "x": round(float(x), 6),
            "y": round(float(y), 6),
            "mapId": map_id,
            "allowedDeviationXY": float(deviation),
        },  # fmt: skip
        "actions": [],
    }


def edge(a, b, sequence_id: int, released: bool, length: float, max_speed: float | None = None) -> dict:
    e = {
        "edgeId": edge_id(a, b),
        "sequenceId": int(sequence_id),
        "released": bool(released),
        "startNodeId": node_id(a),
        "endNodeId": node_id(b),
        "length": float(length),
        "actions": [],
    }
    if max_speed is not None:
        e["maxSpeed"] = float(max_speed)
    return e


def order_graph(cells, first_sequence: int, released_nodes: int, shape, cell_size: float, map_id: str,
                deviation: float, max_speed: float | None = None) -> tuple[list[dict], list[dict]]:  # fmt: skip
    """Nodes and edges of a path of cells starting at sequenceId ``first_sequence`` (even: a node); the first
    ``released_nodes`` nodes (and the edges between them) are the base, the rest the horizon."""
    nodes, edges = [], []
    for k, c in enumerate(cells):
        seq = first_sequence + 2 * k
        nodes.append(node(c, seq, k < released_nodes, shape, cell_size, map_id, deviation))
        if k:
            edges.append(edge(cells[k - 1], c, seq - 1, k < released_nodes, cell_size, max_speed))
    return nodes, edges


def order_message(header: dict, order_id: str, update_id: int, nodes: list[dict], edges: list[dict]) -> dict:
    return {**header, "orderId": order_id, "orderUpdateId": int(update_id), "nodes": nodes, "edges": edges}


def instant_action(action_type: str, action_id: str, parameters: dict | None = None) -> dict:
    a = {"actionType": action_type, "actionId": action_id, "blockingType": "NONE"}
    if parameters:
        a["actionParameters"] = [{"key": k, "value": v} for k, v in parameters.items()]
    return a


def instant_actions_message(header: dict, actions: list[dict]) -> dict:
    return {**header, "actions": actions}


def parameters(action: dict) -> dict:
    return {p["key"]: p["value"] for p in action.get("actionParameters", []) or []}


# ---------------------------------------------------------------------------------------------- version adapter
_RENAME_V3 = {
    "nodeDescription": "nodeDescriptor",
    "edgeDescription": "edgeDescriptor",
    "actionDescription": "actionDescriptor",
    "resultDescription": "actionResult",
    "maxSpeed": "maximumSpeed",
}
_RENAME_V2 = {v: k for k, v in _RENAME_V3.items()}


def _renamed(obj, table: dict):
    if isinstance(obj, dict):
        return {table.get(k, k): _renamed(v, table) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_renamed(v, table) for v in obj]
    return obj


def _position_v3(p: dict) -> dict:
    p = dict(p)
    p["localized"] = p.pop("positionInitialized")
    return p


def _position_v2(p: dict) -> dict:
    p = dict(p)
    p["positionInitialized"] = p.pop("localized")
    return p


def outgoing(message: dict, name: str, version: str) -> dict:
    """The wire form (``version``) of a canonical message of topic ``name`` (the factsheet is built per version)."""
    check_version(version)
    if version == "2.1.0":  # the canonical layout: only the extra 3.0.0 fields go (a shallow copy is enough)
        m = {**message, "version": version}
        if name == "state":
            m["actionStates"] = m.get("actionStates", []) + m.pop("instantActionStates", [])
        if name == "visualization":
            m.pop("referenceStateHeaderId", None)
        return m
    m = copy.deepcopy(message)
    m["version"] = version
    m = _renamed(m, _RENAME_V3)
    if name in ("state", "visualization") and "agvPosition" in m:
        m["mobileRobotPosition"] = _position_v3(m.pop("agvPosition"))
    if name == "state":
        b = m.pop("batteryState")
        m["powerSupply"] = {"stateOfCharge": b["batteryCharge"], "charging": b["charging"]}
        s = m["safetyState"]
        e = s.pop("eStop")
        m["safetyState"] = {"activeEmergencyStop": "NONE" if e == "AUTOACK" else e, **s}
        m.setdefault("instantActionStates", [])
    if name == "visualization":
        m.setdefault("referenceStateHeaderId", 0)
    if name == "connection" and m["connectionState"] == "CONNECTIONBROKEN":
        m["connectionState"] = "CONNECTION_BROKEN"
    if name == "order":
        for n in m["nodes"]:
            pos = n.get("nodePosition")
            if pos and "allowedDeviationXY" in pos:
                r = float(pos["allowedDeviationXY"])
                pos["allowedDeviationXY"] = {"a": r, "b": r, "theta": 0.0}
    return m


def incoming(message: dict, name: str, version: str) -> dict:
    """The canonical form of a validated message of ``version`` (inverse of :func:`outgoing`)."""
    check_version(version)
    if version == "2.1.0":
        return message  # already canonical (a freshly parsed message: nobody else holds it)
    m = _renamed(copy.deepcopy(message), _RENAME_V2)
    if name in ("state", "visualization") and "mobileRobotPosition" in m:
        m["agvPosition"] = _position_v2(m.pop("mobileRobotPosition"))
    if name == "state":
        p = m.pop("powerSupply")
        m["batteryState"] = {"batteryCharge": p["stateOfCharge"], "charging": p["charging"]}
        s = m["safetyState"]
        m["safetyState"] = {"eStop": s.pop("activeEmergencyStop"), **s}
    if name == "connection" and m["connectionState"] == "CONNECTION_BROKEN":
        m["connectionState"] = "CONNECTIONBROKEN"
    if name == "order":
        for n in m["nodes"]:
            pos = n.get("nodePosition")
            if pos and isinstance(pos.get("allowedDeviationXY"), dict):
                d = pos["allowedDeviationXY"]
                pos["allowedDeviationXY"] = float(min(d.get("a", 0.0), d.get("b", 0.0)))
        ids = [n["nodeId"] for n in sorted(m["nodes"], key=lambda n: n["sequenceId"])]
        for k, e in enumerate(sorted(m["edges"], key=lambda e: e["sequenceId"])):
            if k + 1 < len(ids):  # 3.0.0: an edge joins the nodes either side of it in sequence order
                e.setdefault("startNodeId", ids[k])
                e.setdefault("endNodeId", ids[k + 1])
    return m
