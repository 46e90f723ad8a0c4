"""``tirl-phys twin SCENARIO --broker HOST:PORT|local --out DIR``: the scenario's AGVs as VDA 5050 vehicles.

Every AGV of the MuJoCo scene (serial numbers = the scene's robot names, ``agv0``, ``agv1``, ...) subscribes to
``uagv/v2/{manufacturer}/{serial}/order`` and ``.../instantActions`` and publishes ``connection`` (with a last
will), ``state``, ``visualization`` and ``factsheet`` (:mod:`tirl_phys.vda5050`).  It serves until interrupted
(Ctrl-C or SIGTERM), ``--time-limit S`` wall seconds, or with ``--exit-when-idle S`` until every vehicle
finished its orders and nothing arrived for S seconds; then it writes the run folder of ``simulate``
(audit.json, plan.json, trace; video.mp4 with --video, recording.rrd with --rerun) plus traffic.jsonl and
vda5050.json.  Exit 0 iff every robot ended on its scenario goal and the audit is CLEAN, 1 otherwise, 2 on
bad input.
"""

from __future__ import annotations

import signal
import threading

from ..physics.executors import ExecutorConfig
from ..physics.fleet import resolve
from ..physics.margins import Thresholds
from ..scenario import Scenario
from ..vda5050.broker import parse_broker
from ..vda5050.service import run_twin
from ..vda5050.twin import TwinConfig
from ._options import add_video_options, video_options

NAME = "twin"
HELP = "serve the scenario's AGVs as VDA 5050 vehicles over MQTT (a digital twin for a fleet manager) and audit the run"


def add_twin_options(p) -> None:
    """The vehicle-side options ``twin`` and ``dispatch --broker local`` share."""
    p.add_argument("--fleet", default="ideal", metavar="PRESET|FILE",
                   help="fleet model: ideal, realistic, harsh or a JSON file (default ideal)")  # fmt: skip
    p.add_argument("--fleet-seed", type=int, default=0, help="seed of the fleet's per-robot draws (default 0)")
    p.add_argument("--thresholds", metavar="FILE", default=None, help="audit thresholds JSON (default: built in)")
    p.add_argument("--executor", choices=("twin",), default="twin",
                   help="twin: the order-driven executor (each vehicle drives its released base with the executors' "
                        "ruckig profiles and tracking controller)")  # fmt: skip
    p.add_argument("--real-time-factor", type=float, default=1.0, metavar="X",
                   help="simulated seconds per wall second (default 1: real time)")  # fmt: skip
    p.add_argument("--manufacturer", default="tirl_phys", help="manufacturer topic level (default tirl_phys)")
    p.add_argument("--vda-version", default="2.1.0", choices=("2.1.0", "3.0.0"),
                   help="VDA 5050 version spoken and validated (default 2.1.0)")  # fmt: skip
    p.add_argument("--visualization-hz", type=float, default=5.0, metavar="HZ",
                   help="visualization messages per second per vehicle (default 5, 0: none)")  # fmt: skip
    p.add_argument(
        "--state-interval",
        type=float,
        default=1.0,
        metavar="S",
        help="state period while driving, wall seconds (default 1; always on events, and >= every 30 s)",
    )
    p.add_argument("--sim-dt", type=float, default=None, metavar="S",
                   help="physics timestep (s, default 0.005; controller every 2 x S unless --control-dt)")  # fmt: skip
    p.add_argument("--control-dt", type=float, default=None, metavar="S", help="controller period (s, default 0.01)")
    p.add_argument("--safety", choices=("on", "off"), default="off",
                   help="on: the safety layer (scanner fields, protective stops, slowdowns; state.safetyState."
                        "fieldViolation reports its protective field); default off")  # fmt: skip
    p.add_argument("--video", action="store_true", help="also render video.mp4 into the run folder")
    add_video_options(p)
    p.add_argument("--rerun", action="store_true", help="also write the rerun recording recording.rrd")


def twin_config(args, exit_when_idle=None, time_limit=None):
    return TwinConfig(
        manufacturer=args.manufacturer,
        version=args.vda_version,
        real_time_factor=args.real_time_factor,
        visualization_hz=args.visualization_hz,
        driving_state_interval=args.state_interval,
        exit_when_idle=exit_when_idle,
        time_limit=time_limit,
    )


def executor_config(args):
    """ExecutorConfig from --sim-dt / --control-dt (the defaults otherwise), as ``simulate`` reads them."""
    overrides = {k: v for k, v in (("sim_dt", args.sim_dt), ("control_dt", args.control_dt)) if v is not None}
    if "sim_dt" in overrides and "control_dt" not in overrides:
        overrides["control_dt"] = 2 * overrides["sim_dt"]
    return ExecutorConfig(**overrides)


def fleet_of(args, num_robots: int):
    return resolve(args.fleet).sample(num_robots, args.fleet_seed), Thresholds.load(args.thresholds)


def add_arguments(p) -> None:
    p.add_argument("scenario", help="scenario file (.json, .scen, benchmark .npz#K)")
    p.add_argument("--broker", required=True, metavar="HOST:PORT|local",
                   help="MQTT broker to connect to, or local: start Mosquitto on 127.0.0.1 at a free port")  # fmt: skip
    add_twin_options(p)
    p.add_argument("--exit-when-idle", type=float, default=None, metavar="S",
                   help="stop once every vehicle finished its orders and nothing arrived for S seconds")  # fmt: skip
    p.add_argument("--time-limit", type=float, default=None, metavar="S", help="stop after S wall seconds")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder (written when the twin stops)")
    p.add_argument("--no-progress", action="store_true", help="no progress output")


def run(args) -> int:
    size, speed = video_options(args)
    address = parse_broker(args.broker)
    sc = Scenario.load(args.scenario)
    twin = twin_config(args, args.exit_when_idle, args.time_limit)
    fleet, thresholds = fleet_of(args, sc.num_agents)
    stop = threading.Event()
    # Ctrl-C or a service manager's SIGTERM: stop serving, then write the run folder (also where SIGINT came
    # ignored, as for a background job of a non-interactive shell)
    handlers = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        run_ = run_twin(sc, args.out, address, twin, config=executor_config(args), fleet=fleet, thresholds=thresholds,
                        video=args.video,
                        rerun=args.rerun, size=size, speed=speed, progress=not args.no_progress,
                        info={"scenario_file": str(args.scenario)}, stop=stop, safety=args.safety)  # fmt: skip
    finally:
        for sig, h in handlers.items():
            signal.signal(sig, h)
    print(run_.audit.verdict())
    st = run_.trace.info["vda5050"]["stats"]
    print(f"vda5050: {st['orders']} orders, {st['order_updates']} updates, {st['orders_rejected']} rejected, "
          f"{st['instant_actions']} instant actions, {st['sent']} messages sent; real-time factor "
          f"{st.get('real_time_factor', 0):.2f} (asked {args.real_time_factor:g})")  # fmt: skip
    print(f"wrote {run_.out}/ (audit.json, plan.json, trace, traffic.jsonl, vda5050.json)")
    return 0 if run_.ok else 1
