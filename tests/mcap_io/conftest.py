"""Fixtures of the mcap_io tests: an environment that finds nidm_msgs (the messages are in helpers.py)."""

import os
import sys

import pytest


@pytest.fixture(autouse=True)
def ros_environment(monkeypatch):
    """Use the ament index of this venv; DDS (should anything start it) stays on this machine."""
    if not os.environ.get('AMENT_PREFIX_PATH'):
        monkeypatch.setenv('AMENT_PREFIX_PATH', sys.prefix)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.setenv('ROS_DOMAIN_ID', os.environ.get('ROS_DOMAIN_ID', str(200 + os.getpid() % 30)))
