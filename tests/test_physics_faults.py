"""Fault kinds are declared once (physics.fleet.FAULTS): each is drawn from its example spec and attributed."""

from __future__ import annotations

import numpy as np
import pytest

from tirl_phys.physics.executors import make_executor
from tirl_phys.physics.fleet import FAULT_KINDS, FAULTS, FleetSpec, run_faults
from tirl_phys.plan import Plan
from tirl_phys.scenario import Scenario, parse_grid

LANE = Scenario(parse_grid(["...."]), [[0, 0]], [[0, 1]], 0.5, "lane")


def test_the_table_is_the_list_of_kinds():
    assert FAULT_KINDS == tuple(k.name for k in FAULTS) and len(set(FAULT_KINDS)) == len(FAULT_KINDS)
    for k in FAULTS:
        assert k.sampling and k.acts and k.attribution
        assert (k.present is None) == (k.event is not None)  # a fault is either sampled or an event
    assert FleetSpec().sample(3, 0).faults() == [] and run_faults({"fleet": None}) == []


@pytest.mark.parametrize("kind", FAULTS, ids=lambda k: k.name)
def test_each_fault_kind_comes_from_its_example_and_is_attributed(kind):
    spec = FleetSpec(name=f"only-{kind.name}", **kind.example)
    fleet = spec.sample(3, 0)
    if kind.present is not None:
        assert kind.present(fleet).all() and fleet.faults() == [kind.name]  # that fault and no other
        assert run_faults({"fleet": fleet.to_dict()}) == [kind.name]
    else:  # an event: the executor counts it when it happens
        assert fleet.faults() == []
        plan = Plan(np.array([[[0, 0]], [[0, 1]]]))
        trace = make_executor("adg", LANE, fleet=spec.sample(1, 0)).run_plan(plan)
        assert trace.info[kind.event] > 0 and trace.success
        assert run_faults(trace.info) == [kind.name]
