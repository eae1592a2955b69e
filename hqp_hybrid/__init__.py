"""hqp_hybrid: hybrid position/force control of manipulators as a hierarchical QP per tick."""

from hqp_hybrid.config import DEFAULT_GAINS, Gains, Target
from hqp_hybrid.controller import HybridController
from hqp_hybrid.errors import HqpHybridError, InvalidArgument, InvalidType, SolverNotFound
from hqp_hybrid.limits import ForceLimit, JointLimits, Limit, TorqueLimit, TorqueRateLimit
from hqp_hybrid.options import (
    ContactLossOptions,
    ContactOptions,
    ControllerConfig,
    IntegralOptions,
    NormalEstimateOptions,
    QPOptions,
    SafetyOptions,
    SensingOptions,
    Strict,
    Supervisor,
    Weighted,
)
from hqp_hybrid.output import Command
from hqp_hybrid.paths import (
    Circle,
    FigureEight,
    Line,
    Path2D,
    PathFollower,
    Polyline,
    Raster,
    SurfaceTrajectory,
)
from hqp_hybrid.qp import SolverSettings
from hqp_hybrid.robot import Robot
from hqp_hybrid.surfaces import Cylinder, Implicit, Plane, Sphere, Surface
from hqp_hybrid.timing import SpeedProfile, TimingOptions

__all__ = [
    "DEFAULT_GAINS",
    "Circle",
    "Command",
    "ContactLossOptions",
    "ContactOptions",
    "ControllerConfig",
    "Cylinder",
    "FigureEight",
    "ForceLimit",
    "Gains",
    "HqpHybridError",
    "HybridController",
    "Implicit",
    "IntegralOptions",
    "InvalidArgument",
    "InvalidType",
    "JointLimits",
    "Limit",
    "Line",
    "NormalEstimateOptions",
    "Path2D",
    "PathFollower",
    "Plane",
    "Polyline",
    "QPOptions",
    "Raster",
    "Robot",
    "SafetyOptions",
    "SensingOptions",
    "SolverNotFound",
    "SolverSettings",
    "SpeedProfile",
    "Sphere",
    "Strict",
    "Supervisor",
    "Surface",
    "SurfaceTrajectory",
    "Target",
    "TimingOptions",
    "TorqueLimit",
    "TorqueRateLimit",
    "Weighted",
]
