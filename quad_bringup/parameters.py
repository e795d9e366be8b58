"""The ROS parameters of each node of a graph, one source for ``quad run`` and the tests.

``quad run`` writes them to parameter files of its node processes; the in-process graph
(:mod:`quad_bringup.testing`) passes the same values as ``parameter_overrides``, so the same
seed flies the same flight either way.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["DISTURBANCES", "node_parameters"]

#: which of the paper's disturbances the sim applies: all = drift + gusts + voltage noise
DISTURBANCES = ("all", "wind", "noise", "none")


def node_parameters(
    *,
    profile: str = "tuned",
    seed: int = 0,
    disturbances: str = "all",
    state_rate_hz: float = 50.0,
    clock_mode: str = "lockstep",
    rate_factor: float = 1.0,
    mission_text: str = "",
    bag_dir: Path | None = None,
) -> dict[str, dict[str, Any]]:
    """Role (sim, lqr, planner, recorder if ``bag_dir``) -> parameter name -> value."""
    if disturbances not in DISTURBANCES:
        raise ValueError(f"disturbances: expected one of {DISTURBANCES}, got {disturbances!r}")
    params: dict[str, dict[str, Any]] = {
        "sim": {
            "clock_mode": clock_mode,
            "rate_factor": rate_factor,
            "seed": seed,
            "mission": mission_text,
            "wind_drift": disturbances in ("all", "wind"),
            "gusts": disturbances in ("all", "wind"),
            "voltage_noise": disturbances in ("all", "noise"),
            "state_rate_hz": state_rate_hz,
        },
        "lqr": {"use_sim_time": True, "profile": profile},
        # realtime: the vehicle flies on while the planner solves, so a plan starts later
        "planner": {
            "use_sim_time": True,
            "start_delay_s": 1.5 if clock_mode == "realtime" else 0.1,
        },
    }
    if bag_dir is not None:
        params["recorder"] = {"use_sim_time": True, "bag_dir": str(bag_dir)}
    return params
