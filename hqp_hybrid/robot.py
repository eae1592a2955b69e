"""Robot model: a pinocchio model of a fixed-base arm with one tool frame and its limits."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from hqp_hybrid.robots import REGISTRY, RobotSpec


def _placement(tool_offset: Sequence[float] | np.ndarray | pin.SE3) -> pin.SE3:
    """``tool_offset`` of :meth:`Robot.from_urdf` as an SE3: a translation (3,), a 4×4
    homogeneous transform or an SE3."""
    if isinstance(tool_offset, pin.SE3):
        return tool_offset.copy()
    arr = np.asarray(tool_offset, dtype=float)
    if arr.shape == (3,) and np.all(np.isfinite(arr)):
        return pin.SE3(np.eye(3), arr)
    if arr.shape == (4, 4) and np.all(np.isfinite(arr)):
        rot = arr[:3, :3]
        orthonormal = np.allclose(rot.T @ rot, np.eye(3), atol=1e-6)
        if not np.allclose(arr[3], [0, 0, 0, 1]) or not orthonormal:
            raise ValueError("tool_offset: a 4×4 transform needs a rotation block and [0, 0, 0, 1]")
        if np.linalg.det(rot) < 0:
            raise ValueError("tool_offset: the 4×4 transform's rotation block has det −1")
        return pin.SE3(rot, arr[:3, 3])
    raise ValueError(
        "tool_offset must be a translation (3 finite numbers, m), a 4×4 transform or a "
        f"pinocchio.SE3, got {tool_offset!r}"
    )


class Robot:
    """A fixed-base manipulator with a tool frame.

    Attributes:
        model: The pinocchio model (locked joints removed).
        tool_frame: Name of the tool frame; Jacobians are taken there, ``LOCAL_WORLD_ALIGNED``.
        tool_frame_id: Its pinocchio frame index.
        effort_limit: Symmetric joint torque limits from the URDF (N·m), shape (nv,).
        position_lower, position_upper: Joint position limits (rad), shape (nq,).
        velocity_limit: Joint velocity limits (rad/s), shape (nv,).
        q_home: A home configuration (rad), shape (nq,), within the joint limits; the IK of the
            simulator starts there. Default: the middle of each joint's range.
        urdf_path: The URDF the model was built from (None for a model given directly).
        locked_joints: Names of the URDF joints that were locked at zero.
        tool_radius: Radius of the spherical tool tip (m), used by the simulator.
    """

    def __init__(
        self,
        model: pin.Model,
        tool_frame: str,
        *,
        name: str = "custom",
        q_home: Sequence[float] | None = None,
        urdf_path: Path | None = None,
        locked_joints: Sequence[str] = (),
        tool_radius: float = 0.01,
    ) -> None:
        if not isinstance(model, pin.Model):
            raise ValueError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        if not model.existFrame(tool_frame):
            names = [f.name for f in model.frames]
            raise ValueError(
                f"tool_frame {tool_frame!r} is not a frame of the model; frames: {names}"
            )
        self.model = model
        self.name = name
        self.tool_frame = tool_frame
        self.tool_frame_id = model.getFrameId(tool_frame)
        self.effort_limit = np.array(model.effortLimit, dtype=float)
        if self.effort_limit.shape != (model.nv,) or not np.all(self.effort_limit > 0):
            raise ValueError(f"model.effortLimit must be positive, shape ({model.nv},)")
        self.position_lower = np.array(model.lowerPositionLimit, dtype=float)
        self.position_upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        self.q_home = self._checked_home(q_home)
        self.urdf_path = urdf_path
        self.locked_joints = tuple(locked_joints)
        self.tool_radius = float(tool_radius)

    def _checked_home(self, q_home: Sequence[float] | None) -> np.ndarray:
        """``q_home`` validated against the joint limits, or the middle of each joint's range
        (pinocchio's neutral configuration where a limit is infinite)."""
        lower, upper = self.position_lower, self.position_upper
        if q_home is None:
            q = pin.neutral(self.model)
            for joint in self.model.joints[1:]:
                if joint.nq != joint.nv:  # continuous (cos, sin) or free joints: neutral
                    continue
                idx = slice(joint.idx_q, joint.idx_q + joint.nq)
                lo, up = lower[idx], upper[idx]
                bounded = np.isfinite(lo) & np.isfinite(up)
                q[idx] = np.where(bounded, 0.5 * (lo + up), q[idx])
            return q
        q = np.array(q_home, dtype=float)
        if q.shape != (self.model.nq,):
            raise ValueError(f"q_home must have shape ({self.model.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"q_home must be finite, got {q.tolist()}")
        outside = np.flatnonzero((q < lower - 1e-9) | (q > upper + 1e-9))
        if outside.size:
            names = list(self.model.names)[1:]
            detail = ", ".join(
                f"{names[i] if i < len(names) else i} = {q[i]:.3f} not in "
                f"[{lower[i]:.3f}, {upper[i]:.3f}]"
                for i in outside
            )
            raise ValueError(f"q_home is outside the joint limits (rad): {detail}")
        return q

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nv={self.nv}, tool_frame={self.tool_frame!r})"

    @classmethod
    def names(cls) -> list[str]:
        """Names accepted by :meth:`load`."""
        return sorted(REGISTRY)

    @classmethod
    def urdf_path_of(cls, name: str) -> Path:
        """The URDF file of a robot of the registry (``"panda"``, ``"xarm7"``, ``"ur5"``), as
        shipped by the ``example-robot-data`` package hqp_hybrid depends on; a starting point for
        :meth:`from_urdf`. The folder of every shipped robot is
        :func:`hqp_hybrid.robots.example_robot_data_dir`.

        Raises:
            ValueError: ``name`` is not in the registry.
        """
        try:
            return REGISTRY[name].urdf_path
        except KeyError:
            raise ValueError(f"name {name!r} is not a known robot; known: {cls.names()}") from None

    @classmethod
    def load(cls, name: str) -> Robot:
        """Load a robot of the registry (:mod:`hqp_hybrid.robots`): ``"panda"``, ``"xarm7"``,
        ``"ur5"``."""
        try:
            spec: RobotSpec = REGISTRY[name]
        except KeyError:
            raise ValueError(f"name {name!r} is not a known robot; known: {cls.names()}") from None
        return cls.from_urdf(
            spec.urdf_path,
            tool_frame=spec.tool_frame,
            locked_joints=spec.locked_joints,
            tool_parent=spec.tool_parent,
            tool_offset=spec.tool_offset,
            q_home=spec.q_home,
            name=spec.name,
            tool_radius=spec.tool_radius,
        )

    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        *,
        tool_frame: str,
        locked_joints: Sequence[str] = (),
        tool_parent: str | None = None,
        tool_offset: Sequence[float] | np.ndarray | pin.SE3 = (0.0, 0.0, 0.0),
        q_home: Sequence[float] | None = None,
        name: str = "custom",
        tool_radius: float = 0.01,
    ) -> Robot:
        """Build a robot from a URDF file.

        Args:
            path: URDF file (meshes are not needed by the controller; the simulator renders
                them when the URDF's mesh paths resolve). :meth:`urdf_path_of` gives the
                shipped ones.
            tool_frame: Frame at the tool tip (the centre of the spherical tool). With
                ``tool_parent`` it is created, otherwise it must exist in the URDF.
            locked_joints: Joints welded at zero (removed with ``pin.buildReducedModel``).
            tool_parent: Existing frame to attach a new ``tool_frame`` to.
            tool_offset: Placement of the new tool frame in ``tool_parent``'s frame: a
                translation (3 numbers, m; the tool frame then has the parent's orientation),
                a 4×4 homogeneous transform or a ``pinocchio.SE3``.
            q_home: Home configuration of the reduced model (rad), shape (nq,), within the
                joint limits (else ``ValueError``); the simulator's IK starts there and
                regularises toward it. Default: the middle of each joint's range.
            name: A label (``repr``, error messages, plots).
            tool_radius: Radius of the spherical tool tip (m) used by the simulator; the
                controller is given ``surface.offset(tool_radius)``.

        Raises:
            ValueError: a missing file, an unknown joint or frame, a bad ``tool_offset`` or a
                ``q_home`` outside the joint limits (the message names the argument).
        """
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"path {str(path)!r} is not a URDF file")
        full = pin.buildModelFromUrdf(str(path))
        lock_ids = []
        for joint in locked_joints:
            if not full.existJointName(joint):
                raise ValueError(f"locked_joints: {joint!r} is not a joint of {path.name}")
            lock_ids.append(full.getJointId(joint))
        model = pin.buildReducedModel(full, lock_ids, pin.neutral(full)) if lock_ids else full
        if tool_parent is not None:
            if not model.existFrame(tool_parent):
                raise ValueError(f"tool_parent {tool_parent!r} is not a frame of {path.name}")
            parent = model.frames[model.getFrameId(tool_parent)]
            placement = parent.placement * _placement(tool_offset)
            model.addFrame(
                pin.Frame(tool_frame, parent.parentJoint, placement, pin.FrameType.OP_FRAME)
            )
        return cls(
            model,
            tool_frame,
            name=name,
            q_home=q_home,
            urdf_path=path,
            locked_joints=locked_joints,
            tool_radius=tool_radius,
        )

    def tool_pose(self, q: np.ndarray) -> pin.SE3:
        """World placement of the tool frame at ``q`` (allocates its own data: not for the loop)."""
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return data.oMf[self.tool_frame_id].copy()
