"""Paths on a surface: tangent curves, their mapping onto the surface, and a follower that
turns them into each tick's :class:`~hqp_hybrid.Target` (no simulator needed).

A :class:`Path2D` is a planar curve (u(s), v(s)) in metres with (u, v)(0) = (0, 0), s in seconds
of nominal time. :class:`SurfaceTrajectory` maps it onto a surface: through the tangent basis
(t₁, t₂) at the start point p₀, then projected onto the surface,

    x(t) = project(p₀ + u(s(t)) t₁ + v(s(t)) t₂),

with a smooth time warp s(t) that starts and ends at rest, so that it works on a sphere or a
cylinder as on a plane. Velocity and acceleration (centripetal included) are central differences
of x(t), exact to O(h²) for any surface.

:class:`PathFollower` advances along a trajectory tick by tick. By default its progress is the
clock; with ``time_scaling`` it advances by the controller's motion scale ``cmd.scale`` each tick,
so that when the torque limits cannot carry the nominal timing the path takes longer instead of
the tool leaving it. A :class:`~hqp_hybrid.timing.SpeedProfile`, planned before the path starts,
slows it before a stretch the limits cannot carry rather than once they bind. It reports the
completion time and the smallest rate.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hqp_hybrid.config import Target
from hqp_hybrid.surfaces import Surface
from hqp_hybrid.timing import SpeedProfile


def _check_positive(value: float, name: str) -> None:
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number, got {value}")


def _smoothstep(x: float) -> float:
    """3x² − 2x³ on [0, 1]: from rest to rest, peak rate 1.5."""
    return x * x * (3.0 - 2.0 * x)


class Path2D(ABC):
    """A curve in the surface's tangent coordinates, (0, 0) at s = 0."""

    @abstractmethod
    def uv(self, s: float) -> np.ndarray:
        """Tangent coordinates (m), shape (2,), at nominal time s (s)."""


@dataclass(frozen=True)
class Line(Path2D):
    """Back and forth along a line of ``length`` (m) at angle ``angle`` (rad) from t₁, peaking at
    ``speed`` (m/s) mid-stroke: u = (L/2)(1 − cos ωs) along the line, ω = 2·speed/L."""

    length: float = 0.1
    speed: float = 0.05
    angle: float = 0.0

    def __post_init__(self) -> None:
        _check_positive(self.length, "length")
        _check_positive(self.speed, "speed")

    def uv(self, s: float) -> np.ndarray:
        """Tangent coordinates (m), shape (2,), at nominal time ``s`` (s)."""
        omega = 2.0 * self.speed / self.length
        d = 0.5 * self.length * (1.0 - np.cos(omega * s))
        return d * np.array([np.cos(self.angle), np.sin(self.angle)])


@dataclass(frozen=True)
class Circle(Path2D):
    """A circle of ``radius`` (m) at ``frequency`` (Hz), starting at (0, 0), centre (radius, 0)."""

    radius: float = 0.05
    frequency: float = 0.5

    def __post_init__(self) -> None:
        _check_positive(self.radius, "radius")
        _check_positive(self.frequency, "frequency")

    def uv(self, s: float) -> np.ndarray:
        """Tangent coordinates (m), shape (2,), at nominal time ``s`` (s)."""
        theta = 2.0 * np.pi * self.frequency * s
        return self.radius * np.array([1.0 - np.cos(theta), np.sin(theta)])


@dataclass(frozen=True)
class FigureEight(Path2D):
    """A figure eight (1:2 Lissajous) of half-width ``size`` (m) at ``frequency`` (Hz):
    u = a sin ωs, v = (a/2) sin 2ωs."""

    size: float = 0.05
    frequency: float = 0.25

    def __post_init__(self) -> None:
        _check_positive(self.size, "size")
        _check_positive(self.frequency, "frequency")

    def uv(self, s: float) -> np.ndarray:
        """Tangent coordinates (m), shape (2,), at nominal time ``s`` (s)."""
        theta = 2.0 * np.pi * self.frequency * s
        return self.size * np.array([np.sin(theta), 0.5 * np.sin(2.0 * theta)])


@dataclass(frozen=True)
class Raster(Path2D):
    """A smooth raster (sine sweep): strokes of ``width`` (m) along t₁ peaking at ``speed``
    (m/s), advancing ``pitch`` (m) along t₂ per stroke: u = (W/2)(1 − cos ωs), v = p ωs / π,
    ω = 2·speed/W (C∞: no corner asks an infinite acceleration)."""

    width: float = 0.1
    pitch: float = 0.01
    speed: float = 0.05

    def __post_init__(self) -> None:
        _check_positive(self.width, "width")
        _check_positive(self.pitch, "pitch")
        _check_positive(self.speed, "speed")

    def uv(self, s: float) -> np.ndarray:
        omega = 2.0 * self.speed / self.width
        return np.array(
            [0.5 * self.width * (1.0 - np.cos(omega * s)), self.pitch * omega * s / np.pi]
        )


class Polyline(Path2D):
    """Straight segments through ``points`` (m, tangent coordinates, shape (k, 2), k ≥ 2, the
    first at (0, 0)), each crossed from rest to rest (a smoothstep in arc length peaking at
    1.5× ``speed``): the tool stops at every corner instead of turning it at speed, so no corner
    asks an infinite acceleration (or, on a real surface, a force spike).

    Args:
        points: The vertices (m); the path is held at the last one.
        speed: Mean speed along each segment (m/s).
    """

    def __init__(self, points: np.ndarray, speed: float = 0.05) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (k, 2) with k >= 2, got {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError("points must be finite")
        if not np.allclose(pts[0], 0.0):
            raise ValueError(f"points must start at (0, 0) (the start point), got {pts[0]}")
        _check_positive(speed, "speed")
        lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if (lengths <= 0).any():
            raise ValueError("points must not repeat: a segment of zero length")
        self.points = pts
        self.speed = float(speed)
        self._ends = np.concatenate(([0.0], np.cumsum(lengths / self.speed)))

    @property
    def duration(self) -> float:
        """Nominal time to the last vertex (s)."""
        return float(self._ends[-1])

    def uv(self, s: float) -> np.ndarray:
        i = int(np.clip(np.searchsorted(self._ends, s, side="right") - 1, 0, len(self._ends) - 2))
        t0, t1 = self._ends[i], self._ends[i + 1]
        x = _smoothstep(float(np.clip((s - t0) / (t1 - t0), 0.0, 1.0)))
        return self.points[i] + x * (self.points[i + 1] - self.points[i])

    def __repr__(self) -> str:
        return f"Polyline({len(self.points)} points, speed={self.speed})"


def time_warp(t: float, duration: float, ramp: float) -> float:
    """Nominal time s(t) whose rate ṡ rises 0 → 1 over ``ramp`` s (smoothstep), stays 1, and
    falls back to 0 over the last ``ramp`` s of ``duration``; s is held outside [0, duration]."""
    ramp = min(ramp, 0.5 * duration)
    if ramp <= 0:
        return float(np.clip(t, 0.0, duration))

    def rise(tau: float) -> float:  # ∫₀^τ (3x² − 2x³) dx in units of ramp, τ ∈ [0, 1]
        return ramp * (tau**3 - 0.5 * tau**4)

    if t <= 0:
        return 0.0
    total = duration - ramp  # s(duration) = ramp/2 + (duration - 2 ramp) + ramp/2
    if t >= duration:
        return total
    if t < ramp:
        return rise(t / ramp)
    if t > duration - ramp:
        return total - rise((duration - t) / ramp)
    return 0.5 * ramp + (t - ramp)


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b (the cross product and the
    dot product in plain floats: this runs several times per tick)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    axis = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)
    s = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    c = a0 * b0 + a1 * b1 + a2 * b2
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        helper = np.array([1.0, 0.0, 0.0]) if abs(a0) < 0.9 else np.array([0.0, 1.0, 0.0])
        perp = np.cross(a, helper)
        return pin.exp3(np.pi * perp / np.linalg.norm(perp))
    return pin.exp3(np.array(axis) * (math.atan2(s, c) / s))


def tool_down_rotation(surface: Surface, point: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The rotation closest to ``reference`` whose z axis is −ν(point) (tool pointing into the
    surface)."""
    nu = surface.normal(point)
    return _min_rotation(reference[:, 2], -nu) @ reference


@dataclass
class TrajectorySample:
    """A trajectory point: position (m), velocity (m/s), acceleration (m/s²); rotation and
    angular velocity (rad/s) for pose tasks."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rotation: np.ndarray
    angular_velocity: np.ndarray


class SurfaceTrajectory:
    """A :class:`Path2D` mapped onto ``surface`` from ``start`` (see the module docstring).

    Args:
        surface: The surface the point moves on (for the controller: the tool-centre surface).
        path: The tangent path.
        start: Start point (m, world frame) on the surface (within 1 mm: it is projected).
        duration: Duration (s), ramps included.
        ramp: Duration of the smooth start and stop (s).
        rotation0: Tool rotation at the start (z = −ν); carried along by the minimal rotation
            that follows the normal.
        h: Step of the central differences (s).
    """

    def __init__(
        self,
        surface: Surface,
        path: Path2D,
        start: np.ndarray,
        duration: float,
        *,
        ramp: float = 0.5,
        rotation0: np.ndarray | None = None,
        h: float = 1e-3,
    ) -> None:
        _check_positive(duration, "duration")
        if not isinstance(path, Path2D):
            raise TypeError(f"path must be a Path2D, got {type(path).__name__}")
        start = np.asarray(start, dtype=float)
        if start.shape != (3,) or not np.isfinite(start).all():
            raise ValueError(f"start must be a finite point of shape (3,), got {start}")
        on_surface = surface.project(start)
        if np.linalg.norm(on_surface - start) > 1e-3:
            raise ValueError(
                f"start {start} does not lie on the surface (it is "
                f"{np.linalg.norm(on_surface - start):.4f} m away)"
            )
        self.surface = surface
        self.path = path
        self.start = on_surface
        self.basis = surface.tangent_basis(self.start)
        self.nu0 = surface.normal(self.start)
        self.duration = float(duration)
        self.ramp = float(ramp)
        self.h = float(h)
        self.rotation0 = (
            tool_down_rotation(surface, self.start, np.eye(3)) if rotation0 is None else rotation0
        )

    def position(self, t: float) -> np.ndarray:
        """The point x(t) on the surface (m, world frame), shape (3,), at time ``t`` (s) from the
        start of the path: the tangent path at the warped time s(t), projected onto the surface.
        Held at the start before t = 0 and at the end after ``duration``."""
        s = time_warp(t, self.duration, self.ramp)
        return self.surface.project(self.start + self.basis @ self.path.uv(s))

    def rotation(self, x: np.ndarray) -> np.ndarray:
        """The tool rotation (3×3, world frame) at the surface point ``x`` (m): ``rotation0``
        turned by the smallest rotation that takes the start normal ν₀ onto ν(x), so the tool's
        z axis stays along −ν."""
        return _min_rotation(-self.nu0, -self.surface.normal(x)) @ self.rotation0

    def sample(self, t: float) -> TrajectorySample:
        """Position (m), velocity (m/s), acceleration (m/s², centripetal part included),
        rotation and angular velocity (rad/s) at time ``t`` (s), world frame. Derivatives are
        central differences of :meth:`position` and :meth:`rotation` with step ``h``."""
        h = self.h
        xm, x0, xp = self.position(t - h), self.position(t), self.position(t + h)
        velocity = (xp - xm) / (2 * h)
        acceleration = (xp - 2 * x0 + xm) / (h * h)
        rm, rp = self.rotation(xm), self.rotation(xp)
        omega = pin.log3(rp @ rm.T) / (2 * h)
        return TrajectorySample(x0, velocity, acceleration, self.rotation(x0), omega)


class PathFollower:
    """Each tick's :class:`~hqp_hybrid.Target` along a :class:`SurfaceTrajectory`.

    ``progress`` σ is the trajectory's own time (s). Without time scaling it advances with the
    clock; with it, by ``scale · dt`` per tick, ``scale`` the controller's ``cmd.scale`` of the
    previous tick r. The controller's QP slows the motion reference by its scale s itself
    (a_d + s (a_p − a_d): the desired velocity and acceleration are multiplied by s), so the
    target carries the velocity at the nominal rate, x'(σ), and the acceleration once scaled,
    r x''(σ): the commanded motion is then ẋ → s x'(σ) = σ̇ x'(σ) and ẍ → s r x''(σ) ≈ σ̇² x''
    (the σ̈ x' term is left to the feedback). Slowed twice (velocity r x' and acceleration
    r² x'' in the target as well), the tool lagged the slowed target by about
    K_d r (1 − s) |x'| / (s K_p): 10 mm at s = 0.3 on the Panda's 1.5 Hz circle. A controller
    that does not scale (the closed form, ``cmd.scale`` = 1) sees the nominal timing.

    With a planned :class:`~hqp_hybrid.timing.SpeedProfile` the progress rate is r(σ)·s instead
    of s: the path slows before a stretch the limits cannot carry at the nominal timing, not
    after the tool has left it. The target then carries the velocity r x'(σ) and the
    acceleration s_prev r (r x''(σ) + r'(σ) x'(σ)), the derivative of r x' along σ̇ = r s once
    the controller's own s multiplies it.

    Args:
        trajectory: The path on the surface.
        force: Desired normal force f_d (N).
        pose: Give the rotation and angular velocity too (pose task).
        time_scaling: Advance by the motion scale (see above); off by default, for callers who
            want the target to follow the clock.
        profile: A speed profile planned for ``trajectory`` (needs ``time_scaling``); None
            advances by the motion scale alone.

    Raises:
        ValueError: ``force`` is negative or not finite; ``profile`` without ``time_scaling``,
            or planned for a trajectory of another duration.
    """

    def __init__(
        self,
        trajectory: SurfaceTrajectory,
        force: float,
        *,
        pose: bool = True,
        time_scaling: bool = False,
        profile: SpeedProfile | None = None,
    ) -> None:
        if not (np.isfinite(force) and force >= 0):
            raise ValueError(f"force must be finite and >= 0 (N), got {force}")
        if profile is not None:
            if not time_scaling:
                raise ValueError("profile: a planned speed profile needs time_scaling=True")
            if abs(profile.nominal_duration - trajectory.duration) > 1e-9:
                raise ValueError(
                    f"profile: planned for a path of {profile.nominal_duration} s, the "
                    f"trajectory lasts {trajectory.duration} s"
                )
        self.trajectory = trajectory
        self.force = float(force)
        self.pose = bool(pose)
        self.time_scaling = bool(time_scaling)
        self.progress = 0.0
        self.elapsed = 0.0
        self.profile = profile
        self.min_scale = 1.0
        self._rate = 1.0  # the last tick's motion scale
        self._progress_rate = 1.0

    @property
    def rate(self) -> float:
        """The progress rate σ̇ of the last tick (1 without time scaling)."""
        return self._progress_rate

    @property
    def starved(self) -> bool:
        """The planned profile found no feasible rate at the current progress (the static torque
        alone reaches a limit there): the limits will bind whatever the timing, and the path
        passes at the rate the profile's reserve allows. False without a profile."""
        return self.profile is not None and self.profile.starved_at(self.progress)

    @property
    def done(self) -> bool:
        """The path has reached its end."""
        return self.progress >= self.trajectory.duration

    def target(self) -> Target:
        """The target of this tick."""
        sample = self.trajectory.sample(self.progress)
        velocity, acceleration = sample.velocity, self._rate * sample.acceleration
        if self.profile is not None:
            r = self.profile.rate_at(self.progress)
            slope = self.profile.slope_at(self.progress)
            velocity = r * sample.velocity
            acceleration = self._rate * r * (r * sample.acceleration + slope * sample.velocity)
        return Target(
            position=sample.position,
            velocity=velocity,  # the controller's scale s slows it (see above)
            acceleration=acceleration,
            rotation=sample.rotation if self.pose else None,
            angular_velocity=sample.angular_velocity if self.pose else None,
            force=self.force,
        )

    def advance(self, dt: float, scale: float = 1.0) -> None:
        """After a tick of ``dt`` s whose command had motion scale ``scale`` (``cmd.scale``).

        Raises:
            ValueError: ``dt`` is not positive, or ``scale`` is not a number in [0, 1].
        """
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive time (s), got {dt}")
        if not (np.isfinite(scale) and 0.0 <= scale <= 1.0 + 1e-12):
            raise ValueError(f"scale must lie in [0, 1], got {scale}")
        rate = min(float(scale), 1.0) if self.time_scaling else 1.0
        self._rate = rate
        if self.profile is not None:
            rate *= self.profile.rate_at(self.progress)
        self._progress_rate = rate
        self.min_scale = min(self.min_scale, rate)
        self.progress += rate * dt
        self.elapsed += dt
