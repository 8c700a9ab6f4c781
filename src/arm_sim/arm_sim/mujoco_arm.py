"""The MuJoCo plant of an :class:`arm_sim.model.ArmModel`: the same robot description, MuJoCo's physics.

The thesis's DH arm is exported to URDF (:func:`arm_sim.urdf.to_urdf`, tool and sensor frame ``flange``);
a URDF arm is loaded from its own file with its configured base, tool and sensor frames, locked joints
and limits. MuJoCo parses the URDF itself (its own inertias and kinematics), so the pinocchio
controllers and the MuJoCo plant share only the file, not the model.
"""

from __future__ import annotations

import numpy as np

from arm_sim.contact import WallConfig
from arm_sim.model import FLANGE_FRAME, ArmModel
from arm_sim.mujoco_config import MujocoConfig
from arm_sim.mujoco_model import MujocoArmSpec
from arm_sim.mujoco_plant import MujocoPlant
from arm_sim.plant import PlantConfig
from arm_sim.robot_config import RobotConfig
from arm_sim.urdf import to_urdf


def mujoco_arm_spec(model: ArmModel) -> MujocoArmSpec:
    """What :class:`arm_sim.mujoco_plant.MujocoPlant` needs to build the arm of ``model`` in MuJoCo."""
    config = model.config
    gravity = np.asarray(config.gravity, dtype=float)
    if isinstance(config, RobotConfig):
        return MujocoArmSpec(
            to_urdf(config), tuple(model.joint_names), FLANGE_FRAME, FLANGE_FRAME, {}, gravity, model.limits
        )
    return MujocoArmSpec(
        config.urdf_path.read_text(),
        tuple(model.joint_names),
        config.tool_frame,
        config.sensor_frame,
        dict(config.locked_joints),
        gravity,
        model.limits,
        base_frame=config.base_frame,
    )


def mujoco_plant(
    model: ArmModel,
    q0: np.ndarray,
    qd0: np.ndarray | None,
    wall: WallConfig | None,
    config: PlantConfig,
) -> MujocoPlant:
    """The MuJoCo plant of ``model`` in state (q0, q̇0), touching ``wall`` if given (``plant.engine: mujoco``)."""
    return MujocoPlant(mujoco_arm_spec(model), q0, qd0, wall, MujocoConfig.from_dict(config.mujoco or {}))
