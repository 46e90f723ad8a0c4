"""Old import path of ORCA on the AGVs: it lives in :mod:`tirl_phys.physics.executors.orca`."""

from .executors.orca import (
    DEADLOCK,
    ENDS,
    RASTER,
    SUCCESS,
    TIME_LIMIT,
    OrcaConfig,
    OrcaExecutor,
    agent_radius,
    clearance_raster,
    next_cells,
    realisable_speed,
    video_view,
)

__all__ = [
    "DEADLOCK",
    "ENDS",
    "RASTER",
    "SUCCESS",
    "TIME_LIMIT",
    "OrcaConfig",
    "OrcaExecutor",
    "agent_radius",
    "clearance_raster",
    "next_cells",
    "realisable_speed",
    "video_view",
]
