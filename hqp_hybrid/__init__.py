"""hqp_hybrid: hybrid position/force control of manipulators as a hierarchical QP per tick."""

from hqp_hybrid.robot import Robot

__all__ = ["Robot"]
