"""What a per-tick QP formulation provides to the controller."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from hqp_hybrid.laws import Reference
from hqp_hybrid.qp import Level, Problem
from hqp_hybrid.state import RobotState

LEVELS = ("force", "motion", "posture")


@dataclass(frozen=True)
class Dims:
    """Sizes of one mode's QP: variables, rows per level, hard equalities, general inequalities."""

    n_var: int
    level_rows: dict[str, int]
    n_eq: int
    n_ineq: int


@dataclass
class Bounds:
    """Per-tick hard bounds on τ and q̈ (already intersected; ±inf where free), with the name of
    the limit that sets each side, e.g. ``"tau_max[3]"`` or ``"tau_rate[3]"``."""

    tau_lo: np.ndarray
    tau_hi: np.ndarray
    tau_lo_names: list[str]
    tau_hi_names: list[str]
    qdd_lo: np.ndarray | None = None
    qdd_hi: np.ndarray | None = None
    qdd_lo_names: list[str] | None = None
    qdd_hi_names: list[str] | None = None
    max_force: float | None = None
    tau_pairs: list[tuple[str, str]] | None = None

    def outside(self, tau: np.ndarray) -> bool:
        """Whether ``tau`` leaves [tau_lo, tau_hi] on some joint."""
        return bool((tau < self.tau_lo).any() or (tau > self.tau_hi).any())

    def __post_init__(self) -> None:
        if self.tau_pairs is None:  # (lower, upper) names per joint, as the solver takes them
            self.tau_pairs = list(zip(self.tau_lo_names, self.tau_hi_names, strict=True))


@dataclass
class Evaluation:
    """Constraint values of a candidate solution (the fast path's joint-limit check)."""

    values: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lo_names: list[str]
    hi_names: list[str]

    def violation(self) -> float:
        """Largest amount by which a side is exceeded (0 when feasible)."""
        with np.errstate(invalid="ignore"):
            lo = np.where(np.isfinite(self.lo), self.lo - self.values, 0.0)
            hi = np.where(np.isfinite(self.hi), self.values - self.hi, 0.0)
        return float(max(0.0, lo.max(initial=0.0), hi.max(initial=0.0)))


class Formulation(ABC):
    """One law's QP: its variables, levels, hard rows, and how τ follows from the solution."""

    law: str

    def __init__(
        self, n: int, m: int, order: tuple[str, ...], weighted: bool, joint_limits: bool
    ) -> None:
        self.n = n
        self.m = m
        self.order = order
        self.weighted = weighted
        self.joint_limits = joint_limits
        self._no_rows = np.zeros((0, n))  # "no rows" stand-ins, shared by every tick
        self._no_limits = np.zeros(0)

    @abstractmethod
    def dims(self, contact: bool) -> Dims:
        """Sizes in free (``contact=False``) or contact mode."""

    @abstractmethod
    def build(
        self, state: RobotState, ref: Reference, bounds: Bounds, weights: dict[str, float]
    ) -> Problem:
        """The tick's problem (levels in ``self.order``)."""

    @abstractmethod
    def torque(self, x: np.ndarray, state: RobotState, ref: Reference) -> np.ndarray:
        """τ from a solution x."""

    @abstractmethod
    def point(self, tau: np.ndarray, state: RobotState, ref: Reference) -> np.ndarray:
        """The x that the torque ``tau`` corresponds to (the closed form's point, for checks)."""

    @abstractmethod
    def evaluate(
        self, x: np.ndarray, state: RobotState, ref: Reference, bounds: Bounds
    ) -> Evaluation:
        """Every inequality side at x, with names."""

    @abstractmethod
    def contact_force(self, x: np.ndarray, state: RobotState, ref: Reference) -> float:
        """The normal force the solution x exerts on the surface (N), to check the force level."""

    def ordered(
        self, levels: dict[str, tuple[np.ndarray, np.ndarray]], weights: dict[str, float]
    ) -> list[Level]:
        """The levels present this tick, in priority order (empty ones dropped)."""
        return [
            Level(name, a, b, weights[name])
            for name in self.order
            if name in levels
            for a, b in (levels[name],)
            if a.shape[0] > 0
        ]

    def level_rows(self, rows: dict[str, int]) -> dict[str, int]:
        """Row counts of the non-empty levels, in priority order."""
        return {name: rows[name] for name in self.order if rows.get(name, 0) > 0}
