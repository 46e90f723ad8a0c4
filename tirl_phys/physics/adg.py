"""Old import path of the ADG executor: it lives in :mod:`tirl_phys.physics.executors.adg`."""

from .executors.adg import ActionDependencyGraph, AdgExecutor, AdgSettings, Move

__all__ = ["ActionDependencyGraph", "AdgExecutor", "AdgSettings", "Move"]
