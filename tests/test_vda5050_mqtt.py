"""VDA 5050 on a real broker (Mosquitto on 127.0.0.1 at a free port): order acceptance, an order update, cancel
mid-edge, pause, malformed orders, a vehicle restart, and a dispatched real3 run audited with all its traffic
validated.  Skipped only when the mosquitto binary is missing (scripts/setup.sh installs it; CI has it)."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.frames import cell_to_world
from tirl_phys.scenario import Scenario
from tirl_phys.vda5050 import messages as M
from tirl_phys.vda5050.broker import LocalBroker, mosquitto_binary, parse_broker
from tirl_phys.vda5050.service import VehicleSession, run_twin
from tirl_phys.vda5050.transport import Endpoint, Sniffer, TrafficLog, encode, validate_traffic
from tirl_phys.vda5050.twin import TwinConfig, TwinExecutor

pytestmark = pytest.mark.skipif(mosquitto_binary() is None, reason="mosquitto not installed (Debian package)")

LINE = Scenario.from_dict({"name": "line", "cell_size": 0.5, "grid": ["........", "........"],
                           "starts": [[0, 0]], "goals": [[0, 7]]})  # fmt: skip
MFR = "tirl_phys"


@pytest.fixture(scope="module")
def broker():
    with LocalBroker() as b:
        yield b.address


def wait_for(pred, timeout=60.0, every=0.02):
    # a generous limit: the conditions are exact, the time only bounds a hang (CI runs two test workers and the
    # broker on two cores, where a twin's first state has once taken longer than 20 s)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(every)
    raise AssertionError(f"condition not met within {timeout:.0f} s")


class Twin:
    """A twin serving ``scenario`` in a thread, a master endpoint and a sniffer on the broker."""

    def __init__(self, broker, scenario, tmp_path, rtf=4.0, safety="off", **kw):
        self.sc, self.broker = scenario, broker
        self.sniffer = Sniffer(broker, client_id=f"sniff_{id(self)}").start()
        self.master = Endpoint(broker, f"master_{id(self)}").connect()
        self.headers = M.Headers()
        self.ready, self.stop = threading.Event(), threading.Event()
        self.box = {}
        cfg = TwinConfig(real_time_factor=rtf, visualization_hz=10.0, time_limit=60.0, **kw)

        def serve():
            try:
                self.box["run"] = run_twin(scenario, tmp_path / "run", broker, cfg, progress=False, safety=safety,
                                           on_ready=lambda _a: self.ready.set(), stop=self.stop)  # fmt: skip
            except BaseException as exc:
                self.box["error"] = exc
                self.ready.set()

        self.thread = threading.Thread(target=serve, daemon=True)
        self.thread.start()
        assert self.ready.wait(30) and "error" not in self.box, self.box.get("error")

    def send(self, name, payload, serial="agv0"):
        self.master.publish(M.topic(MFR, serial, name), payload if isinstance(payload, bytes) else encode(payload))

    def order(self, cells, released=None, oid="o1", uid=0, first_seq=0, actions=None):
        released = len(cells) if released is None else released
        nodes, edges = M.order_graph(cells, first_seq, released, self.sc.shape, self.sc.cell_size, self.sc.name, 0.05)
        for k, a in (actions or {}).items():
            nodes[k]["actions"].append(a)
        return M.order_message(self.headers.header("order", MFR, "agv0"), oid, uid, nodes, edges)

    def instant(self, *actions):
        return M.instant_actions_message(self.headers.header("instantActions", MFR, "agv0"), list(actions))

    def states(self):
        return [m for _, _, m in self.sniffer.messages("state", "agv0")]

    def last_state(self):
        s = self.states()
        return s[-1] if s else None

    def close(self):
        self.stop.set()
        self.thread.join(60)
        self.master.close()
        self.sniffer.stop()
        if "error" in self.box:
            raise self.box["error"]
        return self.box["run"]


def statuses(state) -> dict:
    return {a["actionId"]: a["actionStatus"] for a in state["actionStates"]}


def xy(cell, sc=LINE):
    return cell_to_world(np.array(cell), sc.shape, sc.cell_size)


def test_broker_option_parsing():
    from tirl_phys.errors import InputError

    assert parse_broker("local") is None
    assert str(parse_broker("127.0.0.1:1883")) == "127.0.0.1:1883"
    for bad in ("127.0.0.1", "host:0", "host:x", ":1883"):
        with pytest.raises(InputError, match="--broker"):
            parse_broker(bad)


def test_order_accepted_driven_and_reported(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path)
    try:
        online = wait_for(lambda: tw.sniffer.messages("connection", "agv0"))
        assert online[-1][2]["connectionState"] == "ONLINE"
        fs = wait_for(lambda: tw.sniffer.messages("factsheet", "agv0"))[-1][2]
        assert fs["physicalParameters"]["speedMax"] == 0.5 and fs["typeSpecification"]["agvKinematic"] == "DIFF"
        tw.send("order", tw.order([(0, 0), (0, 1), (0, 2), (0, 3)]))
        final = wait_for(lambda: (s := tw.last_state()) and s["lastNodeId"] == "r0c3" and not s["driving"] and s)
        assert final["orderId"] == "o1" and final["nodeStates"] == [] and final["errors"] == []
        assert abs(final["agvPosition"]["x"] - xy((0, 3))[0]) < 0.01 and final["agvPosition"]["localizationScore"] == 1
        seen = [s["lastNodeId"] for s in tw.states()]
        assert [n for k, n in enumerate(seen) if n and (k == 0 or seen[k - 1] != n)] == ["r0c0", "r0c1", "r0c2", "r0c3"]
        assert any(s["driving"] and s["velocity"]["vx"] > 0.1 for s in tw.states())
        vis = tw.sniffer.messages("visualization", "agv0")
        assert len(vis) >= 5 and all("agvPosition" in m for _, _, m in vis)
        # stateRequest and factsheetRequest are answered
        n_fs = len(tw.sniffer.messages("factsheet", "agv0"))
        tw.send("instantActions", tw.instant(M.instant_action("stateRequest", "s1"),
                                             M.instant_action("factsheetRequest", "f1")))  # fmt: skip
        st = wait_for(lambda: (s := tw.last_state()) and statuses(s))
        assert st.get("s1") == "FINISHED" and st.get("f1") == "FINISHED"
        assert len(tw.sniffer.messages("factsheet", "agv0")) == n_fs + 1
    finally:
        run = tw.close()
    assert run.audit.clean and run.trace.plan.positions[-1].tolist() == [[0, 3]]
    n, bad = validate_traffic(tmp_path / "run" / "traffic.jsonl", "2.1.0")
    assert n > 20 and bad == []


def test_order_update_extends_the_base(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path)
    try:
        cells = [(0, 0), (0, 1), (0, 2), (0, 3), (0, 4), (0, 5)]
        tw.send("order", tw.order(cells, released=3))  # base r0c0..r0c2, horizon r0c3..r0c5
        s = wait_for(lambda: (s := tw.last_state()) and s["lastNodeId"] == "r0c2" and not s["driving"] and s)
        assert [n["nodeId"] for n in s["nodeStates"]] == ["r0c3", "r0c4", "r0c5"]
        assert not any(n["released"] for n in s["nodeStates"])
        time.sleep(0.3)
        assert tw.last_state()["lastNodeId"] == "r0c2"  # it waits at the end of its base
        # the update: stitching node r0c2 (sequenceId 4) first, everything released
        tw.send("order", tw.order(cells[2:], released=4, uid=1, first_seq=4))
        s = wait_for(lambda: (s := tw.last_state()) and s["lastNodeId"] == "r0c5" and not s["driving"] and s)
        assert s["orderUpdateId"] == 1 and s["errors"] == []
        # a stale update is refused with orderUpdateError and the vehicle stays
        tw.send("order", tw.order(cells[2:], released=4, uid=0, first_seq=4))
        s = wait_for(lambda: (s := tw.last_state()) and s["errors"] and s)
        assert s["errors"][0]["errorType"] == "orderUpdateError" and s["lastNodeId"] == "r0c5"
    finally:
        tw.close()


def test_cancel_mid_edge_stops_within_braking_distance(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path, rtf=2.0)
    try:
        fine = M.instant_action("finePositioning", "fp-end")
        tw.send("order", tw.order([(0, c) for c in range(8)], actions={7: fine}))
        wait_for(lambda: (s := tw.last_state()) and s["lastNodeId"] == "r0c2" and s)
        tw.send("instantActions", tw.instant(M.instant_action("cancelOrder", "cancel-1")))
        s = wait_for(lambda: (s := tw.last_state()) and statuses(s).get("cancel-1") == "FINISHED" and s)
        assert statuses(s)["fp-end"] == "FAILED"  # scheduled order actions are cancelled
        assert s["nodeStates"] == [] and s["edgeStates"] == [] and not s["driving"]
        assert (s["orderId"], s["orderUpdateId"]) == ("o1", 0)  # kept
        running = [st for st in tw.states() if statuses(st).get("cancel-1") == "RUNNING"]
        assert running and all(st["nodeStates"] == [] for st in running)
        # a second cancel: no order to cancel
        tw.send("instantActions", tw.instant(M.instant_action("cancelOrder", "cancel-2")))
        s2 = wait_for(lambda: (s := tw.last_state()) and any(e["errorType"] == "noOrderToCancel" for e in s["errors"])
                      and s)  # fmt: skip
        assert statuses(s2)["cancel-2"] == "FAILED"
    finally:
        run = tw.close()
    (brake,) = run.trace.info["vda5050"]["brakes"]
    from tirl_phys.physics.motion import Limits
    from tirl_phys.vda5050.twin import ruckig_from

    assert brake["phase"] == "move" and brake["speed"] > 0.1
    stop = np.array(brake["stop"])
    travelled = float(np.hypot(*(stop - np.array(brake["pose"][:2]))))
    worst = ruckig_from(0.0, 0.5, 0.0, None, Limits(0.5, 1.0, 5.0), 0.005)[0][-1]  # from top speed
    assert travelled <= brake["braking_distance"] + 0.01 and brake["braking_distance"] <= worst + 1e-9
    final = run.trace.pose[-1, 0, :2]
    assert np.hypot(*(final - stop)) < 0.01  # it stands where the brake ended, between nodes
    assert xy((0, 2))[0] < final[0] < xy((0, 7))[0] - 0.1


def test_pause_holds_and_resumes(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path, rtf=2.0)
    try:
        tw.send("order", tw.order([(0, c) for c in range(6)]))
        wait_for(lambda: (s := tw.last_state()) and s["lastNodeId"] == "r0c1" and s)
        tw.send("instantActions", tw.instant(M.instant_action("startPause", "p1")))
        s = wait_for(lambda: (s := tw.last_state()) and s["paused"] and not s["driving"]
                     and statuses(s).get("p1") == "FINISHED" and s)  # fmt: skip
        x0 = s["agvPosition"]["x"]
        time.sleep(0.5)
        s = tw.last_state()
        assert s["paused"] and abs(s["agvPosition"]["x"] - x0) < 0.005 and s["lastNodeId"] != "r0c5"
        assert len(s["nodeStates"]) >= 1  # the order is kept
        tw.send("instantActions", tw.instant(M.instant_action("stopPause", "p2")))
        s = wait_for(lambda: (s := tw.last_state()) and s["lastNodeId"] == "r0c5" and not s["driving"] and s)
        assert not s["paused"] and s["nodeStates"] == []
    finally:
        run = tw.close()
    assert run.audit.clean


def test_malformed_and_out_of_map_orders_never_move_the_robot(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path)
    try:
        wait_for(tw.last_state)
        bad = tw.order([(0, 0), (0, 1), (0, 2)])
        bad["nodes"][2]["nodePosition"]["x"] = "far"
        tw.send("order", bad)
        s = wait_for(lambda: (s := tw.last_state()) and s["errors"] and s)
        e = s["errors"][0]
        refs = {r["referenceKey"]: r["referenceValue"] for r in e["errorReferences"]}
        assert e["errorType"] == "validationError"
        assert refs == {"topic": "order", "field": "nodes[2].nodePosition.x", "orderId": "o1"}
        assert "vehicle agv0" in e["errorDescription"] and s["orderId"] == ""
        tw.send("order", b"{not json")
        off = tw.order([(0, 0), (0, 1), (0, 2)], oid="o2")
        off["nodes"][2]["nodePosition"]["x"] = 40.0
        tw.send("order", off)
        s = wait_for(lambda: (s := tw.last_state()) and any(e["errorType"] == "orderError" for e in s["errors"]) and s)
        assert s["orderId"] == "" and s["nodeStates"] == []
        time.sleep(0.3)
        assert not any(st["driving"] for st in tw.states())
    finally:
        run = tw.close()
    assert np.abs(run.trace.pose[:, 0, :2] - xy((0, 0))).max() < 0.005  # it never moved
    assert run.trace.info["vda5050"]["stats"]["orders_rejected"] == 3


def test_vehicle_restart_connection_states(broker, tmp_path):
    ex = TwinExecutor(LINE, twin=TwinConfig())
    ex.start()
    conn_topic = ex.topics(0)["connection"]

    def retained():
        got = {}
        ep = Endpoint(broker, f"probe_{time.monotonic_ns()}", lambda t, p, _t: got.setdefault("m", json.loads(p)))
        ep.subscribe(conn_topic)
        ep.connect()
        wait_for(lambda: "m" in got, timeout=10)
        ep.close()
        return got["m"]["connectionState"]

    def becomes(state):  # the retained message is replaced asynchronously (QoS 1): poll, bounded
        return wait_for(lambda: retained() == state, timeout=15)

    s1 = VehicleSession(ex, broker, TrafficLog(None))
    s1.connect()
    assert becomes("ONLINE")
    s1.close(graceful=False)  # a crash: the broker publishes the last will
    assert becomes("CONNECTIONBROKEN")
    s2 = VehicleSession(ex, broker, TrafficLog(None))  # the vehicle restarts
    s2.connect()
    assert becomes("ONLINE")
    s2.close(graceful=True)
    assert becomes("OFFLINE")


@pytest.mark.slow
def test_dispatched_real3_is_clean_and_all_traffic_validates(tmp_path, capsys):
    from tirl_phys.experts import solve
    from tirl_phys.physics.audit import sequences
    from tirl_phys.plan import Plan
    from tirl_phys.resources import REAL3_SCENARIO

    code, out, err = run_cli(capsys, "dispatch", REAL3_SCENARIO, "--solver", "odrmstar", "--broker", "local",
                             "--real-time-factor", "20", "--out", tmp_path, "--no-progress")  # fmt: skip
    assert code == 0, out + err
    assert out.startswith("CLEAN") and "0 missed" in out
    report = json.loads((tmp_path / "dispatch.json").read_text())
    assert report["finished"] and report["sequences_equal"] and report["twin"]["verdict"] == "CLEAN"
    audit = json.loads((tmp_path / "twin" / "audit.json").read_text())
    assert audit["verdict"] == "CLEAN" and audit["success"]
    # the same cells as reproduce's ODrM* plan (trajectories/real3), waits removed
    sc = Scenario.load(REAL3_SCENARIO)
    expected = sequences(solve(sc, "odrmstar"))
    assert sequences(Plan.load(tmp_path / "twin" / "plan.json")) == expected
    for log in (tmp_path / "traffic.jsonl", tmp_path / "twin" / "traffic.jsonl"):
        n, bad = validate_traffic(log, "2.1.0")
        assert n > 50 and bad == []


def test_twin_cli_smoke(tmp_path, capsys):
    at_goal = tmp_path / "home.json"
    Scenario.from_dict({"name": "home", "cell_size": 0.5, "grid": ["...."], "starts": [[0, 1]],
                        "goals": [[0, 1]]}).save(at_goal)  # fmt: skip
    code, out, err = run_cli(capsys, "twin", at_goal, "--broker", "local", "--exit-when-idle", "0.2",
                             "--time-limit", "20", "--out", tmp_path / "run", "--no-progress")  # fmt: skip
    assert code == 0, out + err
    assert out.startswith("CLEAN") and "0 orders" in out
    for name in ("audit.json", "plan.json", "trace.npz", "traffic.jsonl", "vda5050.json"):
        assert (tmp_path / "run" / name).is_file()
    summary = json.loads((tmp_path / "run" / "vda5050.json").read_text())
    assert summary["vehicles"]["agv0"]["orderId"] == "" and summary["messages"] >= 3  # ONLINE, factsheet, state
    code, _, err = run_cli(capsys, "twin", at_goal, "--broker", "nowhere", "--out", tmp_path / "x")
    assert code == 2 and "--broker must be HOST:PORT or local" in err
    code, _, err = run_cli(capsys, "twin", at_goal, "--broker", "local", "--real-time-factor", "0", "--out",
                           tmp_path / "x")  # fmt: skip
    assert code == 2 and "--real-time-factor" in err


def test_version_3_0_0_on_the_wire(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path, version="3.0.0")
    try:
        o = M.outgoing(tw.order([(0, 0), (0, 1)]), "order", "3.0.0")
        tw.master.publish(M.topic(MFR, "agv0", "order", "3.0.0"), encode(o))
        got = wait_for(lambda: [m for _, _, m in tw.sniffer.messages("state", "agv0")
                                if m["lastNodeId"] == "r0c1" and not m["driving"]])  # fmt: skip
        s = got[-1]
        assert s["version"] == "3.0.0" and "mobileRobotPosition" in s and "agvPosition" not in s
        assert "powerSupply" in s and s["safetyState"]["activeEmergencyStop"] == "NONE"
        assert wait_for(lambda: tw.sniffer.messages("factsheet", "agv0"))[-1][2]["mobileRobotGeometry"]
    finally:
        tw.close()
    n, bad = validate_traffic(tmp_path / "run" / "traffic.jsonl", "3.0.0")
    assert n > 5 and bad == []


@pytest.mark.slow
def test_bench_vda5050_smoke(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "bench_vda5050.py"
    spec = importlib.util.spec_from_file_location("bench_vda5050", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.main(["--agents", "4", "--duration", "3", "--real-time-factor", "4", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["vehicles"] == 4 and r["invalid_messages"] == 0 and r["missed_updates"] == 0
    assert r["state"]["count"] > 0 and r["visualization"]["count"] > 0 and r["moves_done"] > 0
    assert r["twin_exit"] in (0, 1)


def test_init_position_accepts_what_the_sensors_see(broker, tmp_path):
    tw = Twin(broker, LINE, tmp_path)
    try:
        wait_for(tw.last_state)
        x, y = xy((0, 0))
        ok = M.instant_action("initPosition", "i1", {"x": x + 0.01, "y": y, "theta": 0.0, "mapId": "line",
                                                     "lastNodeId": "home"})  # fmt: skip
        far = M.instant_action("initPosition", "i2", {"x": x + 2.0, "y": y, "theta": 0.0, "mapId": "line",
                                                      "lastNodeId": "nowhere"})  # fmt: skip
        tw.send("instantActions", tw.instant(ok, far))
        s = wait_for(lambda: (s := tw.last_state()) and "i2" in statuses(s) and s)
        assert statuses(s) == {"i1": "FINISHED", "i2": "FAILED"}
        assert s["lastNodeId"] == "home" and s["errors"][0]["errorType"] == "initPositionError"
        assert abs(s["agvPosition"]["x"] - x) < 0.02  # ground-truth localisation: the pose is what it was
    finally:
        tw.close()


def test_dispatch_reports_a_refused_order(broker, tmp_path, capsys):
    tw = Twin(broker, LINE, tmp_path)
    try:
        elsewhere = tmp_path / "elsewhere.json"
        Scenario.from_dict({"name": "line", "cell_size": 0.5, "grid": ["........", "........"],
                            "starts": [[0, 3]], "goals": [[0, 5]]}).save(elsewhere)  # fmt: skip
        code, out, err = run_cli(capsys, "dispatch", elsewhere, "--solver", "odrmstar", "--broker", str(broker),
                                 "--timeout", "20", "--out", tmp_path / "d", "--no-progress")  # fmt: skip
        assert code == 1, out + err
        assert "a vehicle refused its order: agv0: noRouteError" in out
        report = json.loads((tmp_path / "d" / "dispatch.json").read_text())
        assert not report["finished"] and report["traversed"]["agv0"] == []
    finally:
        run = tw.close()
    assert np.abs(run.trace.pose[:, 0, :2] - xy((0, 0))).max() < 0.005


def test_safety_layer_stops_a_robot_sent_into_another_and_reports_the_field(broker, tmp_path):
    two = Scenario.from_dict({"name": "line", "cell_size": 0.5, "grid": ["........", "........"],
                              "starts": [[0, 0], [0, 4]], "goals": [[0, 7], [0, 4]]})  # fmt: skip
    tw = Twin(broker, two, tmp_path, rtf=2.0, safety="on")
    try:
        tw.send("order", tw.order([(0, c) for c in range(8)]))  # straight through agv1, standing on r0c4
        wait_for(lambda: any(st["safetyState"]["fieldViolation"] for st in tw.states()), timeout=30)
        time.sleep(0.5)
        s = tw.last_state()
        assert s["lastNodeId"] in ("r0c2", "r0c3") and s["nodeStates"]  # held short of agv1, order kept
    finally:
        run = tw.close()
    assert (
        run.audit.report["contacts"]["robot_robot"] == 0
        and run.trace.info["safety"]["summary"]["protective_stop"]["count"] >= 1
    )


def test_connect_returns_once_subscribed(broker):
    # connect() waits for the SUBACKs, not only the CONNACK: a message published right after it returns (the first
    # order of a test or of the master) reaches the new subscriber.  Without the wait the broker could see the
    # PUBLISH first and drop it (once seen under load in CI: the twin never got its order).
    pub = Endpoint(broker, f"pub_{time.monotonic_ns()}").connect()
    try:
        for k in range(10):
            got = threading.Event()
            sub = Endpoint(broker, f"sub_{k}_{time.monotonic_ns()}", lambda t, p, _t, got=got: got.set())
            sub.subscribe(f"uagv/v2/test/sub{k}/order")
            sub.connect()
            pub.publish(f"uagv/v2/test/sub{k}/order", b"{}")
            assert got.wait(10), f"message {k} lost: published before the subscription was active"
            later = threading.Event()
            sub._handler = lambda t, p, _t, later=later: later.set()
            sub.subscribe(f"uagv/v2/test/sub{k}/state")  # a subscription after connect: acknowledged on return
            pub.publish(f"uagv/v2/test/sub{k}/state", b"{}")
            assert later.wait(10)
            sub.close()
    finally:
        pub.close()
