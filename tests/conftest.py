"""Test isolation for DDS: every pytest run gets its own ROS domain, discovery on localhost.

DDS discovery crosses processes (DESIGN.md section 6), so without this two test runs on the
same machine would see each other's topics. Child processes inherit the environment.
"""

from __future__ import annotations

import os
import random
from collections.abc import Iterator
from typing import Any

import pytest

# Fast DDS maps domain ids to UDP ports; 0..101 are valid with default participant ids.
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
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
