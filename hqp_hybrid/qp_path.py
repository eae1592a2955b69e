"""The controller's QP path: the fast path when the closed form fits, else one solve, decoded
into a :class:`~hqp_hybrid.Command` (force-level check, short levels, motion scale)."""

from __future__ import annotations

import numpy as np

from hqp_hybrid.fallback import clipped_command
from hqp_hybrid.formulation import Formulation, TickProblem
from hqp_hybrid.formulation.base import motion_met
from hqp_hybrid.options import QPOptions, SafetyOptions
from hqp_hybrid.output import Command
from hqp_hybrid.qp import HierarchicalSolver
from hqp_hybrid.tick import Tick


class QPPath:
    """One hierarchical solver per contact mode, built once, and the decoding of its answer.

    Args:
        formulation: The law's QP formulation.
        options: How the QP is solved (backend, fast path, settings).
        safety: The force-level check and fallback.
        has_qdd: Some limit bounds q̈ (the fast path must then check the closed form's q̈).
    """

    def __init__(
        self, formulation: Formulation, options: QPOptions, safety: SafetyOptions, has_qdd: bool
    ) -> None:
        self.options = options
        self.safety = safety
        self.has_qdd = has_qdd
        self.backend = options.backend
        priorities = "weighted" if formulation.weighted else "strict"
        self.solvers: dict[bool, HierarchicalSolver] = {}
        for in_contact in (False, True):
            dims = formulation.dims(in_contact)
            self.solvers[in_contact] = HierarchicalSolver(
                n_var=dims.n_var,
                level_rows=list(dims.level_rows.values()),
                n_eq=dims.n_eq,
                n_ineq=dims.n_ineq,
                priorities=priorities,
                backend=options.backend,
                settings=options.settings,
            )
        self.last_problem: TickProblem | None = None
        self.last_solution: np.ndarray | None = None

    def command(self, tick: Tick) -> Command:
        """This tick's command from the QP (or the closed form, when it is the QP's optimum)."""
        self.last_problem = self.last_solution = None
        if self.options.fast_path and self._closed_form_fits(tick):
            return tick.command(tick.closed_form, self.backend, "fast_path", tick.ref.f_star)
        problem = tick.problem
        result = self.solvers[tick.contact].solve(problem.qp)
        self.last_problem, self.last_solution = problem, result.x
        if not result.ok:
            return clipped_command(
                tick, self.backend, "fallback", "solver_failure", result.iterations
            )
        x = result.x
        residuals = dict(zip(problem.level_names(), result.level_residuals, strict=True))
        active = tuple(name for name in result.active if name)
        degraded: tuple[str, ...] = ()
        if active or result.status != "solved":  # else the optimum is the closed form's
            short_levels = problem.short_levels(residuals, problem.x_of(tick.closed_form))
            degraded = _motion_for_scale(short_levels)
        f_cmd = problem.force_of(x)
        short = tick.contact and abs(f_cmd - tick.force_target()) > self.safety.force_tolerance
        if short and self.safety.force_fallback:
            return clipped_command(tick, self.backend, "fallback", "force_level", result.iterations)
        tau = tick.bounds.clip(problem.torque_of(x))  # within the solver's tolerance already
        return tick.command(
            tau,
            self.backend,
            "qp",
            f_cmd,
            active=active,
            degraded=degraded,
            fault="force_level" if short else None,
            iterations=result.iterations,
            residuals=residuals,
            scale=min(1.0, max(0.0, problem.scale_of(x))),
        )

    def holds_off(self, tick: Tick, whole: bool = False) -> bool:
        """Whether free mode can carry the tool where it is: on ``tick`` (a free-mode tick),
        the closed form fits the limits, or the QP meets the motion level at some motion
        scale s ∈ [0, 1] (:func:`~hqp_hybrid.formulation.base.motion_met`; at s = 0 the
        damping alone, the tool brought to rest). False when not even that is possible: at a
        tool resting on the surface, the arm cannot hold its own weight off it within the
        torque limits. With ``whole`` (a release already refused), True only when the QP
        meets the motion at s = 1, the whole reference: the hysteresis of the check, from
        "not even at rest" to "all of it". A failed solve answers True (no claim either
        way)."""
        if not tick.bounds.outside(tick.closed_form):
            return True
        problem = tick.problem
        result = self.solvers[False].solve(problem.qp)
        if not result.ok:
            return True
        residuals = dict(zip(problem.level_names(), result.level_residuals, strict=True))
        if whole and problem.scale_of(result.x) < 1.0 - 1e-9:
            return False
        return motion_met(problem, residuals)

    def _closed_form_fits(self, tick: Tick) -> bool:
        """Whether the closed form meets every inequality (then it is the QP's optimum)."""
        tau_cf = tick.closed_form
        if tick.bounds.outside(tau_cf):
            return False
        if tick.contact and tick.force_target() != tick.ref.f_star:
            return False
        if self.has_qdd:
            problem = tick.problem
            return problem.feasible(problem.x_of(tau_cf))
        return True


def _motion_for_scale(levels: tuple[str, ...]) -> tuple[str, ...]:
    """A short motion scale is reported as the motion level (slowed), once."""
    if "scale" not in levels:
        return levels
    return tuple(dict.fromkeys("motion" if name == "scale" else name for name in levels))
