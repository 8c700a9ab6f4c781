"""Shared fixtures. Every ROS-touching test keeps traffic on loopback with its own domain."""

import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')

from pathlib import Path

import numpy as np
import pytest
from arm_sim.model import ArmModel
from arm_sim.robot_config import RobotConfig

ROOT = Path(__file__).resolve().parents[1]
ROBOT_YAML = ROOT / 'config' / 'robot.yaml'


@pytest.fixture(scope='session')
def robot_config() -> RobotConfig:
    return RobotConfig.from_file(ROBOT_YAML)


@pytest.fixture(scope='session')
def arm(robot_config) -> ArmModel:
    return ArmModel(robot_config)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def context():
    """A fresh rclpy Context per test (rclpy's own test idiom), shut down afterwards."""
    import rclpy  # here, so that the pure-math tests never load rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
