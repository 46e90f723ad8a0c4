"""Audit of a physics run: continuous (contacts, clearance, tracking, settling) and discrete (grid) checks.

Verdict (``verdict``): COLLISION (a contact), MARGIN (no contact, but a threshold of
:class:`~tirl_phys.physics.margins.Thresholds` broken or another check below failed), CLEAN.
A run is **clean** (verdict CLEAN) when: no robot-robot and no robot-obstacle contact was recorded; the executed
cell sequence has no vertex, swap or obstacle conflict and every joint move is exactly what the
step rules make of the commanded actions; it is identical (cells and actions) to the reference plan
when one is given (the pure grid rollout of the same policy and seed, or the executed plan itself);
the cells each robot visits (waits removed) are the reference's; every safety threshold holds (minimum
clearance robot-robot and to obstacles at every physics step, tracking error, unsettled steps, tilt,
wheel slip); and the executor reported no failure.  Reaching the goals is reported (``success``) but is not part
of "clean": a collision-free, grid-identical run of a policy that times out is still a valid run.

``Audit.to_dict()`` schema (audit.json), units m / s / rad:
    version: int (2); verdict: "CLEAN" | "MARGIN" | "COLLISION"; clean: bool (verdict == CLEAN);
    success: bool; mode: "policy" | "plan"; failure: str
    scenario: {name, shape [H, W], num_robots, cell_size}
    steps: int (decision steps executed); sim_time: float (s)
    contacts: {robot_robot: int, robot_obstacle: int, max_depth: float,
               events: [{time, step, kind, body_a, body_b, depth, position [x, y, z], duration}]}
    clearance: {min: float | null (null with one robot), time: float, step: int, robots: [name, name]}
    tracking: {max: [float per robot], rms: [float per robot], max_overall: float, robots: [names]}
    settling: {max: float, mean: float, per_step: [float], unsettled_steps: [int]}
    discrete: {conflicts: [{step, kind: "vertex"|"swap"|"obstacle"|"jump", agents: [int], cell: [r, c]}],
               rule_mismatches: [{step, agents: [int]}],
               reference: "identical" | "different" | "none", first_difference: int | null,
               reference_conflicts: [the same conflict records for the reference plan itself; kind "rules":
                                     a step the rules would resolve differently, cell null]}
    joint_moves: {straight_follows: int, right_angle_follows: int, rotation_cycles: int,
                  min_clearance_in_right_angle_steps: float | null (clearance over the steps that had a
                  right-angle follow or a rotation: the footprint-critical DHC joint moves),
                  events: [{step, kind: "straight"|"right-angle", follower, leader} | {step, kind: "rotation", agents}]}
    thresholds: [{name, limit, measured, ok, unit}] (every threshold beside the measured value);
    threshold_config: {name: limit}; measured: {min_clearance, min_obstacle_clearance, max_tracking_error,
    unsettled_fraction, max_tilt, max_wheel_slip}; margin_events: [{time, duration, step, kind, value,
    limit, robots, position}] (where and when a threshold was broken); sequences: "identical" |
    "different" | "none" (per-robot visited cells against the reference)
    localisation: {agrees: bool | null, first_disagreement: {step, robot, estimated [r, c], true [r, c]} | null}
                  (the executed cells above are the TRUE ones; a wrong estimate of a cell is an issue)
    issues: [str]  (why the run is not clean, one line each; empty when clean)
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..atomic import write_text_atomic
from ..identity import stamp
from ..plan import Plan
from ..rules import MOVES
from ..validate import conflicts, rule_replay
from .agv import AgvParams
from .footprint import min_clearance
from .margins import VERDICTS, Thresholds, check, describe
from .trace import PhysicsTrace

AUDIT_VERSION = 2
MAX_MARGIN_EVENTS = 200


@dataclass(frozen=True, eq=False)
class Audit:
    """Result of :func:`audit` (see the module docstring for the meaning of every field)."""

    clean: bool
    success: bool
    report: dict
    issues: tuple[str, ...]
    reference: Plan | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        return self.report

    @property
    def grade(self) -> str:
        """COLLISION, MARGIN or CLEAN (tirl_phys.physics.margins)."""
        return self.report["verdict"]

    @property
    def ok(self) -> bool:
        """Goals reached AND CLEAN: what the commands' exit 0 means."""
        return self.clean and self.success

    def margin_lines(self) -> list[str]:
        """Every threshold beside its measured value, one line each."""
        return describe(self.report["thresholds"])

    def verdict(self) -> str:
        """The verdict line (COLLISION / MARGIN / CLEAN, the key figures, the first reasons) and the thresholds."""
        return self._headline() + "\n" + "\n".join("  " + line for line in self.margin_lines())

    def _headline(self) -> str:
        r = self.report
        c = r["clearance"]["min"]
        figures = (
            f"{r['scenario']['num_robots']} robots, {r['steps']} steps, {r['sim_time']:.1f} s simulated, "
            f"{'goals reached' if self.success else 'goals NOT reached'}; "
            f"contacts {r['contacts']['robot_robot']} robot-robot / {r['contacts']['robot_obstacle']} robot-obstacle, "
            f"min clearance {'n/a' if c is None else f'{c * 1000:.1f} mm'}, "
            f"max track error {r['tracking']['max_overall'] * 1000:.1f} mm, grid reference {r['discrete']['reference']}"
        )
        jm = r["joint_moves"]
        if jm["right_angle_follows"] or jm["rotation_cycles"]:
            tight = jm["min_clearance_in_right_angle_steps"]
            figures += (
                f"; {jm['right_angle_follows']} right-angle follows, {jm['rotation_cycles']} rotations "
                f"(min clearance {'n/a' if tight is None else f'{tight * 1000:.1f} mm'})"
            )
        if self.clean:
            return f"CLEAN: {figures}"
        more = f" (+{len(self.issues) - 2} more)" if len(self.issues) > 2 else ""
        return f"{self.grade}: {'; '.join(self.issues[:2])}{more} | {figures}"


def discrete_conflicts(plan: Plan, obstacles: np.ndarray) -> list[dict]:
    """Vertex, swap, obstacle and jump conflicts of a cell sequence (int[T+1, N, 2]), judged by tirl_phys.validate.

    ``step`` t is the move t -> t+1 (conflicts of the first cells, before any move, are not steps).
    """
    kind = {"off_map": "obstacle"}  # the audit names a cell off the map an obstacle hit (the border wall)
    return [
        {"step": c.time - 1, "kind": kind.get(c.kind, c.kind), "agents": list(c.agents), "cell": list(c.cell)}
        for c in conflicts(plan.positions, obstacles)
        if c.time > 0
    ]


def joint_moves(plan: Plan) -> list[dict]:
    """Per step, the robots that enter a cell another robot leaves in the same step (DHC allows it).

    Returns [{step, kind: "straight" | "right-angle", follower, leader}] plus one
    {step, kind: "rotation", agents: [...]} per cycle of such follows (e.g. 4 robots around a 2x2 block).
    These are the joint moves whose physical safety depends on the footprint (README "Footprint").
    """
    out: list[dict] = []
    pos = plan.positions
    for t in range(plan.horizon):
        a, b = pos[t], pos[t + 1]
        d = b - a  # [N, 2]
        moved = np.abs(d).sum(-1) == 1
        source = {tuple(a[j]): int(j) for j in np.flatnonzero(moved)}
        follows: dict[int, int] = {}
        for i in np.flatnonzero(moved):
            j = source.get(tuple(b[i]))
            if j is None or j == i:
                continue
            follows[int(i)] = j
            kind = "straight" if np.array_equal(d[i], d[j]) else "right-angle"
            out.append({"step": t, "kind": kind, "follower": int(i), "leader": j})
        seen: set[int] = set()
        for start in follows:
            path, i = [], start
            while i in follows and i not in seen and i not in path:
                path.append(i)
                i = follows[i]
            if i == start and len(path) >= 3:
                out.append({"step": t, "kind": "rotation", "agents": sorted(path)})
            seen.update(path)
    return out


def rule_mismatches(plan: Plan, obstacles: np.ndarray, goals: np.ndarray) -> list[dict]:
    """Steps where the cells reached differ from what the step rules make of the commanded actions."""
    T = plan.horizon
    if T == 0:
        return []
    rows, differs, _ = rule_replay(plan.positions, plan.actions, obstacles, goals)
    bad = np.zeros((T, plan.num_agents), dtype=bool)  # [T, N]
    bad[rows] = differs
    unreplayed = np.setdiff1d(np.arange(T), rows)  # an invalid action or a cell off the map: not the rules' move
    acts = plan.actions[unreplayed]
    bad[unreplayed] = (acts < 0) | (acts >= len(MOVES))
    return [{"step": int(t), "agents": np.flatnonzero(bad[t]).tolist()} for t in np.flatnonzero(bad.any(axis=1))]


def first_difference(a: Plan, b: Plan) -> int | None:
    """First step index at which two plans differ (cells at t or action t); None when identical."""
    T = max(a.horizon, b.horizon)
    for t in range(T + 1):
        if t > a.horizon or t > b.horizon:
            return t
        if not np.array_equal(a.positions[t], b.positions[t]):
            return t
        if t < min(a.horizon, b.horizon) and not np.array_equal(a.actions[t], b.actions[t]):
            return t
    return None


def sequences(plan: Plan) -> list[list[list[int]]]:
    """Per robot, the cells visited in order with consecutive repeats removed (waits do not count)."""
    out = []
    for i in range(plan.num_agents):
        seq: list[list[int]] = []
        for c in plan.positions[:, i].tolist():
            if not seq or c != seq[-1]:
                seq.append(c)
        out.append(seq)
    return out


def margin_events(trace: PhysicsTrace, thresholds: Thresholds) -> list[dict]:
    """Where and when a threshold was broken without a contact: one event per run of consecutive samples.

    Each: {time, duration, step, kind, value, limit, robots: [names], position: [x, y, z]}; the value is the
    worst in the run (the per-physics-step minimum for clearances).
    """
    names = list(trace.robot_names)
    K = len(trace.time)
    if K == 0:
        return []
    pose = trace.pose
    series = []
    if trace.num_robots > 1:
        series.append(("clearance", trace.clearance, thresholds.min_clearance, "min"))
    series.append(("obstacle_clearance", trace.obstacle_clearance, thresholds.min_obstacle_clearance, "min"))
    te = trace.track_error if trace.track_error.size else np.zeros((K, 1))
    series.append(("tracking", te.max(axis=1), thresholds.max_tracking_error, "max"))
    series.append(("tilt", trace.tilt, thresholds.max_tilt, "max"))
    series.append(("slip", trace.slip, thresholds.max_wheel_slip, "max"))
    out: list[dict] = []
    for kind, values, limit, how in series:
        v = np.asarray(values, dtype=np.float64)
        bad = v < limit if how == "min" else v > limit
        if not bad.any():
            continue
        edges = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            k = int(a + (np.argmin(v[a:b]) if how == "min" else np.argmax(v[a:b])))
            if kind == "clearance":
                i, j = (int(x) for x in trace.clearance_pair[k])
                if i < 0:
                    _, (i, j) = min_clearance(pose[k], *_footprint(trace))
                robots = [i, j]
            elif kind == "obstacle_clearance":
                robots = [int(trace.obstacle_robot[k])]
            elif kind == "tracking":
                robots = [int(np.argmax(te[k]))]
            else:
                robots = list(range(trace.num_robots))
            xy = pose[k, robots, :2].mean(axis=0)
            out.append(
                {
                    "time": float(trace.time[a]),
                    "duration": float(trace.time[b - 1] - trace.time[a]) + float(trace.record_dt),
                    "step": int(trace.step[k]),
                    "kind": kind,
                    "value": float(v[k]),
                    "limit": float(limit),
                    "robots": [names[r] for r in robots if 0 <= r < len(names)],
                    "position": [float(xy[0]), float(xy[1]), 0.1],
                }
            )
    out.sort(key=lambda e: e["time"])
    return out[:MAX_MARGIN_EVENTS]


def audit(trace: PhysicsTrace, reference_plan: Plan | None = None, thresholds: Thresholds | None = None) -> Audit:
    """Check ``trace``; ``reference_plan``: the grid rollout of the same policy/seed, or the plan that was executed."""
    sc = trace.scenario
    issues: list[str] = []  # every check appends its reasons, in the order below
    thresholds = thresholds or Thresholds()
    contacts, collided = _contacts(trace, issues)
    clearance = _clearance(trace, issues, contacts["robot_robot"] > 0)
    tracking, settling = _tracking(trace)
    discrete, seq_state = _discrete(trace, reference_plan, issues)
    localisation = _localisation(trace, issues)
    if trace.failure:
        issues.append(f"run stopped: {trace.failure}")
    measured, records = _margins(trace, thresholds, clearance["min"], tracking, settling, issues)
    events = margin_events(trace, thresholds)
    collided = collided or (clearance["min"] is not None and clearance["min"] <= 0)
    grade = VERDICTS[2] if collided else (VERDICTS[1] if issues else VERDICTS[0])
    clean = not issues
    report = {
        "version": AUDIT_VERSION,
        "verdict": grade,
        "clean": clean,
        "success": bool(trace.success),
        "mode": trace.mode,
        "failure": trace.failure,
        "scenario": {
            "name": sc.name,
            "shape": list(sc.shape),
            "num_robots": trace.num_robots,
            "cell_size": sc.cell_size,
        },
        "steps": trace.plan.horizon,
        "sim_time": trace.duration,
        "contacts": contacts,
        "clearance": clearance,
        "tracking": tracking,
        "settling": settling,
        "discrete": discrete,
        "joint_moves": _joint_move_report(trace),
        "thresholds": records,
        "threshold_config": thresholds.to_dict(),
        "measured": measured,
        "margin_events": events,
        "sequences": seq_state,
        "localisation": localisation,
        "issues": list(issues),
    }
    return Audit(
        clean=clean, success=bool(trace.success), report=report, issues=tuple(issues), reference=reference_plan
    )


def _contacts(trace: PhysicsTrace, issues: list[str]) -> tuple[dict, bool]:
    """The contacts section and whether any contact happened; the deepest of each kind is an issue."""
    rr = [c for c in trace.contacts if c.kind == "robot-robot"]
    ro = [c for c in trace.contacts if c.kind == "robot-obstacle"]
    for kind, evs in (("robot-robot", rr), ("robot-obstacle", ro)):
        if evs:
            e = max(evs, key=lambda e: e.depth)
            issues.append(
                f"{len(evs)} {kind} contact(s), deepest {e.depth * 1000:.1f} mm at t={e.time:.2f} s "
                f"(step {e.step}, {e.body_a} - {e.body_b})"
            )
    section = {
        "robot_robot": len(rr),
        "robot_obstacle": len(ro),
        "max_depth": float(max((c.depth for c in trace.contacts), default=0.0)),
        "events": [c.to_dict() for c in trace.contacts],
    }
    return section, bool(rr or ro)


def _clearance(trace: PhysicsTrace, issues: list[str], robot_contact: bool) -> dict:
    """The smallest robot-robot clearance of the run (the pair is recomputed at the worst sample)."""
    clearance: dict = {"min": None, "time": None, "step": None, "robots": []}
    if trace.num_robots > 1 and len(trace.clearance):
        names = list(trace.robot_names)
        k = int(np.argmin(trace.clearance))
        i, j = (int(x) for x in trace.clearance_pair[k])
        if i < 0:  # a trace without the monitor's pairs: recompute at the sample
            _, (i, j) = min_clearance(trace.pose[k], *_footprint(trace))
        clearance = {
            "min": float(trace.clearance[k]),
            "time": float(trace.time[k]),
            "step": int(trace.step[k]),
            "robots": [names[i], names[j]],
        }
        if trace.clearance[k] <= 0 and not robot_contact:
            issues.append(f"robot footprints overlap by {-trace.clearance[k] * 1000:.1f} mm at t={trace.time[k]:.2f} s")
    return clearance


def _tracking(trace: PhysicsTrace) -> tuple[dict, dict]:
    """The tracking-error and settling sections."""
    te = trace.track_error
    tmax = te.max(axis=0) if len(te) else np.zeros(trace.num_robots)
    trms = np.sqrt((te**2).mean(axis=0)) if len(te) else np.zeros(trace.num_robots)
    st = np.asarray(trace.settle_time, dtype=np.float64)
    tracking = {
        "max": [float(v) for v in tmax],
        "rms": [float(v) for v in trms],
        "max_overall": float(tmax.max(initial=0.0)),
        "robots": list(trace.robot_names),
    }
    settling = {
        "max": float(st.max(initial=0.0)),
        "mean": float(st.mean()) if len(st) else 0.0,
        "per_step": [float(v) for v in st],
        "unsettled_steps": [int(t) for t in trace.info.get("unsettled_steps", [])],
    }
    return tracking, settling


def _discrete(trace: PhysicsTrace, reference_plan: Plan | None, issues: list[str]) -> tuple[dict, str]:
    """The grid checks of the executed cells (conflicts, the step rules, the reference) and the sequences state."""
    sc = trace.scenario
    conflicts = discrete_conflicts(trace.plan, sc.obstacles)
    mismatches = rule_mismatches(trace.plan, sc.obstacles, sc.goals)
    for c in conflicts[:3]:
        issues.append(f"{c['kind']} conflict at step {c['step']}: agents {c['agents']} at cell {tuple(c['cell'])}")
    if len(conflicts) > 3:
        issues.append(f"{len(conflicts) - 3} more discrete conflicts")
    if mismatches:
        m = mismatches[0]
        issues.append(
            f"{len(mismatches)} step(s) where the cells reached are not what the step rules allow "
            f"(first: step {m['step']}, agents {m['agents']})"
        )
    ref_state, diff = "none", None
    ref_conflicts: list[dict] = []
    if reference_plan is not None:
        # an illegal reference (e.g. a planner bug) is reported even when the robots could not execute it
        ref_conflicts = discrete_conflicts(reference_plan, sc.obstacles)
        if reference_plan.horizon and reference_plan.num_agents == sc.num_agents:
            ref_conflicts += [
                {"step": m["step"], "kind": "rules", "agents": m["agents"], "cell": None}
                for m in rule_mismatches(reference_plan, sc.obstacles, sc.goals)
            ]
        for c in ref_conflicts[:2]:
            issues.append(
                f"the reference plan itself has a {c['kind']} conflict at step {c['step']}: agents {c['agents']}"
            )
        diff = first_difference(trace.plan, reference_plan)
        ref_state = "identical" if diff is None else "different"
        if diff is not None:
            issues.append(f"executed cells differ from the grid reference from step {diff}")
    # the cells each robot visits (waits removed) must be the reference's, also without a global clock
    seq_state = "none"
    if reference_plan is not None and reference_plan.num_agents == trace.num_robots:
        bad_seq = [i for i, (a, b) in enumerate(zip(sequences(trace.plan), sequences(reference_plan))) if a != b]
        seq_state = "identical" if not bad_seq else "different"
        if bad_seq and diff is None:
            issues.append(f"robot {bad_seq[0]} visited other cells than the reference")
    section = {
        "conflicts": conflicts,
        "rule_mismatches": mismatches,
        "reference": ref_state,
        "first_difference": diff,
        "reference_conflicts": ref_conflicts,
    }
    return section, seq_state


def _localisation(trace: PhysicsTrace, issues: list[str]) -> dict:
    """Whether the cells the robots believed they stood on (their localisation's) were the true ones; the
    verdict is judged on the true cells (``trace.plan``), a disagreement is an issue of its own."""
    loc = trace.info.get("localisation")
    if not loc:
        return {"agrees": None, "first_disagreement": None}  # no cell record (ORCA, an older trace)
    first = loc.get("first_disagreement")
    if not loc["agrees"] and first:
        issues.append(
            f"localisation: at step {first['step']} robot {first['robot']} believed it stood on cell "
            f"{tuple(first['estimated'])} while it truly stood on {tuple(first['true'])} (the estimate was wrong)"
        )
    return {"agrees": bool(loc["agrees"]), "first_disagreement": first}


def _margins(trace: PhysicsTrace, thresholds: Thresholds, min_clear, tracking: dict, settling: dict,
             issues: list[str]) -> tuple[dict, list[dict]]:  # fmt: skip
    """Every threshold against the measured value (continuous monitor, every physics step): (measured, records)."""
    oc = np.asarray(trace.obstacle_clearance, dtype=np.float64)
    n_settle = len(settling["per_step"])
    measured = {
        "min_clearance": min_clear,
        "min_obstacle_clearance": float(oc.min()) if len(oc) and np.isfinite(oc.min()) else None,
        "max_tracking_error": tracking["max_overall"],
        "unsettled_fraction": len(settling["unsettled_steps"]) / n_settle if n_settle else 0.0,
        "max_tilt": float(np.max(trace.tilt, initial=0.0)),
        "max_wheel_slip": float(np.max(trace.slip, initial=0.0)),
    }
    records = check(thresholds, measured)
    for rec, line in zip(records, describe(records)):
        if not rec["ok"]:
            issues.append(f"margin: {line}")
    return measured, records


def _joint_move_report(trace: PhysicsTrace) -> dict:
    """Joint moves whose safety depends on the footprint, and the clearance they actually had: over every sample
    at which any robot executes one of those steps (per robot: under adg robots run different steps at once)."""
    moves = joint_moves(trace.plan)
    tight_steps = sorted({m["step"] for m in moves if m["kind"] != "straight"})
    in_tight = np.isin(trace.robot_step, tight_steps).any(axis=1)
    tight_clearance = float(trace.clearance[in_tight].min()) if in_tight.any() else None
    return {
        "straight_follows": sum(m["kind"] == "straight" for m in moves),
        "right_angle_follows": sum(m["kind"] == "right-angle" for m in moves),
        "rotation_cycles": sum(m["kind"] == "rotation" for m in moves),
        "min_clearance_in_right_angle_steps": tight_clearance,
        "events": moves,
    }


def _footprint(trace: PhysicsTrace) -> tuple[float, float]:
    """The AGV footprint (half length, half width) the run used: recorded in the trace, else read from its asset."""
    fp = trace.info.get("agv_footprint")
    if fp is not None:
        return float(fp[0]), float(fp[1])
    xml = trace.info.get("agv")
    agv = AgvParams(xml) if xml and Path(xml).is_file() else AgvParams()
    return agv.half_length, agv.half_width


def write_run(out_dir: str | os.PathLike, trace: PhysicsTrace, result: Audit) -> Path:
    """Write out_dir/{trace.npz, trace.json, model.xml, plan.json, reference.json (if any), audit.json}, atomically."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    trace.save(d)
    stamp(trace.plan, trace.scenario).save(d / "plan.json")  # the scenario's identity: a foreign plan is refused
    if result.reference is not None:
        stamp(result.reference, trace.scenario).save(d / "reference.json")
    elif (d / "reference.json").exists():
        (d / "reference.json").unlink()  # a stale reference from an earlier run must not be audited against
    write_text_atomic(d / "audit.json", json.dumps(result.to_dict(), indent=1) + "\n")
    return d
