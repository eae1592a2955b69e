"""hqp_hybrid: hybrid position/force control of manipulators as a hierarchical QP per tick."""

from hqp_hybrid.config import Gains, Supervisor, Target
from hqp_hybrid.controller import HybridController
from hqp_hybrid.output import Command
from hqp_hybrid.robot import Robot
from hqp_hybrid.surfaces import Cylinder, Implicit, Plane, Sphere, Surface

__all__ = [
    "Command",
    "Cylinder",
    "Gains",
    "HybridController",
    "Implicit",
    "Plane",
    "Robot",
    "Sphere",
    "Supervisor",
    "Surface",
    "Target",
]
