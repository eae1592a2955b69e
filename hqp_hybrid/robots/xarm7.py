"""UFACTORY xArm7, 7-DOF. Its URDF carries joint damping and friction: the simulator zeroes them."""

from hqp_hybrid.robots.spec import RobotSpec

SPEC = RobotSpec(
    name="xarm7",
    urdf="xarm_description/urdf/xarm7.urdf",
    tool_parent="link_eef",
    tool_offset=(0.0, 0.0, 0.10),
    tool_frame="xarm7_tool",
    q_home=(0.0, -0.2, 0.0, 0.9, 0.0, 1.1, 0.0),
)
