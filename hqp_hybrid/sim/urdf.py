"""One URDF text for the simulator and the IK: the arm exactly as the pinocchio model sees it.

:func:`prepared_urdf` rewrites ``robot.urdf_path`` so that MuJoCo and placo load exactly the arm of
``robot.model``: ``package://`` URIs resolved to absolute paths, locked joints turned into fixed
joints at zero (mimic tags dropped), and the tool frame added as a massless link with the same
placement as the pinocchio frame ``robot.tool_frame``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from hqp_hybrid.robot import Robot
from hqp_hybrid.robots import REGISTRY
from hqp_hybrid.robots.spec import example_robot_data_dir

_ERD_PREFIX = "package://example-robot-data/robots/"

#: The compiler settings MuJoCo needs to keep every URDF link as its own body (names match the
#: pinocchio frames) and to skip the Panda's ``.dae`` visual meshes it cannot decode.
MUJOCO_COMPILER = {"fusestatic": "false", "discardvisual": "true"}


def _resolve_uri(uri: str) -> str:
    """Absolute path for a mesh URI of the example-robot-data package (other URIs unchanged)."""
    robots = example_robot_data_dir()
    if uri.startswith(_ERD_PREFIX):
        return str(robots / uri[len(_ERD_PREFIX) :])
    if uri.startswith("package://"):
        candidate = robots / uri[len("package://") :]
        if candidate.exists():
            return str(candidate)
        rest = uri[len("package://") :].split("/", 1)
        if len(rest) == 2 and (robots / rest[0] / rest[1]).exists():
            return str(robots / rest[0] / rest[1])
    return uri


def tool_link_placement(robot: Robot) -> tuple[str, pin.SE3]:
    """The URDF link the tool frame is rigidly attached to, and the tool's placement in it.

    The registry's ``tool_parent`` is used when ``robot`` comes from the registry; otherwise the
    first body frame moved by the tool frame's parent joint.
    """
    model = robot.model
    tool = model.frames[robot.tool_frame_id]
    parent_name = None
    spec = REGISTRY.get(robot.name)
    if spec is not None and spec.tool_frame == robot.tool_frame:
        parent_name = spec.tool_parent
    if parent_name is None:
        for frame in model.frames:
            if (
                frame.type == pin.FrameType.BODY
                and frame.parentJoint == tool.parentJoint
                and frame.name != robot.tool_frame
            ):
                parent_name = frame.name
                break
    if parent_name is None or not model.existFrame(parent_name):
        raise ValueError(f"no link found to attach the tool frame {robot.tool_frame!r} to")
    parent = model.frames[model.getFrameId(parent_name)]
    if parent.parentJoint != tool.parentJoint:
        raise ValueError(
            f"tool frame {robot.tool_frame!r} and link {parent_name!r} move with different joints"
        )
    return parent_name, parent.placement.inverse() * tool.placement


def _fmt(values: np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in values)


def prepared_urdf(robot: Robot, *, mujoco: bool = True) -> str:
    """The URDF text of ``robot`` rewritten for the simulator (``mujoco=True``) or for placo.

    Args:
        robot: A robot built from a URDF (``robot.urdf_path`` must be set).
        mujoco: Add the ``<mujoco><compiler .../></mujoco>`` element (:data:`MUJOCO_COMPILER`).

    Raises:
        ValueError: ``robot`` has no URDF, or a locked joint is not in it.
    """
    if robot.urdf_path is None:
        raise ValueError("robot.urdf_path is None: the simulator needs the robot's URDF")
    root = ET.fromstring(Path(robot.urdf_path).read_text())
    for mesh in root.iter("mesh"):
        if "filename" in mesh.attrib:
            mesh.attrib["filename"] = _resolve_uri(mesh.attrib["filename"])
    joints = {j.attrib.get("name"): j for j in root.iter("joint")}
    locked = set(robot.locked_joints)
    for name in locked:
        if name not in joints:
            raise ValueError(f"locked joint {name!r} is not in {robot.urdf_path}")
        joints[name].attrib["type"] = "fixed"
    for joint in joints.values():
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
    links = {link.attrib.get("name") for link in root.iter("link")}
    if robot.tool_frame not in links:
        parent, placement = tool_link_placement(robot)
        ET.SubElement(root, "link", {"name": robot.tool_frame})
        joint = ET.SubElement(root, "joint", {"name": f"{robot.tool_frame}_joint", "type": "fixed"})
        ET.SubElement(joint, "parent", {"link": parent})
        ET.SubElement(joint, "child", {"link": robot.tool_frame})
        rpy = pin.rpy.matrixToRpy(placement.rotation)
        ET.SubElement(joint, "origin", {"xyz": _fmt(placement.translation), "rpy": _fmt(rpy)})
    if mujoco:
        for old in root.findall("mujoco"):
            root.remove(old)
        element = ET.Element("mujoco")
        ET.SubElement(element, "compiler", MUJOCO_COMPILER)
        root.insert(0, element)
    return ET.tostring(root, encoding="unicode")
