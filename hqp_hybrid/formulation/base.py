"""What a per-tick QP formulation provides: one problem object per tick, built once.

:meth:`Formulation.build` turns this tick's state, references and bounds into a
:class:`TickProblem`: the hierarchical QP for the solver, plus everything needed to decode its
solution (τ, the normal force, the point a torque corresponds to, level residuals and which
levels fell short). Nothing is called again with the state after the build.

The problem's arrays are the formulation's own (:class:`ModeArrays`, one set per contact mode,
allocated in its constructor): each build fills them in place, so a :class:`TickProblem` holds
its tick's numbers until the next build in the same mode (the controller builds one per mode
and tick, and reads it within that tick). They are laid out as a solver's
:class:`~hqp_hybrid.qp.guards.Stack`, and the controller's solver of each mode is built on that
stack (:meth:`Formulation.stack`): the build writes the numbers where the solver reads them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hqp_hybrid import _kernels
from hqp_hybrid.bounds import Bounds
from hqp_hybrid.laws import Reference
from hqp_hybrid.options import Priorities, Weighted
from hqp_hybrid.qp import Level, Problem
from hqp_hybrid.qp.guards import Stack
from hqp_hybrid.qp.problem import RowName
from hqp_hybrid.qp.unconstrained import satisfies
from hqp_hybrid.state import RobotState


@dataclass(frozen=True)
class Dims:
    """Sizes of one mode's QP: variables, rows per level, hard equalities, general inequalities."""

    n_var: int
    level_rows: dict[str, int]
    n_eq: int
    n_ineq: int


#: The motion scale's band (:attr:`hqp_hybrid.qp.problem.Level.backoff`): when the limits
#: cannot carry the whole motion (s* < 1), the posture level may slow the motion by up to
#: min(0.2 s*, 1 − s*) below the largest feasible s*. Without it, s* alone decides the torque
#: at a vertex of the torque limits, which jumps from one tick to the next (full-range torque
#: swings of the Panda's shoulder, measured in the binding-limit map's over-demand cells).
SCALE_BACKOFF = 0.2


class TickProblem(ABC):
    """One tick's QP (:attr:`qp`) and the maps that decode a solution x of it.

    Every formulation has the motion scale s ∈ [0, 1] as its last variable (as σ = c s, see
    :attr:`scale_unit`): the motion level asks for s times the motion reference (the direction
    kept), and the level right below it asks for s = 1. When the limits can carry the motion
    task, s = 1 and the QP is the law; when they cannot, the motion task is met exactly at the
    largest feasible s (optimal task scaling, as in saturation in the null space): the limits
    slow the tool instead of bending its path.

    Attributes:
        qp: The hierarchical problem handed to the solver.
        contact: Contact mode (the force level and the contact rows are present).
    """

    qp: Problem
    contact: bool

    @abstractmethod
    def torque_of(self, x: np.ndarray) -> np.ndarray:
        """τ (N·m) of a solution x."""

    @abstractmethod
    def force_of(self, x: np.ndarray) -> float:
        """The normal force (N) that x exerts on the surface, per the model; 0 in free mode."""

    @abstractmethod
    def x_of(self, tau: np.ndarray) -> np.ndarray:
        """The x that the torque ``tau`` corresponds to, at motion scale 1 (the closed form's
        point, for checks)."""

    #: The motion scale's variable is σ = c s (its last entry), with c the norm of the motion
    #: reference's column, so that the column has unit norm (conditioning).
    scale_unit: float = 1.0

    def scale_of(self, x: np.ndarray) -> float:
        """The motion scale s ∈ [0, 1] of x."""
        return float(x[-1]) / self.scale_unit

    def decode(self, x: np.ndarray, bounds: Bounds) -> tuple[np.ndarray, float, float]:
        """The command's numbers of a solution x: (τ clipped to ``bounds`` (N·m), the normal
        force f (N), the motion scale s ∈ [0, 1]), i.e. ``bounds.clip(torque_of(x))``,
        :meth:`force_of` and :meth:`scale_of` held to [0, 1]. The formulations answer in one
        compiled call."""
        s = min(1.0, max(0.0, self.scale_of(x)))
        return bounds.clip(self.torque_of(x)), self.force_of(x), s

    def level_names(self) -> tuple[str, ...]:
        """The levels present this tick, in priority order."""
        return tuple(level.name for level in self.qp.levels)

    def feasible(self, x: np.ndarray) -> bool:
        """Whether x meets every inequality of the QP exactly (its equalities hold by
        construction for the points this is asked about)."""
        p = self.qp
        return satisfies(x, p.C, p.l, p.u, p.lb, p.ub)

    def residuals(self, x: np.ndarray) -> dict[str, float]:
        """‖A x − b‖ of each level at x."""
        return {lv.name: float(np.linalg.norm(lv.A @ x - lv.b)) for lv in self.qp.levels}

    def short_levels(self, residuals: dict[str, float], x_ref: np.ndarray) -> tuple[str, ...]:
        """Levels whose residual exceeds the one at ``x_ref`` (the unconstrained closed form's
        point) by more than 1e-6 (1 + ‖b‖): what the hard limits took from each level. A level
        met to 1e-6 is never short. One compiled call (``cpp/kernels.cpp``)."""
        return _kernels.short_levels(self.qp.levels, residuals, x_ref)


def within(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """lo ≤ v ≤ hi, exactly (no tolerance, as the QP's own check of its rows)."""
    return not ((v < lo).any() or (v > hi).any())


def motion_met(problem: TickProblem, residuals: dict[str, float]) -> bool:
    """Whether the solution met the motion level exactly: residual ≤ 1e-6 (1 + ‖b‖), in the
    level's units (law D: m/s², rad/s²; law K: N, N·m); True when the tick has none.

    The level has the motion scale s ∈ [0, 1] among its variables, so it is met whenever the
    limits can carry the reference at some s, down to s = 0: the damping alone, the tool
    brought to rest. Not met means that not even that is possible: in free mode, an arm that
    cannot hold the tool where it is (its weight beyond the torque limits).
    """
    for level in problem.qp.levels:
        if level.name == "motion":
            tol = 1e-6 * (1.0 + float(np.linalg.norm(level.b)))
            return residuals[level.name] <= tol
    return True


class Formulation(ABC):
    """One law's QP: its variables, levels and hard rows (see :class:`TickProblem`).

    Args:
        n: Joints (nv).
        m: Task dimension (3 or 6).
        priorities: :class:`~hqp_hybrid.Strict` (level order) or
            :class:`~hqp_hybrid.Weighted` (weights; the posture level is then projected).
        qdd_limits: Some limit bounds q̈ (joint limits): add its rows.
    """

    #: The scale level's :attr:`~hqp_hybrid.qp.problem.Level.backoff` (strict priorities).
    scale_backoff: float = 0.0

    #: Each mode's arrays (False: free mode; True: contact), made by the subclass.
    _modes: dict[bool, ModeArrays]

    def __init__(self, n: int, m: int, priorities: Priorities, qdd_limits: bool) -> None:
        self.n = n
        self.m = m
        # the motion scale is the motion task's own second level: right after it, always
        self.order = tuple(
            level
            for name in priorities.order
            for level in ((name, "scale") if name == "motion" else (name,))
        )
        self.weighted = isinstance(priorities, Weighted)
        if self.weighted:
            self.weights = dict(priorities.weights)
            self.weights["scale"] = self.weights["motion"]
        else:
            self.weights = dict.fromkeys(self.order, 1.0)
        self.qdd_limits = qdd_limits

    def stack(self, contact: bool) -> Stack:
        """The buffers behind the problems of one mode (the ``stack`` of
        :class:`~hqp_hybrid.formulation.base.ModeArrays`): a
        :class:`~hqp_hybrid.qp.HierarchicalSolver` built on it solves them where they are."""
        return self._modes[contact].stack

    @abstractmethod
    def dims(self, contact: bool) -> Dims:
        """Sizes in free (``contact=False``) or contact mode."""

    @abstractmethod
    def build(self, state: RobotState, ref: Reference, bounds: Bounds) -> TickProblem:
        """This tick's problem (levels in priority order).

        Raises:
            numpy.linalg.LinAlgError: the model is singular here (J lost rank, M not SPD).
        """

    @abstractmethod
    def qdd_fits(self, state: RobotState, ref: Reference, bounds: Bounds, tau: np.ndarray) -> bool:
        """Whether the joint accelerations this formulation's model gives ``tau`` (N·m) lie
        within ``bounds.qdd_lo``/``qdd_hi`` (rad/s²): the QP's q̈ rows at τ, exactly, without
        building the QP (the fast path's check when joint limits are on)."""

    def ordered(self, levels: dict[str, tuple[np.ndarray, np.ndarray]]) -> list[Level]:
        """The levels present this tick, in priority order (empty ones dropped)."""
        return [
            Level(name, a, b, self.weights[name], self.scale_backoff if name == "scale" else 0.0)
            for name in self.order
            if name in levels
            for a, b in (levels[name],)
            if a.shape[0] > 0
        ]

    def level_rows(self, rows: dict[str, int]) -> dict[str, int]:
        """Row counts of the non-empty levels, in priority order."""
        return {name: rows[name] for name in self.order if rows.get(name, 0) > 0}


class ModeArrays:
    """The arrays of one contact mode's problem, allocated once and filled in place each tick.

    They are the views of one :class:`~hqp_hybrid.qp.guards.Stack` (``stack``), the
    layout a :class:`~hqp_hybrid.qp.HierarchicalSolver` solves from: a solver built on that
    stack takes the problems of :meth:`problem` as they are, their numbers checked where they
    are, nothing copied (and refuses any other problem, which would overwrite them).

    Zeros (the bounds ∓inf) until a build writes them; entries no build writes keep the values
    the formulation's constructor gave them (e.g. the zero columns of f and s in a level on q̈).

    Args:
        formulation: Its level order, weights and backoffs.
        dims: The mode's sizes (:meth:`Formulation.dims`).

    Attributes:
        stack: The buffers behind every array below.
        A, b: Each level's matrix and target, by name.
        E, e: Hard equalities.
        C, l, u: Hard inequalities.
        lb, ub: Variable bounds.
        levels: The :class:`~hqp_hybrid.qp.problem.Level` objects of these arrays, in priority
            order.
        names: Their names.
    """

    def __init__(self, formulation: Formulation, dims: Dims) -> None:
        stack = self.stack = Stack(
            dims.n_var, tuple(dims.level_rows.values()), dims.n_eq, dims.n_ineq
        )
        self.A = dict(zip(dims.level_rows, stack.A, strict=True))
        self.b = dict(zip(dims.level_rows, stack.b, strict=True))
        self.E, self.e, self.C = stack.E, stack.e, stack.C
        self.l, self.u, self.lb, self.ub = stack.l, stack.u, stack.lb, stack.ub
        self.l[:] = 0.0
        self.u[:] = 0.0
        self.lb[:] = -np.inf
        self.ub[:] = np.inf
        self.levels = tuple(
            formulation.ordered({name: (self.A[name], self.b[name]) for name in self.A})
        )
        self.names = tuple(level.name for level in self.levels)
        self._bounds: Bounds | None = None
        self._problem: Problem | None = None

    def same_bounds(self, bounds: Bounds) -> bool:
        """Whether ``bounds`` is the object the last :meth:`problem` was made with (then the
        arrays written from it alone still hold its numbers)."""
        return bounds is self._bounds and self._problem is not None

    def problem(
        self,
        bounds: Bounds,
        names: Callable[[Bounds], tuple[Sequence[RowName], Sequence[RowName]]],
    ) -> Problem:
        """The :class:`~hqp_hybrid.qp.problem.Problem` of these arrays with the row names that
        ``names(bounds)`` gives (inequalities, bounds), a function of the bounds' side names
        alone; made again only when those names change (limits that move every tick, such as
        a torque-rate limit, give new bounds every tick, mostly with the same names)."""
        if bounds is not self._bounds or self._problem is None:
            last = self._bounds
            self._bounds = bounds
            if self._problem is not None and last is not None and _same_names(bounds, last):
                return self._problem
            ineq_names, bound_names = names(bounds)
            self._problem = Problem(
                levels=self.levels,
                E=self.E,
                e=self.e,
                C=self.C,
                l=self.l,
                u=self.u,
                lb=self.lb,
                ub=self.ub,
                ineq_names=ineq_names,
                bound_names=bound_names,
            )
            self.stack.own(self._problem)
        return self._problem


def _same_names(a: Bounds, b: Bounds) -> bool:
    """Whether two bounds name their sides alike (the names of a tick's rows are theirs)."""
    return (
        a.tau_lo_names == b.tau_lo_names
        and a.tau_hi_names == b.tau_hi_names
        and a.qdd_lo_names == b.qdd_lo_names
        and a.qdd_hi_names == b.qdd_hi_names
    )
