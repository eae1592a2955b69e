"""HybridController: one call per control tick, ``step(q, v, wrench, target) -> Command``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hqp_hybrid.config import Gains, Supervisor, Target
from hqp_hybrid.contact import ContactMonitor
from hqp_hybrid.formulation import FORMULATIONS, Bounds, Formulation
from hqp_hybrid.formulation.base import LEVELS
from hqp_hybrid.laws import LAWS, Reference, ReferenceBuilder
from hqp_hybrid.output import Command
from hqp_hybrid.qp import HierarchicalSolver, Problem
from hqp_hybrid.robot import Robot
from hqp_hybrid.state import RobotState, StateComputer
from hqp_hybrid.surfaces import Surface

TASK_DIMS = {"position": 3, "pose": 6}
DEFAULT_WEIGHTS = {"force": 1e4, "motion": 1e2, "posture": 1.0}


def _vector(value: object, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A float copy of ``value`` (a caller's buffer reused next tick cannot change it)."""
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


class HybridController:
    """Hybrid position/force controller of one arm on one surface (DESIGN §4).

    Each tick the tool's motion is controlled in the surface's tangent space (S_p = I − ννᵀ) and
    its force along the outward normal ν (S_f = ννᵀ), either by a closed-form law (``solver=
    "closed-form"``: law K or law D of DESIGN §2, clipped to the torque limits) or by that law's
    QP (``solver="qp"``: DESIGN §3), which keeps the torque limits, the unilateral force and the
    optional bounds as hard constraints and reduces exactly to the law when none binds.

    Args:
        robot: The arm (:meth:`Robot.load` or :meth:`Robot.from_urdf`).
        surface: Implicit surface φ(x) of the tool centre; ν(x) is its outward normal.
        gains: :class:`Gains` (defaults: the seed's section-6 controller).
        law: ``"K"`` (kinematic null space) or ``"D"`` (operational space).
        task: ``"position"`` (m = 3) or ``"pose"`` (m = 6; the target must give a rotation).
        solver: ``"qp"`` or ``"closed-form"``.
        priorities: ``"strict"`` (cascade in ``order``) or ``"weighted"`` (one QP, ``weights``).
        q_posture: Posture target q₀ (rad); default ``robot.q_home``.
        torque_limits: Symmetric limits (N·m), shape (nv,); default ``robot.effort_limit``.
        max_force: Hard bound on the contact force f ≤ f_max (N); None for no bound.
        contact_threshold: Enter contact when f_n > this (N); leave below half of it.
        backend: QP backend: ``"daqp"`` (default, measured fastest and exact here), ``"proxqp"``,
            or ``"qpsolvers:<name>"``.
        order: Level order of the strict cascade (a permutation of force, motion, posture).
        weights: Level weights of the weighted QP.
        fast_path: Return the closed form without a solve when it satisfies every inequality.
        joint_limits: Add joint position/velocity limits as hard bounds on q̈.
        dt: Control period (s), for the torque-rate and joint-limit rows.
        joint_limit_horizon: Horizon H (s) of the joint-position rows: q + q̇ H + ½ q̈ H² stays
            within the limits.
        torque_rate_limit: |τ − τ_prev| ≤ rate·dt (N·m/s, scalar or (nv,)); None for no bound.
        force_tolerance: A force level short by more than this (N) is a fault (``"force_level"``).
        force_fallback: On a force-level fault, send the clipped closed form (never worse than
            clipping, notes/limits.md §3) instead of the QP's torque.
        safe_damping: Damping rate d of the safe command τ = g(q) − d M(q) q̇ (1/s); scaled by
            the inertia so that it is stable at 1 kHz on light wrists too (d·dt < 2).
        max_error: Clamp of the translation error ‖e‖ (m) before the gains; None = no clamp.
            Bounds the motion demand after a limit cost tracking (notes/limits.md §3).
        max_rotation_error: The same for the rotation error (rad).
        supervisor: A :class:`Supervisor` (QP only): falls back to the clipped closed form while
            the measured contact shows over-demand; None (default) = off.
    """

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        gains: Gains | None = None,
        law: str = "K",
        task: str = "position",
        solver: str = "qp",
        priorities: str = "strict",
        q_posture: Sequence[float] | np.ndarray | None = None,
        torque_limits: Sequence[float] | np.ndarray | None = None,
        max_force: float | None = None,
        contact_threshold: float = 1.0,
        *,
        backend: str = "daqp",
        order: Sequence[str] = LEVELS,
        weights: dict[str, float] | None = None,
        fast_path: bool = True,
        joint_limits: bool = False,
        dt: float = 1e-3,
        joint_limit_horizon: float = 0.02,
        torque_rate_limit: float | Sequence[float] | None = None,
        force_tolerance: float = 0.5,
        force_fallback: bool = True,
        safe_damping: float = 10.0,
        max_error: float | None = None,
        max_rotation_error: float | None = None,
        supervisor: Supervisor | None = None,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ValueError(f"robot must be an hqp_hybrid.Robot, got {type(robot).__name__}")
        if not isinstance(surface, Surface):
            raise ValueError(f"surface must be an hqp_hybrid surface, got {type(surface).__name__}")
        if gains is None:
            gains = Gains()
        if not isinstance(gains, Gains):
            raise ValueError(f"gains must be an hqp_hybrid.Gains, got {type(gains).__name__}")
        if law not in LAWS:
            raise ValueError(f"law must be one of {sorted(LAWS)}, got {law!r}")
        if task not in TASK_DIMS:
            raise ValueError(f"task must be one of {sorted(TASK_DIMS)}, got {task!r}")
        if solver not in ("qp", "closed-form"):
            raise ValueError(f"solver must be 'qp' or 'closed-form', got {solver!r}")
        if priorities not in ("strict", "weighted"):
            raise ValueError(f"priorities must be 'strict' or 'weighted', got {priorities!r}")
        order = tuple(order)
        if sorted(order) != sorted(LEVELS):
            raise ValueError(f"order must be a permutation of {LEVELS}, got {order}")
        n = robot.nv
        m = TASK_DIMS[task]
        if m > n:
            raise ValueError(f"task {task!r} needs at least {m} joints, robot has {n}")
        self.robot = robot
        self.surface = surface
        self.gains = gains
        self.law = law
        self.task = task
        self.m = m
        self.n = n
        self.solver_name = solver
        self.priorities = priorities
        self.q_posture = (
            robot.q_home.copy()
            if q_posture is None
            else _vector(q_posture, (robot.nq,), "q_posture")
        )
        if not np.all(np.isfinite(self.q_posture)):
            raise ValueError("q_posture must be finite")
        limits = robot.effort_limit if torque_limits is None else torque_limits
        self.torque_limits = _vector(limits, (n,), "torque_limits").copy()
        if not np.all(np.isfinite(self.torque_limits)) or np.any(self.torque_limits <= 0):
            raise ValueError("torque_limits must be positive and finite (N·m)")
        if max_force is not None:
            max_force = float(max_force)
            if not np.isfinite(max_force) or max_force <= 0:
                raise ValueError(f"max_force must be a positive force (N) or None, got {max_force}")
        self.max_force = max_force
        self.contact = ContactMonitor(contact_threshold)
        self.contact_threshold = self.contact.threshold
        self.weights = dict(DEFAULT_WEIGHTS if weights is None else weights)
        if sorted(self.weights) != sorted(LEVELS) or any(
            not np.isfinite(w) or w <= 0 for w in self.weights.values()
        ):
            raise ValueError(f"weights must give a positive weight to each of {LEVELS}")
        for name, value in (("dt", dt), ("joint_limit_horizon", joint_limit_horizon)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive time (s), got {value}")
        for name, value in (("force_tolerance", force_tolerance), ("safe_damping", safe_damping)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        self.dt = float(dt)
        self.horizon = float(joint_limit_horizon)
        self.rate = None
        if torque_rate_limit is not None:
            self.rate = np.broadcast_to(np.asarray(torque_rate_limit, dtype=float), (n,)).copy()
            if not np.all(np.isfinite(self.rate)) or np.any(self.rate <= 0):
                raise ValueError("torque_rate_limit must be positive (N·m/s)")
        self.fast_path = bool(fast_path)
        self.joint_limits = bool(joint_limits)
        self.force_tolerance = float(force_tolerance)
        self.force_fallback = bool(force_fallback)
        self.safe_damping = float(safe_damping)
        self.backend = backend
        if supervisor is not None and not isinstance(supervisor, Supervisor):
            raise ValueError(f"supervisor must be a Supervisor or None, got {supervisor!r}")
        self.supervisor = supervisor
        self._sup_reason: str | None = None  # the fallback's fault while it is on
        self._sup_bad = 0
        self._sup_calm = 0
        self._sup_binding = False  # a limit bound on the previous tick

        self._states = StateComputer(robot, m)
        for name, value in (("max_error", max_error), ("max_rotation_error", max_rotation_error)):
            if value is not None and (not np.isfinite(value) or value <= 0):
                raise ValueError(f"{name} must be positive or None, got {value}")
        self.max_error = max_error
        self.max_rotation_error = max_rotation_error
        self._refs = ReferenceBuilder(gains, m, self.q_posture, max_error, max_rotation_error)
        self._law = LAWS[law]
        self.formulation: Formulation = FORMULATIONS[law](
            n, m, order, priorities == "weighted", self.joint_limits
        )
        self._solvers: dict[bool, HierarchicalSolver] = {}
        if solver == "qp":
            for contact in (False, True):
                dims = self.formulation.dims(contact)
                self._solvers[contact] = HierarchicalSolver(
                    n_var=dims.n_var,
                    level_rows=list(dims.level_rows.values()),
                    n_eq=dims.n_eq,
                    n_ineq=dims.n_ineq,
                    mode=priorities,
                    backend=backend,
                )
        self._hi_names = [f"tau_max[{i}]" for i in range(n)]
        self._lo_names = [f"tau_min[{i}]" for i in range(n)]
        self._rate_names = [f"tau_rate[{i}]" for i in range(n)]
        self._static_bounds = Bounds(
            -self.torque_limits,
            self.torque_limits.copy(),
            self._lo_names,
            self._hi_names,
            max_force=self.max_force,
        )
        for arr in (self._static_bounds.tau_lo, self._static_bounds.tau_hi):
            arr.flags.writeable = False  # shared by every tick
        self.last_problem: Problem | None = None
        self.last_solution: np.ndarray | None = None
        self._tau_prev: np.ndarray | None = None
        self._last_state: RobotState | None = None  # for the safe command when q is unusable

    # ------------------------------------------------------------------ public API
    @property
    def mode(self) -> str:
        """Current contact mode, ``"free"`` or ``"contact"``."""
        return "contact" if self.contact.in_contact else "free"

    def reset(self) -> None:
        """Back to free mode, forgetting the previous torque (torque-rate limit)."""
        self.contact.reset()
        self._tau_prev = None
        self._sup_reason, self._sup_bad, self._sup_calm, self._sup_binding = None, 0, 0, False

    def step(self, q: np.ndarray, v: np.ndarray, wrench: np.ndarray, target: Target) -> Command:
        """One control tick.

        Args:
            q: Joint positions (rad), shape (nq,).
            v: Joint velocities (rad/s), shape (nv,).
            wrench: Measured F_c, what the environment applies on the tool (world frame),
                shape (3,) force (N) or (6,) force then torque (N, N·m).
            target: This tick's :class:`Target`.

        Returns:
            The :class:`Command`. Non-finite input never reaches the solver: it yields the safe
            command (gravity compensation plus joint damping, clipped) with ``fault`` set.
        """
        q = _vector(q, (self.robot.nq,), "q")
        v = _vector(v, (self.n,), "v")
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape not in ((3,), (6,)):
            raise ValueError(f"wrench must have shape (3,) or (6,), got {wrench.shape}")
        if not isinstance(target, Target):
            raise ValueError(f"target must be an hqp_hybrid.Target, got {type(target).__name__}")
        if not np.isfinite(q).all():
            return self._safe(v, "nonfinite_q")
        if not np.isfinite(v).all():
            return self._safe(v, "nonfinite_v", self._states.compute(q, np.zeros(self.n)))
        if not np.isfinite(wrench).all():
            return self._safe(v, "nonfinite_wrench", self._states.compute(q, v))
        tgt = self._check_target(target)
        if tgt is None:
            return self._safe(v, "nonfinite_target", self._states.compute(q, v))
        rotation = tgt[1]

        state = self._states.compute(q, v)
        self._last_state = state
        F_c = np.zeros(self.m)
        k = min(self.m, wrench.shape[0])
        F_c[:k] = wrench[:k]
        try:
            normal = self.surface.normal(state.position)
        except ValueError:
            return self._safe(v, "singular", state)
        f_n = float(normal @ F_c[:3])
        was_in_contact = self.contact.in_contact
        in_contact = self.contact.update(f_n)
        ref = self._refs.build(state, target, normal if in_contact else None, F_c, f_n, rotation)
        bounds = self._bounds(state)
        # the QP path without fast path or supervisor needs the closed form only to fall back
        lazy = self.solver_name == "qp" and not self.fast_path and self.supervisor is None
        tau_cf = None if lazy else self._closed_form(state, ref)
        if not lazy and tau_cf is None:
            return self._safe(v, "singular", state)
        if self.solver_name == "qp" and self.supervisor is not None:
            cf_binds = bounds.outside(tau_cf)
            error = abs(f_n - float(target.force)) if in_contact else 0.0
            reason = self._supervise(cf_binds, error, in_contact, was_in_contact)
            if reason is not None:
                cmd = self._clipped(tau_cf, state, ref, bounds, "fallback", reason)
                self._sup_binding = bool(cmd.active)
                return cmd
        if self.solver_name == "closed-form":
            return self._clipped(tau_cf, state, ref, bounds, "clipped", None, "closed_form")
        cmd = self._solve_qp(state, ref, bounds, tau_cf)
        self._sup_binding = bool(cmd.active)
        return cmd

    # ------------------------------------------------------------------ internals
    def _clipped(
        self,
        tau_cf: np.ndarray,
        state: RobotState,
        ref: Reference,
        bounds: Bounds,
        status: str,
        fault: str | None,
        unclipped_status: str | None = None,
    ) -> Command:
        """The closed form clipped to the limits, the clipped sides named and every level short;
        unchanged (status ``unclipped_status``, default ``status``) when it fits them."""
        lo_hit = tau_cf < bounds.tau_lo
        hi_hit = tau_cf > bounds.tau_hi
        if not (lo_hit.any() or hi_hit.any()):
            status = status if unclipped_status is None else unclipped_status
            return self._finish(tau_cf, ref, status, (), (), fault, 0, ref.f_star)
        tau = np.clip(tau_cf, bounds.tau_lo, bounds.tau_hi)
        clipped = tuple(
            [bounds.tau_lo_names[i] for i in np.flatnonzero(lo_hit)]
            + [bounds.tau_hi_names[i] for i in np.flatnonzero(hi_hit)]
        )
        x = self.formulation.point(tau, state, ref)
        f_cmd = self.formulation.contact_force(x, state, ref) if ref.normal is not None else 0.0
        levels = self._present_levels(ref)
        return self._finish(tau, ref, status, clipped, levels, fault, 0, f_cmd)

    def _supervise(
        self, cf_binds: bool, error: float, in_contact: bool, was_in_contact: bool
    ) -> str | None:
        """Update the supervisor's hysteresis; the fallback's fault while it is on, else None."""
        sup = self.supervisor
        assert sup is not None
        bad = in_contact and error > sup.force_error
        binding = cf_binds or self._sup_binding
        if self._sup_reason is None:
            self._sup_bad = self._sup_bad + 1 if bad and binding else 0
            if self._sup_bad >= sup.enter_ticks:
                self._sup_reason = "force_error"
            elif sup.lift_off and was_in_contact and not in_contact and binding:
                self._sup_reason = "lift_off"
            if self._sup_reason is not None:
                self._sup_calm = 0
        else:
            self._sup_calm = self._sup_calm + 1 if not (cf_binds or bad) else 0
            if self._sup_calm >= sup.exit_ticks:
                self._sup_reason, self._sup_bad = None, 0
        return self._sup_reason

    def _present_levels(self, ref: Reference) -> tuple[str, ...]:
        dims = self.formulation.dims(ref.normal is not None)
        return tuple(dims.level_rows)

    def _check_target(self, target: Target) -> tuple[np.ndarray, np.ndarray | None] | None:
        x_d = _vector(target.position, (3,), "target.position")
        arrays = [x_d]
        for name in ("velocity", "acceleration", "angular_velocity"):
            value = getattr(target, name)
            if value is not None:
                arrays.append(_vector(value, (3,), f"target.{name}"))
        rotation = None
        if self.m == 6:
            if target.rotation is None:
                raise ValueError("target.rotation is required with task='pose'")
            rotation = _vector(target.rotation, (3, 3), "target.rotation")
            arrays.append(rotation)
        force = float(target.force)
        if not all(np.isfinite(a).all() for a in arrays) or not np.isfinite(force):
            return None
        if force < 0:
            raise ValueError(f"target.force must be >= 0 (N), got {force}")
        return x_d, rotation

    def _bounds(self, state: RobotState) -> Bounds:
        lim = self.torque_limits
        if self.rate is None and not self.joint_limits:  # the same every tick
            return self._static_bounds
        lo, hi = -lim.copy(), lim.copy()
        lo_names, hi_names = list(self._lo_names), list(self._hi_names)
        if self.rate is not None and self._tau_prev is not None:
            r_lo = self._tau_prev - self.rate * self.dt
            r_hi = self._tau_prev + self.rate * self.dt
            for i in np.flatnonzero(r_lo > lo):
                lo_names[i] = self._rate_names[i]
            for i in np.flatnonzero(r_hi < hi):
                hi_names[i] = self._rate_names[i]
            lo, hi = np.maximum(lo, r_lo), np.minimum(hi, r_hi)
        bounds = Bounds(lo, hi, lo_names, hi_names, max_force=self.max_force)
        if self.joint_limits:
            self._joint_bounds(state, bounds)
        return bounds

    def _joint_bounds(self, state: RobotState, bounds: Bounds) -> None:
        """q̈ bounds that keep q̇ within ±v_max next tick and q within its limits over a horizon."""
        r = self.robot
        q, v, dt, hz = state.q, state.v, self.dt, self.horizon
        v_lo, v_hi = (-r.velocity_limit - v) / dt, (r.velocity_limit - v) / dt
        p_lo = 2.0 * (r.position_lower - q - v * hz) / hz**2
        p_hi = 2.0 * (r.position_upper - q - v * hz) / hz**2
        lo, hi = np.maximum(v_lo, p_lo), np.minimum(v_hi, p_hi)
        bad = lo > hi  # already beyond a position limit: keep the velocity bound only
        lo[bad], hi[bad] = v_lo[bad], v_hi[bad]
        bounds.qdd_lo, bounds.qdd_hi = lo, hi
        bounds.qdd_lo_names = [
            (f"q_min[{i}]" if p_lo[i] >= v_lo[i] and not bad[i] else f"v_min[{i}]")
            for i in range(self.n)
        ]
        bounds.qdd_hi_names = [
            (f"q_max[{i}]" if p_hi[i] <= v_hi[i] and not bad[i] else f"v_max[{i}]")
            for i in range(self.n)
        ]

    def _closed_form(self, state: RobotState, ref: Reference) -> np.ndarray | None:
        """The law's τ, or None where it is undefined (singular J: a fault)."""
        try:
            tau = self._law(state, ref).tau
        except np.linalg.LinAlgError:
            return None
        return tau if np.isfinite(tau).all() else None

    def _solve_qp(
        self, state: RobotState, ref: Reference, bounds: Bounds, tau_cf: np.ndarray | None
    ) -> Command:
        form = self.formulation
        contact = ref.normal is not None
        self.last_problem = self.last_solution = None
        if (
            self.fast_path
            and tau_cf is not None
            and self._closed_form_feasible(tau_cf, state, ref, bounds)
        ):
            return self._finish(tau_cf, ref, "fast_path", (), (), None, 0, ref.f_star)
        try:
            problem = form.build(state, ref, bounds, self.weights)
        except np.linalg.LinAlgError:
            return self._safe(state.v, "singular", state)
        result = self._solvers[contact].solve(problem)
        self.last_problem, self.last_solution = problem, result.x
        active: tuple[str, ...] = ()
        f_cmd, short = 0.0, False
        if result.ok:
            x = result.x
            active = tuple(name for name in result.active if name)
            f_cmd = form.contact_force(x, state, ref)
            # the unilateral and max-force bounds are part of the design, not a shortfall
            f_max = np.inf if self.max_force is None else self.max_force
            short = contact and abs(f_cmd - min(max(ref.f_star, 0.0), f_max)) > self.force_tolerance
        # the closed form is needed to fall back and to tell which levels are short
        needed = (
            not result.ok or active or result.status != "solved" or (short and self.force_fallback)
        )
        if tau_cf is None and needed:
            tau_cf = self._closed_form(state, ref)
            if tau_cf is None:
                return self._safe(state.v, "singular", state)
        if not result.ok:
            clipped = np.clip(tau_cf, bounds.tau_lo, bounds.tau_hi)
            levels = self._present_levels(ref)
            return self._finish(
                clipped, ref, "fallback", (), levels, "solver_failure", result.iterations, 0.0
            )
        if active or result.status != "solved":
            x_cf = form.point(tau_cf, state, ref)
            degraded, residuals = self._degraded(problem, result.level_residuals, x_cf)
        else:  # no inequality binds: the optimum is the closed form's, no level is short
            degraded = ()
            names = (lv.name for lv in problem.levels)
            residuals = dict(zip(names, result.level_residuals, strict=True))
        fault = "force_level" if short else None
        if short and self.force_fallback:
            tau = np.clip(tau_cf, bounds.tau_lo, bounds.tau_hi)
            return self._finish(
                tau, ref, "fallback", active, degraded, fault, result.iterations, f_cmd, residuals
            )
        tau = np.clip(form.torque(x, state, ref), bounds.tau_lo, bounds.tau_hi)  # tolerance only
        return self._finish(
            tau, ref, "qp", active, degraded, fault, result.iterations, f_cmd, residuals
        )

    def _closed_form_feasible(
        self, tau_cf: np.ndarray, state: RobotState, ref: Reference, bounds: Bounds
    ) -> bool:
        """Whether the closed form meets every inequality (then it is the QP's optimum)."""
        if bounds.outside(tau_cf):
            return False
        if ref.normal is not None and (
            ref.f_star < 0.0 or (self.max_force is not None and ref.f_star > self.max_force)
        ):
            return False
        if self.joint_limits:
            evaluation = self.formulation.evaluate(
                self.formulation.point(tau_cf, state, ref), state, ref, bounds
            )
            return evaluation.violation() <= 0.0
        return True

    @staticmethod
    def _degraded(
        problem: Problem, residuals_x: tuple[float, ...], x_cf: np.ndarray
    ) -> tuple[tuple[str, ...], dict[str, float]]:
        """Levels whose residual at the solution exceeds the closed form's residual at x_cf
        by more than 1e-6 (1 + ‖b‖) (the closed form's residual is computed only then)."""
        degraded = []
        residuals = {}
        for level, r in zip(problem.levels, residuals_x, strict=True):
            residuals[level.name] = r
            tol = 1e-6 * (1.0 + float(np.linalg.norm(level.b)))
            if r > tol and r > float(np.linalg.norm(level.A @ x_cf - level.b)) + tol:
                degraded.append(level.name)
        return tuple(degraded), residuals

    def _finish(
        self,
        tau: np.ndarray,
        ref: Reference,
        status: str,
        active: tuple[str, ...],
        degraded: tuple[str, ...],
        fault: str | None,
        iterations: int,
        f_cmd: float,
        residuals: dict[str, float] | None = None,
    ) -> Command:
        self._tau_prev = tau
        return Command(
            tau=tau,
            mode="contact" if ref.normal is not None else "free",
            active=active,
            degraded=degraded,
            fault=fault,
            status=status,
            solver="closed-form" if self.solver_name == "closed-form" else self.backend,
            iterations=iterations,
            f_n=ref.f_n,
            f_star=ref.f_star,
            f_cmd=f_cmd,
            residuals=residuals or {},
        )

    def _safe(self, v: np.ndarray, fault: str, state: RobotState | None = None) -> Command:
        """Gravity compensation plus inertia-scaled joint damping, τ = g − d M q̇, clipped to the
        torque limits; without a usable q, the last good tick's g and M."""
        state = self._last_state if state is None else state
        if state is not None:
            g, M = self._states.gravity(state.q), state.M
        else:
            g, M = np.zeros(self.n), np.zeros((self.n, self.n))
        damping = -self.safe_damping * (M @ np.where(np.isfinite(v), v, 0.0))
        tau = np.clip(g + damping, -self.torque_limits, self.torque_limits)
        if self._tau_prev is not None and self.rate is not None:
            step = self.rate * self.dt
            tau = np.clip(tau, self._tau_prev - step, self._tau_prev + step)
        self._tau_prev = tau
        return Command(tau=tau, mode=self.mode, fault=fault, status="safe", solver="safe")
