"""The robots of the MuJoCo tests: the thesis arm (exported to URDF), UR5 and Panda, each given twice from the
same URDF text: as the :class:`arm_sim.mujoco_model.MujocoArmSpec` of the MuJoCo plant and as pinocchio's model
(``buildModelFromXML``, then ``buildReducedModel`` for locked joints), with the same gravity."""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from arm_sim.limits import JointLimits
from arm_sim.mujoco_model import MujocoArmSpec
from arm_sim.robot_config import RobotConfig
from arm_sim.urdf import to_urdf

ROOT = Path(__file__).resolve().parents[1]
GRAVITY = np.array([0.0, 0.0, -9.81])
PANDA_FINGERS = ('panda_finger_joint1', 'panda_finger_joint2')


@dataclass(frozen=True)
class Robot:
    """One robot on both sides: MuJoCo's spec and pinocchio's model (joint order = ``arm.joint_names``)."""

    name: str
    arm: MujocoArmSpec
    model: pin.Model
    tool_frame: int
    sensor_frame: int
    limits: JointLimits  # the URDF's (pinocchio's reading); a bound of ±2π stands for a continuous-like joint

    @property
    def n(self) -> int:
        return self.model.nv

    def with_limits(self) -> MujocoArmSpec:
        """The same arm with the URDF's joint limits enforced by the MuJoCo plant."""
        return dataclasses.replace(self.arm, limits=self.limits)

    def sample(self, rng: np.random.Generator, margin: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A random state (q within the limits, shrunk by ``margin``; |q̇| <= 1) and torque (|τ_i| <= 10)."""
        lower = np.maximum(self.limits.lower, -np.pi) + margin
        upper = np.minimum(self.limits.upper, np.pi) - margin
        return rng.uniform(lower, upper), rng.uniform(-1, 1, self.n), rng.uniform(-10, 10, self.n)


def robot_data_urdf(relative: str) -> Path:
    """A URDF of the example-robot-data wheel (files only, under cmeel.prefix/share)."""
    dist = importlib.metadata.distribution('example-robot-data')
    return Path(str(dist.locate_file(f'cmeel.prefix/share/example-robot-data/robots/{relative}')))


def pinocchio_limits(model: pin.Model) -> JointLimits:
    """Position, velocity and effort limits of a pinocchio model of a URDF (a zero bound means none)."""
    velocity = np.where(model.velocityLimit > 0, model.velocityLimit, np.inf)
    effort = np.where(model.effortLimit > 0, model.effortLimit, np.inf)
    return JointLimits(model.lowerPositionLimit.copy(), model.upperPositionLimit.copy(), velocity, effort)


def _robot(name: str, text: str, tool: str, sensor: str, locked: dict[str, float]) -> Robot:
    full = pin.buildModelFromXML(text)
    if locked:
        reference = pin.neutral(full)
        ids = [full.getJointId(j) for j in locked]
        for jid, value in zip(ids, locked.values(), strict=True):
            reference[full.joints[jid].idx_q] = value
        model = pin.buildReducedModel(full, ids, reference)
    else:
        model = full
    model.gravity = pin.Motion(GRAVITY, np.zeros(3))
    arm = MujocoArmSpec(text, tuple(model.names[1:]), tool, sensor, dict(locked), GRAVITY)
    limits = pinocchio_limits(model)
    return Robot(name, arm, model, model.getFrameId(tool), model.getFrameId(sensor), limits)


@functools.cache
def robot(name: str, locked_value: float = 0.0) -> Robot:
    """'thesis', 'ur5' or 'panda' (fingers locked at ``locked_value``); 'ur5_locked': UR5 with wrist 3 locked."""
    if name == 'thesis':
        text = to_urdf(RobotConfig.from_file(ROOT / 'config' / 'robot.yaml'))
        return _robot(name, text, 'flange', 'flange', {})
    if name in ('ur5', 'ur5_locked'):
        text = robot_data_urdf('ur_description/urdf/ur5_robot.urdf').read_text()
        locked = {'wrist_3_joint': locked_value} if name == 'ur5_locked' else {}
        return _robot(name, text, 'tool0', 'wrist_3_link', locked)
    if name == 'panda':
        text = robot_data_urdf('panda_description/urdf/panda.urdf').read_text()
        return _robot(name, text, 'panda_hand_tcp', 'panda_link8', dict.fromkeys(PANDA_FINGERS, locked_value))
    raise KeyError(name)


ROBOTS = ('thesis', 'ur5', 'panda')
