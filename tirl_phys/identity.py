"""A scenario's identity: what a plan was made for, recorded in ``plan.json`` and checked before a run.

``scenario_identity(sc)`` is a digest of the map (shape and obstacle cells), the starts and the goals (not the
name or the cell size: the same task at another scale is the same task).  :func:`stamp` records it in a plan's
``info["scenario"]`` (``{"name", "identity"}``); :func:`check_identity` refuses a plan stamped for another
scenario with one :class:`~tirl_phys.errors.InputError` line.  A plan without a stamp (older files, plans
built in code) is judged cell by cell instead (:mod:`tirl_phys.judge`).
"""

from __future__ import annotations

import hashlib

import numpy as np

from .errors import InputError
from .plan import Plan
from .scenario import Scenario

IDENTITY_LENGTH = 16  # hex digits kept of the sha256: 64 bits, ample to tell scenarios apart


def scenario_identity(scenario: Scenario) -> str:
    """sha256 (first 16 hex digits) of shape + obstacle cells + starts + goals."""
    h = hashlib.sha256()
    H, W = scenario.shape
    h.update(f"{H}x{W};".encode())
    h.update(np.packbits(np.asarray(scenario.obstacles, dtype=bool)).tobytes())
    h.update(np.asarray(scenario.starts, dtype=np.int64).tobytes())
    h.update(np.asarray(scenario.goals, dtype=np.int64).tobytes())
    return h.hexdigest()[:IDENTITY_LENGTH]


def stamp(plan: Plan, scenario: Scenario) -> Plan:
    """``plan`` with ``info["scenario"]`` = the scenario it is for (positions, actions and solver unchanged)."""
    info = {**plan.info, "scenario": {"name": scenario.name, "identity": scenario_identity(scenario)}}
    return Plan(plan.positions, plan.actions, plan.solver, info)


def check_identity(plan: Plan, scenario: Scenario, where: str = "plan") -> None:
    """InputError when ``plan`` is stamped for another scenario than ``scenario`` (an unstamped plan passes)."""
    rec = plan.info.get("scenario")
    if not isinstance(rec, dict) or "identity" not in rec:
        return
    mine = scenario_identity(scenario)
    if rec["identity"] != mine:
        raise InputError(
            f"{where}: made for scenario {rec.get('name', '?')!r} (identity {rec['identity']}), not for "
            f"{scenario.name!r} (identity {mine}): another map, other starts or other goals"
        )
