"""Shared fixtures: every test that starts ROS 2 gets its own domain id and stays on loopback."""
from __future__ import annotations

import os
import random

import pytest


def pytest_configure(config: pytest.Config) -> None:
    # One domain per test session, so parallel sessions on one machine never meet.
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.Random(os.getpid()).randint(1, 100)))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for child processes that create ROS 2 contexts (same domain, loopback)."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def ros_node():
    """A plain rclpy node in this test process (the test runs inside the private namespace)."""
    rclpy = pytest.importorskip('rclpy')
    rclpy.init()
    node = rclpy.create_node(f'test_probe_{os.getpid()}')
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown()
