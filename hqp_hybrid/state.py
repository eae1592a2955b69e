"""One pinocchio pass per tick: everything the laws and the QPs read about the robot."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hqp_hybrid.robot import Robot

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass
class RobotState:
    """Kinematics and dynamics at (q, q̇), world frame, task dimension m (3 or 6).

    Attributes:
        q, v: Joint positions (rad) and velocities (rad/s).
        M, M_inv: Joint-space inertia M(q) and its inverse (``crba``, ``computeMinverse``).
        h: Bias torque h(q, q̇) = rnea(q, q̇, 0) (gravity, Coriolis, centrifugal), N·m.
        J: Tool Jacobian, ``LOCAL_WORLD_ALIGNED``, the first m rows of (linear; angular), m×n.
        dJv: J̇q̇, the tool's classical acceleration at q̈ = 0, shape (m,).
        position, rotation: Tool placement (m, 3×3).
        twist: Tool velocity J q̇, shape (m,) (linear, then angular for m = 6).
    """

    q: np.ndarray
    v: np.ndarray
    M: np.ndarray
    M_inv: np.ndarray
    h: np.ndarray
    J: np.ndarray
    dJv: np.ndarray
    position: np.ndarray
    rotation: np.ndarray
    twist: np.ndarray


class StateComputer:
    """Owns the pinocchio ``Data`` and fills a :class:`RobotState` each tick."""

    def __init__(self, robot: Robot, m: int) -> None:
        if m not in (3, 6):
            raise ValueError(f"m must be 3 or 6, got {m}")
        self.model = robot.model
        self.data = robot.model.createData()
        self.frame_id = robot.tool_frame_id
        self.m = m
        self._zero = np.zeros(robot.nv)

    def compute(self, q: np.ndarray, v: np.ndarray) -> RobotState:
        """Run forward kinematics (with q̈ = 0), Jacobians, CRBA, M⁻¹ and the bias torque."""
        model, data, fid, m = self.model, self.data, self.frame_id, self.m
        pin.forwardKinematics(model, data, q, v, self._zero)
        placement = pin.updateFramePlacement(model, data, fid)
        pin.computeJointJacobians(model, data)
        J = pin.getFrameJacobian(model, data, fid, _LWA)[:m]
        acc = pin.getFrameClassicalAcceleration(model, data, fid, _LWA)
        dJv = acc.vector[:m].copy()
        M = pin.crba(model, data, q).copy()
        M_inv = pin.computeMinverse(model, data, q).copy()
        h = pin.nonLinearEffects(model, data, q, v).copy()
        return RobotState(
            q=q,
            v=v,
            M=M,
            M_inv=M_inv,
            h=h,
            J=J,
            dJv=dJv,
            position=placement.translation.copy(),
            rotation=placement.rotation.copy(),
            twist=J @ v,
        )

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) alone (N·m), for the safe command (not part of the tick's pass)."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
