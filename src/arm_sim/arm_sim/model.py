"""The arm as a pinocchio model: the thesis's 6-DOF DH arm (Appendix A), or any URDF arm of >= 6 joints.

``ArmModel(RobotConfig)`` builds the thesis arm from its DH table (below); ``ArmModel(UrdfRobotConfig)``
uses the reduced, re-rooted model of :mod:`arm_sim.urdf_robot`. Either way the *flange* frame is the
tool frame (the end-effector point X, the contact point, J) and ``sensor_frame_id`` the wrist F/T
sensor's frame; for the thesis arm they are the same frame (DH frame 6).

Frames: pinocchio joint i sits at DH frame i-1 and turns about its z-axis; the placement from
joint i to joint i+1 is the constant part of DH row i, Rz(offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i);
the flange (end-effector, wrist-sensor) frame is DH frame 6. Row 0 is the fixed base transform.

Centre of mass of link i (DESIGN section 5): on the line from O_{i-1} (joint i's origin) toward
O_i at distance lc_i, continued past O_i if lc_i is longer; where O_{i-1} = O_i (link 5) the
direction toward O_{i+1} (evaluated at q_{i+1} = 0) is used.

One :class:`ArmModel` is shared; every user (plant, controller, sensor) owns its own
``pinocchio.Data`` from :meth:`ArmModel.new_data`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from arm_sim.limits import JointLimits
from arm_sim.robot_config import N_JOINTS, DHRow, RobotConfig, RobotDescription
from arm_sim.urdf_robot import UrdfRobotConfig, urdf_model

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
FLANGE_FRAME = 'flange'


def row_placement(row: DHRow) -> pin.SE3:
    """Constant part of a DH row (the joint angle excluded)."""
    ct, st = np.cos(row.theta_offset), np.sin(row.theta_offset)
    ca, sa = np.cos(row.alpha), np.sin(row.alpha)
    rot = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
    return pin.SE3(rot, np.array([row.a * ct, row.a * st, row.d]))


ZERO_LENGTH = 1e-12
"""A link vector shorter than this [m] has no direction (O_{i-1} = O_i, e.g. link 5): the COM convention
then looks one joint further (see the module docstring)."""


def com_offsets(config: RobotConfig) -> list[np.ndarray]:
    """COM of each link in its joint frame, by the convention stated in the module docstring."""
    placements = [row_placement(r) for r in config.joint_rows]
    out = []
    for i, link in enumerate(config.links):
        toward = placements[i].translation.copy()
        if np.linalg.norm(toward) < ZERO_LENGTH and i + 1 < N_JOINTS:
            toward = placements[i].act(placements[i + 1].translation)
        norm = np.linalg.norm(toward)
        out.append(np.zeros(3) if norm < ZERO_LENGTH else link.com_distance * toward / norm)
    return out


@dataclass
class ArmTerms:
    """All model terms of one state (q, q̇), world frame, geometric Jacobian rows [v; ω]."""

    position: np.ndarray  # flange origin p (3)
    rotation: np.ndarray  # flange orientation R (3x3)
    jacobian: np.ndarray  # J (6xn), LOCAL_WORLD_ALIGNED
    jdot_qdot: np.ndarray  # J̇ q̇ (6), classical acceleration of the flange at q̈ = 0
    mass_matrix: np.ndarray  # M (nxn), symmetric
    nonlinear: np.ndarray  # C(q, q̇) q̇ + g(q)
    gravity: np.ndarray  # g(q)

    @property
    def coriolis(self) -> np.ndarray:
        """C(q, q̇) q̇."""
        return self.nonlinear - self.gravity


class ArmModel:
    """Pinocchio model of the arm plus the few queries the controllers and plant need."""

    def __init__(self, config: RobotDescription, name: str = 'hybrid_arm') -> None:
        self.config = config
        self.sensor_in_tool: pin.SE3 | None = None  # sensor frame in the tool frame; None: the same frame
        if isinstance(config, UrdfRobotConfig):
            self._init_urdf(config)
        else:
            self._init_dh(config, name)
        n = self.model.nv
        self.n_joints = n
        self.limits = (
            JointLimits.unlimited(n, config.torque_limits) if isinstance(config, RobotConfig) else config.limits
        )
        self.rest_posture = config.rest_posture if isinstance(config, UrdfRobotConfig) else None
        self._zero = np.zeros(n)
        self._lower = np.tril_indices(n, -1)  # crba fills the upper triangle only

    def _init_dh(self, config: RobotConfig, name: str) -> None:
        model = pin.Model()
        model.name = name
        base = row_placement(config.base_row)
        placements = [row_placement(r) for r in config.joint_rows]
        coms = com_offsets(config)
        parent, parent_frame = 0, 0
        for i in range(N_JOINTS):
            joint_placement = base if i == 0 else placements[i - 1]
            jid = model.addJoint(parent, pin.JointModelRZ(), joint_placement, f'joint_{i + 1}')
            link = config.links[i]
            inertia = pin.Inertia(link.mass, coms[i], np.diag(link.inertia_diagonal))
            model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
            joint_frame = model.addJointFrame(jid, parent_frame)
            parent_frame = model.addBodyFrame(f'link_{i + 1}', jid, pin.SE3.Identity(), joint_frame)
            parent = jid
        self.flange_frame_id = model.addFrame(
            pin.Frame(FLANGE_FRAME, parent, parent_frame, placements[-1], pin.FrameType.OP_FRAME)
        )
        model.gravity = pin.Motion(np.asarray(config.gravity, dtype=float), np.zeros(3))
        model.effortLimit = (
            np.full(N_JOINTS, np.inf) if config.torque_limits is None else np.asarray(config.torque_limits, dtype=float)
        )
        self.model = model
        self.sensor_frame_id = self.flange_frame_id  # the wrist sensor sits at the flange (DH frame 6)
        self.joint_names = [f'joint_{i + 1}' for i in range(N_JOINTS)]

    def _init_urdf(self, config: UrdfRobotConfig) -> None:
        model, tool_id, sensor_id = urdf_model(
            config.urdf_path, config.base_frame, config.tool_frame, config.sensor_frame, config.locked_joints, 'robot'
        )
        model.gravity = pin.Motion(np.asarray(config.gravity, dtype=float), np.zeros(3))
        self.model = model
        self.flange_frame_id = tool_id
        self.sensor_frame_id = sensor_id
        self.joint_names = list(config.joint_names)
        if sensor_id != tool_id:
            placement = model.frames[tool_id].placement.inverse() * model.frames[sensor_id].placement
            if not placement.isIdentity(1e-12):
                self.sensor_in_tool = placement

    def sensor_wrench_in_tool_frame(self, wrench_sensor: np.ndarray) -> np.ndarray:
        """A wrench in the sensor frame (about its origin) expressed in the tool frame, about the tool point."""
        if self.sensor_in_tool is None:
            return wrench_sensor
        return self.sensor_in_tool.act(pin.Force(np.asarray(wrench_sensor, dtype=float))).vector

    def tool_wrench_in_sensor_frame(self, wrench_tool: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`sensor_wrench_in_tool_frame`."""
        if self.sensor_in_tool is None:
            return wrench_tool
        return self.sensor_in_tool.actInv(pin.Force(np.asarray(wrench_tool, dtype=float))).vector

    def new_data(self) -> pin.Data:
        return self.model.createData()

    # --- kinematics --------------------------------------------------------------------------
    def flange_pose(self, data: pin.Data, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the flange in the world frame."""
        pin.forwardKinematics(self.model, data, q)
        oMf = pin.updateFramePlacement(self.model, data, self.flange_frame_id)
        return oMf.rotation.copy(), oMf.translation.copy()

    def jacobian(self, data: pin.Data, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian J(q) of the flange, world frame, rows [v; ω]."""
        return pin.computeFrameJacobian(self.model, data, q, self.flange_frame_id, LWA).copy()

    def flange_point_state(self, data: pin.Data, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flange origin position and linear velocity (world)."""
        pin.forwardKinematics(self.model, data, q, qd)
        oMf = pin.updateFramePlacement(self.model, data, self.flange_frame_id)
        v = pin.getFrameVelocity(self.model, data, self.flange_frame_id, LWA)
        return oMf.translation.copy(), v.linear.copy()

    def flange_motion(
        self, data: pin.Data, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(R, p, twist [v; ω], classical acceleration J q̈ + J̇ q̇) of the flange, world frame.

        One forward-kinematics pass, no dynamics: what a leader's measured motion needs.
        """
        model, fid = self.model, self.flange_frame_id
        pin.forwardKinematics(model, data, q, qd, qdd)
        oMf = pin.updateFramePlacement(model, data, fid)
        twist = pin.getFrameVelocity(model, data, fid, LWA).vector.copy()
        accel = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.copy()
        return oMf.rotation.copy(), oMf.translation.copy(), twist, accel

    # --- dynamics ----------------------------------------------------------------------------
    def terms(self, data: pin.Data, q: np.ndarray, qd: np.ndarray) -> ArmTerms:
        """Everything a task-space controller needs, from one ``computeAllTerms`` pass."""
        model, fid = self.model, self.flange_frame_id
        pin.computeAllTerms(model, data, q, qd)
        oMf = pin.updateFramePlacement(model, data, fid)
        jac = pin.getFrameJacobian(model, data, fid, LWA)
        mass = data.M.copy()
        mass[self._lower] = mass.T[self._lower]
        # computeAllTerms' forward pass runs at q̈ = 0 (for C q̇ + g), so the classical (not spatial)
        # flange acceleration it leaves in data.a is J̇ q̇.
        acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
        return ArmTerms(oMf.translation.copy(), oMf.rotation.copy(), jac, acc, mass, data.nle.copy(), data.g.copy())

    def forward_dynamics(self, data: pin.Data, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M^-1 (τ - C q̇ - g) (articulated-body algorithm)."""
        return pin.aba(self.model, data, q, qd, tau).copy()

    def frame_pose(self, data: pin.Data, frame_id: int) -> pin.SE3:
        """World placement of a frame after a kinematics pass on ``data`` (e.g. :meth:`flange_pose`)."""
        return pin.updateFramePlacement(self.model, data, frame_id)

    def inverse_dynamics(self, data: pin.Data, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ = M q̈ + C q̇ + g (recursive Newton-Euler)."""
        return pin.rnea(self.model, data, q, qd, qdd).copy()
