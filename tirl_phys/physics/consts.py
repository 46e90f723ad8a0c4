"""MJCF names and contact bits shared by the AGV asset, the scene builder and the executor.

The robot asset (``assets/agv/agv.xml``) must define these names; the scene prefixes every
robot's names with ``ROBOT_PREFIX.format(i)``.
"""

from __future__ import annotations

from ..resources import AGV_XML, shipped  # noqa: F401  (AGV_XML: the robot asset, the wheel's copy or the checkout's)

ASSETS_DIR = shipped("assets")

ROBOT_PREFIX = "agv{}/"
BASE_BODY = "base"
ROOT_JOINT = "root"
BODY_GEOM = "collision_body"  # the footprint box: robot-robot and robot-obstacle contacts
WHEEL_JOINTS = ("left_wheel", "right_wheel")
WHEEL_ACTUATORS = ("left_wheel", "right_wheel")
WHEEL_GEOMS = ("left_wheel_collision", "right_wheel_collision")
#: visual geoms painted in the robot's colour
COLOURED_GEOMS = ("deck",)

FLOOR_GEOM = "floor"
OBSTACLE_PREFIX = "obstacle/"
GOAL_PREFIX = "goal/"
GRID_LINE_PREFIX = "gridline/"

# contact bits (contype/conaffinity): a pair collides when (a.contype & b.conaffinity) | (b.contype & a.conaffinity)
FLOOR_BIT = 1  # wheels and casters touch the floor only
BODY_BIT = 2  # chassis boxes touch each other and obstacles

# geom groups (MuJoCo renders 0-2 by default)
GROUP_SCENE = 0
GROUP_MARKERS = 1
GROUP_VISUAL = 2
GROUP_COLLISION = 3
