"""The contract between the quad nodes: typed records, topic names, missions, conversions.

Everything here except :mod:`quad_msgs_py.convert` is pure Python + numpy and never imports
rclpy, so the numerical cores and their tests run without ROS.
"""

from quad_msgs_py.errors import MissionError, QuadError
from quad_msgs_py.mission import (
    Cylinder,
    Geofence,
    MissionCatalog,
    MissionSpec,
    Obstacle,
    Shaft,
    Sphere,
    WindSpec,
    load_catalog,
    parse_mission,
)
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState
from quad_msgs_py.vehicle import GRAVITY_MPS2, VehicleParams, load_vehicle

__all__ = [
    "GRAVITY_MPS2",
    "ActuatorCommand",
    "Cylinder",
    "Geofence",
    "MissionCatalog",
    "MissionError",
    "MissionSpec",
    "Obstacle",
    "QuadError",
    "ReferenceTrajectory",
    "Shaft",
    "Sphere",
    "StatusEvent",
    "VehicleParams",
    "VehicleState",
    "WindSpec",
    "load_catalog",
    "load_vehicle",
    "parse_mission",
]
