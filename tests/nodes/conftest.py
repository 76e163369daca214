"""
Fixtures of the node tests: real node processes over DDS (tests/nodes/helpers.py), a probe node.

Every test session picks its own ROS_DOMAIN_ID (1-100) and always sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, in os.environ and so in every child's environment, so
parallel sessions never see each other and nothing leaves the machine.
"""

from __future__ import annotations

import os
from pathlib import Path
import random
import signal
import sys
from typing import Any

import pytest

from tests.nodes.helpers import NodeProcess, Probe


@pytest.fixture(scope='session', autouse=True)
def ros_domain():
    """Set this session's ROS domain (random 1-100), with discovery kept on localhost."""
    saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'AMENT_PREFIX_PATH')}
    domain = str(random.SystemRandom().randint(1, 100))
    os.environ['ROS_DOMAIN_ID'] = domain
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if not os.environ.get('AMENT_PREFIX_PATH'):
        os.environ['AMENT_PREFIX_PATH'] = sys.prefix
    yield domain
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture
def start_node(tmp_path):
    """
    Return a function that starts a node: start(name, **parameters) returns a NodeProcess.

    Every node still running is stopped (SIGINT) after the test.
    """
    started: list[NodeProcess] = []

    def start(name: str, command: list[str] | None = None, **parameters: Any) -> NodeProcess:
        node = NodeProcess(name, parameters, tmp_path, command)
        started.append(node)
        return node

    yield start
    for node in started:
        node.stop(signal.SIGINT, timeout=20)


@pytest.fixture
def probe():
    """Yield a Probe, closed after the test."""
    node = Probe()
    yield node
    node.close()


@pytest.fixture(scope='session')
def checkpoint(tmp_path_factory) -> Path:
    """Return an untrained NIDM checkpoint of the current format (loads like a shipped model, in a second)."""
    import dataclasses

    from nidm_ros.data.dataset import build_dataset, DatasetConfig
    from nidm_ros.learning.checkpoint import save_checkpoint
    from nidm_ros.learning.registry import build_policy, default_config
    from nidm_ros.learning.train import TrainConfig
    from nidm_ros.sim import SimConfig

    sim = SimConfig()
    dataset = build_dataset(DatasetConfig(episodes=6, seed=3), sim)
    config = default_config('nidm', sim)
    policy = build_policy('nidm', config, dataset.scaler)
    path = tmp_path_factory.mktemp('models') / 'untrained_nidm.pt'
    save_checkpoint(path, policy, model_name='nidm', model_config=config, train_config=TrainConfig(),
                    scaler=dataset.scaler, sim_config=sim,
                    dataset={'seed': 3, 'config': dataclasses.asdict(dataset.config)}, metrics={})
    return path
