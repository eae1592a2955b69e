"""One pinocchio pass per tick: everything the laws and the QPs read about the robot."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from hqp_hybrid import _dynamics, _kernels
from hqp_hybrid.robot import Robot

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: The joint types the compiled pass rebuilds (``cpp/dynamics.cpp``), by pinocchio's short
#: name: revolute and prismatic, about a frame axis or about any axis.
JOINT_CODES = {
    "JointModelRX": 0,
    "JointModelRY": 1,
    "JointModelRZ": 2,
    "JointModelRevoluteUnaligned": 3,
    "JointModelPX": 4,
    "JointModelPY": 5,
    "JointModelPZ": 6,
    "JointModelPrismaticUnaligned": 7,
}


def compiled_dynamics(robot: Robot, m: int = 6) -> _dynamics.Dynamics | None:
    """The robot's pinocchio model rebuilt in the compiled module (``cpp/dynamics.cpp``), with
    its own data: each joint's type, axis, parent, placement and inertia, the armature, the
    gravity and the tool frame. None when a joint is of a type it does not rebuild (then the
    caller makes pinocchio's calls from Python)."""
    model = robot.model
    joints = list(model.joints)[1:]
    names = [j.shortname() for j in joints]
    if not joints or any(name not in JOINT_CODES for name in names):
        return None
    axes = np.zeros((len(joints), 3))
    for i, (joint, name) in enumerate(zip(joints, names, strict=True)):
        if name.endswith("Unaligned"):
            axes[i] = joint.extract().axis
    inertias = [model.inertias[i] for i in range(1, model.njoints)]
    frame = model.frames[robot.tool_frame_id]
    return _dynamics.Dynamics(
        np.array([JOINT_CODES[name] for name in names], dtype=np.int64),
        axes,
        np.array([model.parents[i] for i in range(1, model.njoints)], dtype=np.int64),
        np.vstack([model.jointPlacements[i].homogeneous for i in range(1, model.njoints)]),
        np.array([inertia.mass for inertia in inertias]),
        np.array([inertia.lever for inertia in inertias]),
        np.vstack([inertia.inertia for inertia in inertias]),
        np.asarray(model.armature, dtype=float),
        np.asarray(model.gravity.linear, dtype=float),
        int(frame.parentJoint),
        frame.placement.homogeneous,
        m,
    )


class RobotState:
    """Kinematics and dynamics at (q, q̇), world frame, task dimension m (3 or 6).

    Attributes:
        q, v: Joint positions (rad) and velocities (rad/s).
        M: Joint-space inertia M(q) (``crba``).
        M_chol: Upper triangular Cholesky factor U of M = Uᵀ U (zeros below the diagonal,
            read-only), or None when M is not positive definite.
        M_inv: M⁻¹, computed from ``M_chol`` the first time it is read (one triangular solve
            pair; ``numpy.linalg.inv`` when M has no Cholesky factor).
        h: Bias torque h(q, q̇) = rnea(q, q̇, 0) (gravity, Coriolis, centrifugal), N·m.
        J: Tool Jacobian, ``LOCAL_WORLD_ALIGNED``, the first m rows of (linear; angular), m×n.
        dJv: J̇q̇, the tool's classical acceleration at q̈ = 0, shape (m,).
        position, rotation: Tool placement (m, 3×3).
        twist: Tool velocity J q̇, shape (m,) (linear, then angular for m = 6).
    """

    __slots__ = (
        "J",
        "M",
        "M_chol",
        "_M_inv",
        "dJv",
        "h",
        "position",
        "q",
        "rotation",
        "twist",
        "v",
    )

    def __init__(
        self,
        q: np.ndarray,
        v: np.ndarray,
        M: np.ndarray,
        M_chol: np.ndarray | None,
        h: np.ndarray,
        J: np.ndarray,
        dJv: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        twist: np.ndarray,
    ) -> None:
        self.q = q
        self.v = v
        self.M = M
        self.M_chol = M_chol
        self.h = h
        self.J = J
        self.dJv = dJv
        self.position = position
        self.rotation = rotation
        self.twist = twist
        self._M_inv: np.ndarray | None = None

    @property
    def M_inv(self) -> np.ndarray:
        """M⁻¹ (symmetric), made once per state."""
        if self._M_inv is None:
            if self.M_chol is None:
                self._M_inv = np.linalg.inv(self.M)
            else:
                X = lapack.dpotrs(self.M_chol, _identity(self.M.shape[0]))[0]
                X += X.T
                X *= 0.5
                self._M_inv = X
        return self._M_inv


_IDENTITY: dict[int, np.ndarray] = {}


def _identity(n: int) -> np.ndarray:
    eye = _IDENTITY.get(n)
    if eye is None:
        eye = _IDENTITY[n] = np.eye(n)
        eye.setflags(write=False)
    return eye


class StateComputer:
    """Owns the pinocchio ``Data`` (and the compiled pass, which rebuilds the robot's model
    here: later changes to ``robot.model`` are not seen) and fills a :class:`RobotState` each
    tick."""

    def __init__(self, robot: Robot, m: int) -> None:
        if m not in (3, 6):
            raise ValueError(f"m must be 3 or 6, got {m}")
        self.model = robot.model
        self.data = robot.model.createData()
        self.frame_id = robot.tool_frame_id
        self.m = m
        self._zero = np.zeros(robot.nv)
        #: The compiled pass (None: a joint type it does not rebuild; pinocchio's calls then).
        self.dynamics = compiled_dynamics(robot, m)

    def compute(self, q: np.ndarray, v: np.ndarray) -> RobotState:
        """Forward kinematics (with q̈ = 0), Jacobians, CRBA with its Cholesky factor, and the
        bias torque: one compiled call (``cpp/dynamics.cpp``, pinocchio's algorithms on the
        model rebuilt there, and the Cholesky factorisation by Eigen); for a model it does not
        rebuild, seven pinocchio calls and one compiled call (``cpp/kernels.cpp``: the copies
        out of pinocchio's buffers, the Cholesky factorisation, the twist)."""
        if self.dynamics is not None:
            M, chol, twist, h, position, rotation, J, dJv = self.dynamics.state(q, v)
            return RobotState(q, v, M, chol, h, J, dJv, position, rotation, twist)
        model, data, fid, m = self.model, self.data, self.frame_id, self.m
        pin.forwardKinematics(model, data, q, v, self._zero)
        placement = pin.updateFramePlacement(model, data, fid)
        pin.computeJointJacobians(model, data)
        J = pin.getFrameJacobian(model, data, fid, _LWA)  # a new array each call
        if m < J.shape[0]:
            J = J[:m]
        dJv = pin.getFrameClassicalAcceleration(model, data, fid, _LWA).vector  # a copy
        if m < dJv.shape[0]:
            dJv = dJv[:m]
        # M, h and the tool pose copied out of pinocchio's buffers, M's Cholesky factor (read-only:
        # QP-D's posture level is this very matrix) and J q̇, in one compiled call
        M, chol, twist, h, position, rotation = _kernels.state_products(
            pin.crba(model, data, q),
            J,
            v,
            pin.nonLinearEffects(model, data, q, v),
            placement.translation,
            placement.rotation,
        )
        return RobotState(q, v, M, chol, h, J, dJv, position, rotation, twist)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) alone (N·m), for the safe command (not part of the tick's pass)."""
        if self.dynamics is not None:
            return self.dynamics.gravity(q)
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
