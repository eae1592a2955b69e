"""Scenario runs: a robot wipes a surface under a hybrid controller, every tick logged.

Phases of a run (target handed to the controller each 1 ms tick):

1. ``settle``: hold the IK start pose, ``approach_height`` above the start point (free space).
2. ``approach``: the target moves along −ν at ``approach_speed`` until it is ``guard_distance``
   above the surface, then creeps at ``touchdown_speed`` down to ``approach_depth`` *into* the
   surface, asking ``touchdown_force``; the controller's own hysteresis detects the touchdown
   (f_n > contact_threshold). The phase ends on the first tick it reports ``contact``. The
   impact peak grows with the speed at touchdown (≈ v √(k m) on a contact of stiffness k and an
   effective mass m), hence the slow last millimetres.
3. ``ramp``: the desired force goes from ``touchdown_force`` to ``force`` in ``force_ramp`` s.
4. ``slide``: the tangent path, mapped onto the tool-centre surface, with velocity and
   acceleration feed-forward (and rotation, angular velocity for ``task="pose"``).
5. ``lift``: the desired force ramps down to 0 in ``force_ramp`` s.
6. ``retreat``: the target rises along ν to ``approach_height`` and holds.

The controller is any object with ``step(q, v, wrench, target) -> cmd`` (``cmd.tau``,
``cmd.mode``, ``cmd.active``, ``cmd.degraded``, ``cmd.fault``): by default a
``HybridController`` built from ``Scenario.controller`` (``controller_factory`` to change it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hqp_hybrid.errors import InvalidType
from hqp_hybrid.options import ControllerConfig
from hqp_hybrid.robot import Robot
from hqp_hybrid.sim.log import PHASES, Metrics, RunLog
from hqp_hybrid.sim.paths import Circle, Path2D
from hqp_hybrid.sim.scene import ContactSettings, HeightField
from hqp_hybrid.surfaces import Cylinder, Implicit, Plane, Sphere, Surface
from hqp_hybrid.timing import TimingOptions

__all__ = [
    "PHASES",
    "ControllerFactory",
    "Metrics",
    "RunLog",
    "Scenario",
    "default_controller",
    "default_start",
]


def _default_surface() -> Surface:
    return Plane(point=(0.5, 0.0, 0.1), normal=(0.0, 0.0, 1.0))


@dataclass
class Scenario:
    """Everything that defines a run (SI units).

    Attributes:
        robot: Registry name (``"panda"``, ``"xarm7"``, ``"ur5"``) or a :class:`hqp_hybrid.Robot`.
        surface: The real surface (φ = 0 where the tool's rim touches); the controller gets
            ``surface.offset(robot.tool_radius)``.
        start: Where the path starts on the surface (default: a point of ``surface``, see
            :func:`default_start`).
        path: Tangent path in surface coordinates (default a 5 cm circle at 0.5 Hz).
        duration: Sliding time (s), including ``path_ramp`` at both ends.
        path_ramp: Smooth start and stop of the path (s).
        force: Desired contact force f_d while sliding (N).
        friction: Tool-surface μ.
        contact: Full contact settings (then ``friction`` is ignored). MuJoCo's ``solref`` is
            mass-normalised: the same settings give a stiffer contact (N/m) on an arm with a
            larger effective mass at the tool (UR5 ≈ 3× the Panda at the default start).
        controller: The controller's options (:class:`~hqp_hybrid.ControllerConfig`; default:
            law D, pose task, the law's measured gains, the robot's torque limits);
            ``controller.torque_limits`` also sets the simulator's violation count. Change one
            option with :meth:`configure`.
        q_posture: The controller's posture: ``"initial"`` (default) the IK start configuration,
            an array, or None for the controller's own default.
        posture_offset: Added to the posture target (rad, shape (nv,)), e.g. to move the elbow
            in the null space; None for no offset.
        approach_height, approach_speed, approach_depth: Guarded approach (m, m/s, m).
        guard_distance, touchdown_speed: The last ``guard_distance`` (m) above the surface are
            crossed at ``touchdown_speed`` (m/s, default 4 mm/s: the impact peak grows with the
            speed at touchdown); ``touchdown_speed=None`` keeps ``approach_speed`` all the way.
        touchdown_force: Desired force during the approach (N, default 2), where the ramp
            starts; None for the contact threshold.
        force_ramp: Duration of the force ramps up and down (s).
        settle_time: Free-space hold before the approach (s).
        retreat_time: Duration of the retreat phase (s).
        touchdown_timeout: Extra approach time (s) after the target reaches its depth.
        noise_std, bias, cutoff_hz, seed: Force-sensor model (see :class:`Simulator`).
        remove_surface_at: Time after the slide starts (s) at which the surface is removed
            (contact-loss tests); None keeps it.
        plane_half_size: Half size of a plane's table top (m), None for an infinite plane.
        time_scaling: The path advances by the controller's motion scale each tick (its
            progress rate is ``cmd.scale``): when the limits cannot carry the nominal timing, the
            path takes longer instead of the tool leaving it.
        timing: With ``time_scaling``, the path's rate is also planned before it starts
            (:class:`~hqp_hybrid.timing.SpeedProfile`, from the controller's torque limits and
            the initial configuration), so that it slows before a stretch the limits cannot
            carry; None leaves the motion scale alone to slow it.
        heightfield: How an :class:`~hqp_hybrid.Implicit` graph surface z = h(x, y) becomes a
            MuJoCo height field (:class:`~hqp_hybrid.sim.scene.HeightField`: grid, tool contact);
            None for the simulator's default grid around the surface's point.
        disturbances: Differences between the world and the controller's model
            (:mod:`hqp_hybrid.sim.disturbances`: sensor noise, bias, spikes, drop-outs, masses,
            a tilted or moving table), applied in order.
    """

    robot: str | Robot = "panda"
    surface: Surface = field(default_factory=_default_surface)
    start: tuple[float, float, float] | None = None
    path: Path2D = field(default_factory=Circle)
    duration: float = 4.0
    path_ramp: float = 0.5
    force: float = 10.0
    friction: float = 0.2
    contact: ContactSettings | None = None
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    q_posture: np.ndarray | str | None = "initial"
    posture_offset: np.ndarray | None = None
    approach_height: float = 0.02
    approach_speed: float = 0.02
    approach_depth: float = 0.005
    guard_distance: float = 0.003
    touchdown_speed: float | None = 0.004
    touchdown_force: float | None = 2.0
    force_ramp: float = 0.2
    settle_time: float = 0.3
    retreat_time: float = 1.0
    touchdown_timeout: float = 1.0
    noise_std: float = 0.0
    bias: tuple[float, ...] | None = None
    cutoff_hz: float | None = None
    seed: int = 0
    remove_surface_at: float | None = None
    plane_half_size: float | None = 0.25
    heightfield: HeightField | None = None
    time_scaling: bool = False
    timing: TimingOptions | None = field(default_factory=TimingOptions)
    disturbances: tuple[Any, ...] = ()

    def __post_init__(self) -> None:
        if self.timing is not None and not isinstance(self.timing, TimingOptions):
            raise InvalidType(
                f"timing must be TimingOptions or None, got {type(self.timing).__name__}"
            )
        for name in ("duration", "approach_height", "approach_speed", "force_ramp"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value}")
        if self.touchdown_speed is not None and (
            not np.isfinite(self.touchdown_speed) or self.touchdown_speed <= 0
        ):
            raise ValueError(
                f"touchdown_speed must be a positive number or None, got {self.touchdown_speed}"
            )
        for name in (
            "force",
            "friction",
            "approach_depth",
            "guard_distance",
            "settle_time",
            "retreat_time",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a number >= 0, got {value}")
        if not isinstance(self.controller, ControllerConfig):
            raise InvalidType(
                f"controller must be an hh.ControllerConfig, got {type(self.controller).__name__}"
            )

    def configure(self, **options: Any) -> Scenario:
        """A copy with the controller options ``options`` changed, e.g. ``configure(law="K")``
        (the fields of :class:`~hqp_hybrid.ControllerConfig`)."""
        return replace(self, controller=replace(self.controller, **options))

    @property
    def touchdown_target(self) -> float:
        """The desired force during the approach (N): ``touchdown_force``, or the controller's
        contact threshold when it is None."""
        if self.touchdown_force is not None:
            return self.touchdown_force
        return self.controller.resolved_contact().threshold

    @property
    def pose(self) -> bool:
        """The controller's task is the 6-D pose."""
        return self.controller.task == "pose"

    def approach_profile(self) -> tuple[float, float, float]:
        """(t₁, t₂, h₁): the approach target leaves ``approach_height`` at ``approach_speed``,
        reaches the guard height h₁ at t₁ and creeps at ``touchdown_speed`` to ``−approach_depth``
        at t₂ (s from the start of the phase)."""
        slow = self.approach_speed if self.touchdown_speed is None else self.touchdown_speed
        h1 = min(self.approach_height, self.guard_distance)
        t1 = (self.approach_height - h1) / self.approach_speed
        return t1, t1 + (h1 + self.approach_depth) / slow, h1

    def approach_height_at(self, tau: float) -> tuple[float, float]:
        """Height of the approach target above the surface (m) and its speed towards it (m/s),
        ``tau`` s into the approach."""
        t1, t2, h1 = self.approach_profile()
        if tau < t1:
            return self.approach_height - self.approach_speed * tau, self.approach_speed
        if tau < t2:
            slow = self.approach_speed if self.touchdown_speed is None else self.touchdown_speed
            return h1 - slow * (tau - t1), slow
        return -self.approach_depth, 0.0

    def load_robot(self) -> Robot:
        return self.robot if isinstance(self.robot, Robot) else Robot.load(self.robot)


def default_start(surface: Surface) -> np.ndarray:
    """A natural start point: a plane's ``point``, a sphere's top, a cylinder's upper line, an
    implicit surface's own ``point``."""
    up = np.array([0.0, 0.0, 1.0])
    if isinstance(surface, Plane):
        return surface.point.copy()
    if isinstance(surface, Sphere):
        return surface.center + surface.radius * up
    if isinstance(surface, Cylinder):
        radial = up - (surface.axis @ up) * surface.axis
        if np.linalg.norm(radial) < 1e-9:
            radial = np.cross(surface.axis, [1.0, 0.0, 0.0])
        return surface.point + surface.radius * radial / np.linalg.norm(radial)
    if isinstance(surface, Implicit):
        return surface.point.copy()
    raise ValueError(f"give Scenario.start for a {type(surface).__name__} surface")


ControllerFactory = Callable[[Robot, Surface, Scenario], Any]


def default_controller(robot: Robot, surface: Surface, scenario: Scenario) -> Any:
    """``hh.HybridController`` built from ``scenario.controller`` for the tool-centre
    ``surface``, with the scenario's posture."""
    from hqp_hybrid.controller import HybridController

    return HybridController.from_config(
        robot, surface, scenario.controller, q_posture=scenario.q_posture
    )
