"""What the in-process graph (:mod:`quad_bringup.testing`) hands back, pure: no rclpy here.

A mission as the text sent, and the error a wait raises when it ends otherwise than
expected. A flown mission is the one flight record, :class:`quad_analysis.flight.Flight`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import yaml

from quad_msgs_py.mission import Cylinder, MissionSpec, Obstacle, Shaft, Sphere
from quad_msgs_py.types import StatusEvent

__all__ = [
    "GraphExpectationError",
    "describe",
    "mission_yaml",
]


class GraphExpectationError(AssertionError):
    """A wait on the graph ended otherwise than expected (the message says how)."""


# --- missions as text ----------------------------------------------------------------------


def _obstacle_yaml(obstacle: Obstacle) -> dict[str, Any]:
    if isinstance(obstacle, Sphere):
        return {"sphere": {"center": list(obstacle.center_w_m), "radius": obstacle.radius_m}}
    if isinstance(obstacle, Cylinder):
        return {"cylinder": {"center": list(obstacle.center_xy_w_m), "radius": obstacle.radius_m}}
    shaft: Shaft = obstacle
    return {
        "shaft": {
            "center": list(shaft.center_xy_w_m),
            "radius": shaft.radius_m,
            "top": shaft.top_z_m,
        }
    }


def mission_yaml(mission: str | MissionSpec | Mapping[str, Any]) -> str:
    """The ``/quad/mission`` text of a mission: YAML as given, a record or a mapping.

    A :class:`~quad_msgs_py.mission.MissionSpec` is written out in full, so it parses back
    to an equal record (whatever the catalogue's defaults are).
    """
    if isinstance(mission, str):
        return mission
    if isinstance(mission, Mapping):
        return yaml.safe_dump(dict(mission), sort_keys=False)
    body: dict[str, Any] = {}
    if mission.name != "inline":
        body["name"] = mission.name
    body.update(
        goal=[*mission.goal_w_m, mission.goal_yaw_rad],
        horizon=mission.horizon_s,
        tolerance=mission.tolerance_m,
        obstacles=[_obstacle_yaml(o) for o in mission.obstacles],
        basis=mission.basis,
        safety_margin=mission.safety_margin_m,
        end_at_rest=mission.end_at_rest,
    )
    if mission.order is not None:
        body["order"] = mission.order
    wind = mission.wind
    body["wind"] = {
        "drift": list(wind.drift_w_mps),
        "gust_sigma": wind.gust_sigma_mps,
        "gust_length": wind.gust_length_m,
        **({"above_z": wind.above_z_m} if wind.above_z_m is not None else {}),
    }
    return yaml.safe_dump(body, sort_keys=False)


def describe(event: StatusEvent) -> str:
    reason = f": {event.reason}" if event.reason else ""
    return f"t={event.stamp_s:.2f} s {event.source} {event.event} {event.mission!r}{reason}"
