"""The master-control side: dispatch a plan's orders to the vehicles and release them as the states come in.

:class:`Dispatcher` connects to the broker, waits (bounded) until every vehicle's retained ``connection`` says
ONLINE and a first ``state`` arrived (asked for with ``stateRequest``: an idle vehicle states every 30 s),
sends each robot its first order (base + horizon, :class:`~.orders.OrderBook`),
then follows the ``state`` messages: each new ``lastNodeSequenceId`` may release other robots' nodes, sent as
order updates.  An update a vehicle's state does not acknowledge (its ``orderUpdateId``) within ``resend_after``
seconds is sent again (the standard's resend; at most ``max_resends`` times); one still missing at the end is a
*missed order update*.  Every received message is validated against the schema of the version; a failing one
is an error naming topic, field and vehicle.  The loop ends when every robot traversed its last node, on a
vehicle error about its order, or ``timeout`` wall seconds after the first orders went out.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field

import numpy as np

from .broker import BrokerAddress
from .messages import incoming, instant_action, instant_actions_message, outgoing, parse_timestamp, split_topic, topic
from .orders import OrderBook
from .schema import MessageError, check, parse
from .transport import Endpoint, TrafficLog, encode

ORDER_ERRORS = ("validationError", "orderError", "noRouteError", "orderUpdateError")


@dataclass
class DispatchResult:
    """What a dispatch saw: per-robot traversed node ids, latencies (publish -> receive, s), errors."""

    finished: bool
    reason: str
    traversed: dict = field(default_factory=dict)
    planned: dict = field(default_factory=dict)
    updates_sent: int = 0
    resends: int = 0
    missed_updates: int = 0
    latency: dict = field(default_factory=dict)  # topic -> [s]
    errors: list = field(default_factory=list)
    invalid: list = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def sequences_equal(self) -> bool:
        return all(self.traversed.get(s) == p for s, p in self.planned.items())

    def to_dict(self) -> dict:
        lat = {k: {"count": len(v), "p50_ms": float(np.percentile(v, 50) * 1e3) if v else None,
                   "p99_ms": float(np.percentile(v, 99) * 1e3) if v else None,
                   "max_ms": float(max(v) * 1e3) if v else None} for k, v in self.latency.items()}  # fmt: skip
        return {
            "finished": self.finished,
            "reason": self.reason,
            "sequences_equal": self.sequences_equal,
            "updates_sent": self.updates_sent,
            "resends": self.resends,
            "missed_updates": self.missed_updates,
            "latency": lat,
            "errors": self.errors,
            "invalid_messages": self.invalid,
            "wall_s": self.wall_s,
            "planned": self.planned,
            "traversed": self.traversed,
        }


class Dispatcher:
    """Sends ``book``'s orders over MQTT and releases them from the vehicles' states."""

    def __init__(self, book: OrderBook, address: BrokerAddress, traffic: TrafficLog | None = None,
                 resend_after: float = 2.0, max_resends: int = 5, client_id: str | None = None):  # fmt: skip
        self.book, self.address = book, address
        self.traffic = traffic or TrafficLog(None)
        self.resend_after, self.max_resends = resend_after, max_resends
        self.inbox: queue.Queue = queue.Queue()
        self._index = {s: i for i, s in enumerate(book.serials)}
        self.last_sent: dict[int, dict] = {}
        self.endpoint = Endpoint(address, client_id or f"tirl_master_{id(self)}", self._receive)
        v = book.version
        for name in ("state", "connection", "visualization"):
            self.endpoint.subscribe(topic(book.manufacturer, "+", name, v))

    def _receive(self, tp: str, payload: bytes, t: float) -> None:
        self.traffic.add("in", tp, payload, t)
        self.inbox.put((tp, payload, t))

    def _send(self, i: int, message: dict) -> None:
        self.last_sent[i] = message
        tp = topic(self.book.manufacturer, self.book.serials[i], "order", self.book.version)
        payload = encode(message)
        self.endpoint.publish(tp, payload)
        self.traffic.add("out", tp, payload, time.time())

    def _request_state(self, i: int) -> None:
        b = self.book
        h = b.headers[i].header("instantActions", b.manufacturer, b.serials[i], b.version)
        msg = instant_actions_message(h, [instant_action("stateRequest", f"state-request-{h['headerId']}")])
        msg = check(outgoing(msg, "instantActions", b.version), "instantActions", b.version, b.serials[i])
        tp = topic(b.manufacturer, b.serials[i], "instantActions", b.version)
        payload = encode(msg)
        self.endpoint.publish(tp, payload)
        self.traffic.add("out", tp, payload, time.time())

    def run(self, timeout: float = 600.0, connect_timeout: float = 30.0, progress=None) -> DispatchResult:
        book, N = self.book, len(self.book.serials)
        res = DispatchResult(False, "", planned={s: [f"r{c[0]}c{c[1]}" for c in p]
                                                 for s, p in zip(book.serials, book.paths)})  # fmt: skip
        res.traversed = {s: [] for s in book.serials}
        res.latency = {"state": [], "visualization": []}
        t0 = time.monotonic()
        self.endpoint.connect()
        online, seen_state = set(), set()
        last_msg: dict[int, dict] = {}
        try:
            # 1. every vehicle ONLINE with a state (bounded)
            deadline = time.monotonic() + connect_timeout
            asked = time.monotonic()
            while len(online) < N or len(seen_state) < N:
                if time.monotonic() - asked > 0.5:  # an idle vehicle states only every 30 s: ask (stateRequest)
                    asked = time.monotonic()
                    for i in sorted(online - seen_state):
                        self._request_state(i)
                if time.monotonic() > deadline:
                    missing = [s for i, s in enumerate(book.serials) if i not in online or i not in seen_state]
                    res.reason = f"vehicles not ONLINE within {connect_timeout:g} s: {', '.join(missing[:5])}"
                    return res
                for i, name, msg in self._take(res, 0.1):
                    if name == "connection" and msg["connectionState"] == "ONLINE":
                        online.add(i)
                    if name == "state":
                        seen_state.add(i)
                        last_msg[i] = msg
            # 2. first orders; 3. follow states, release updates
            sent_at = {}
            for i in range(N):
                self._send(i, book.order(i))
                sent_at[i] = time.monotonic()
            acked = {i: -1 for i in range(N)}
            resends = {i: 0 for i in range(N)}
            deadline = time.monotonic() + timeout  # from the first orders (the wait for the vehicles is bounded above)
            while True:
                if time.monotonic() > deadline:
                    res.reason = f"timeout after {timeout:g} s"
                    break
                grown: set[int] = set()
                for i, name, msg in self._take(res, 0.05):
                    if name == "connection" and msg["connectionState"] != "ONLINE":
                        res.errors.append(f"{book.serials[i]}: connection {msg['connectionState']}")
                    if name != "state":
                        continue
                    if msg["orderId"] == book.order_ids[i]:
                        acked[i] = max(acked[i], int(msg["orderUpdateId"]))
                        trav = res.traversed[book.serials[i]]
                        if not trav or trav[-1] != msg["lastNodeId"]:
                            if msg["lastNodeId"]:
                                trav.append(msg["lastNodeId"])
                        grown.update(book.report(i, int(msg["lastNodeSequenceId"])))
                    for e in msg["errors"]:
                        refs = {r["referenceKey"]: r["referenceValue"] for r in e.get("errorReferences", [])}
                        if e["errorType"] in ORDER_ERRORS and refs.get("orderId") == book.order_ids[i]:
                            line = f"{book.serials[i]}: {e['errorType']}: {e.get('errorDescription', '')}"
                            if line not in res.errors:
                                res.errors.append(line)
                if any(e.split(": ")[1] in ORDER_ERRORS for e in res.errors if ": " in e):
                    res.reason = f"a vehicle refused its order: {res.errors[0]}"
                    break
                now = time.monotonic()
                for i in sorted(grown):
                    self._send(i, book.order(i, update=True))
                    res.updates_sent += 1
                    sent_at[i] = now
                for i in range(N):  # unacknowledged updates: resend the latest (bounded)
                    want = int(book.update_ids[i])
                    if acked[i] < want and now - sent_at[i] > self.resend_after and resends[i] < self.max_resends:
                        b = book
                        h = b.headers[i].header("order", b.manufacturer, b.serials[i], b.version)
                        again = {**self.last_sent[i], "headerId": h["headerId"], "timestamp": h["timestamp"]}
                        self._send(i, again)
                        resends[i] += 1
                        res.resends += 1
                        sent_at[i] = now
                if progress is not None:
                    progress(book)
                if book.finished() and all(acked[i] >= int(book.update_ids[i]) for i in range(N)):
                    res.finished = True
                    res.reason = "every robot traversed its last node"
                    break
            res.missed_updates = int(sum(max(0, int(book.update_ids[i]) - max(acked[i], 0)) for i in range(N)))
        finally:
            self.endpoint.close()
            res.wall_s = time.monotonic() - t0
        return res

    def _take(self, res: DispatchResult, wait: float):
        """Validated (robot, topic name, canonical message) of what arrived within ``wait`` s (bounded)."""
        out = []
        try:
            first = self.inbox.get(timeout=wait)
        except queue.Empty:
            return out
        items = [first]
        for _ in range(100000):
            try:
                items.append(self.inbox.get_nowait())
            except queue.Empty:
                break
        v = self.book.version
        for tp, payload, t in items:
            try:
                _, serial, name = split_topic(tp)
            except ValueError:
                continue
            i = self._index.get(serial)
            if i is None:
                continue
            try:
                msg = incoming(parse(payload, name, v, serial), name, v)
            except MessageError as exc:
                res.invalid.append(str(exc))
                continue
            if name in res.latency:
                res.latency[name].append(t - parse_timestamp(msg["timestamp"]))
            out.append((i, name, msg))
        return out
