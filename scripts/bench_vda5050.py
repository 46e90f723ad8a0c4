"""VDA 5050 over MQTT at scale: a DHC case's robots as twin vehicles, dispatched by a master, latencies measured.

The vehicles run as their own process (``tirl-phys twin``, as a real fleet's would), the master (the
:class:`~tirl_phys.vda5050.master.Dispatcher`) in this one, both on a Mosquitto child process on 127.0.0.1.
Reported: the twin's achieved real-time factor; ``state`` / ``visualization`` latency (publish timestamp ->
receipt by the master, ms: p50 / p99 / max); the machine's own floor (``loopback``: plain messages at the
fleet's rate through the same broker with nothing else running); order updates sent / resent / missed (an
update no state ever acknowledged); moves completed; the messages on the wire.  Bounded by ``--duration``.

    python scripts/bench_vda5050.py                      # 64 vehicles, DHC 40x40 case 0, real time, 60 s
    python scripts/bench_vda5050.py --agents 4 --duration 5 --json
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def loopback(address, rate: float, seconds: float) -> dict:
    """The floor this machine sets: small JSON messages published at ``rate`` per second through the same broker
    by a client of this process to another one, nothing else running here (ms: p50 / p99 / max)."""
    import numpy as np

    from tirl_phys.vda5050.transport import Endpoint, encode

    got: list[float] = []
    sub = Endpoint(address, "bench_loop_sub", lambda t, p, r: got.append(r - json.loads(p)["t"]))
    sub.subscribe("bench/loop")
    sub.connect()
    pub = Endpoint(address, "bench_loop_pub").connect()
    n = int(rate * seconds)
    t0 = time.monotonic()
    for k in range(n):  # bounded: n messages, paced at ``rate``
        pub.publish("bench/loop", encode({"t": time.time(), "k": k, "pad": "x" * 200}))
        ahead = t0 + (k + 1) / rate - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
    time.sleep(0.5)
    pub.close()
    sub.close()
    lat = np.array(got) * 1e3
    if not len(lat):
        return {"count": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    p50, p99 = np.percentile(lat, [50, 99])
    return {"count": len(lat), "p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(lat.max())}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", type=int, default=40, help="DHC map size (40 or 80)")
    p.add_argument("--agents", type=int, default=64, help="DHC team size (4, 8, 16, 32, 64)")
    p.add_argument("--case", type=int, default=0, help="DHC case 0..199")
    p.add_argument("--solver", default="lacam", help="planner of the dispatched plan (default lacam)")
    p.add_argument("--real-time-factor", type=float, default=1.0, help="the twin's real-time factor (default 1)")
    p.add_argument("--duration", type=float, default=60.0, help="wall seconds of dispatching (default 60)")
    p.add_argument("--visualization-hz", type=float, default=5.0, help="visualization rate per vehicle")
    p.add_argument("--sim-dt", type=float, default=None, help="the twin's physics timestep (default 0.005 s)")
    p.add_argument("--json", action="store_true", help="print the results as JSON only")
    args = p.parse_args(argv)

    from tirl_phys.benchmarks import load_dhc
    from tirl_phys.experts import solve_detailed
    from tirl_phys.physics.consts import ROBOT_PREFIX
    from tirl_phys.scenario import Scenario
    from tirl_phys.vda5050.broker import LocalBroker
    from tirl_phys.vda5050.master import Dispatcher
    from tirl_phys.vda5050.orders import OrderBook

    case = load_dhc(args.size, args.agents)[args.case]
    sc = Scenario(case.obstacles, case.starts, case.goals, 0.5, f"dhc{args.size}x{args.agents}_{args.case}")
    res = solve_detailed(sc, args.solver, time_limit=30.0)
    if res.plan is None:
        print(f"bench_vda5050: {args.solver} found no plan ({res.status})", file=sys.stderr)
        return 1
    serials = [ROBOT_PREFIX.format(i).rstrip("/") for i in range(sc.num_agents)]
    with tempfile.TemporaryDirectory(prefix="bench_vda5050_") as tmp, LocalBroker() as broker:
        rate = sc.num_agents * (args.visualization_hz + 1.0)  # about what the fleet publishes
        floor = loopback(broker.address, rate, min(5.0, args.duration))
        scen = Path(tmp) / "scenario.json"
        sc.save(scen)
        cmd = [sys.executable, "-m", "tirl_phys.cli", "twin", str(scen), "--broker", str(broker.address),
               "--real-time-factor", str(args.real_time_factor), "--visualization-hz", str(args.visualization_hz),
               "--time-limit", str(args.duration + 30), "--exit-when-idle", "1", "--out", str(Path(tmp) / "twin"),
               "--no-progress"] + (["--sim-dt", str(args.sim_dt)] if args.sim_dt else [])  # fmt: skip
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        twin = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        try:
            book = OrderBook(sc, res.plan, serials)
            t0 = time.monotonic()
            result = Dispatcher(book, broker.address).run(timeout=args.duration, connect_timeout=60.0)
            wall = time.monotonic() - t0
        finally:
            if twin.poll() is None:
                twin.send_signal(signal.SIGTERM)  # the twin stops serving and writes its run folder
            try:
                out, _ = twin.communicate(timeout=120)
            except subprocess.TimeoutExpired:
                twin.kill()
                out, _ = twin.communicate()
        summary_file = Path(tmp) / "twin" / "vda5050.json"
        twin_summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
    d = result.to_dict()
    total_moves = int(sum(len(m) for m in book.graph.moves))
    report = {
        "scenario": sc.name,
        "vehicles": sc.num_agents,
        "solver": args.solver,
        "real_time_factor": args.real_time_factor,
        "sim_dt": args.sim_dt or 0.005,
        "achieved_real_time_factor": twin_summary.get("achieved_real_time_factor"),
        "duration_s": round(wall, 2),
        "finished": result.finished,
        "reason": result.reason,
        "moves_done": int(book.progress.sum()),
        "moves_total": total_moves,
        "order_updates": result.updates_sent,
        "resends": result.resends,
        "missed_updates": result.missed_updates,
        "state": d["latency"]["state"],
        "visualization": d["latency"]["visualization"],
        "loopback": floor,
        "twin_messages": twin_summary.get("messages"),
        "invalid_messages": len(result.invalid),
        "errors": result.errors[:5],
        "twin_exit": twin.returncode,
        "twin_output_tail": "" if twin.returncode in (0, 1) else out.decode(errors="replace")[-2000:],
    }
    if args.json:
        print(json.dumps(report, indent=1))
        return 0

    def ms(v):
        return "-" if v is None else f"{v:.1f}"

    achieved = report["achieved_real_time_factor"] or 0.0
    print(f"VDA 5050 bench: {report['vehicles']} vehicles on {sc.name} ({args.solver} plan, {total_moves} moves), "
          f"real-time factor {args.real_time_factor:g} (achieved {achieved:.2f})")  # fmt: skip
    print(f"{'topic':<14}{'messages':>10}{'p50 ms':>10}{'p99 ms':>10}{'max ms':>10}")
    for name in ("state", "visualization", "loopback"):
        r = report[name]
        print(f"{name:<14}{r['count']:>10}{ms(r['p50_ms']):>10}{ms(r['p99_ms']):>10}{ms(r['max_ms']):>10}")
    print(f"order updates {result.updates_sent} (resent {result.resends}, missed {result.missed_updates}); "
          f"moves {report['moves_done']}/{total_moves} in {wall:.1f} s; {result.reason}; "
          f"{report['invalid_messages']} invalid messages")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
