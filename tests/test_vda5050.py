"""VDA 5050 without a broker: schemas, messages and the 3.0.0 adapter, the vehicle's order logic, the order book
(plan -> orders with a release horizon) and ``export-vda5050``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import run_cli

from tirl_phys.errors import InputError
from tirl_phys.plan import Plan
from tirl_phys.resources import REAL3_SCENARIO
from tirl_phys.scenario import Scenario
from tirl_phys.vda5050 import messages as M
from tirl_phys.vda5050.orders import OrderBook
from tirl_phys.vda5050.schema import SCHEMA_DIR, TOPICS, VERSIONS, MessageError, check, parse, problems
from tirl_phys.vda5050.twin import ruckig_from
from tirl_phys.vda5050.vehicle import OrderRejected, VehicleLogic

CORRIDOR = Scenario.from_dict({"name": "corridor", "cell_size": 0.5, "grid": ["......", ".#...."],
                               "starts": [[0, 0]], "goals": [[0, 5]]})  # fmt: skip


def order(cells, released=None, oid="o1", uid=0, first_seq=0, sc=CORRIDOR, actions=None):
    released = len(cells) if released is None else released
    nodes, edges = M.order_graph(cells, first_seq, released, sc.shape, sc.cell_size, sc.name, 0.05)
    for k, a in (actions or {}).items():
        nodes[k]["actions"].append(a)
    return M.order_message(M.Headers().header("order", "m", "agv0"), oid, uid, nodes, edges)


def xy(cell, sc=CORRIDOR):
    from tirl_phys.frames import cell_to_world

    return cell_to_world(np.array(cell), sc.shape, sc.cell_size)


def test_shipped_schemas_and_licence():
    for v in VERSIONS:
        for t in TOPICS:
            assert (SCHEMA_DIR / v / f"{t}.schema").is_file()
    assert "Verband der Automobilindustrie" in (SCHEMA_DIR / "LICENSE.txt").read_text()


def test_a_failing_message_names_topic_field_and_vehicle():
    o = order([(0, 0), (0, 1), (0, 2)])
    check(o, "order", "2.1.0", "agv0")
    o["nodes"][1]["nodePosition"]["x"] = "left"
    with pytest.raises(MessageError) as e:
        check(o, "order", "2.1.0", "agv7")
    assert (e.value.topic, e.value.field, e.value.vehicle) == ("order", "nodes[1].nodePosition.x", "agv7")
    assert "VDA 5050 order of vehicle agv7: field nodes[1].nodePosition.x" in str(e.value)
    assert isinstance(e.value, InputError)
    del o["edges"][0]["released"]
    assert ("edges[0].released", "'released' is a required property") in problems(o, "order", "2.1.0")
    with pytest.raises(MessageError, match="field \\(message\\): not JSON"):
        parse(b"{nope", "order", "2.1.0", "agv0")


def test_version_adapter_round_trip_validates_both_ways():
    o = order([(0, 0), (0, 1), (0, 2)], released=2)
    o3 = M.outgoing(o, "order", "3.0.0")
    check(o3, "order", "3.0.0", "agv0")
    assert o3["nodes"][0]["nodePosition"]["allowedDeviationXY"] == {"a": 0.05, "b": 0.05, "theta": 0.0}
    back = M.incoming(o3, "order", "3.0.0")
    assert {**back, "version": "2.1.0"} == o
    conn = {**M.Headers().header("connection", "m", "agv0"), "connectionState": "CONNECTIONBROKEN"}
    c3 = M.outgoing(conn, "connection", "3.0.0")
    assert c3["connectionState"] == "CONNECTION_BROKEN"
    check(c3, "connection", "3.0.0", "agv0")
    assert M.topic("m", "agv0", "state", "3.0.0") == "uagv/v3/m/agv0/state"
    assert M.split_topic("uagv/v2/m/agv0/order") == ("m", "agv0", "order")
    assert abs(M.parse_timestamp(M.timestamp(1234.5678)) - 1234.567) < 1e-6


def test_vehicle_takes_an_order_and_traverses_it():
    lg = VehicleLogic("agv0", CORRIDOR, "corridor")
    fine = M.instant_action("finePositioning", "a-end")
    assert lg.receive_order(order([(0, 0), (0, 1), (0, 2)], actions={2: fine}), xy((0, 0)))
    assert lg.last_node_id == "r0c0" and [n["nodeId"] for n in lg.nodes] == ["r0c1", "r0c2"]
    assert [r.node_id for r in lg.route()] == ["r0c1", "r0c2"]
    assert lg.action_states["a-end"]["actionStatus"] == "WAITING"
    lg.traverse(2)
    assert lg.last_node_id == "r0c1" and [e["edgeId"] for e in lg.edges] == ["r0c1-r0c2"]
    lg.traverse(4)
    assert not lg.executing() and lg.action_states["a-end"]["actionStatus"] == "FINISHED"
    part = lg.order_part()
    assert part["nodeStates"] == [] and part["lastNodeSequenceId"] == 4
    # a resend of the same update is ignored; a lower update id is refused
    assert lg.receive_order(order([(0, 0), (0, 1), (0, 2)]), xy((0, 2))) is False


def test_order_updates_stitch_and_refuse():
    lg = VehicleLogic("agv0", CORRIDOR, "corridor")
    lg.receive_order(order([(0, 0), (0, 1), (0, 2), (0, 3)], released=2), xy((0, 0)))
    assert [r.node_id for r in lg.route()] == ["r0c1"] and lg.has_horizon()
    # wrong stitching node: the update's first node must be the last base node (r0c1, sequenceId 2)
    with pytest.raises(OrderRejected, match="stitching"):
        lg.receive_order(order([(0, 2), (0, 3)], uid=1, first_seq=4), xy((0, 0)))
    assert lg.errors[-1]["errorType"] == "orderUpdateError"
    lg.receive_order(order([(0, 1), (0, 2), (0, 3), (0, 4)], released=3, uid=1, first_seq=2), xy((0, 0)))
    assert [r.node_id for r in lg.route()] == ["r0c1", "r0c2", "r0c3"]
    assert [n["nodeId"] for n in lg.nodes] == ["r0c1", "r0c2", "r0c3", "r0c4"] and not lg.errors
    with pytest.raises(OrderRejected):
        lg.receive_order(order([(0, 1), (0, 2)], uid=0, first_seq=2), xy((0, 0)))
    assert lg.errors[-1]["errorType"] == "orderUpdateError" and lg.update_id == 1


@pytest.mark.parametrize(
    "cells, kind, field",
    [
        ([(0, 0), (1, 1)], "orderError", "nodePosition"),  # (1, 1) is an obstacle
        ([(0, 0), (0, 1), (0, 9)], "orderError", "nodePosition"),  # off the map
        ([(0, 1), (0, 2)], "noRouteError", None),  # the first node is not where the vehicle stands
    ],
)
def test_undrivable_orders_are_refused_without_touching_the_buffer(cells, kind, field):
    lg = VehicleLogic("agv0", CORRIDOR, "corridor")
    with pytest.raises(OrderRejected):
        lg.receive_order(order(cells), xy((0, 0)))
    assert lg.order_id == "" and lg.nodes == [] and lg.route() == []
    refs = {r["referenceKey"]: r["referenceValue"] for r in lg.errors[0]["errorReferences"]}
    assert lg.errors[0]["errorType"] == kind and refs["orderId"] == "o1"
    if field:
        assert refs["field"] == field
    # an accepted order clears the warning
    lg.receive_order(order([(0, 0), (0, 1)], oid="o2"), xy((0, 0)))
    assert lg.errors == []


def test_edge_through_an_obstacle_and_unsupported_actions():
    lg = VehicleLogic("agv0", CORRIDOR, "corridor")
    o = order([(0, 0), (0, 1)])
    o["nodes"][1]["nodePosition"].update(x=0.75, y=0.25)  # (1, 1): an obstacle
    with pytest.raises(OrderRejected):
        lg.receive_order(o, xy((0, 0)))
    lift = M.instant_action("pick", "p1")
    with pytest.raises(OrderRejected, match="pick is not supported"):
        lg.receive_order(order([(0, 0), (0, 1)], actions={1: lift}), xy((0, 0)))


def test_cancel_fails_scheduled_actions_and_keeps_ids():
    lg = VehicleLogic("agv0", CORRIDOR, "corridor")
    cancel = M.instant_action("cancelOrder", "c1")
    assert not lg.start_cancel(cancel)  # no order: FAILED + noOrderToCancel
    assert lg.instant_states["c1"]["actionStatus"] == "FAILED" and lg.errors[0]["errorType"] == "noOrderToCancel"
    fine = M.instant_action("finePositioning", "a-end")
    lg.receive_order(order([(0, 0), (0, 1), (0, 2)], actions={2: fine}), xy((0, 0)))
    assert lg.start_cancel(M.instant_action("cancelOrder", "c2"))
    assert lg.instant_states["c2"]["actionStatus"] == "RUNNING" and lg.route() == []
    assert lg.action_states["a-end"]["actionStatus"] == "FAILED"
    lg.finish_cancel()
    assert lg.instant_states["c2"]["actionStatus"] == "FINISHED" and (lg.order_id, lg.update_id) == ("o1", 0)
    assert not lg.start_cancel(M.instant_action("cancelOrder", "c3"))  # the order was cancelled already


def test_ruckig_brake_and_extension():
    from tirl_phys.physics.motion import Limits

    lim = Limits(0.5, 1.0, 5.0)
    pos, vel, acc = ruckig_from(0.0, 0.5, 0.0, None, lim, 0.005)
    assert vel[-1] == 0 and np.all(np.diff(pos) >= -1e-12)
    assert 0.5**2 / 2 < pos[-1] < 0.5**2 / 2 + 0.5 * 0.5 * (1.0 / 5.0) + 1e-9  # v^2/2a plus the jerk ramp
    pos, vel, _ = ruckig_from(0.2, 0.4, 0.0, 1.5, lim, 0.005)
    assert pos[-1] == 1.5 and vel[-1] == 0 and np.abs(vel).max() <= 0.5 + 1e-9


def test_order_book_releases_follow_the_dependency_graph():
    sc = Scenario.load(REAL3_SCENARIO)
    from tirl_phys.experts import solve

    plan = solve(sc, "odrmstar")
    book = OrderBook(sc, plan, ["agv0", "agv1", "agv2"], order_prefix="t")
    for i, o in enumerate(book.export()["orders"].values()):
        check(o, "order", "2.1.0", f"agv{i}")
        released = [n["nodeId"] for n in o["nodes"] if n["released"]]
        assert len(released) == book.released[i] + 1
    # no robot holds a cell another robot still has to leave: every released move's dependencies are met
    for r in book.releases():
        if r.sequence_id // 2 <= book.released[r.robot]:
            assert all(book.progress[j] * 2 >= q for j, q in r.needs)
    # report the robots' progress until every move is released and done
    for _ in range(100):
        if book.finished():
            break
        for i in range(3):
            book.report(i, 2 * int(book.released[i]))
    assert book.finished() and list(book.released) == [len(m) for m in book.graph.moves]
    seqs = [[f"r{c[0]}c{c[1]}" for c in p] for p in book.paths]
    from tirl_phys.physics.audit import sequences

    assert seqs == [[f"r{c[0]}c{c[1]}" for c in s] for s in sequences(plan)]


def test_order_update_starts_at_the_stitching_node():
    sc = Scenario.load(REAL3_SCENARIO)
    from tirl_phys.experts import solve

    book = OrderBook(sc, solve(sc, "odrmstar"), ["agv0", "agv1", "agv2"], order_prefix="t")
    i = next(k for k in range(3) if book.released[k] < len(book.graph.moves[k]))
    first = book.order(i)
    last_base = max(n["sequenceId"] for n in first["nodes"] if n["released"])
    for j in range(3):
        book.report(j, 2 * int(book.released[j]))
    upd = book.order(i, update=True)
    assert upd["orderUpdateId"] == 1 and upd["orderId"] == first["orderId"]
    assert upd["nodes"][0]["sequenceId"] == last_base and upd["nodes"][0]["released"]


def test_export_vda5050_cli(tmp_path, capsys):
    code, out, err = run_cli(capsys, "export-vda5050", "trajectories/real3/plan.json", "--out", str(tmp_path / "x"))
    assert code == 0, err
    files = sorted(p.name for p in (tmp_path / "x").iterdir())
    assert files == ["agv0.full.json", "agv0.order.json", "agv1.full.json", "agv1.order.json", "agv2.full.json",
                     "agv2.order.json", "releases.json"]  # fmt: skip
    for i in range(3):
        full = json.loads((tmp_path / "x" / f"agv{i}.full.json").read_text())
        check(full, "order", "2.1.0", f"agv{i}")
        assert all(n["released"] for n in full["nodes"])
    plan = Plan.load("trajectories/real3/plan.json")
    from tirl_phys.physics.audit import sequences

    full0 = json.loads((tmp_path / "x" / "agv0.full.json").read_text())
    assert [n["nodeId"] for n in full0["nodes"]] == [f"r{r}c{c}" for r, c in sequences(plan)[0]]
    code, _, err = run_cli(
        capsys, "export-vda5050", str(tmp_path / "x" / "releases.json"), "--out", str(tmp_path / "y")
    )
    assert code == 2 and "not a plan" in err
    lone = tmp_path / "lone"
    lone.mkdir()
    plan.save(lone / "plan.json")
    code, _, err = run_cli(capsys, "export-vda5050", str(lone / "plan.json"), "--out", str(tmp_path / "z"))
    assert code == 2 and "--scenario" in err


def test_incremental_release_equals_the_full_fixpoint():
    from tirl_phys.benchmarks import load_dhc
    from tirl_phys.experts import solve_detailed

    case = load_dhc(40, 16)[3]
    sc = Scenario(case.obstacles, case.starts, case.goals, 0.5, "x")
    plan = solve_detailed(sc, "lacam", time_limit=10).plan
    serials = [f"agv{i}" for i in range(16)]
    inc, full = OrderBook(sc, plan, serials), OrderBook(sc, plan, serials)
    rng = np.random.default_rng(0)
    for _ in range(20000):  # robots report their released moves done in a random order
        if inc.finished():
            break
        i = int(rng.integers(16))
        if inc.progress[i] < inc.released[i]:
            inc.report(i, 2 * int(inc.progress[i] + 1))
            full.progress[i] = inc.progress[i]
            full._advance()
            assert np.array_equal(inc.released, full.released)
    assert inc.finished()
