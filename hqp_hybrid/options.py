"""Configuration objects of the controller: priorities, QP, contact, safety, supervisor.

Each groups the options of one concern, with the defaults most users want; each checks its own
values when it is made (the error names the field). ``HybridController`` takes them by keyword::

    ctrl = hh.HybridController(
        robot, surface, priorities=hh.Strict(order=("force", "motion", "posture")),
        qp=hh.QPOptions(backend="proxqp"), contact=hh.ContactOptions(threshold=2.0),
        safety=hh.SafetyOptions(max_error=0.01))
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import partial
from types import MappingProxyType

import numpy as np

from hqp_hybrid import _validate
from hqp_hybrid.config import DEFAULT_GAINS, Gains
from hqp_hybrid.errors import InvalidArgument
from hqp_hybrid.limits import ForceLimit, Limit, TorqueLimit
from hqp_hybrid.qp.settings import SolverSettings

#: Task dimension m of each task: translation only, or translation then rotation.
TASK_DIMS: dict[str, int] = {"position": 3, "pose": 6}
#: The closed-form laws: K (kinematic) and D (operational space).
LAW_NAMES: tuple[str, ...] = ("D", "K")
#: ``"qp"`` (the per-tick QP) or ``"closed-form"`` (the law, clipped to the torque limits).
SOLVERS: tuple[str, ...] = ("qp", "closed-form")

#: The controller's task levels, highest priority first by default.
LEVELS: tuple[str, ...] = ("force", "motion", "posture")


@dataclass(frozen=True)
class Strict:
    """Strict priorities: a cascade, each level optimal in the null space of those above.

    Attributes:
        order: A permutation of ``("force", "motion", "posture")``, highest priority first.
    """

    order: tuple[str, ...] = LEVELS

    def __post_init__(self) -> None:
        order = tuple(self.order)
        if sorted(order) != sorted(LEVELS):
            raise InvalidArgument(f"order must be a permutation of {LEVELS}, got {order}")
        object.__setattr__(self, "order", order)


@dataclass(frozen=True)
class Weighted:
    """Weighted priorities: one QP minimising Σ wₖ ½‖Aₖ x − bₖ‖² (the posture residual projected
    into the task null space, so the QP stays exact when nothing binds).

    Attributes:
        weights: A positive weight for each of ``force``, ``motion`` and ``posture``
            (dimensionless; each level's residual is in its own units).
    """

    weights: Mapping[str, float] = field(
        default_factory=lambda: {"force": 1e4, "motion": 1e2, "posture": 1.0}
    )

    def __post_init__(self) -> None:
        weights = dict(self.weights)
        if sorted(weights) != sorted(LEVELS):
            raise InvalidArgument(f"weights must give a weight to each of {LEVELS}, got {weights}")
        for name, w in weights.items():
            _validate.positive(w, f"weights[{name!r}]")
        object.__setattr__(self, "weights", MappingProxyType(weights))

    @property
    def order(self) -> tuple[str, ...]:
        """The levels in decreasing weight (how they are reported)."""
        return LEVELS


Priorities = Strict | Weighted


def priorities_of(value: str | Strict | Weighted) -> Priorities:
    """``"strict"`` → :class:`Strict`, ``"weighted"`` → :class:`Weighted`, objects as given."""
    if isinstance(value, Strict | Weighted):
        return value
    if value == "strict":
        return Strict()
    if value == "weighted":
        return Weighted()
    raise InvalidArgument(
        f"priorities must be 'strict', 'weighted', hh.Strict(...) or hh.Weighted(...), "
        f"got {value!r}"
    )


@dataclass(frozen=True)
class QPOptions:
    """How the per-tick QP is solved (``solver="qp"`` only).

    Attributes:
        backend: ``"daqp"`` (default: measured exact and fastest here), ``"proxqp"``, or
            ``"qpsolvers:<name>"`` for any solver qpsolvers has installed.
        fast_path: Return the closed form without a solve when it meets every inequality (it
            is then the QP's optimum, exactly).
        settings: Numerical settings of the hierarchical solver.
    """

    backend: str = "daqp"
    fast_path: bool = True
    settings: SolverSettings = field(default_factory=SolverSettings)

    def __post_init__(self) -> None:
        _validate.instance(self.backend, str, "backend")
        _validate.instance(self.fast_path, bool, "fast_path")
        _validate.instance(self.settings, SolverSettings, "settings")


@dataclass(frozen=True)
class ContactOptions:
    """Contact-mode hysteresis on the measured normal force f_n = ν · F_c (N).

    Attributes:
        threshold: Enter contact on the first tick with f_n > threshold (N).
        release_ratio: Leave contact when f_n < release_ratio · threshold, in (0, 1).
        rest_height: With ``solver="qp"``, a release is refused while free mode cannot hold
            the tool off the surface and the tool centre is at most this far above the
            modelled surface (m): a capped arm that bounces on the surface after landing on it
            stays in contact mode. Higher up, contact mode would let such an arm fall from
            there, so the release goes through. 0 refuses releases only in the surface.
    """

    threshold: float = 1.0
    release_ratio: float = 0.5
    rest_height: float = 0.001

    def __post_init__(self) -> None:
        _validate.positive(self.threshold, "contact_threshold", "N")
        ratio = _validate.number(self.release_ratio, "release_ratio")
        if not 0.0 < ratio < 1.0:
            raise InvalidArgument(f"release_ratio must lie in (0, 1), got {ratio}")
        _validate.nonnegative(self.rest_height, "rest_height", "m")


@dataclass(frozen=True)
class SafetyOptions:
    """What the controller does when it cannot do what it was asked.

    Attributes:
        force_tolerance: A QP force level short by more than this (N) is a fault
            (``"force_level"``).
        force_fallback: On a force-level fault, send the clipped closed form instead of the QP's
            torque (never worse than clipping).
        safe_damping: Damping rate d (1/s) of the safe command τ = g(q) − d M(q) q̇, scaled by
            the inertia so that it is stable at 1 kHz on light wrists too (needs d·dt < 2).
        max_error: Clamp of the translation error ‖e‖ (m) before the gains; None for none. It
            bounds the motion demand after a limit cost tracking, a lift-off or a jump of the
            target, and changes nothing while the error is below it.
        max_rotation_error: The same for the rotation error (rad).
    """

    force_tolerance: float = 0.5
    force_fallback: bool = True
    safe_damping: float = 10.0
    max_error: float | None = None
    max_rotation_error: float | None = None

    def __post_init__(self) -> None:
        _validate.nonnegative(self.force_tolerance, "force_tolerance", "N")
        _validate.instance(self.force_fallback, bool, "force_fallback")
        _validate.nonnegative(self.safe_damping, "safe_damping", "1/s")
        if self.max_error is not None:
            _validate.positive(self.max_error, "max_error", "m")
        if self.max_rotation_error is not None:
            _validate.positive(self.max_rotation_error, "max_rotation_error", "rad")


@dataclass(frozen=True)
class Supervisor:
    """A floor under the QP in over-demand: never worse than clipping (``solver="qp"`` only).

    The supervisor watches what the model cannot see, the *measured* contact: on entry it sends
    the closed form clipped to the limits (``cmd.status == "fallback"``) with ``cmd.fault`` naming
    why, and it goes back to the QP once the closed form has fitted the limits for a while.

    Attributes:
        force_error: Measured |f_n − f_d| in contact (N) above which a tick counts as bad.
        enter_ticks: Consecutive bad ticks, with a limit binding, that enter the fallback
            (fault ``"force_error"``).
        lift_off: Enter at once (fault ``"lift_off"``) when contact is lost on a tick where a
            limit binds (the QP "letting go").
        exit_ticks: Consecutive ticks with the closed form inside the limits and the force error
            below ``force_error`` that leave the fallback (there the QP's optimum is the closed
            form, so the hand-back is smooth).

    The defaults are the over-demand case's of ``examples/panda_torque_limits.py`` (measured:
    never worse than clipping there). They also trip where the QP would have won (the onset of
    both cases looks the same in the measured force): leave it off when the limits can carry the
    task.
    """

    force_error: float = 0.5
    enter_ticks: int = 2
    lift_off: bool = True
    exit_ticks: int = 300

    def __post_init__(self) -> None:
        _validate.positive(self.force_error, "supervisor.force_error", "N")
        _validate.count(self.enter_ticks, "supervisor.enter_ticks")
        _validate.count(self.exit_ticks, "supervisor.exit_ticks")
        _validate.instance(self.lift_off, bool, "supervisor.lift_off")


@dataclass(frozen=True)
class SensingOptions:
    """How the measured wrench is conditioned before the controller uses it
    (:class:`hqp_hybrid.sensing.WrenchConditioner`; docs/design.md#wrench-conditioning).

    The filter, the outlier test and the learned bias carry over between consecutive ticks of
    one motion only: a tick whose q does not follow from the last tick's (q, q̇) within
    ``continuity`` restarts them, so a caller that feeds unrelated states (a test, a new motion
    after a pause) gets the reading as it is.

    Attributes:
        cutoff_hz: Cut-off (Hz) of the Butterworth low-pass on F_c; None: no filter. Its delay
            at low frequency is ``WrenchConditioner.delay`` (s): 3.2 ms for the default.
        order: Order of the low-pass (1 or 2).
        outlier_force: A reading whose force differs from the filtered estimate by more than
            this (N) is not believed (flag ``"wrench_outlier"``): the estimate is held.
        outlier_ticks: At most this many consecutive readings are rejected; the next one is
            believed (a real step of the force) and the filter restarts there. In free mode
            within ``free_distance`` of the modelled surface a jump is believed at once (the
            touchdown's impact).
        stale_ticks: In contact, this many identical readings in a row mean the stream is stale
            (flag ``"wrench_stale"``): the estimate is held. In free space, and for a reading
            of exactly 0, a live reading may repeat exactly, so staleness is not tested there.
        hold_time: Longest hold of the last good estimate (s) for non-finite, stale or outlier
            readings; beyond it ``step`` sends the safe command (fault ``"nonfinite_wrench"`` or
            ``"stale_wrench"``). Must be ≥ one tick.
        bias_time: Time constant (s) of the bias learned while the surface model says that
            contact is impossible (φ(x) > ``free_distance``); None: no learning (``tare()``
            still works).
        free_distance: Distance above the modelled surface (m) beyond which contact is
            impossible.
        noise_margin: The contact threshold is raised to this many standard deviations of the
            filtered force noise learned while contact is impossible (a noisy sensor must not
            make a touchdown); 0 keeps the threshold as given.
        continuity: Largest ‖q − (q_prev + q̇_prev dt)‖∞ (rad) of consecutive ticks of one
            motion.
    """

    cutoff_hz: float | None = 50.0
    order: int = 1
    outlier_force: float = 15.0
    outlier_ticks: int = 8
    stale_ticks: int = 3
    hold_time: float = 0.03
    bias_time: float | None = 0.05
    free_distance: float = 0.005
    noise_margin: float = 5.0
    continuity: float = 0.01

    def __post_init__(self) -> None:
        if self.cutoff_hz is not None:
            _validate.positive(self.cutoff_hz, "sensing.cutoff_hz", "Hz")
        order = _validate.count(self.order, "sensing.order")
        if order > 2:
            raise InvalidArgument(f"sensing.order must be 1 or 2, got {order}")
        _validate.positive(self.outlier_force, "sensing.outlier_force", "N")
        _validate.count(self.outlier_ticks, "sensing.outlier_ticks", minimum=0)
        _validate.count(self.stale_ticks, "sensing.stale_ticks", minimum=2)
        _validate.nonnegative(self.hold_time, "sensing.hold_time", "s")
        if self.bias_time is not None:
            _validate.positive(self.bias_time, "sensing.bias_time", "s")
        _validate.nonnegative(self.free_distance, "sensing.free_distance", "m")
        _validate.nonnegative(self.noise_margin, "sensing.noise_margin")
        _validate.positive(self.continuity, "sensing.continuity", "rad")


@dataclass(frozen=True)
class IntegralOptions:
    """Anti-windup of the force loop's integral term k_i ∫(f_d − f_n) dt (``Gains.ki``).

    The integral is frozen (kept, not grown) on a tick where a limit binds, the wrench is not
    trusted (held, rejected or stale) or the contact was entered less than ``settle_time`` ago,
    and it is reset to 0 in free mode.

    Attributes:
        limit: Bound on |k_i ∫ e dt| (N).
        settle_time: Time after entering contact before the integral runs (s): the touchdown's
            transient is not an unmodelled steady force.
    """

    limit: float = 5.0
    settle_time: float = 0.1

    def __post_init__(self) -> None:
        _validate.nonnegative(self.limit, "integral.limit", "N")
        _validate.nonnegative(self.settle_time, "integral.settle_time", "s")


@dataclass(frozen=True)
class ContactLossOptions:
    """What the controller does when the contact is lost while a force is asked, and when the
    tool touches a face that the surface model does not know
    (:class:`hqp_hybrid.contact_loss.ContactLossPolicy`; docs/design.md#contact-loss).

    Attributes:
        speed: Speed of the re-approach along −ν (m/s); at most the guarded approach's.
        depth: Deepest point of the re-approach below the modelled surface (m, tool centre);
            beyond it the surface is missing (flag ``"surface_missing"``) and the tool rises
            back to ``guard`` above it, then searches down again. In contact, a tool centre
            deeper than this presses through where the surface should be: f_d is 0 there.
        guard: Height above the modelled surface the search rises back to (m).
        retouch_time: After a re-touch, f_d ramps from the contact threshold to the target
            over this time (s), bounding the re-touch peak.
        face_force: A measured force above this (N) ...
        face_angle: ... more than this angle (degrees) from ν is contact on an unknown face
            (flag ``"unknown_face"``): the motion into it and the compensation of that force
            are dropped until the force falls below half ``face_force`` and the target no
            longer points into the face.
    """

    speed: float = 0.01
    depth: float = 0.003
    guard: float = 0.003
    retouch_time: float = 0.2
    face_force: float = 3.0
    face_angle: float = 45.0

    def __post_init__(self) -> None:
        _validate.positive(self.speed, "contact_loss.speed", "m/s")
        _validate.nonnegative(self.depth, "contact_loss.depth", "m")
        _validate.nonnegative(self.guard, "contact_loss.guard", "m")
        _validate.nonnegative(self.retouch_time, "contact_loss.retouch_time", "s")
        _validate.positive(self.face_force, "contact_loss.face_force", "N")
        angle = _validate.positive(self.face_angle, "contact_loss.face_angle", "degrees")
        if angle >= 90.0:
            raise InvalidArgument(f"contact_loss.face_angle must be below 90 degrees, got {angle}")
        if self.depth + self.guard <= 0.0:
            raise InvalidArgument("contact_loss.depth and contact_loss.guard are both 0")


@dataclass(frozen=True)
class NormalEstimateOptions:
    """Settings of the surface-normal estimate (:class:`hqp_hybrid.normal_estimate.NormalEstimator`;
    ``HybridController.normal_estimate``), reported, not used by the law.

    Attributes:
        max_angle: Largest angle between the estimate and the model's normal (degrees).
        time_constant: Low-pass of the estimate (s).
        min_force: Smallest measured force that updates it (N).
        min_speed: Sliding speed above which friction is removed along the motion (m/s).
    """

    max_angle: float = 10.0
    time_constant: float = 0.1
    min_force: float = 2.0
    min_speed: float = 0.01

    def __post_init__(self) -> None:
        angle = _validate.positive(self.max_angle, "normal_estimate.max_angle", "degrees")
        if angle >= 90.0:
            raise InvalidArgument(
                f"normal_estimate.max_angle must be below 90 degrees, got {angle}"
            )
        _validate.positive(self.time_constant, "normal_estimate.time_constant", "s")
        _validate.positive(self.min_force, "normal_estimate.min_force", "N")
        _validate.nonnegative(self.min_speed, "normal_estimate.min_speed", "m/s")


@dataclass(frozen=True)
class ControllerConfig:
    """Every option of :class:`~hqp_hybrid.HybridController` except the robot, the surface and
    the posture, in one object (a scenario holds one; ``HybridController.from_config`` builds
    from it). The fields mean what the controller's arguments of the same name mean.

    ``contact_threshold`` and ``contact`` are two ways to give the same threshold: give one.
    Options left None take their defaults when a controller is built (``gains``: the law's);
    ``sensing=None`` turns the wrench conditioning off (the reading is used as it is),
    ``contact_loss=None`` the contact-loss policy; ``normal_estimate`` (off by default) reports
    an estimate of the real surface's normal.
    """

    gains: Gains | None = None
    law: str = "D"
    task: str = "pose"
    solver: str = "qp"
    priorities: str | Strict | Weighted = "strict"
    torque_limits: np.ndarray | None = None
    max_force: float | None = None
    contact_threshold: float | None = None
    limits: tuple[Limit, ...] = ()
    qp: QPOptions | None = None
    contact: ContactOptions | None = None
    safety: SafetyOptions | None = None
    supervisor: Supervisor | None = None
    dt: float = 1e-3
    sensing: SensingOptions | None = field(default_factory=SensingOptions)
    integral: IntegralOptions = field(default_factory=IntegralOptions)
    contact_loss: ContactLossOptions | None = field(default_factory=ContactLossOptions)
    normal_estimate: NormalEstimateOptions | None = None

    def __post_init__(self) -> None:
        set_ = partial(object.__setattr__, self)
        _validate.choice(self.law, LAW_NAMES, "law")
        _validate.choice(self.task, TASK_DIMS, "task")
        _validate.choice(self.solver, SOLVERS, "solver")
        if self.gains is not None:
            _validate.instance(self.gains, Gains, "gains")
        set_("priorities", priorities_of(self.priorities))
        if self.max_force is not None:
            _validate.positive(self.max_force, "max_force", "N")
        limits = tuple(self.limits)
        for i, lim in enumerate(limits):
            _validate.instance(lim, Limit, f"limits[{i}]")
            if isinstance(lim, TorqueLimit | ForceLimit):
                raise InvalidArgument(
                    f"limits[{i}]: give torque limits as torque_limits= and the force bound as "
                    "max_force=, not in limits"
                )
        set_("limits", limits)
        if self.contact is not None and self.contact_threshold is not None:
            raise InvalidArgument(
                "contact_threshold and contact both set the contact threshold: give one "
                "(contact=ContactOptions(threshold=...) or contact_threshold=...)"
            )
        if self.contact_threshold is not None:
            ContactOptions(threshold=self.contact_threshold)  # checks it
        for name, cls in (
            ("qp", QPOptions),
            ("contact", ContactOptions),
            ("safety", SafetyOptions),
            ("supervisor", Supervisor),
            ("sensing", SensingOptions),
            ("integral", IntegralOptions),
            ("contact_loss", ContactLossOptions),
            ("normal_estimate", NormalEstimateOptions),
        ):
            value = getattr(self, name)
            if value is not None:
                _validate.instance(value, cls, name)
        if self.solver == "closed-form":
            for name in ("qp", "supervisor"):
                if getattr(self, name) is not None:
                    raise InvalidArgument(f"{name} applies to solver='qp' only, not 'closed-form'")
            if isinstance(self.priorities, Weighted) or self.priorities.order != LEVELS:
                raise InvalidArgument("priorities apply to solver='qp' only, not 'closed-form'")
            for i, lim in enumerate(limits):
                if lim.space == "qdd":  # clipping acts on τ alone: q̈ rows would go unkept
                    raise InvalidArgument(
                        f"limits[{i}]: {type(lim).__name__} bounds q̈, which the clipped "
                        "closed form cannot keep: use solver='qp'"
                    )
        set_("dt", _validate.positive(self.dt, "dt", "s"))
        if self.sensing is not None and self.sensing.hold_time and self.sensing.hold_time < self.dt:
            raise InvalidArgument(
                f"sensing.hold_time ({self.sensing.hold_time} s) is shorter than one tick "
                f"(dt = {self.dt} s): give 0 for no hold, or at least dt"
            )

    # the options left as None resolve to their defaults here (so that ``replace`` of one field
    # keeps the others' defaults right, e.g. the gains of a new law)
    def resolved_gains(self) -> Gains:
        """``gains``, or the law's measured default."""
        return DEFAULT_GAINS[self.law] if self.gains is None else self.gains

    def resolved_contact(self) -> ContactOptions:
        """``contact``, or the options of ``contact_threshold`` (default 1 N)."""
        if self.contact is not None:
            return self.contact
        threshold = 1.0 if self.contact_threshold is None else self.contact_threshold
        return ContactOptions(threshold=threshold)

    def resolved_qp(self) -> QPOptions:
        """``qp``, or the default :class:`QPOptions`."""
        return QPOptions() if self.qp is None else self.qp

    def resolved_safety(self) -> SafetyOptions:
        """``safety``, or the default :class:`SafetyOptions`."""
        return SafetyOptions() if self.safety is None else self.safety
