"""DDS in these tests stays on this machine (LOCALHOST discovery) in a domain of its own."""

import os
import random

import pytest


@pytest.fixture(scope='session')
def ros_domain_id() -> str:
    """Return a domain id for this test session (Fast DDS allows up to 232)."""
    return str(random.Random(os.getpid()).randrange(150, 232))


@pytest.fixture(autouse=True)
def ros_environment(monkeypatch, ros_domain_id):
    """Set the discovery range and domain before anything calls rclpy.init."""
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', ros_domain_id)
