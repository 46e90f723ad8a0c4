"""The ``factsheet`` of a simulated AGV: its real limits, from the AGV model and the executor's motion limits.

Speed, acceleration and deceleration are the ruckig limits the twin drives with (``ExecutorConfig``), capped by
what the wheels allow (``AgvParams.max_speed``); width / length / height and the wheel positions come from the
MJCF (``assets/agv/``), the envelope is the chassis footprint.  Built per version (3.0.0 renamed most fields).
"""

from __future__ import annotations

from .messages import INSTANT_ACTIONS
from .vehicle import NODE_ACTIONS

TIMING = {"minOrderInterval": 0.1, "minStateInterval": 0.05, "defaultStateInterval": 30.0}


def factsheet(header: dict, agv, config, version: str, visualization_interval: float | None) -> dict:
    """The factsheet message (wire form of ``version``) of a vehicle with ``agv`` (AgvParams) and ``config``
    (ExecutorConfig, the motion limits it drives with)."""
    speed = min(float(config.v_max), float(agv.max_speed()))
    hl, hw = float(agv.half_length), float(agv.half_width)
    box = [{"x": hl, "y": hw}, {"x": -hl, "y": hw}, {"x": -hl, "y": -hw}, {"x": hl, "y": -hw}]
    wheel_d = 2 * float(agv.wheel_radius)
    wheels = [
        {"type": "DRIVE", "isActiveDriven": True, "isActiveSteered": False,
         "position": {"x": 0.0, "y": side * float(agv.track) / 2, "theta": 0.0}, "diameter": wheel_d, "width": 0.02}
        for side in (1, -1)
    ]  # fmt: skip
    timing = dict(TIMING)
    if visualization_interval:
        timing["visualizationInterval"] = float(visualization_interval)
    actions = [(a, ["INSTANT"]) for a in INSTANT_ACTIONS] + [(a, ["NODE", "EDGE"]) for a in NODE_ACTIONS]
    if version == "2.1.0":
        return {
            **header,
            "typeSpecification": {
                "seriesName": "tirl_phys AGV (MuJoCo twin)",
                "agvKinematic": "DIFF",
                "agvClass": "CARRIER",
                "maxLoadMass": 0.0,
                "localizationTypes": ["GRID"],
                "navigationTypes": ["VIRTUAL_LINE_GUIDED"],
            },
            "physicalParameters": {
                "speedMin": 0.0,
                "speedMax": speed,
                "accelerationMax": float(config.a_max),
                "decelerationMax": float(config.a_max),
                "heightMin": float(agv.height),
                "heightMax": float(agv.height),
                "width": 2 * hw,
                "length": 2 * hl,
            },
            "protocolLimits": {"maxStringLens": {}, "maxArrayLens": {}, "timing": timing},
            "protocolFeatures": {
                "optionalParameters": [
                    {"parameter": "order.nodes.nodePosition", "support": "REQUIRED"},
                    {"parameter": "order.edges.maxSpeed", "support": "SUPPORTED"},
                ],
                "agvActions": [{"actionType": a, "actionScopes": s} for a, s in actions],
            },
            "agvGeometry": {"wheelDefinitions": wheels, "envelopes2d": [{"set": "chassis", "polygonPoints": box}]},
            "loadSpecification": {"loadPositions": [], "loadSets": []},
        }
    t3 = {
        "minimumOrderInterval": timing["minOrderInterval"],
        "minimumStateInterval": timing["minStateInterval"],
        "defaultStateInterval": timing["defaultStateInterval"],
    }
    if "visualizationInterval" in timing:
        t3["visualizationInterval"] = timing["visualizationInterval"]
    return {
        **header,
        "typeSpecification": {
            "seriesName": "tirl_phys AGV (MuJoCo twin)",
            "mobileRobotKinematics": "DIFFERENTIAL",
            "mobileRobotClass": "CARRIER",
            "maximumLoadMass": 0.0,
            "localizationTypes": ["GRID"],
            "navigationTypes": ["VIRTUAL_LINE_GUIDED"],
        },
        "physicalParameters": {
            "minimumSpeed": 0.0,
            "maximumSpeed": speed,
            "minimumAngularSpeed": 0.0,
            "maximumAngularSpeed": float(config.omega_max),
            "maximumAcceleration": float(config.a_max),
            "maximumDeceleration": float(config.a_max),
            "minimumHeight": float(agv.height),
            "maximumHeight": float(agv.height),
            "width": 2 * hw,
            "length": 2 * hl,
        },
        "protocolLimits": {"maximumStringLengths": {}, "maximumArrayLengths": {}, "timing": t3},
        "protocolFeatures": {
            "optionalParameters": [{"parameter": "order.nodes.nodePosition", "support": "REQUIRED"}],
            "mobileRobotActions": [
                {"actionType": a, "actionScopes": s, "pauseAllowed": False, "cancelAllowed": True} for a, s in actions
            ],
        },
        "mobileRobotGeometry": {
            "wheelDefinitions": wheels,
            "envelopes2d": [{"envelope2dId": "chassis", "vertices": box}],
        },
        "loadSpecification": {"loadPositions": [], "loadSets": []},
    }
