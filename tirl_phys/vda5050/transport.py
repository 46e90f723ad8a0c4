"""MQTT clients (paho-mqtt 2): bounded connects, JSON publish / receive, and the traffic log.

Why paho-mqtt: the Eclipse reference client for Python, MQTT 3.1.1 / 5 with last wills and retained messages
(what the ``connection`` topic needs), thread-safe publishing from the simulation thread while its own
network thread receives.  Every connect is bounded in attempts and time and stops by itself.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import paho.mqtt.client as mqtt

from ..errors import InputError
from .broker import BrokerAddress
from .messages import split_topic
from .schema import MessageError, parse

CONNECT_TIMEOUT = 10.0  # s: a broker that does not answer within this is an error, not a hang


def encode(message: dict) -> bytes:
    return json.dumps(message, separators=(",", ":")).encode("utf-8")


def _no_delay(client, userdata, sock) -> None:
    """No Nagle on the client socket: a state of a few hundred bytes goes out at once instead of waiting up to
    the peer's delayed ACK (40 ms on Linux) behind the previous one."""
    try:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    except (OSError, AttributeError):  # not a TCP socket (e.g. a websocket wrapper)
        pass


class Endpoint:
    """One MQTT client: a vehicle (with its last will) or the master.  ``on_message(topic, payload, t_recv)``
    runs on the client's network thread."""

    def __init__(self, address: BrokerAddress, client_id: str, on_message=None, will: tuple[str, bytes] | None = None,
                 keepalive: int = 30):  # fmt: skip
        self.address = address
        self.client_id = client_id
        self._handler = on_message
        self._topics: list[str] = []
        self._connected = threading.Event()  # CONNACK received and every subscription of the connect SUBACKed
        self._pending: set[int] = set()  # SUBSCRIBE message ids of the connect still waiting for their SUBACK
        self._acks: dict[int, threading.Event] = {}  # later subscriptions: message id -> set on its SUBACK
        self._lock = threading.Lock()
        self.client = mqtt.Client(
            mqtt.CallbackAPIVersion.VERSION2, client_id=client_id, protocol=mqtt.MQTTv311, clean_session=True
        )
        self.client.max_queued_messages_set(0)
        if will is not None:
            # the broker publishes this when the connection ends unexpectedly (section 6.14): QoS 1, retained
            self.client.will_set(will[0], will[1], qos=1, retain=True)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self.client.on_subscribe = self._on_subscribe
        self.client.on_socket_open = _no_delay
        self.keepalive = keepalive

    def _on_connect(self, client, userdata, flags, reason_code, properties) -> None:
        # connected means subscribed: a message published right after connect() returns (a test's or the master's
        # first order) must find the subscription in the broker, so the SUBACKs are awaited (on_subscribe), not
        # only the CONNACK.  Callbacks run on the network thread, so no SUBACK is handled before this returns.
        if reason_code.is_failure:
            return
        with self._lock:
            self._pending = {client.subscribe(t, qos=0)[1] for t in self._topics}
            done = not self._pending
        if done:
            self._connected.set()

    def _on_subscribe(self, client, userdata, mid, reason_codes, properties) -> None:
        with self._lock:
            ev = self._acks.pop(mid, None)
            was = mid in self._pending
            self._pending.discard(mid)
            done = was and not self._pending
        if ev is not None:
            ev.set()
        if done:
            self._connected.set()

    def _on_message(self, client, userdata, msg) -> None:
        if self._handler is not None:
            self._handler(msg.topic, msg.payload, time.time())

    def connect(self, timeout: float = CONNECT_TIMEOUT) -> Endpoint:
        deadline = time.monotonic() + timeout
        for _attempt in range(int(timeout / 0.2) + 2):  # bounded in count and time: a refused connect is retried
            try:
                self.client.connect(self.address.host, self.address.port, keepalive=self.keepalive)
                break
            except OSError as exc:
                if time.monotonic() + 0.2 >= deadline:
                    raise InputError(f"--broker {self.address}: cannot connect ({exc})") from None
                time.sleep(0.2)
        self.client.loop_start()
        if not self._connected.wait(max(0.1, deadline - time.monotonic())):
            self.client.loop_stop()
            raise InputError(f"--broker {self.address}: no CONNACK and SUBACK within {timeout:g} s")
        return self

    def subscribe(self, topic: str, timeout: float = CONNECT_TIMEOUT) -> None:
        """Subscribe now (when connected: returns once the broker has acknowledged it) and after every reconnect."""
        self._topics.append(topic)
        if self._connected.is_set():
            with self._lock:  # the SUBACK handler takes the lock: it cannot run before the event is registered
                _, mid = self.client.subscribe(topic, qos=0)
                ev = self._acks[mid] = threading.Event()
            if not ev.wait(timeout):
                raise InputError(f"--broker {self.address}: no SUBACK for {topic} within {timeout:g} s")

    def publish(self, topic: str, payload: bytes, qos: int = 0, retain: bool = False):
        return self.client.publish(topic, payload, qos=qos, retain=retain)

    def close(self) -> None:
        """Graceful: DISCONNECT (no last will) and stop the network thread."""
        self.client.disconnect()
        self.client.loop_stop()

    def drop(self) -> None:
        """Ungraceful: the socket closes without DISCONNECT, so the broker sends the last will (a crash)."""
        sock = self.client.socket()
        self.client.loop_stop()
        if sock is not None:
            sock.close()


def _is_json_object(text: str) -> bool:
    try:
        return isinstance(json.loads(text), dict)
    except ValueError:
        return False


class TrafficLog:
    """Every message a side sent or received, one JSON line each: {t, dir, topic, payload}; ``payload`` is the
    message itself (written as it went over the wire, not re-encoded) or, for bytes that are no JSON, a string
    with ``"raw": true``."""

    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path is not None else None
        self._lock = threading.Lock()
        self._f = None
        self.count = 0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "w", encoding="utf-8")  # noqa: SIM115 (closed in close)

    def add(self, direction: str, topic: str, payload: bytes, t: float) -> None:
        with self._lock:
            self.count += 1
            if self._f is None:
                return
            head = f'{{"t":{t:.6f},"dir":"{direction}","topic":{json.dumps(topic)},'
            text = payload.decode("utf-8", errors="replace")
            if direction == "out" or _is_json_object(text):
                self._f.write(f'{head}"payload":{text}}}\n')
            else:
                self._f.write(f'{head}"raw":true,"payload":{json.dumps(text)}}}\n')

    def close(self) -> None:
        with self._lock:
            if self._f is not None:
                self._f.close()
                self._f = None


def validate_traffic(path: str | Path, version: str) -> tuple[int, list[str]]:
    """(messages, one line per message that fails its schema) of a traffic log; the topic names the schema."""
    n, bad = 0, []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        rec = json.loads(line)
        n += 1
        _, serial, name = split_topic(rec["topic"])
        payload = rec["payload"]
        try:
            parse(payload if rec.get("raw") else json.dumps(payload), name, version, serial)
        except MessageError as exc:
            bad.append(f"{rec['dir']} {rec['topic']}: {exc}")
    return n, bad


class Sniffer:
    """A passive client recording every message under ``uagv/#`` with its receive time (tests, the benchmark)."""

    def __init__(self, address: BrokerAddress, pattern: str = "uagv/#", client_id: str = "tirl_sniffer"):
        self.records: list[tuple[float, str, bytes]] = []
        self._lock = threading.Lock()
        self.endpoint = Endpoint(address, client_id, on_message=self._add)
        self.endpoint.subscribe(pattern)

    def _add(self, topic: str, payload: bytes, t: float) -> None:
        with self._lock:
            self.records.append((t, topic, payload))

    def start(self) -> Sniffer:
        self.endpoint.connect()
        return self

    def stop(self) -> None:
        self.endpoint.close()

    def messages(self, name: str | None = None, serial: str | None = None) -> list[tuple[float, str, dict]]:
        with self._lock:
            recs = list(self.records)
        out = []
        for t, tp, p in recs:
            _, s, n = split_topic(tp)
            if (name is None or n == name) and (serial is None or s == serial):
                out.append((t, tp, json.loads(p)))
        return out
