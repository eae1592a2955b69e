"""Franka Emika Panda, 7-DOF, fingers locked, tool tip 0.15 m along the hand's z axis."""

from hqp_hybrid.robots.spec import RobotSpec

SPEC = RobotSpec(
    name="panda",
    urdf="panda_description/urdf/panda.urdf",
    tool_parent="panda_hand",
    tool_offset=(0.0, 0.0, 0.15),
    tool_frame="panda_tool",
    q_home=(0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785),
    locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
)
