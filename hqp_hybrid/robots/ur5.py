"""Universal Robots UR5, 6-DOF: the non-redundant case (no null space for a pose task)."""

from hqp_hybrid.robots.spec import RobotSpec

SPEC = RobotSpec(
    name="ur5",
    urdf="ur_description/urdf/ur5_robot.urdf",
    tool_parent="tool0",
    tool_offset=(0.0, 0.0, 0.10),
    tool_frame="ur5_tool",
    q_home=(0.0, -1.9, 1.9, -1.57, -1.57, 0.0),
)
