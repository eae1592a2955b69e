"""The controller's QP path: the fast path when the closed form fits, else one solve, decoded
into a :class:`~hqp_hybrid.Command` (force-level check, short levels, motion scale)."""

from __future__ import annotations

import dataclasses

import numpy as np

from hqp_hybrid.fallback import clipped_command
from hqp_hybrid.formulation import Formulation, TickProblem
from hqp_hybrid.formulation.base import motion_met
from hqp_hybrid.options import QPOptions, SafetyOptions
from hqp_hybrid.output import Command
from hqp_hybrid.qp import HierarchicalSolver, QPResult
from hqp_hybrid.tick import Tick

#: Contact mode's level order for a tool that must rest on the surface: the motion level (at any
#: motion scale) above the force level, so that the force gives way (the arm leans) rather than
#: the arm's hold on its own weight.
RESTING: tuple[str, ...] = ("motion", "force", "scale", "posture")


class QPPath:
    """One hierarchical solver per contact mode (and, with strict priorities, one for contact mode
    in the :data:`RESTING` order), built once, and the decoding of their answers.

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
                stack=formulation.stack(in_contact),  # (the problems solved where they are)
            )
        # strict priorities: contact mode with the motion level above the force level, for a
        # tool that must rest on the surface (see command)
        self._resting: HierarchicalSolver | None = None
        if not formulation.weighted:
            dims = formulation.dims(True)
            rows = dims.level_rows
            self._resting_order = tuple(name for name in RESTING if name in rows)
            self._resting = HierarchicalSolver(
                n_var=dims.n_var,
                level_rows=[rows[name] for name in self._resting_order],
                n_eq=dims.n_eq,
                n_ineq=dims.n_ineq,
                priorities="strict",
                backend=options.backend,
                settings=options.settings,
            )
        self.last_problem: TickProblem | None = None
        self.last_solution: np.ndarray | None = None

    def command(self, tick: Tick, letting_go: bool = False) -> Command:
        """This tick's command from the QP (or the closed form, when it is the QP's optimum).

        ``letting_go``: the target force is at or below the contact's release level (a lift,
        a retreat). In contact, when the strict QP cannot meet the motion level even at rest
        (s = 0: the arm cannot hold its own weight within the torque limits), its answer is a
        zero-force point that lets the tool leave the surface only for the arm to fall back
        onto it. The tick is then solved again in the order :data:`RESTING` (the motion above
        the force): the least normal force (N) with which the arm holds its motion, so that
        the tool rests on the surface (fault ``"motion_level"``, the force level reported
        short)."""
        self.last_problem = self.last_solution = None
        if self.options.fast_path and self._closed_form_fits(tick):
            return tick.command(tick.closed_form, self.backend, "fast_path", tick.ref.f_star)
        problem = tick.problem
        contact = problem.contact  # (the tick's mode)
        result = self.solvers[contact].solve(problem.qp)
        self.last_problem, self.last_solution = problem, result.x
        if not result.ok:
            return clipped_command(
                tick, self.backend, "fallback", "solver_failure", result.iterations
            )
        x = result.x
        residuals = dict(zip(problem.level_names(), result.level_residuals, strict=True))
        active = result.active  # (the solver never reports an empty name)
        degraded: tuple[str, ...] = ()
        if active or result.status != "solved":  # else the optimum is the closed form's
            short_levels = problem.short_levels(residuals, problem.x_of(tick.closed_form))
            degraded = _motion_for_scale(short_levels)
        fault: str | None = None
        if letting_go and contact and self._resting is not None:
            if not motion_met(problem, residuals):
                rest = self._rest(problem)
                if rest is not None:
                    result, residuals = rest
                    x, fault = result.x, "motion_level"
                    self.last_solution = x  # (the command's x: the same variables)
                    active = result.active  # (the solver never reports an empty name)
                    short_levels = problem.short_levels(residuals, problem.x_of(tick.closed_form))
                    degraded = _motion_for_scale(short_levels)
        tau, f_cmd, scale = problem.decode(x, tick.bounds)  # (τ within the solver's tolerance)
        short = contact and abs(f_cmd - tick.force_target()) > self.safety.force_tolerance
        if short and fault is None:
            if self.safety.force_fallback:
                return clipped_command(
                    tick, self.backend, "fallback", "force_level", result.iterations
                )
            fault = "force_level"
        return tick.command(
            tau,
            self.backend,
            "qp",
            f_cmd,
            active=active,
            degraded=degraded,
            fault=fault,
            iterations=result.iterations,
            residuals=residuals,
            scale=scale,
        )

    def _rest(self, problem: TickProblem) -> tuple[QPResult, dict[str, float]] | None:
        """The contact-mode QP with the motion level above the force level: the least normal
        force with which the arm can hold its motion (at some s); None when it cannot even so,
        or the solve fails."""
        assert self._resting is not None
        by_name = {level.name: level for level in problem.qp.levels}
        if set(by_name) != set(self._resting_order):
            return None
        levels = [by_name[name] for name in self._resting_order]
        result = self._resting.solve(dataclasses.replace(problem.qp, levels=levels))
        if not result.ok:
            return None
        residuals = dict(zip(self._resting_order, result.level_residuals, strict=True))
        if not motion_met(problem, residuals):
            return None
        return result, residuals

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
        if self.has_qdd:  # the QP's q̈ rows at the closed form, without building the QP
            return tick.formulation.qdd_fits(tick.state, tick.ref, tick.bounds, tau_cf)
        return True


def _motion_for_scale(levels: tuple[str, ...]) -> tuple[str, ...]:
    """A short motion scale is reported as the motion level (slowed), once."""
    if "scale" not in levels:
        return levels
    return tuple(dict.fromkeys("motion" if name == "scale" else name for name in levels))
