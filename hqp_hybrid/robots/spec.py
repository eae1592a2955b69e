"""What a registry entry says about a robot: where its URDF is, which joints are locked, where
its tool is, and a home configuration."""

from __future__ import annotations

import sysconfig
from dataclasses import dataclass, field
from pathlib import Path


def example_robot_data_dir() -> Path:
    """Folder holding the ``*_description`` folders of the installed example-robot-data (v6)."""
    candidates = [
        Path(sysconfig.get_paths()[key])
        / "cmeel.prefix"
        / "share"
        / "example-robot-data"
        / "robots"
        for key in ("purelib", "platlib")
    ]
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(
        "example-robot-data is not installed in this environment (looked in "
        + ", ".join(str(c) for c in candidates)
        + "); install hqp-hybrid with its dependencies (make test does this)"
    )


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the registry.

    Attributes:
        name: Registry key, e.g. ``"panda"``.
        urdf: URDF path relative to :func:`example_robot_data_dir`.
        tool_parent: Existing URDF frame the tool is attached to.
        tool_offset: Tool tip position in ``tool_parent``'s frame (m); the tool frame has the
            parent's orientation.
        tool_frame: Name of the tool frame added to the pinocchio model.
        locked_joints: URDF joints welded at zero (e.g. the Panda fingers).
        q_home: A comfortable configuration (rad), tool pointing down, away from limits.
        tool_radius: Radius of the spherical tool tip used by the simulator (m).
    """

    name: str
    urdf: str
    tool_parent: str
    tool_offset: tuple[float, float, float]
    tool_frame: str
    q_home: tuple[float, ...]
    locked_joints: tuple[str, ...] = field(default_factory=tuple)
    tool_radius: float = 0.01

    @property
    def urdf_path(self) -> Path:
        return example_robot_data_dir() / self.urdf
