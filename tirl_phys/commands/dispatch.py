"""``tirl-phys dispatch SCENARIO (--solver S | --plan FILE) --broker HOST:PORT|local``: a plan as VDA 5050 orders.

The master-control side (:mod:`tirl_phys.vda5050.master`): each robot gets one order (its cells as nodes, in
metres) whose base holds only the cells it may enter (the plan's Action Dependency Graph), the rest as horizon;
order updates release more as the vehicles' ``state`` messages report progress.  ``--broker local`` starts
Mosquitto and the vehicles too (``tirl-phys twin`` in-process, run folder in ``--out DIR/twin``), so the loop
runs end to end in one command.  Writes ``--out DIR/dispatch.json`` (per-robot planned and traversed nodes,
updates, resends, missed updates, state / visualization latencies) and ``DIR/traffic.jsonl``.  Exit 0 iff every
robot traversed its last node, no update was missed and the traversed nodes are the plan's (with ``local``:
also the twin's audit CLEAN with every robot on its goal), 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

from tqdm import tqdm

from ..atomic import write_text_atomic
from ..errors import InputError
from ..experts.solver import solve_detailed, solver_choices
from ..physics.consts import ROBOT_PREFIX
from ..plan import Plan
from ..scenario import Scenario
from ..vda5050.broker import LocalBroker, parse_broker
from ..vda5050.master import Dispatcher
from ..vda5050.orders import OrderBook
from ..vda5050.service import run_twin
from ..vda5050.transport import TrafficLog
from ._options import video_options
from .twin import add_twin_options, executor_config, fleet_of, twin_config

NAME = "dispatch"
HELP = "send a grid plan (--solver or --plan) to VDA 5050 vehicles as orders with a release horizon and follow them"


def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario file (.json, .scen, benchmark .npz#K)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--solver", choices=solver_choices(), help="planner whose plan is dispatched")
    src.add_argument("--plan", metavar="FILE", help="a saved plan (plan.json) to dispatch")
    p.add_argument("--broker", required=True, metavar="HOST:PORT|local",
                   help="MQTT broker of the vehicles, or local: start Mosquitto and the vehicles (twin) here",
                   )  # fmt: skip
    p.add_argument("--time-limit", type=float, default=10.0, help="planner time limit in seconds (default 10)")
    p.add_argument("--timeout", type=float, default=600.0, metavar="S",
                   help="give up S wall seconds after the first orders went out (default 600)")  # fmt: skip
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                   help="wait at most S s for every vehicle to be ONLINE (default 30)")  # fmt: skip
    p.add_argument("--out", default=None, metavar="DIR", help="write DIR/dispatch.json and DIR/traffic.jsonl")
    add_twin_options(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    size, speed = video_options(args)
    sc = Scenario.load(args.scenario)
    address = parse_broker(args.broker)
    if address is None and args.out is None:
        raise InputError("--broker local runs the vehicles here too: give --out DIR for their run folder")
    if args.plan:
        plan = Plan.load(args.plan)
        if plan.num_agents != sc.num_agents or not (plan.positions[0] == sc.starts).all():
            raise InputError(f"--plan {args.plan}: its first cells are not {sc.name}'s {sc.num_agents} starts")
    else:
        res = solve_detailed(sc, args.solver, time_limit=args.time_limit)
        if res.plan is None:
            print(f"tirl-phys dispatch: {args.solver} found no plan ({res.status}: {res.reason})", file=sys.stderr)
            return 1
        plan = res.plan
    serials = [ROBOT_PREFIX.format(i).rstrip("/") for i in range(sc.num_agents)]
    book = OrderBook(sc, plan, serials, args.manufacturer, args.vda_version)
    out = Path(args.out) if args.out else None
    traffic = TrafficLog(out / "traffic.jsonl" if out else None)
    broker = twin_thread = None
    twin_box: dict = {}
    try:
        if address is None:
            broker = LocalBroker()
            address = broker.start()
            fleet, thresholds = fleet_of(args, sc.num_agents)
            ready, stop = threading.Event(), threading.Event()

            def serve():
                try:
                    twin_box["run"] = run_twin(sc, out / "twin", address, twin_config(args, exit_when_idle=None),
                                               config=executor_config(args),
                                               fleet=fleet, thresholds=thresholds, progress=False,
                                               video=args.video, rerun=args.rerun, size=size, speed=speed,
                                               safety=args.safety,
                                               on_ready=lambda _a: ready.set(), stop=stop)  # fmt: skip
                except BaseException as exc:  # reported by the main thread
                    twin_box["error"] = exc
                    ready.set()

            twin_thread = threading.Thread(target=serve, name="twin", daemon=True)
            twin_thread.start()
            ready.wait(args.connect_timeout)
            if "error" in twin_box:
                raise twin_box["error"]
        bar = None
        if not args.no_progress:
            bar = tqdm(total=int(sum(len(m) for m in book.graph.moves)), unit="node", desc="dispatch", leave=False)

        def progress(b):
            if bar is not None:
                bar.update(int(b.progress.sum()) - bar.n)

        result = Dispatcher(book, address, traffic).run(args.timeout, args.connect_timeout, progress)
        if bar is not None:
            bar.close()
    finally:
        if twin_thread is not None:
            stop.set()
            twin_thread.join(timeout=600)
        traffic.close()
        if broker is not None:
            broker.stop()
    report = result.to_dict()
    ok = result.finished and result.missed_updates == 0 and result.sequences_equal and not result.invalid
    if "run" in twin_box:
        tw = twin_box["run"]
        report["twin"] = {"verdict": tw.audit.grade, "success": bool(tw.trace.success), "out": str(tw.out)}
        print(tw.audit.verdict())
        ok = ok and tw.ok
    elif "error" in twin_box:
        raise twin_box["error"]
    if out is not None:
        write_text_atomic(out / "dispatch.json", json.dumps(report, indent=1) + "\n")
    lat = report["latency"]["state"]
    print(f"dispatch: {result.reason}; {result.updates_sent} order updates ({result.resends} resent, "
          f"{result.missed_updates} missed); nodes as planned: {'yes' if result.sequences_equal else 'NO'}; "
          f"state latency p99 {lat['p99_ms'] if lat['p99_ms'] is not None else float('nan'):.1f} ms; "
          f"{len(result.invalid)} invalid messages")  # fmt: skip
    for line in result.errors[:5] + result.invalid[:5]:
        print(f"  {line}")
    return 0 if ok else 1
