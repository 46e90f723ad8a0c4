"""``tirl-phys export-vda5050 plan.json --out DIR``: a grid plan as VDA 5050 order files for a fleet manager.

Writes ``DIR/{serial}.order.json`` (each robot's first order: the cells it may enter at once released, the rest
as horizon), ``DIR/{serial}.full.json`` (the whole path released, for a fleet manager that does its own traffic
control) and ``DIR/releases.json`` (when each horizon node may be released: the other vehicles'
``lastNodeSequenceId``, the plan's Action Dependency Graph).  The map comes from ``--scenario`` or a
``scenario.json`` / ``trace.json`` beside the plan.  Every file validates against the version's order schema.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..atomic import write_text_atomic
from ..errors import InputError
from ..physics.consts import ROBOT_PREFIX
from ..plan import Plan
from ..scenario import Scenario
from ..validate import executable_violations
from ..vda5050.orders import OrderBook, dumps

NAME = "export-vda5050"
HELP = "write a plan as VDA 5050 order files (first orders, fully released orders, release conditions)"


def add_arguments(p) -> None:
    p.add_argument("plan", help="plan.json (tirl-phys plan --out, or a run folder's plan.json)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="the plan's scenario (default: scenario.json or trace.json beside the plan)")  # fmt: skip
    p.add_argument("--manufacturer", default="tirl_phys", help="manufacturer field (default tirl_phys)")
    p.add_argument("--vda-version", default="2.1.0", choices=("2.1.0", "3.0.0"), help="VDA 5050 version")
    p.add_argument("--order-prefix", default=None, help="orderId prefix (default: scenario name and time)")


def scenario_beside(plan_path: Path, explicit: str | None):
    if explicit:
        return Scenario.load(explicit)
    d = plan_path.parent
    if (d / "scenario.json").is_file():
        return Scenario.load(d / "scenario.json")
    if (d / "trace.json").is_file():
        meta = json.loads((d / "trace.json").read_text())
        if isinstance(meta.get("scenario"), dict):
            return Scenario.from_dict(meta["scenario"], source=str(d / "trace.json"))
    raise InputError(f"{plan_path}: no scenario.json or trace.json beside it; pass --scenario FILE")


def run(args) -> int:
    path = Path(args.plan)
    loaded = Plan.load(path)
    plan = Plan(loaded.positions, None, loaded.solver, loaded.info)  # the cells count (a bounced action is a wait)
    sc = scenario_beside(path, args.scenario)
    bad = executable_violations(sc, plan)
    if bad:
        raise InputError(f"{path}: {bad[0].message}")
    serials = [ROBOT_PREFIX.format(i).rstrip("/") for i in range(plan.num_agents)]
    book = OrderBook(sc, plan, serials, args.manufacturer, args.vda_version, args.order_prefix)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = book.export()
    for s, order in data["orders"].items():
        write_text_atomic(out / f"{s}.order.json", dumps(order))
    full = OrderBook(sc, plan, serials, args.manufacturer, args.vda_version, args.order_prefix)
    full.released[:] = [len(m) for m in full.graph.moves]
    for i, s in enumerate(serials):
        write_text_atomic(out / f"{s}.full.json", dumps(full.order(i)))
    write_text_atomic(out / "releases.json", json.dumps(data["releases"], indent=1) + "\n")
    held = sum(len(p) - 1 for p in book.paths) - int(book.released.sum())
    print(
        f"wrote {out}/: {len(serials)} orders ({int(book.released.sum())} moves released at once, {held} on the "
        f"horizon, {len(data['releases'])} release conditions), {len(serials)} full orders, releases.json"
    )
    return 0
