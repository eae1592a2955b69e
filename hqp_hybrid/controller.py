"""HybridController: one call per control tick, ``step(q, v, wrench, target) -> Command``."""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import numpy as np

from hqp_hybrid import _kernels, _validate
from hqp_hybrid.bounds import Bounds, BoundsBuilder
from hqp_hybrid.config import Gains, Target
from hqp_hybrid.contact import ContactMonitor
from hqp_hybrid.contact_loss import ContactLossPolicy
from hqp_hybrid.errors import InvalidArgument, _Singular
from hqp_hybrid.fallback import clipped_command, safe_torque
from hqp_hybrid.force_integral import ForceIntegral
from hqp_hybrid.formulation import FORMULATIONS, TickProblem
from hqp_hybrid.laws import LAWS, ReferenceBuilder
from hqp_hybrid.limits import ForceLimit, Limit, TorqueLimit
from hqp_hybrid.margin import TorqueMargin, gravity_margin
from hqp_hybrid.normal_estimate import NormalEstimator
from hqp_hybrid.options import (
    TASK_DIMS,
    ContactLossOptions,
    ContactOptions,
    ControllerConfig,
    IntegralOptions,
    NormalEstimateOptions,
    QPOptions,
    SafetyOptions,
    SensingOptions,
    Strict,
    Supervisor,
    Weighted,
)
from hqp_hybrid.output import Command, with_changes
from hqp_hybrid.qp_path import QPPath
from hqp_hybrid.robot import Robot
from hqp_hybrid.sensing import Conditioned, Continuity, WrenchConditioner
from hqp_hybrid.state import RobotState, StateComputer
from hqp_hybrid.supervisor import SupervisorMonitor
from hqp_hybrid.surfaces import Plane, Surface
from hqp_hybrid.tick import Tick

_EPS_NORMAL = 1e-12
_DEFAULT_SENSING = SensingOptions()
_DEFAULT_INTEGRAL = IntegralOptions()
_DEFAULT_CONTACT_LOSS = ContactLossOptions()


class HybridController:
    """Hybrid position/force controller of one arm on one surface.

    Each tick the tool's motion is controlled in the surface's tangent space (S_p = I − ννᵀ) and
    its force along the outward normal ν (S_f = ννᵀ), either by a closed-form law (``solver=
    "closed-form"``: law K or law D, clipped to the torque limits) or by that law's QP
    (``solver="qp"``), which keeps the torque limits, the unilateral force and the optional
    bounds as hard constraints and reduces exactly to the law when none binds. See
    ``docs/design.md`` for the math.

    Args:
        robot: The arm (:meth:`Robot.load` or :meth:`Robot.from_urdf`). Its pinocchio model is
            read here (the tick's compiled pass rebuilds it): build a new controller after
            changing the model, e.g. a tool's mass added to the last link.
        surface: Implicit surface φ(x) of the tool centre; ν(x) is its outward normal.
        gains: :class:`Gains`; None gives the law's measured set (``DEFAULT_GAINS[law]``).
        law: ``"D"`` (operational space, default) or ``"K"`` (kinematic null space).
        task: ``"pose"`` (m = 6, default; the target must give a rotation) or ``"position"``
            (m = 3).
        solver: ``"qp"`` (default) or ``"closed-form"``.
        priorities: ``"strict"`` (default: force > motion > posture), ``"weighted"``, or a
            :class:`Strict` (level order) / :class:`Weighted` (weights) object.
        q_posture: Posture target q₀ (rad), shape (nq,); default ``robot.q_home``.
        torque_limits: Symmetric limits (N·m), shape (nv,); default ``robot.effort_limit``.
        max_force: Hard bound on the model's contact force f ≤ f_max (N); None for none.
        contact_threshold: Enter contact when f_n > this (N, default 1); the same as
            ``contact=ContactOptions(threshold=...)`` (give one of the two).
        limits: Further limits: :class:`TorqueRateLimit`, :class:`JointLimits`.
        qp: :class:`QPOptions` (backend, fast path, solver settings); ``solver="qp"`` only.
        contact: :class:`ContactOptions` (threshold, release ratio).
        safety: :class:`SafetyOptions` (force-level fault and fallback, safe-command damping,
            error clamps).
        supervisor: A :class:`Supervisor` (``solver="qp"`` only): falls back to the clipped
            closed form while the measured contact shows over-demand; None (default) = off.
        sensing: :class:`SensingOptions`, the wrench conditioning (low-pass, outliers, stale
            stream, hold-last, bias); on by default, None turns it off.
        integral: :class:`IntegralOptions`, the anti-windup of the force integral
            (``Gains.ki``).
        contact_loss: :class:`ContactLossOptions`, the re-approach after a lost contact and
            the unknown-face guard; on by default, None turns it off.
        normal_estimate: :class:`NormalEstimateOptions` to estimate the real surface's normal
            from the wrench and the motion (:attr:`normal_estimate`); None (default): off.
        dt: Control period (s), for the torque-rate and joint limits, the filter and the
            integral.

    Raises:
        InvalidArgument (a ValueError): a value is out of range, or options that contradict
            each other (the message names them).
        InvalidType (a TypeError): an argument has the wrong type.
        SolverNotFound (a ValueError): the QP backend is unknown or not installed.
    """

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        gains: Gains | None = None,
        law: str = "D",
        task: str = "pose",
        solver: str = "qp",
        priorities: str | Strict | Weighted = "strict",
        q_posture: Sequence[float] | np.ndarray | None = None,
        torque_limits: Sequence[float] | np.ndarray | None = None,
        max_force: float | None = None,
        contact_threshold: float | None = None,
        *,
        limits: Sequence[Limit] = (),
        qp: QPOptions | None = None,
        contact: ContactOptions | None = None,
        safety: SafetyOptions | None = None,
        supervisor: Supervisor | None = None,
        sensing: SensingOptions | None = _DEFAULT_SENSING,
        integral: IntegralOptions = _DEFAULT_INTEGRAL,
        contact_loss: ContactLossOptions | None = _DEFAULT_CONTACT_LOSS,
        normal_estimate: NormalEstimateOptions | None = None,
        dt: float = 1e-3,
    ) -> None:
        config = ControllerConfig(
            gains=gains,
            law=law,
            task=task,
            solver=solver,
            priorities=priorities,
            torque_limits=torque_limits,
            max_force=max_force,
            contact_threshold=contact_threshold,
            limits=tuple(limits),
            qp=qp,
            contact=contact,
            safety=safety,
            supervisor=supervisor,
            sensing=sensing,
            integral=integral,
            contact_loss=contact_loss,
            normal_estimate=normal_estimate,
            dt=dt,
        )
        self._setup(robot, surface, config, q_posture)

    @classmethod
    def from_config(
        cls,
        robot: Robot,
        surface: Surface,
        config: ControllerConfig,
        q_posture: Sequence[float] | np.ndarray | None = None,
    ) -> HybridController:
        """A controller with every option from ``config`` (see :class:`ControllerConfig`)."""
        _validate.instance(config, ControllerConfig, "config")
        ctrl = cls.__new__(cls)
        ctrl._setup(robot, surface, config, q_posture)
        return ctrl

    def _setup(
        self,
        robot: Robot,
        surface: Surface,
        config: ControllerConfig,
        q_posture: Sequence[float] | np.ndarray | None,
    ) -> None:
        _validate.instance(robot, Robot, "robot")
        _validate.instance(surface, Surface, "surface")
        m = TASK_DIMS[config.task]
        if m > robot.nv:
            raise InvalidArgument(
                f"task {config.task!r} needs at least {m} joints, robot has {robot.nv}"
            )
        self.robot = robot
        self.surface = surface
        # a plane's normal is the same everywhere (and read-only)
        self._plane_normal = surface.unit_normal if type(surface) is Plane else None
        self.config = config
        self.m = m
        self.n = robot.nv
        self._law = LAWS[config.law]
        self._states = StateComputer(robot, m)
        self.contact = ContactMonitor(config.resolved_contact())
        self._supervisor = (
            None if config.supervisor is None else SupervisorMonitor(config.supervisor)
        )
        self._gains = config.resolved_gains()
        self._margin = TorqueMargin(robot, self._gains.km)
        # the URDF's joint speed limits (rad/s), a joint without one (0 or inf) never flagged,
        # and its position limits (rad, m) on the coordinates of one-coordinate joints (a
        # continuous joint's cos/sin pair, or a joint without limits, never flagged)
        self._speed_limit = np.array(
            [lim if math.isfinite(lim) and lim > 0.0 else math.inf
             for lim in robot.velocity_limit.tolist()]
        )  # fmt: skip
        self._q_min, self._q_max = _position_limits(robot)
        sensing = config.sensing
        self._sensing = None if sensing is None else WrenchConditioner(sensing, config.dt)
        self._continuity = Continuity(
            (SensingOptions() if sensing is None else sensing).continuity, config.dt
        )
        lowpass = None
        if sensing is not None and sensing.cutoff_hz is not None:
            lowpass = (sensing.cutoff_hz, sensing.order)
        self._integral = ForceIntegral(self._gains.ki, config.integral, config.dt, lowpass)
        loss = config.contact_loss
        self._loss = None if loss is None else ContactLossPolicy(loss, config.dt)
        est = config.normal_estimate
        self._normals = None if est is None else NormalEstimator(est, config.dt)
        self._qp = config.resolved_qp()
        self._safety = config.resolved_safety()
        self._q_posture = robot.q_home.copy()
        self._refs: ReferenceBuilder
        self.set_posture(robot.q_home if q_posture is None else q_posture)
        for lim in config.limits:
            lim.check(robot)
        qdd_limits = any(lim.space == "qdd" for lim in config.limits)
        self.formulation = FORMULATIONS[config.law](self.n, m, config.priorities, qdd_limits)
        self._qp_path = (
            QPPath(self.formulation, self._qp, self._safety, qdd_limits)
            if config.solver == "qp"
            else None
        )
        self._backend = self._qp.backend if config.solver == "qp" else "closed-form"
        self.set_torque_limits(
            robot.effort_limit if config.torque_limits is None else config.torque_limits
        )
        self._tau_prev: np.ndarray | None = None
        self._continuous = False
        self._resume = False  # the last tick sent the safe command for a lost wrench
        self._flags: tuple[str, ...] = ()
        self._f_d = 0.0
        self._last_state: RobotState | None = None  # for the safe command when q is unusable
        self._height_of: RobotState | None = None  # the state whose φ(x) _height_value is
        self._height_value = 0.0

    # ------------------------------------------------------------------ parameters
    @property
    def gains(self) -> Gains:
        """The gains in use (change them with :meth:`set_gains`)."""
        return self._gains

    @property
    def q_posture(self) -> np.ndarray:
        """The posture target q₀ (rad), a read-only copy (change it with :meth:`set_posture`)."""
        out = self._q_posture.copy()
        out.flags.writeable = False
        return out

    @property
    def torque_limits(self) -> np.ndarray:
        """The symmetric torque limits (N·m), read-only (change them with
        :meth:`set_torque_limits`)."""
        return self._torque_limit.limits

    @property
    def law(self) -> str:
        """``"D"`` or ``"K"``."""
        return self.config.law

    @property
    def task(self) -> str:
        """``"pose"`` or ``"position"``."""
        return self.config.task

    @property
    def solver(self) -> str:
        """``"qp"`` or ``"closed-form"``."""
        return self.config.solver

    @property
    def last_problem(self) -> TickProblem | None:
        """The last tick's QP problem (None on a fast-path, clipped or safe tick). Its arrays are
        the formulation's buffers, filled again by the next tick in the same contact mode: copy
        what must outlive the tick."""
        return None if self._qp_path is None else self._qp_path.last_problem

    @property
    def last_solution(self) -> np.ndarray | None:
        """The last tick's QP solution x (None where there was no solve, or it failed)."""
        return None if self._qp_path is None else self._qp_path.last_solution

    @property
    def mode(self) -> str:
        """Current contact mode, ``"free"`` or ``"contact"``."""
        return "contact" if self.contact.in_contact else "free"

    def set_gains(self, gains: Gains) -> None:
        """Use ``gains`` from the next tick on."""
        _validate.instance(gains, Gains, "gains")
        self._gains = gains
        self._integral.ki = gains.ki
        self._margin = TorqueMargin(self.robot, gains.km)
        self._make_references()

    def set_posture(self, q_posture: Sequence[float] | np.ndarray) -> None:
        """Use the posture target ``q_posture`` (rad, shape (nq,)) from the next tick on."""
        self._q_posture = _validate.finite_vector(q_posture, (self.robot.nq,), "q_posture")
        self._make_references()

    def set_torque_limits(self, torque_limits: Sequence[float] | np.ndarray) -> None:
        """Use the symmetric torque limits ``torque_limits`` (N·m, shape (nv,)) from the next
        tick on, for the QP, the clipped closed form and the safe command alike."""
        limit = TorqueLimit(torque_limits)
        limit.check(self.robot)
        self._torque_limit = limit
        limits: list[Limit] = [limit, *self.config.limits]
        if self.config.max_force is not None:
            limits.append(ForceLimit(self.config.max_force))
        self._bounds = BoundsBuilder(self.robot, limits, self.config.dt)

    def _make_references(self) -> None:
        safety = self._safety
        self._refs = ReferenceBuilder(
            self._gains, self.m, self._q_posture, safety.max_error, safety.max_rotation_error
        )

    def reset(self) -> None:
        """Back to free mode, forgetting the previous torque, the supervisor's history, the
        wrench filter and the force integral (not the learned sensor bias)."""
        self.contact.reset()
        self._tau_prev = None
        if self._supervisor is not None:
            self._supervisor.reset()
        self._restart_stream()

    def tare(self) -> None:
        """Take the current filtered wrench reading as the sensor's zero (the tool free of
        contact); needs the conditioning on (``sensing``) and at least one tick."""
        if self._sensing is None:
            raise InvalidArgument("tare() needs the wrench conditioning (sensing=None is off)")
        self._sensing.tare()

    @property
    def sensor_bias(self) -> np.ndarray:
        """The sensor offset subtracted from each reading (N, N·m; world frame, shape (6,))."""
        return np.zeros(6) if self._sensing is None else self._sensing.bias.copy()

    @property
    def force_integral(self) -> float:
        """The force loop's integral term k_i ∫(f_d − f_n) dt (N) that f* carries."""
        return self._integral.value

    @property
    def normal_estimate(self) -> np.ndarray | None:
        """The estimated outward normal of the real surface (world frame, unit), within
        ``NormalEstimateOptions.max_angle`` of the model's; None when off or not yet in contact."""
        return None if self._normals is None else self._normals.estimate

    def _restart_stream(self) -> None:
        self._continuity.reset()
        self._new_stream()

    def _new_stream(self) -> None:
        self._integral.reset()
        if self._sensing is not None:
            self._sensing.reset()
        if self._loss is not None:
            self._loss.reset()
        if self._normals is not None:
            self._normals.reset()

    # ------------------------------------------------------------------ the tick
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
            command (gravity compensation plus joint damping, clipped) with ``fault`` set; so
            does a singular model (``fault="singular"``).

        Raises:
            InvalidArgument, InvalidType: wrong shapes or types (programming errors).
        """
        q = _validate.vector(q, (self.robot.nq,), "q")
        v = _validate.vector(v, (self.n,), "v")
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape not in ((3,), (6,)):
            raise InvalidArgument(f"wrench must have shape (3,) or (6,), got {wrench.shape}")
        _validate.instance(target, Target, "target")
        if self.m == 6 and target.rotation is None:
            raise InvalidArgument("target.rotation is required with task='pose'")
        if not _validate.finite(q):
            cmd = self._safe(None, v, "nonfinite_q")
        elif not _validate.finite(v):
            cmd = self._safe(self._states.compute(q, np.zeros(self.n)), v, "nonfinite_v")
        else:
            state = self._states.compute(q, v)
            cond = self._condition(state, wrench)
            if cond.wrench is None:
                self._resume = True
                cmd = with_changes(
                    self._safe(state, v, cond.fault or "nonfinite_wrench"), flags=cond.flags
                )
            elif not _finite_target(target):
                cmd = self._safe(state, v, "nonfinite_target")
            else:
                self._flags, self._f_d = (), target.force
                try:
                    cmd = self._control(state, cond.wrench, target)
                except _Singular:
                    cmd = self._safe(state, v, "singular")
                cmd = self._after_control(cmd, cond)
        # (a NaN compares False: the nonfinite_q / _v command is not flagged for it)
        limits = _kernels.joint_flags(q, v, self._q_min, self._q_max, self._speed_limit)
        if limits:
            names = ("joint_speed",) * (limits & 1) + ("joint_position",) * (limits >> 1 & 1)
            cmd = with_changes(cmd, flags=(*cmd.flags, *names))
        self._tau_prev = cmd.tau
        return cmd

    def _condition(self, state: RobotState, wrench: np.ndarray) -> Conditioned:
        """The wrench the tick uses (shape (6,)), after the conditioning when it is on."""
        if wrench.shape[0] == 6:
            raw = wrench.copy()  # the caller's buffer is not ours
        else:
            raw = np.zeros(6)
            raw[:3] = wrench
        self._continuous = self._continuity.check(state.q, state.v)
        if not self._continuous:
            self._new_stream()
        if self._sensing is None:
            if _validate.finite(raw):
                return Conditioned(raw)
            return Conditioned(None, (), "nonfinite_wrench")
        try:
            distance = self._height(state)
        except (ValueError, ArithmeticError):
            distance = 0.0
        if not math.isfinite(distance):
            distance = 0.0
        return self._sensing.update(raw, self.contact.in_contact, distance)

    def _after_control(self, cmd: Command, cond: Conditioned) -> Command:
        """The force integral's update after a tick, and the tick's flags."""
        binding = bool(cmd.active) or cmd.status in ("fallback", "safe") or bool(self._flags)
        frozen = binding or not cond.trusted
        in_contact = cmd.mode == "contact"
        self._integral.update(self._f_d, cmd.f_n, in_contact, frozen)
        flags = (*cond.flags, *self._flags)
        if frozen and in_contact and self._integral.ki > 0.0:
            flags = (*flags, "integral_frozen")
        if cond.fault is not None and cmd.fault is None:
            cmd = with_changes(cmd, fault=cond.fault)
        return with_changes(cmd, flags=flags) if flags else cmd

    def _control(self, state: RobotState, wrench: np.ndarray, target: Target) -> Command:
        """The tick with finite inputs: contact mode, references, bounds, then the law or QP."""
        self._last_state = state
        F_c = wrench[: self.m]  # a view, read only (the conditioned wrench has all six entries)
        normal = self._normal(state.position)
        (nx, ny, nz), (fx, fy, fz) = normal.tolist(), wrench[:3].tolist()
        f_n = nx * fx + ny * fy + nz * fz  # plain floats: three products
        was_in_contact = self.contact.in_contact
        target_in = target
        if self._sensing is not None:  # a noisy sensor raises the threshold (never lowers it)
            self.contact.raise_threshold(
                self._sensing.contact_threshold(self.contact.base_threshold)
            )
        in_contact = self.contact.update(f_n)
        if self._resume and self._loss is not None:  # resume from the measured force
            self._loss.start_ramp(f_n)
        self._resume = False
        push = self._margin.push(state.q, self._torque_limit.limits)
        bounds = self._bounds(state, self._tau_prev)
        held = self.contact.held  # the last release was refused, and none went through since
        modes = (was_in_contact and self._continuous, in_contact)
        releasing = modes == (True, False) and self._qp_path is not None
        if releasing:  # only a tool at the surface rests on it: not higher than rest_height
            # (from there contact mode's rigid row would let a capped arm fall: Panda 0.18×
            # re-touched at 244 N from 2.4 mm), nor deeper than the contact-loss band (there the
            # surface is missing)
            band = self._loss.options if self._loss is not None else _DEFAULT_CONTACT_LOSS
            height = self._height(state)
            releasing = -band.depth <= height <= self.contact.rest_height
        loss = copy.copy(self._loss) if releasing else None  # its state before this tick
        tick, target = self._tick(state, target, wrench, F_c, normal, f_n, modes, push, bounds)
        # pressing (not letting go), an arm that cannot hold its own weight here, moving or
        # not, only bounced: free mode's check can pass on the rebound's upward speed alone
        bounced = self._margin.value < 0.0 and target_in.force > self.contact.release
        if releasing and (
            bounced or not self._qp_path.holds_off(tick, held)  # type: ignore[union-attr]
        ):
            # free mode would drop the tool back onto the surface: stay in contact mode
            self.contact.hold()
            in_contact = True
            self._loss = loss
            tick, target = self._tick(
                state, target_in, wrench, F_c, normal, f_n, (True, True), push, bounds
            )
            self._flags = (*self._flags, "release_held")
        if self._normals is not None:
            self._normals.update(F_c[:3], state.twist[:3], normal, in_contact)
        if self._supervisor is not None:
            error = abs(f_n - target.force) if in_contact else 0.0
            binds = tick.bounds.outside(tick.closed_form)
            reason = self._supervisor.update(binds, error, in_contact, was_in_contact)
            if reason is not None:
                cmd = clipped_command(tick, self._backend, "fallback", reason)
                self._supervisor.was_binding = bool(cmd.active)
                return cmd
        if self.config.solver == "closed-form":
            return clipped_command(tick, self._backend, "clipped", None, unclipped="closed_form")
        letting_go = target.force <= self.contact.release
        cmd = self._qp_path.command(tick, letting_go)  # type: ignore[union-attr]
        if self._supervisor is not None:
            self._supervisor.was_binding = bool(cmd.active)
        return cmd

    def _tick(
        self,
        state: RobotState,
        target: Target,
        wrench: np.ndarray,
        F_c: np.ndarray,
        normal: np.ndarray,
        f_n: float,
        modes: tuple[bool, bool],
        push: np.ndarray | None,
        bounds: Bounds,
    ) -> tuple[Tick, Target]:
        """This tick's problem in the mode ``modes[1]`` (``modes``: contact mode on the
        previous tick, when this one follows it, and on this one), after the contact-loss
        policy; returns it with the target the law gets (sets the tick's flags and f_d).
        ``F_c`` is the wrench in the task's dimension (not modified)."""
        in_contact = modes[1]
        self._flags = ()
        if self._loss is not None:
            heights = (
                self._height(state),
                float(self.surface.phi(target.position)),
            )
            adjusted = self._loss.adjust(
                target, wrench, state.position, normal, heights, modes, self.contact.threshold
            )
            target, self._flags = adjusted.target, adjusted.flags
            F_c = adjusted.wrench[: self.m]  # (the policy's own array when it replaced it)
        self._f_d = target.force
        ref = self._refs.build(
            state,
            target,
            normal if in_contact else None,
            F_c,
            f_n,
            target.rotation,
            posture_push=push,
            integral=self._integral.value if in_contact else 0.0,
        )
        tick = Tick(state, ref, bounds, self._law, self.formulation, self._margin.value)
        return tick, target

    def _height(self, state: RobotState) -> float:
        """φ(x) of this tick's tool centre (m), computed once per state."""
        if self._height_of is not state:
            self._height_value = float(self.surface.phi(state.position))
            self._height_of = state
        return self._height_value

    def _normal(self, x: np.ndarray) -> np.ndarray:
        """ν(x); the internal singular signal where ∇φ vanishes or is not finite. A plane's is
        made once (read-only)."""
        if self._plane_normal is not None:
            return self._plane_normal
        grad = np.asarray(self.surface.gradient(x), dtype=float)
        norm = math.hypot(*grad.tolist())
        if not (math.isfinite(norm) and norm >= _EPS_NORMAL):
            raise _Singular("the surface normal is undefined here")
        return grad / norm

    def _safe(self, state: RobotState | None, v: np.ndarray, fault: str) -> Command:
        """The safe command; without a usable q, from the last good tick's g and M."""
        usable = state is not None
        state = self._last_state if state is None else state
        if state is None:
            g, M = np.zeros(self.n), np.zeros((self.n, self.n))
        else:
            g, M = self._states.gravity(state.q), state.M
        bounds = self._bounds(None, self._tau_prev)  # no q̈ rows without a state
        tau = safe_torque(g, M, v, self._safety.safe_damping, bounds)
        margin = gravity_margin(g, self._torque_limit.limits) if usable else float("nan")
        return Command(
            tau=tau,
            mode=self.mode,
            fault=fault,
            status="safe",
            backend="safe",
            torque_margin=margin,
        )


def _finite_target(target: Target) -> bool:
    """Whether every value of ``target`` is finite (one compiled call for its arrays)."""
    return math.isfinite(target.force) and _kernels.all_finite(
        target.position,
        target.velocity,
        target.acceleration,
        target.rotation,
        target.angular_velocity,
    )


def _position_limits(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """The URDF's position limits of each q coordinate that ``"joint_position"`` checks (those
    of joints with one coordinate, nq = nv = 1); ∓inf elsewhere (never flagged)."""
    lo = np.full(robot.nq, -np.inf)
    hi = np.full(robot.nq, np.inf)
    for joint in robot.model.joints[1:]:
        if joint.nq == 1 and joint.nv == 1:
            i = joint.idx_q
            lo[i], hi[i] = robot.position_lower[i], robot.position_upper[i]
    lo[~np.isfinite(lo)] = -np.inf  # (a NaN limit is none)
    hi[~np.isfinite(hi)] = np.inf
    return lo, hi
