"""Robot model: a pinocchio model of a fixed-base arm with one tool frame and its limits."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from hqp_hybrid.robots import REGISTRY, RobotSpec


class Robot:
    """A fixed-base manipulator with a tool frame.

    Attributes:
        model: The pinocchio model (locked joints removed).
        tool_frame: Name of the tool frame; Jacobians are taken there, ``LOCAL_WORLD_ALIGNED``.
        tool_frame_id: Its pinocchio frame index.
        effort_limit: Symmetric joint torque limits from the URDF (N·m), shape (nv,).
        position_lower, position_upper: Joint position limits (rad), shape (nq,).
        velocity_limit: Joint velocity limits (rad/s), shape (nv,).
        q_home: A home configuration (rad), shape (nq,).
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
        if q_home is None:
            self.q_home = pin.neutral(model)
        else:
            self.q_home = np.asarray(q_home, dtype=float)
            if self.q_home.shape != (model.nq,):
                raise ValueError(f"q_home must have shape ({model.nq},), got {self.q_home.shape}")
        self.urdf_path = urdf_path
        self.locked_joints = tuple(locked_joints)
        self.tool_radius = float(tool_radius)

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
    def load(cls, name: str) -> Robot:
        """Load a robot of the registry (``robots/``): ``"panda"``, ``"xarm7"``, ``"ur5"``."""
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
        tool_offset: Sequence[float] = (0.0, 0.0, 0.0),
        q_home: Sequence[float] | None = None,
        name: str = "custom",
        tool_radius: float = 0.01,
    ) -> Robot:
        """Build a robot from a URDF file.

        Args:
            path: URDF file (meshes are not needed: only kinematics and inertias are read).
            tool_frame: Frame at the tool tip. With ``tool_parent`` it is created, otherwise it
                must exist in the URDF.
            locked_joints: Joints welded at zero (removed with ``pin.buildReducedModel``).
            tool_parent: Existing frame to attach a new ``tool_frame`` to.
            tool_offset: Position of the new tool frame in ``tool_parent`` (m).
            q_home: Home configuration of the reduced model (rad).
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
            offset = np.asarray(tool_offset, dtype=float)
            if offset.shape != (3,) or not np.all(np.isfinite(offset)):
                raise ValueError(f"tool_offset must be 3 finite numbers, got {tool_offset!r}")
            parent = model.frames[model.getFrameId(tool_parent)]
            placement = parent.placement * pin.SE3(np.eye(3), offset)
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
