"""Registry of the robots behind :meth:`hqp_hybrid.Robot.load`.

Each robot is one module with a :class:`RobotSpec` named ``SPEC``. The URDFs and meshes come from
the ``example-robot-data`` package installed with hqp_hybrid, so loading never touches a network.
"""

from __future__ import annotations

from hqp_hybrid.robots.spec import RobotSpec, example_robot_data_dir

from . import panda, ur5, xarm7

REGISTRY: dict[str, RobotSpec] = {spec.name: spec for spec in (panda.SPEC, xarm7.SPEC, ur5.SPEC)}

__all__ = ["REGISTRY", "RobotSpec", "example_robot_data_dir"]
