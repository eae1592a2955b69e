"""One tick's hard bounds: the intersection of every limit's sides, per space."""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from hqp_hybrid import _kernels
from hqp_hybrid.limits import Limit, Sides
from hqp_hybrid.robot import Robot
from hqp_hybrid.state import RobotState


@dataclass(frozen=True)
class Bounds:
    """Per-tick hard bounds on τ (N·m) and q̈ (rad/s²), already intersected (±inf where free),
    with the name of the limit that sets each side, e.g. ``"tau_max[3]"`` or ``"tau_rate[3]"``.

    Attributes:
        tau_lo, tau_hi: Torque bounds, shape (nv,).
        tau_lo_names, tau_hi_names: The side names.
        qdd_lo, qdd_hi, qdd_lo_names, qdd_hi_names: Acceleration bounds and names, None when no
            limit bounds q̈.
        max_force: Upper bound on the model's normal force (N), None for none.
        tau_pairs: ``(lower, upper)`` name per joint, as the QP solver takes them.
    """

    tau_lo: np.ndarray
    tau_hi: np.ndarray
    tau_lo_names: tuple[str, ...]
    tau_hi_names: tuple[str, ...]
    qdd_lo: np.ndarray | None = None
    qdd_hi: np.ndarray | None = None
    qdd_lo_names: tuple[str, ...] | None = None
    qdd_hi_names: tuple[str, ...] | None = None
    max_force: float | None = None
    tau_pairs: list[tuple[str, str]] = field(init=False, repr=False)
    _tau_lists: tuple[list[float], list[float]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pairs = list(zip(self.tau_lo_names, self.tau_hi_names, strict=True))
        object.__setattr__(self, "tau_pairs", pairs)
        # plain floats for outside(): a handful of comparisons, cheaper than numpy's
        object.__setattr__(self, "_tau_lists", (self.tau_lo.tolist(), self.tau_hi.tolist()))

    def outside(self, tau: np.ndarray) -> bool:
        """Whether ``tau`` leaves [tau_lo, tau_hi] on some joint."""
        lo, hi = self._tau_lists
        t = tau.tolist()
        return any(map(operator.lt, t, lo)) or any(map(operator.gt, t, hi))

    def clip(self, tau: np.ndarray) -> np.ndarray:
        """``tau`` clipped to [tau_lo, tau_hi], a new array: ``np.clip``'s arithmetic (max with
        tau_lo, then min with tau_hi, NaN kept) in one compiled call (``cpp/kernels.cpp``)."""
        return _kernels.clip(tau, self.tau_lo, self.tau_hi)

    def clipped_sides(self, tau: np.ndarray) -> tuple[str, ...]:
        """Names of the sides that ``tau`` exceeds (lower sides first)."""
        lo = [self.tau_lo_names[i] for i in np.flatnonzero(tau < self.tau_lo)]
        hi = [self.tau_hi_names[i] for i in np.flatnonzero(tau > self.tau_hi)]
        return tuple(lo + hi)


def _intersect(parts: list[Sides]) -> Sides:
    """The tightest side of each entry over ``parts``, keeping the name of the limit that set
    it (the first part on a tie).

    In plain floats: a few parts of a few entries each, where numpy's per-call cost would be
    most of the work (a NaN side never replaces a number, as with ``>``/``<`` in numpy)."""
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    lo, hi = first.lo.tolist(), first.hi.tolist()
    lo_names, hi_names = list(first.lo_names), list(first.hi_names)
    for part in parts[1:]:
        for i, (value, name) in enumerate(zip(part.lo.tolist(), part.lo_names, strict=True)):
            if value > lo[i]:
                lo[i], lo_names[i] = value, name
        for i, (value, name) in enumerate(zip(part.hi.tolist(), part.hi_names, strict=True)):
            if value < hi[i]:
                hi[i], hi_names[i] = value, name
    return Sides(np.array(lo), np.array(hi), tuple(lo_names), tuple(hi_names))


class BoundsBuilder:
    """Intersects the controller's limits each tick; when every limit is static (no torque-rate
    or joint limit) the bounds are made once, read-only, and shared by every tick.

    Args:
        robot: The arm.
        limits: Every limit of the controller; at least one of space ``"tau"``.
        dt: Control period (s).
    """

    def __init__(self, robot: Robot, limits: Sequence[Limit], dt: float) -> None:
        self.robot = robot
        self.dt = dt
        self._tau = [lim for lim in limits if lim.space == "tau"]
        self._qdd = [lim for lim in limits if lim.space == "qdd"]
        forces = [lim for lim in limits if lim.space == "force"]
        if not self._tau:
            raise ValueError("the controller needs a torque limit")  # pragma: no cover
        self.max_force = min((f.max_force for f in forces), default=None)  # type: ignore[attr-defined]
        self._static: Bounds | None = None
        if not self._qdd and all(lim.static for lim in self._tau):
            self._static = self._build(None, None)
            for arr in (self._static.tau_lo, self._static.tau_hi):
                arr.flags.writeable = False

    def __call__(self, state: RobotState | None, tau_prev: np.ndarray | None) -> Bounds:
        """This tick's bounds; with ``state`` None the torque bounds alone (the safe command:
        no q to evaluate q̈ limits)."""
        if self._static is not None:
            return self._static
        return self._build(state, tau_prev)

    def _build(self, state: RobotState | None, tau_prev: np.ndarray | None) -> Bounds:
        r, dt = self.robot, self.dt
        tau = _intersect(
            [s for lim in self._tau if (s := lim.sides(r, state, tau_prev, dt)) is not None]
        )
        qdd = None
        if self._qdd and state is not None:
            qdd = _intersect([lim.sides(r, state, tau_prev, dt) for lim in self._qdd])
        return Bounds(
            tau.lo,
            tau.hi,
            tau.lo_names,
            tau.hi_names,
            qdd_lo=None if qdd is None else qdd.lo,
            qdd_hi=None if qdd is None else qdd.hi,
            qdd_lo_names=None if qdd is None else qdd.lo_names,
            qdd_hi_names=None if qdd is None else qdd.hi_names,
            max_force=self.max_force,
        )
