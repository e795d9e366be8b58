"""Collision detection: clearance semantics of quad_msgs_py.mission, vehicle radius counted."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quad_msgs_py.mission import (
    Cylinder,
    MissionCatalog,
    Shaft,
    Sphere,
    parse_mission,
    with_overrides,
)
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.collision import CollisionMonitor, clearances_m
from quad_sim.core import SimConfig, Simulation, hover_command


@pytest.mark.parametrize(
    "obstacle",
    [Sphere((3.0, 0.5, -1.0), 1.0), Cylinder((1.0, -2.0), 0.7), Shaft((10.0, 0.0), 2.0, 0.0)],
)
def test_vectorised_clearance_equals_the_contract(obstacle: Sphere | Cylinder | Shaft) -> None:
    rng = np.random.default_rng(0)
    points = rng.uniform(-12.0, 12.0, (500, 3))
    expected = [obstacle.clearance_m((p[0], p[1], p[2])) for p in points]
    np.testing.assert_allclose(clearances_m(obstacle, points), expected, rtol=1e-12)


def cruise(
    vehicle: VehicleParams,
    calm: SimConfig,
    mission_obstacles: tuple[Sphere | Cylinder | Shaft, ...],
    catalog: MissionCatalog,
    *,
    start: tuple[float, float, float],
    velocity: tuple[float, float, float],
    duration_s: float,
) -> Simulation:
    """Straight line at constant velocity: hover thrust, no drag, no disturbances."""
    mission = with_overrides(parse_mission("obstacle", catalog), obstacles=mission_obstacles)
    initial = VehicleState(0.0, np.array(start), np.array(velocity), np.zeros(3), np.zeros(3))
    sim = Simulation(vehicle, calm, mission, initial=initial)
    for _ in range(round(duration_s / 0.1)):
        sim.advance(hover_command(vehicle), 0.1)
    return sim


def test_sphere_contact_time_counts_the_vehicle_radius(
    dragless: VehicleParams, calm: SimConfig, catalog: MissionCatalog
) -> None:
    sim = cruise(
        dragless,
        calm,
        (Sphere((3.0, 0.0, 0.0), 1.0),),
        catalog,
        start=(0, 0, 0),
        velocity=(1, 0, 0),
        duration_s=6,
    )
    r = dragless.collision_radius_m
    assert len(sim.collisions) == 1  # one entry; leaves on the far side, no second event
    event = sim.collisions[0]
    assert event.kind == "sphere"
    assert event.obstacle_index == 0
    # Surface at x = 2; the vehicle touches it when its centre is at x = 2 - r (t = 1.92 s).
    assert 2.0 - r <= event.time_s < 2.0 - r + calm.max_step_s
    assert event.pos_w_m[0] == pytest.approx(event.time_s, abs=1e-9)
    assert -calm.max_step_s <= event.clearance_m < 0.0
    # Straight through the centre: the deepest point is the centre, clearance -1 - r.
    assert sim.min_clearance_m == pytest.approx(-1.0 - r, abs=1e-3)


def test_glancing_pass_outside_radius_is_no_collision(
    dragless: VehicleParams, calm: SimConfig, catalog: MissionCatalog
) -> None:
    r = dragless.collision_radius_m
    offset = 1.0 + r + 0.01  # 1 cm of air between the vehicle and the sphere
    sim = cruise(
        dragless,
        calm,
        (Sphere((3.0, 0.0, 0.0), 1.0),),
        catalog,
        start=(0, offset, 0),
        velocity=(1, 0, 0),
        duration_s=6,
    )
    assert sim.collisions == ()
    assert sim.min_clearance_m == pytest.approx(0.01, abs=1e-6)


def test_cylinder_entries_are_counted_each_time(
    dragless: VehicleParams, calm: SimConfig, catalog: MissionCatalog
) -> None:
    columns = (Cylinder((2.0, 0.0), 0.3), Cylinder((4.0, 0.0), 0.3))
    sim = cruise(
        dragless,
        calm,
        columns,
        catalog,
        start=(0, 0, 5),
        velocity=(1, 0, 0),
        duration_s=5,
    )
    assert [(e.obstacle_index, e.kind) for e in sim.collisions] == [
        (0, "cylinder"),
        (1, "cylinder"),
    ]
    r = dragless.collision_radius_m
    assert sim.collisions[1].time_s == pytest.approx(4.0 - 0.3 - r, abs=calm.max_step_s)


def test_shaft_wall_semantics(
    dragless: VehicleParams, calm: SimConfig, catalog: MissionCatalog
) -> None:
    """Below the top the vehicle must stay within radius - r_vehicle of the axis."""
    shaft = (Shaft((10.0, 0.0), 2.0, 0.0),)
    r = dragless.collision_radius_m
    # Descending the axis: clear all the way, clearance = radius - r.
    inside = cruise(
        dragless,
        calm,
        shaft,
        catalog,
        start=(10.0, 0.0, 1.0),
        velocity=(0, 0, -1.0),
        duration_s=5,
    )
    assert inside.collisions == ()
    assert inside.min_clearance_m == pytest.approx(2.0 - r, abs=1e-9)
    # Drifting sideways at -2 m depth: touches the wall when 2 - r from the axis.
    wall = cruise(
        dragless,
        calm,
        shaft,
        catalog,
        start=(10.0, 0.0, -2.0),
        velocity=(0, 0.5, 0),
        duration_s=5,
    )
    assert len(wall.collisions) == 1
    event = wall.collisions[0]
    assert event.kind == "shaft"
    assert event.time_s == pytest.approx((2.0 - r) / 0.5, abs=calm.max_step_s)
    # Above the top the shaft is free air, wherever the vehicle is.
    above = cruise(
        dragless,
        calm,
        shaft,
        catalog,
        start=(0.0, 0.0, 0.5),
        velocity=(1, 0, 0),
        duration_s=3,
    )
    assert above.collisions == ()
    assert math.isinf(above.min_clearance_m)


def test_no_obstacles_min_clearance_is_infinite(vehicle: VehicleParams, calm: SimConfig) -> None:
    sim = Simulation(vehicle, calm)
    sim.advance(hover_command(vehicle), 1.0)
    assert math.isinf(sim.min_clearance_m)
    assert sim.collisions == ()


def test_set_mission_starts_a_new_record(
    dragless: VehicleParams, calm: SimConfig, catalog: MissionCatalog
) -> None:
    sim = cruise(
        dragless,
        calm,
        (Sphere((3.0, 0.0, 0.0), 1.0),),
        catalog,
        start=(0, 0, 0),
        velocity=(1, 0, 0),
        duration_s=3,
    )
    assert len(sim.collisions) == 1
    sim.set_mission(None)
    assert sim.collisions == ()
    assert math.isinf(sim.min_clearance_m)


def test_monitor_reports_an_initial_contact_once() -> None:
    monitor = CollisionMonitor([Sphere((0.0, 0.0, 0.0), 1.0)], vehicle_radius_m=0.1)
    times = np.array([0.0, 0.1, 0.2])
    inside = np.zeros((3, 3))
    assert len(monitor.check(times, inside)) == 1
    assert monitor.check(times + 0.3, inside) == []  # still in contact: no new event
    assert monitor.min_margin_m == pytest.approx(-1.1)


def test_shaft_top_tolerance_ignores_ground_level_dips(
    dragless: VehicleParams, calm: SimConfig, catalog: MissionCatalog
) -> None:
    """The well mission starts on the top plane: a 1 cm/s sink there is a collision under
    the contract (tolerance 0) and not with a 5 cm tolerance; a real wall hit still is."""
    shaft = (Shaft((10.0, 0.0), 2.0, 0.0),)
    kwargs = {"start": (0.0, 0.0, 0.0), "velocity": (0.0, 0.0, -0.01), "duration_s": 2}
    strict_cfg = dataclasses.replace(calm, shaft_top_tolerance_m=0.0)
    strict = cruise(dragless, strict_cfg, shaft, catalog, **kwargs)
    assert len(strict.collisions) == 1
    assert strict.collisions[0].clearance_m == pytest.approx(2.0 - 10.0 - 0.08, abs=1e-6)
    lenient_cfg = dataclasses.replace(calm, shaft_top_tolerance_m=0.05)
    lenient = cruise(dragless, lenient_cfg, shaft, catalog, **kwargs)
    assert lenient.collisions == ()
    wall = cruise(
        dragless,
        lenient_cfg,
        shaft,
        catalog,
        start=(10.0, 0.0, -2.0),
        velocity=(0.0, 0.5, 0.0),
        duration_s=5,
    )
    assert len(wall.collisions) == 1
