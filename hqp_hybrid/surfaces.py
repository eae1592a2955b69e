"""Contact surfaces given by an implicit function φ(x).

φ(x) = 0 on the surface and φ(x) > 0 in free space; ν(x) = ∇φ/‖∇φ‖ is the outward unit normal
(docs/design.md#conventions-and-signs). Plane, Sphere and Cylinder are exact signed distances
(m); :class:`Implicit` wraps any user φ and ∇φ.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence

import numpy as np

_EPS = 1e-12


def _vector3(value: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _unit(value: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    arr = _vector3(value, name)
    norm = np.linalg.norm(arr)
    if norm < _EPS:
        raise ValueError(f"{name} must be non-zero, got {arr}")
    return arr / norm


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


class Surface(ABC):
    """An implicit surface: φ(x) (m for the built-in ones) and ∇φ(x)."""

    @abstractmethod
    def phi(self, x: np.ndarray) -> float:
        """Signed value φ(x): 0 on the surface, > 0 in free space."""

    @abstractmethod
    def gradient(self, x: np.ndarray) -> np.ndarray:
        """∇φ(x), shape (3,)."""

    def normal(self, x: np.ndarray) -> np.ndarray:
        """Outward unit normal ν(x) = ∇φ/‖∇φ‖, shape (3,).

        Raises:
            ValueError: where ∇φ vanishes or is not finite (ν undefined).
        """
        grad = self.gradient(x)
        norm = float(np.linalg.norm(grad))
        if not np.isfinite(norm) or norm < _EPS:
            raise ValueError(f"the surface normal is undefined at x = {np.asarray(x)}")
        return grad / norm

    def project(self, x: np.ndarray, iterations: int = 20) -> np.ndarray:
        """A point of the surface near ``x`` (Newton steps along ∇φ; exact for built-ins)."""
        p = np.array(x, dtype=float)
        for _ in range(iterations):
            value = self.phi(p)
            if abs(value) < 1e-12:
                break
            grad = self.gradient(p)
            p = p - value * grad / float(grad @ grad)
        return p

    def tangent_basis(self, x: np.ndarray) -> np.ndarray:
        """Two orthonormal tangent vectors at ``x`` as columns, shape (3, 2), ``t1 × t2 = ν``."""
        nu = self.normal(x)
        helper = np.array([1.0, 0.0, 0.0]) if abs(nu[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        t1 = np.cross(helper, nu)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(nu, t1)
        return np.column_stack((t1, t2))

    @abstractmethod
    def offset(self, distance: float) -> Surface:
        """The surface moved by ``distance`` (m) along its outward normal (e.g. a tool radius)."""


class Plane(Surface):
    """Plane through ``point`` with outward ``normal``: φ(x) = ν·(x − p).

    Its arrays ``point`` (m) and ``unit_normal`` are read-only: a plane does not move (use
    :meth:`offset`, or a new plane, for one that does)."""

    def __init__(self, point: Sequence[float], normal: Sequence[float]) -> None:
        self.point = _vector3(point, "point")
        self.unit_normal = _unit(normal, "normal")
        for arr in (self.point, self.unit_normal):  # fixed: a controller reads ν once
            arr.setflags(write=False)

    def phi(self, x: np.ndarray) -> float:
        # ν·x − ν·p in plain floats for a point (three products: numpy's per-call cost would
        # be most of it); the same expression through numpy for anything else
        if type(x) is np.ndarray and x.shape == (3,):
            (nx, ny, nz), (px, py, pz) = self.unit_normal.tolist(), self.point.tolist()
            x0, x1, x2 = x.tolist()
            return nx * (x0 - px) + ny * (x1 - py) + nz * (x2 - pz)
        return float(self.unit_normal @ (np.asarray(x, dtype=float) - self.point))

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self.unit_normal.copy()

    def normal(self, x: np.ndarray) -> np.ndarray:
        return self.unit_normal.copy()

    def tangent_basis(self, x: np.ndarray) -> np.ndarray:
        nu = self.unit_normal
        if abs(nu[2]) > 0.9:  # a table: tangents along world x and y when possible
            t1 = np.array([1.0, 0.0, 0.0]) - nu[0] * nu
            t1 /= np.linalg.norm(t1)
            return np.column_stack((t1, np.cross(nu, t1)))
        return super().tangent_basis(x)

    def offset(self, distance: float) -> Plane:
        return Plane(self.point + float(distance) * self.unit_normal, self.unit_normal)

    def __repr__(self) -> str:
        return f"Plane(point={self.point.tolist()}, normal={self.unit_normal.tolist()})"


class Sphere(Surface):
    """Sphere of ``radius`` (m) around ``center``, free space outside: φ(x) = ‖x − c‖ − r."""

    def __init__(self, center: Sequence[float], radius: float) -> None:
        self.center = _vector3(center, "center")
        self.radius = _positive(radius, "radius")

    def phi(self, x: np.ndarray) -> float:
        return float(np.linalg.norm(np.asarray(x, dtype=float) - self.center) - self.radius)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        d = np.asarray(x, dtype=float) - self.center
        n = float(np.linalg.norm(d))
        if n < _EPS:
            return np.zeros(3)
        return d / n

    def offset(self, distance: float) -> Sphere:
        return Sphere(self.center, self.radius + float(distance))

    def __repr__(self) -> str:
        return f"Sphere(center={self.center.tolist()}, radius={self.radius})"


class Cylinder(Surface):
    """Infinite cylinder of ``radius`` (m) around the line (``point``, ``axis``), free space
    outside: φ(x) = ‖(I − a aᵀ)(x − p)‖ − r."""

    def __init__(self, point: Sequence[float], axis: Sequence[float], radius: float) -> None:
        self.point = _vector3(point, "point")
        self.axis = _unit(axis, "axis")
        self.radius = _positive(radius, "radius")

    def _radial(self, x: np.ndarray) -> np.ndarray:
        d = np.asarray(x, dtype=float) - self.point
        return d - (self.axis @ d) * self.axis

    def phi(self, x: np.ndarray) -> float:
        return float(np.linalg.norm(self._radial(x)) - self.radius)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        r = self._radial(x)
        n = float(np.linalg.norm(r))
        if n < _EPS:
            return np.zeros(3)
        return r / n

    def offset(self, distance: float) -> Cylinder:
        return Cylinder(self.point, self.axis, self.radius + float(distance))

    def __repr__(self) -> str:
        return (
            f"Cylinder(point={self.point.tolist()}, axis={self.axis.tolist()}, "
            f"radius={self.radius})"
        )


def _name(f: Callable) -> str:
    return getattr(f, "__qualname__", None) or repr(f)


class Implicit(Surface):
    """A user surface from callables ``phi(x) -> float`` and ``grad_phi(x) -> (3,)`` (x in m,
    world frame; φ > 0 in free space, φ need not be a distance).

    Both functions are checked at construction on a probe point: φ must be a finite number,
    ``grad_phi`` a finite, non-zero array of shape (3,) that matches central differences of φ
    (a wrong sign or factor is caught there, not as a ``"singular"`` fault on every tick).

    Args:
        phi: φ(x), 0 on the surface, > 0 in free space.
        grad_phi: ∇φ(x), shape (3,).
        point: A point on or near the surface (m) where the functions are checked; it becomes
            :attr:`point`, projected onto the surface. Default: the origin projected onto the
            surface (give one if ∇φ vanishes at the origin or the projection fails).

    Attributes:
        point: A point of the surface (φ = 0 to 1e-9): the centre of the simulator's height
            field and a natural start point.

    Raises:
        ValueError: a callable is missing, or φ / ``grad_phi`` fails the check (the message
            names the function and the probe point).
    """

    def __init__(
        self,
        phi: Callable[[np.ndarray], float],
        grad_phi: Callable[[np.ndarray], np.ndarray],
        point: Sequence[float] | None = None,
    ) -> None:
        if not callable(phi):
            raise ValueError("phi must be a callable of a point x, shape (3,)")
        if not callable(grad_phi):
            raise ValueError("grad_phi must be a callable of a point x, shape (3,)")
        self._phi = phi
        self._grad = grad_phi
        self._foot: _Offset | None = None
        probe = np.zeros(3) if point is None else _vector3(point, "point")
        self._check(probe, default=point is None)
        foot = self.project(probe)
        if not np.all(np.isfinite(foot)) or abs(self.phi(foot)) > 1e-9:
            where = "the origin" if point is None else f"point = {probe.tolist()}"
            raise ValueError(
                f"no point of the surface was found from {where} (Newton steps along grad_phi); "
                "give point= a point near the surface"
            )
        self.point = foot

    def _check(self, x: np.ndarray, default: bool) -> None:
        """φ and ∇φ at the probe ``x``: finite, shape (3,), non-zero, matching central
        differences of φ (step 1e-6 m, tolerance 1e-3 relative). ``default``: x is the
        default probe (the origin), which the messages then say."""
        hint = " (the default probe, the origin: give point= a point near the surface)"
        hint = hint if default else ""
        raw = self._phi(x.copy())
        if np.ndim(raw) != 0:
            raise ValueError(f"phi must return a number, got shape {np.shape(raw)} at x = {x}")
        value = float(raw)
        if not np.isfinite(value):
            raise ValueError(f"phi returned {value} at the probe point x = {x.tolist()}{hint}")
        grad = np.asarray(self._grad(x.copy()), dtype=float)
        if grad.shape != (3,):
            raise ValueError(
                f"grad_phi must return shape (3,), got {grad.shape} at the probe point "
                f"x = {x.tolist()}"
            )
        if not np.all(np.isfinite(grad)):
            raise ValueError(
                f"grad_phi returned {grad.tolist()} at the probe point x = {x.tolist()}{hint}"
            )
        norm = float(np.linalg.norm(grad))
        if norm < _EPS:
            raise ValueError(
                f"grad_phi is zero at the probe point x = {x.tolist()} (no normal there); if the "
                "surface is singular there, give point= a point near the surface"
            )
        h = 1e-6
        numeric = np.array(
            [float(self._phi(x + h * e)) - float(self._phi(x - h * e)) for e in np.eye(3)]
        ) / (2 * h)
        if np.linalg.norm(grad - numeric) > 1e-3 * max(norm, float(np.linalg.norm(numeric))):
            raise ValueError(
                f"grad_phi does not match the derivative of phi at the probe point "
                f"x = {x.tolist()}: grad_phi = {grad.tolist()}, central differences of phi = "
                f"{numeric.round(6).tolist()}"
            )

    def phi(self, x: np.ndarray) -> float:
        value = float(self._phi(np.asarray(x, dtype=float)))
        if not np.isfinite(value):
            raise ValueError(f"phi returned a non-finite value at x = {np.asarray(x)}")
        return value

    def gradient(self, x: np.ndarray) -> np.ndarray:
        grad = np.asarray(self._grad(np.asarray(x, dtype=float)), dtype=float)
        if grad.shape != (3,):
            raise ValueError(f"grad_phi must return shape (3,), got {grad.shape}")
        return grad

    def foot(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """(t, ν): the signed distance t (m) from ``x`` to the surface and the unit normal ν at
        its foot point p = x − t ν (see :meth:`offset`)."""
        if self._foot is None:
            self._foot = _Offset(self, 0.0)
        return self._foot.foot(x)

    def offset(self, distance: float) -> Surface:
        """The surface moved by ``distance`` (m) along its normal, exact even where φ is not a
        distance: φ_d(x) = t − d with t the signed distance from x to its foot point p on the
        surface (x = p + t ν(p), found by Newton steps along the normal) and ∇φ_d(x) = ν(p).
        Valid within the radius of curvature of the surface (a tool radius, say)."""
        return _Offset(self, float(distance))

    def __repr__(self) -> str:
        return (
            f"Implicit(phi={_name(self._phi)}, grad_phi={_name(self._grad)}, "
            f"point={self.point.round(6).tolist()})"
        )


class _Offset(Surface):
    """:meth:`Implicit.offset`: the locus at signed distance ``distance`` from ``base``."""

    def __init__(self, base: Surface, distance: float) -> None:
        if not np.isfinite(distance):
            raise ValueError(f"distance must be finite, got {distance}")
        self.base = base
        self.distance = distance
        self.point = base.point + distance * base.normal(base.point)  # type: ignore[attr-defined]
        self._last_x: np.ndarray | None = None
        self._last: tuple[float, np.ndarray] = (0.0, np.zeros(3))

    def foot(self, x: np.ndarray, iterations: int = 50) -> tuple[float, np.ndarray]:
        """(t, ν): the signed distance t (m) from ``x`` to the base surface and the unit normal ν
        of its foot point p = x − t ν (φ(p) = 0, ν = ∇φ(p)/‖∇φ(p)‖).

        Each iteration is one Newton step on φ(x − t ν) = 0 in t and one update of ν to the
        normal at x − t ν; it starts from the previous call's answer when ``x`` is within 1 cm
        of it (a control loop's consecutive points). Converged to 1e-12 m and 1e-10 in ν; about
        60 µs per new point here.

        Raises:
            ValueError: no convergence (x beyond the radius of curvature) or no normal.
        """
        x = np.asarray(x, dtype=float)
        last = self._last_x
        if last is not None and np.array_equal(x, last):
            return self._last
        base = self.base
        if last is not None and float(np.linalg.norm(x - last)) < 1e-2:
            t, nu = self._last
            t = t + float(nu @ (x - last))
        else:
            grad = base.gradient(x)
            norm = float(np.linalg.norm(grad))
            if not np.isfinite(norm) or norm < _EPS:
                raise ValueError(f"the surface normal is undefined at x = {x}")
            t, nu = base.phi(x) / norm, grad / norm
        for _ in range(iterations):
            y = x - t * nu
            grad = base.gradient(y)
            norm = float(np.linalg.norm(grad))
            slope = float(grad @ nu)
            if not np.isfinite(norm) or norm < _EPS or abs(slope) < _EPS:
                raise ValueError(f"the surface normal is undefined near x = {x}")
            step = base.phi(y) / slope
            new = grad / norm
            moved = float(np.linalg.norm(new - nu))
            t, nu = t + step, new
            if abs(step) < 1e-12 and moved < 1e-10:
                break
        else:
            raise ValueError(
                f"no foot point on the surface from x = {x} in {iterations} iterations (x is "
                "farther from the surface than its radius of curvature, or φ is not smooth there)"
            )
        self._last_x, self._last = x.copy(), (t, nu)
        return t, nu

    def project(self, x: np.ndarray, iterations: int = 20) -> np.ndarray:
        """The point of the offset surface nearest ``x``: x − (t − d) ν (one foot point)."""
        t, nu = self.foot(x)
        return np.asarray(x, dtype=float) - (t - self.distance) * nu

    def phi(self, x: np.ndarray) -> float:
        return self.foot(x)[0] - self.distance

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self.foot(x)[1].copy()

    def offset(self, distance: float) -> Surface:
        return _Offset(self.base, self.distance + float(distance))

    def __repr__(self) -> str:
        return f"{self.base!r}.offset({self.distance})"
