"""Hard limits as small objects: each computes its own sides for this tick and names them.

A limit bounds either the joint torques τ (N·m, ``space = "tau"``), the joint accelerations q̈
(rad/s², ``space = "qdd"``) or the normal contact force f (N, ``space = "force"``). The
controller intersects the sides of every limit of a space (:mod:`hqp_hybrid.bounds`); each
side keeps the name of the limit that set it (``"tau_max[3]"``, ``"tau_rate[2]"``,
``"q_max[1]"``, ``"f_max"``), which is what ``Command.active`` reports.

The torque limits and the force bound come from the controller's ``torque_limits`` and
``max_force`` arguments; the others are passed as ``limits=[...]``::

    ctrl = hh.HybridController(robot, surface, limits=[hh.TorqueRateLimit(1000.0),
                                                       hh.JointLimits(horizon=0.02)])
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from functools import cache
from typing import ClassVar, NamedTuple

import numpy as np

from hqp_hybrid import _kernels, _validate
from hqp_hybrid.errors import InvalidArgument
from hqp_hybrid.robot import Robot
from hqp_hybrid.state import RobotState


@cache
def side_names(prefix: str, n: int) -> tuple[str, ...]:
    """``("prefix[0]", …, "prefix[n-1]")``, made once per (prefix, n)."""
    return tuple(f"{prefix}[{i}]" for i in range(n))


class Sides(NamedTuple):
    """One limit's bounds of one tick: ``lo ≤ value ≤ hi`` (±inf where free), with names.

    A named tuple: made on every tick by the limits that change, where a frozen dataclass's
    construction cost several times as much."""

    lo: np.ndarray
    hi: np.ndarray
    lo_names: tuple[str, ...]
    hi_names: tuple[str, ...]


class Limit(ABC):
    """A hard limit of the per-tick QP (and of the clipped closed form, for τ limits).

    Subclasses set ``space`` (``"tau"``, ``"qdd"`` or ``"force"``) and ``static`` (the sides
    never change, so the controller computes them once), and implement :meth:`sides`.
    """

    space: ClassVar[str]
    static: ClassVar[bool] = False

    def check(self, robot: Robot) -> None:  # noqa: B027 (optional hook)
        """Raise :class:`~hqp_hybrid.errors.InvalidArgument` if the limit does not fit
        ``robot`` (called once, when the controller is built)."""

    @abstractmethod
    def sides(
        self, robot: Robot, state: RobotState, tau_prev: np.ndarray | None, dt: float
    ) -> Sides | None:
        """This tick's sides, or None when the limit does not apply this tick.

        Args:
            robot: The arm (joint limits).
            state: This tick's state.
            tau_prev: The torque sent on the previous tick (N·m), None on the first tick.
            dt: Control period (s).
        """


class TorqueLimit(Limit):
    """|τᵢ| ≤ limitᵢ (N·m), shape (nv,): the actuators' torque limits (``tau_min/max[i]``)."""

    space = "tau"
    static = True

    def __init__(self, limits: np.ndarray) -> None:
        arr = np.atleast_1d(np.array(limits, dtype=float))
        if arr.ndim != 1 or not np.isfinite(arr).all() or (arr <= 0).any():
            raise InvalidArgument(
                f"torque_limits must be a vector of positive finite torques (N·m), got {arr}"
            )
        arr.flags.writeable = False
        self.limits = arr
        n = arr.shape[0]
        lo = -arr
        lo.flags.writeable = False
        self._sides = Sides(lo, arr, side_names("tau_min", n), side_names("tau_max", n))

    def check(self, robot: Robot) -> None:
        if self.limits.shape != (robot.nv,):
            raise InvalidArgument(
                f"torque_limits must have shape ({robot.nv},), got {self.limits.shape}"
            )

    def sides(self, robot, state, tau_prev, dt) -> Sides:
        return self._sides

    def __repr__(self) -> str:
        return f"TorqueLimit({np.array2string(self.limits, precision=3)})"


class TorqueRateLimit(Limit):
    """|τ − τ_prev| ≤ rate · dt: the actuators' torque-rate limit (``tau_rate[i]``).

    Args:
        rate: Largest torque rate (N·m/s), a scalar for every joint or shape (nv,); the
            Franka arms' is 1000 N·m/s.
    """

    space = "tau"

    def __init__(self, rate: float | np.ndarray) -> None:
        arr = np.atleast_1d(np.array(rate, dtype=float))
        if arr.ndim != 1 or not np.isfinite(arr).all() or (arr <= 0).any():
            raise InvalidArgument(f"rate must be positive and finite (N·m/s), got {rate!r}")
        self.rate = arr
        self._step: tuple[tuple[float, int], np.ndarray, tuple[str, ...]] | None = None

    def check(self, robot: Robot) -> None:
        if self.rate.shape not in ((1,), (robot.nv,)):
            raise InvalidArgument(
                f"rate must be a scalar or have shape ({robot.nv},), got {self.rate.shape}"
            )

    def sides(self, robot, state, tau_prev, dt) -> Sides | None:
        if tau_prev is None:
            return None
        key = (dt, robot.nv)
        if self._step is None or self._step[0] != key:  # rate · dt and the names, made once
            self._step = (key, self.rate * dt, side_names("tau_rate", robot.nv))
        _, step, names = self._step
        return Sides(tau_prev - step, tau_prev + step, names, names)

    def __repr__(self) -> str:
        rate = self.rate[0] if self.rate.shape == (1,) else self.rate
        return f"TorqueRateLimit({rate!r})"


class JointLimits(Limit):
    """Joint position and velocity limits of the URDF, as bounds on q̈ (rad/s²).

    Velocity: q̇ + q̈ H stays within ±v_max (H at least one tick): the speed approaches its
    limit over H, and a joint beyond it is brought back over H, not within one tick (that asked
    a capped arm for decelerations of hundreds of rad/s², the QP had no solution and the clipped
    fallback kept no joint limit at all: the Panda under a 0.22× torque cap ran its joints at up
    to 2.3× their speed limits with 1198 faulted ticks, against 0.6× and none over H = 20 ms).
    Position: q + q̇ H + ½ q̈ H² stays within [q_min, q_max] over the horizon H. The two are
    one object because they are not independent:
    on a joint already beyond a position limit the position rows cannot hold, and that joint
    keeps its velocity rows only (so it can still be brought back). Names ``q_min[i]``,
    ``q_max[i]``, ``v_min[i]``, ``v_max[i]``, whichever is tighter.

    Args:
        horizon: H (s), > 0.
    """

    space = "qdd"

    def __init__(self, horizon: float = 0.02) -> None:
        self.horizon = _validate.positive(horizon, "horizon", "s")
        # the names of each side, by which joints use their position row (a few patterns per
        # run: made once each, not on every tick)
        self._names: dict[tuple[int, int], tuple[tuple[str, ...], tuple[str, ...]]] = {}

    def sides(self, robot, state, tau_prev, dt) -> Sides:
        # one compiled call (cpp/kernels.cpp) with numpy's order of operations; the speed
        # rows' horizon is H, at least one tick
        H = self.horizon
        lo, hi, lo_mask, hi_mask = _kernels.joint_bounds(
            state.q,
            state.v,
            robot.velocity_limit,
            robot.position_lower,
            robot.position_upper,
            max(dt, H),
            H,
            H**2,
        )
        names = self._names.get((lo_mask, hi_mask))
        if names is None:
            n = robot.nv
            q_lo, q_hi = side_names("q_min", n), side_names("q_max", n)
            s_lo, s_hi = side_names("v_min", n), side_names("v_max", n)
            names = self._names[lo_mask, hi_mask] = (
                tuple(q_lo[i] if lo_mask >> i & 1 else s_lo[i] for i in range(n)),
                tuple(q_hi[i] if hi_mask >> i & 1 else s_hi[i] for i in range(n)),
            )
        return Sides(lo, hi, *names)

    def __repr__(self) -> str:
        return f"JointLimits(horizon={self.horizon!r})"


class ForceLimit(Limit):
    """0 ≤ f ≤ f_max on the normal contact force of the model (N): ``f_n>=0``, ``f_max``.

    The lower side (the robot never pulls on the surface) is part of every contact tick; this
    object adds the upper one. It bounds the force the *model* exerts: an arm that cannot hold
    itself up may still press harder on the real surface.
    """

    space = "force"
    static = True

    def __init__(self, max_force: float) -> None:
        self.max_force = _validate.positive(max_force, "max_force", "N")
        self._sides = Sides(np.zeros(1), np.array([self.max_force]), ("f_n>=0",), ("f_max",))

    def sides(self, robot, state, tau_prev, dt) -> Sides:
        return self._sides

    def __repr__(self) -> str:
        return f"ForceLimit({self.max_force!r})"
