"""The ``quad_graph`` pytest fixture, in every project that installs quad (entry point
``pytest11``: no conftest needed; ``-p no:quad`` switches it off).

``quad_graph`` is a running :class:`quad_bringup.testing.QuadGraph`, one per test, closed
after it. Its options come from the ``quad_graph`` marker::

    @pytest.mark.quad_graph(seed=3, profile="paper", record=True,
                            parameters={"sim": {"voltage_noise_sigma_V": 0.02}})
    def test_something(quad_graph):
        flight = quad_graph.fly("name: obstacle")
        assert flight.min_clearance_m > 0.0

With ``record=True`` the bag is written under the test's ``tmp_path`` (``bag_path``).
Importing this module costs nothing: rclpy and the nodes load when a test asks for the
fixture.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from quad_bringup.testing import QuadGraph

__all__ = ["quad_graph"]

MARKER = (
    "quad_graph(**options): options of the quad_graph fixture (seed, profile, disturbances, "
    "preset, state_rate_hz, parameters, record, bag_dir, domain_id; see quad_bringup.testing)"
)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", MARKER)


@pytest.fixture
def quad_graph(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[QuadGraph]:
    """The quad graph (sim, LQR, planner; recorder with ``record=True``) in this process.

    Private rclpy Context and ROS domain, lockstep sim time, options from
    ``@pytest.mark.quad_graph(...)``. Use ``fly(mission)`` for a whole mission, or
    ``send_mission`` and ``wait_for(event, sim_timeout_s=...)``; ``states()``,
    ``references``, ``events`` and ``bag_path`` for what happened.
    """
    from quad_bringup.testing import QuadGraph

    marker = request.node.get_closest_marker("quad_graph")
    options = dict(marker.kwargs) if marker is not None else {}
    if options.get("record") and "bag_dir" not in options:
        options["bag_dir"] = tmp_path / "bag"
    with QuadGraph(**options) as graph:
        yield graph
