"""The twin as a service: vehicles on a broker, the physics served in real time, then the run folder.

:func:`run_twin` is what ``tirl-phys twin`` calls: it starts Mosquitto for ``--broker local``, connects one
MQTT client per vehicle (last will ``connection`` CONNECTIONBROKEN, retained, QoS 1), announces ONLINE and the
factsheet, serves (:meth:`~.twin.TwinExecutor.serve`), says OFFLINE and disconnects, then writes the same run
folder as ``simulate`` (:func:`tirl_phys.physics.run.finish_run`: audit, trace, video, recording) plus
``traffic.jsonl`` (every message the vehicles sent and received) and ``vda5050.json`` (the vehicles' final
order states, errors and traffic figures).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..atomic import write_text_atomic
from ..physics import gl
from ..physics.executors import ExecutorConfig
from ..physics.run import finish_run
from .broker import BrokerAddress, LocalBroker
from .messages import split_topic
from .transport import Endpoint, TrafficLog, encode
from .twin import TwinConfig, TwinExecutor

TRAFFIC = "traffic.jsonl"
SUMMARY = "vda5050.json"


class VehicleSession:
    """The MQTT side of a :class:`TwinExecutor`: one client per vehicle, messages into the executor's inbox."""

    def __init__(self, executor: TwinExecutor, address: BrokerAddress, traffic: TrafficLog):
        self.ex, self.address, self.traffic = executor, address, traffic
        self.endpoints: list[Endpoint] = []
        self._index = {s: i for i, s in enumerate(executor.serials)}
        executor.publisher = self.publish

    def _receive(self, topic: str, payload: bytes, t: float) -> None:
        try:
            _, serial, name = split_topic(topic)
        except ValueError:
            return
        i = self._index.get(serial)
        if i is None or name not in ("order", "instantActions"):
            return
        self.traffic.add("in", topic, payload, t)
        self.ex.inbox.put((i, name, payload))

    def publish(self, i: int, name: str, message: dict, qos: int = 0, retain: bool = False) -> None:
        topic = self.ex.topics(i)[name]
        payload = encode(message)
        self.endpoints[i].publish(topic, payload, qos=qos, retain=retain)
        self.traffic.add("out", topic, payload, time.time())

    def connect(self) -> None:
        ex = self.ex
        for i, serial in enumerate(ex.serials):
            t = ex.topics(i)
            will = encode(ex.connection(i, "CONNECTIONBROKEN"))
            ep = Endpoint(self.address, f"{ex.twin.manufacturer}_{serial}_{id(self)}", self._receive,
                          will=(t["connection"], will))  # fmt: skip
            ep.subscribe(t["order"])
            ep.subscribe(t["instantActions"])
            self.endpoints.append(ep)
            ep.connect()
        for i in range(len(ex.serials)):
            ex._publish(i, "connection", ex.connection(i, "ONLINE"), qos=1, retain=True)
            ex._publish(i, "factsheet", ex.factsheet(i), retain=True)

    def close(self, graceful: bool = True) -> None:
        ex = self.ex
        for i, ep in enumerate(self.endpoints):
            if graceful:
                topic, payload = ex.topics(i)["connection"], encode(ex.connection(i, "OFFLINE"))
                info = ep.publish(topic, payload, qos=1, retain=True)
                self.traffic.add("out", topic, payload, time.time())
                info.wait_for_publish(timeout=2.0)
                ep.close()
            else:
                ep.drop()


class _progress_bar:
    """A tqdm bar of the simulated seconds served (rate: the real-time factor), nodes traversed and messages."""

    def __init__(self, ex: TwinExecutor):
        from tqdm import tqdm  # lazy: only with progress output

        self.bar = tqdm(unit="sim s", desc="twin", bar_format="{desc}: {n:.1f} sim s [{elapsed}, {rate_fmt}]{postfix}")
        self._next = 0.0

    def __call__(self, ex: TwinExecutor) -> None:
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + 0.5
        self.bar.update(float(ex.data.time) - self.bar.n)
        nodes = sum(len(lg.traversed) for lg in ex.logic)
        st = ex.stats
        self.bar.set_postfix(orders=st["orders"], updates=st["order_updates"], nodes=nodes, sent=st["sent"],
                             refresh=False)  # fmt: skip

    def close(self) -> None:
        self.bar.close()


def run_twin(scenario, out, address: BrokerAddress | None, twin: TwinConfig, *, config: ExecutorConfig | None = None,
             fleet=None, thresholds=None, video: bool = False, rerun: bool = False, size=(640, 480), speed=None,
             progress: bool = True, source: str = "vda5050", info: dict | None = None, on_ready=None,
             stop=None, safety: str = "off"):  # fmt: skip
    """Serve ``scenario``'s robots as VDA 5050 vehicles on ``address`` (None: a local Mosquitto) and write ``out``.

    ``on_ready(address)`` is called once the vehicles are ONLINE (tests and ``dispatch`` start from there);
    ``safety``: ``on`` attaches the safety layer (:meth:`~.twin.TwinExecutor.attach_safety`)."""
    if video:
        gl.require()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    broker = None
    if address is None:
        broker = LocalBroker()
        address = broker.start()
    traffic = TrafficLog(out / TRAFFIC)
    ex = TwinExecutor(scenario, config, fleet=fleet, twin=twin)
    ex.attach_safety(safety)
    session = VehicleSession(ex, address, traffic)
    try:
        ex.start()
        session.connect()
        if progress:
            print(f"tirl-phys twin: {len(ex.serials)} vehicles ONLINE on {address} "
                  f"(uagv/{ex.topics(0)['order'].split('/')[1]}/{twin.manufacturer}/{{{','.join(ex.serials[:4])}"
                  f"{',...' if len(ex.serials) > 4 else ''}}}/...)", flush=True)  # fmt: skip
        if on_ready is not None:
            on_ready(address)
        bar = _progress_bar(ex) if progress else None
        try:
            ex.serve(stop=stop, progress=bar)
        finally:
            if bar is not None:
                bar.close()
        session.close()
    finally:
        traffic.close()
        if broker is not None:
            broker.stop()
    trace = ex.finish({"broker": str(address)})
    run = finish_run(ex, trace, None, out, video=video, rerun=rerun, size=size, speed=speed, source=source,
                     info=info, progress=progress, thresholds=thresholds)  # fmt: skip
    summary = {
        "broker": str(address),
        "version": twin.version,
        "manufacturer": twin.manufacturer,
        "real_time_factor": twin.real_time_factor,
        "achieved_real_time_factor": ex.stats.get("real_time_factor"),
        "messages": traffic.count,
        "stats": ex.stats,
        "vehicles": {
            s: {
                "orderId": lg.order_id,
                "orderUpdateId": lg.update_id,
                "lastNodeId": lg.last_node_id,
                "traversed": [n for _, n in lg.traversed],
                "errors": lg.errors,
                "actionStates": list(lg.action_states.values()),
                "instantActionStates": list(lg.instant_states.values()),
            }
            for s, lg in zip(ex.serials, ex.logic)
        },  # fmt: skip
        "brakes": ex.brakes,
        "verdict": run.audit.grade,
        "success": bool(run.trace.success),
    }
    write_text_atomic(out / SUMMARY, json.dumps(summary, indent=1) + "\n")
    return run
