"""What one control tick returns."""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

import numpy as np


@dataclass(frozen=True)
class Command:
    """The torque of one tick and what happened on the way.

    Attributes:
        tau: Joint torque command (N·m), shape (nv,), always finite and within the torque limits.
        mode: ``"free"`` or ``"contact"``.
        active: Names of the inequality sides that bind, e.g. ``("tau_max[3]", "f_max")``.
        degraded: Levels whose residual the hard limits left above the unconstrained closed
            form's this tick, e.g. ``("motion",)``.
        fault: None, or the fault's name: ``"nonfinite_q"``, ``"nonfinite_v"``,
            ``"nonfinite_wrench"`` (also while the last good wrench is held, see ``flags``),
            ``"stale_wrench"``, ``"nonfinite_target"``, ``"singular"``, ``"solver_failure"``,
            ``"force_level"`` (the force level could not be met: the clipped closed form was sent),
            ``"motion_level"`` (letting go in contact, the arm could not hold its motion even at
            rest: the QP leaned on the surface with the least force that holds it),
            ``"force_error"`` / ``"lift_off"`` (the controller's ``Supervisor`` saw the measured
            force off its target, or the contact lost, while a limit bound: the clipped closed
            form is sent until the closed form fits the limits again).
        status: How τ was produced: ``"closed_form"``, ``"clipped"``, ``"fast_path"``, ``"qp"``,
            ``"fallback"`` (clipped closed form after a fault) or ``"safe"``.
        backend: The QP backend that produced it (e.g. ``"daqp"``), ``"closed-form"``, or
            ``"safe"`` for the safe command.
        iterations: Backend iterations this tick (0 without a QP solve).
        f_n: Measured normal force ν·F_c (N), ≥ 0 when pressing.
        f_star: Force-loop output f* (N); 0 in free mode.
        f_cmd: Normal force the command exerts on the surface (N), per the law's model.
        residuals: Each level's residual at the solution.
        scale: The motion scale s ∈ [0, 1]: the share of the motion reference the limits let
            the QP keep, its direction unchanged (1: all of it). A path that advances by s per
            tick (:class:`~hqp_hybrid.paths.PathFollower`) slows instead of the tool leaving it.
        torque_margin: The gravity-torque margin at q: min over joints of 1 − |gᵢ(q)| / τ_max,i,
            the share of the tightest joint's torque limit left once the arm holds its own
            weight (what a lift-off or a retreat needs; the posture is pushed toward more of it
            above 80 % utilisation). Below 0 the arm cannot hold itself in free space here;
            NaN on a safe command without a usable q.
        flags: Degradations that are not faults, named on every tick they last: the wrench
            conditioning's ``"wrench_held"`` (the last good estimate is used), ``"wrench_outlier"``
            (a reading too far from the estimate was not believed), ``"wrench_stale"`` (identical
            readings in contact), ``"wrench_lost"`` (held beyond the time-out: the safe command,
            with ``fault`` ``"nonfinite_wrench"`` or ``"stale_wrench"``), ``"integral_frozen"``
            (the force integral did not grow: a limit bound or the wrench was not trusted);
            the contact-loss policy's ``"contact_lost"``, ``"surface_missing"``,
            ``"unknown_face"`` (see :class:`~hqp_hybrid.ContactLossOptions`); the QP's
            ``"release_held"`` (f_n fell below the release level, but free mode could not hold
            the tool off the surface within the limits, or, while pressing, the arm cannot hold
            its own weight there, ``torque_margin`` < 0: contact mode kept); ``"joint_speed"``
            (some |q̇ᵢ| above the URDF's speed limit of joint i: a real arm would stop on it;
            the controller keeps these limits only with :class:`~hqp_hybrid.JointLimits`);
            ``"joint_position"`` (some qᵢ outside the URDF's position limits of its joint,
            revolute or prismatic: the same).
    """

    tau: np.ndarray
    mode: str
    active: tuple[str, ...] = ()
    degraded: tuple[str, ...] = ()
    fault: str | None = None
    status: str = "qp"
    backend: str = "closed-form"
    iterations: int = 0
    f_n: float = 0.0
    f_star: float = 0.0
    f_cmd: float = 0.0
    residuals: dict[str, float] = field(default_factory=dict)
    scale: float = 1.0
    torque_margin: float = float("nan")
    flags: tuple[str, ...] = ()


#: The fields with a default, and the default (``residuals``: a new dict per command).
_DEFAULTS = {f.name: f.default for f in fields(Command) if f.default is not MISSING}


def new_command(tau: np.ndarray, mode: str, **values: object) -> Command:
    """``Command(tau=tau, mode=mode, **values)`` without the frozen dataclass's constructor,
    which sets each of its fifteen fields through ``object.__setattr__`` (1.6 against 2.6 µs
    here, on every tick). ``values`` are taken as given, as the constructor does."""
    cmd = object.__new__(Command)
    data = cmd.__dict__
    data.update(_DEFAULTS)
    data["residuals"] = {}
    data["tau"], data["mode"] = tau, mode
    data.update(values)
    return cmd


def with_changes(cmd: Command, **changes: object) -> Command:
    """A copy of ``cmd`` with the fields ``changes`` (``dataclasses.replace`` without a call of
    the constructor: 0.9 against 5.2 µs here, and a tick may amend its command twice). The
    fields are taken as given: the callers pass tuples of names and fault names."""
    new = object.__new__(Command)
    data = new.__dict__
    data.update(cmd.__dict__)
    data.update(changes)
    return new
