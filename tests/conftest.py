"""Test isolation for DDS: every pytest run gets its own ROS domain, discovery on localhost.

DDS discovery crosses processes (DESIGN.md section 6), so without this two test runs on the
same machine would see each other's topics. Child processes inherit the environment.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest

from quad_bringup.domain import acquire_domain

# A domain of our own for the whole session, locked like `quad run` locks its domains, so
# concurrent test sessions and the runs they start never share one.
if "ROS_DOMAIN_ID" not in os.environ:
    _SESSION_DOMAIN = acquire_domain()
    os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN.domain_id)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


@pytest.fixture
def ros_context() -> Iterator[Any]:
    """A private, initialised rclpy Context, shut down after the test."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)
