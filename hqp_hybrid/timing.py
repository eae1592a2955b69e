"""A path's timing under the torque limits, planned before the path starts.

Time scaling alone reacts: the controller's motion scale s falls only once the limits already
bind, and braking then takes torque from the same limits, so a fast tool goes wide of the path
before it slows. A :class:`SpeedProfile` looks ahead instead. It plans the progress rate
r(σ) ∈ (0, 1] of a :class:`~hqp_hybrid.paths.SurfaceTrajectory` (σ its nominal time, s; the
path moves at σ̇ = r, 1 being the nominal timing) once, from the arm's dynamics along the path:

1. The joint path q(σ) by inverse kinematics from the arm's configuration, the posture target
   held in the null space of the tool pose (what the controller's posture task does; its
   torque-margin push is not modelled).
2. At each table point, the torque at rate r (σ̇ = r, σ̈ = u) splits into

       τ(σ) = τ_s(σ) + r² τ_d(σ) + u M q'(σ),
       τ_s = g(q) − J_vᵀ ν f_d,      τ_d = M q'' + c(q, q')   (rnea(q, q', q'') − g),

   the static torque (gravity, and the tool pressing with f_d along −ν) and the path's own
   dynamics at the nominal rate.
3. The path's dynamics may use a fraction ``margin`` of the headroom that the static torque
   leaves, τ_max − τ_s and τ_min − τ_s per joint, with the plan's own rate change u (the plan
   is made twice: first with u = 0). The rest is for the feedback. This bounds r² at each
   point: r_max(σ).
4. A backward pass lets the rate fall at ``decel`` (1/s) at most, r(σ)² ≤ r(σ + Δ)² + 2·decel·Δ,
   so that it has slowed *before* a hard stretch, and a forward pass lets it rise at ``accel``.

Where the static torque alone reaches a limit no timing can carry the path, and
:attr:`SpeedProfile.starved` marks those points. The headroom is then taken as at least
``reserve`` (10 %) of the limit, so that the path passes such a stretch at a moderate rate
instead of crawling through it: an arm that cannot hold the pose sags further the longer it
stays (measured: the Panda at 0.18× from the far table point, 7.4 N RMS and 166 mm off the
path crawling, 0.04 N and 4.1 mm passing). The rate never falls below ``floor``.
The controller's motion scale still acts on top of the profile (σ̇ = r·s), for what the frozen
model does not see: friction, the feedback, a configuration that drifted from the plan.

The plan is one pass over the path, done before the loop (≈ 0.4-0.5 s for a 3 s path at the
default step: Gauss-Newton to convergence from the previous point and four dynamics calls per
point); a tick reads the profile in O(1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from hqp_hybrid import _validate as check
from hqp_hybrid.errors import InvalidArgument, InvalidType
from hqp_hybrid.robot import Robot

if TYPE_CHECKING:  # paths imports this module
    from hqp_hybrid.paths import SurfaceTrajectory

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Plans of the rate: the first with no rate change, each next with the last one's (u = r r').
PASSES = 2


@dataclass(frozen=True)
class TimingOptions:
    """How a :class:`SpeedProfile` is planned.

    Attributes:
        margin: Fraction of the torque headroom left by the static torque (per joint) that the
            path's dynamics may use, in (0, 1]; the rest is left to the feedback.
        decel: Largest fall of the progress rate, 1/s (from 1 to rest in 1/decel s).
        accel: Largest rise of the progress rate, 1/s.
        floor: Smallest rate, in (0, 1]: where no timing is feasible the path still advances.
        step: Spacing of the table along the path, s of nominal time.
        reserve: The least headroom, as a fraction of the limit in [0, 1), granted to the
            path's dynamics where the static torque leaves less (0: none, the rate falls to
            ``floor`` wherever the static torque alone reaches a limit).
    """

    margin: float = 0.6
    decel: float = 2.0
    accel: float = 2.0
    floor: float = 0.05
    step: float = 0.005
    reserve: float = 0.1

    def __post_init__(self) -> None:
        margin = check.positive(self.margin, "margin")
        if margin > 1.0:
            raise InvalidArgument(f"margin must lie in (0, 1], got {margin}")
        check.positive(self.decel, "decel", "1/s")
        check.positive(self.accel, "accel", "1/s")
        floor = check.positive(self.floor, "floor")
        if floor > 1.0:
            raise InvalidArgument(f"floor must lie in (0, 1], got {floor}")
        check.positive(self.step, "step", "s")
        reserve = check.nonnegative(self.reserve, "reserve")
        if reserve >= 1.0:
            raise InvalidArgument(f"reserve must lie in [0, 1), got {reserve}")


class SpeedProfile:
    """The planned progress rate r(σ) of one trajectory (see the module docstring).

    Attributes:
        sigma: Table points σ_k, s of nominal time, from 0 to the trajectory's duration.
        rate: The planned rate r_k ∈ [floor, 1] at each point.
        rate_max: The rate the torque limits allow at each point, before the passes (≤ 1; 0
            where starved when ``reserve`` is 0).
        starved: Points where the static torque alone is at or beyond a limit: no rate is
            feasible there (the rate is bounded as if ``reserve`` of the limit were left).
        q: The planned joint path q(σ_k) (rad), shape (K, nv).
        rate_change: The rate change u = σ̈ (1/s) that ``rate_max`` was bounded with: that of
            the plan before the last (the plan is made twice, first with u = 0).
        duration: Time (s) the path takes at the planned rate, ∫ dσ / r.
        nominal_duration: The trajectory's duration at the nominal timing (s).
    """

    def __init__(
        self,
        sigma: np.ndarray,
        rate: np.ndarray,
        rate_max: np.ndarray,
        starved: np.ndarray,
        q: np.ndarray,
        rate_change: np.ndarray,
    ) -> None:
        self.sigma = sigma
        self.rate_change = rate_change
        self.rate = rate
        self.rate_max = rate_max
        self.starved = starved
        self.q = q
        self.nominal_duration = float(sigma[-1])
        self._step = float(sigma[1] - sigma[0])
        self._slope = np.diff(rate) / self._step
        inverse = 1.0 / rate
        self.duration = float(np.sum(0.5 * (inverse[1:] + inverse[:-1])) * self._step)
        for array in (sigma, rate, rate_max, starved, q, rate_change, self._slope):
            array.setflags(write=False)

    @property
    def min_rate(self) -> float:
        """The smallest planned rate."""
        return float(self.rate.min())

    def _segment(self, sigma: float) -> tuple[int, float]:
        x = min(max(sigma, 0.0), self.nominal_duration) / self._step
        k = min(int(x), len(self.rate) - 2)
        return k, x - k

    def rate_at(self, sigma: float) -> float:
        """r(σ), linear between table points; the end values outside [0, duration]."""
        k, w = self._segment(sigma)
        return float(self.rate[k] + w * (self.rate[k + 1] - self.rate[k]))

    def starved_at(self, sigma: float) -> bool:
        """Whether the table point nearest σ is starved."""
        k, w = self._segment(sigma)
        return bool(self.starved[k + 1 if w >= 0.5 else k])

    def slope_at(self, sigma: float) -> float:
        """dr/dσ (1/s) on the table segment that holds σ."""
        return float(self._slope[self._segment(sigma)[0]])

    @classmethod
    def plan(
        cls,
        robot: Robot,
        torque_limits: np.ndarray,
        trajectory: SurfaceTrajectory,
        q: np.ndarray,
        force: float,
        *,
        q_posture: np.ndarray | None = None,
        options: TimingOptions | None = None,
    ) -> SpeedProfile:
        """Plan the rate of ``trajectory`` (a :class:`~hqp_hybrid.paths.SurfaceTrajectory`).

        Args:
            robot: The arm.
            torque_limits: Symmetric torque limits (N·m), shape (nv,): the controller's.
            trajectory: The path; its tool rotation is part of the inverse kinematics.
            q: The arm's configuration (rad) near the path's start: the inverse kinematics
                starts there.
            force: The normal force f_d (N) the tool presses with along the path.
            q_posture: The posture target (rad) held in the null space; default ``q``.
            options: How to plan (:class:`TimingOptions`).

        Raises:
            ValueError: a bad argument (named), or a path the arm cannot reach from ``q``
                (the inverse kinematics misses a point by more than 0.1 mm).
        """
        from hqp_hybrid.paths import SurfaceTrajectory

        check.instance(trajectory, SurfaceTrajectory, "trajectory")
        if not isinstance(options, TimingOptions | None):
            raise InvalidType(f"options must be TimingOptions, got {type(options).__name__}")
        options = TimingOptions() if options is None else options
        n = robot.nv
        limit = check.finite_vector(torque_limits, (n,), "torque_limits")
        if np.any(limit <= 0):
            raise InvalidArgument("torque_limits must be > 0 (N·m)")
        q = check.finite_vector(q, (robot.nq,), "q")
        q0 = q if q_posture is None else check.finite_vector(q_posture, (robot.nq,), "q_posture")
        force = check.nonnegative(force, "force", "N")
        count = max(2, math.ceil(trajectory.duration / options.step) + 1)
        sigma = np.linspace(0.0, trajectory.duration, count)
        step = float(sigma[1] - sigma[0])
        samples = [trajectory.sample(float(s)) for s in sigma]
        path = _joint_path(robot, samples, q, q0)
        dq = np.gradient(path, step, axis=0)
        ddq = np.gradient(dq, step, axis=0)

        model, data = robot.model, robot.model.createData()
        static = np.empty((count, n))
        dynamic = np.empty((count, n))
        braking = np.empty((count, n))
        zero = np.zeros(n)
        for k, sample in enumerate(samples):
            qk = path[k]
            g = pin.computeGeneralizedGravity(model, data, qk).copy()
            J = pin.computeFrameJacobian(model, data, qk, robot.tool_frame_id, _LWA)
            nu = trajectory.surface.normal(sample.position)
            static[k] = g - J[:3].T @ (force * nu)
            dynamic[k] = pin.rnea(model, data, qk, dq[k], ddq[k]) - g
            braking[k] = pin.rnea(model, data, qk, zero, dq[k]) - g  # M q'
        # the rate change u = σ̈ = r r' of the plan, first taken as 0, then the last plan's
        change = np.zeros(count)
        for _ in range(PASSES):
            rate_max, starved = _rate_bound(
                static, dynamic, change[:, None] * braking, limit, options
            )
            rate = _passes(rate_max, options, step)
            used, change = change, rate * np.gradient(rate, step)
        return cls(sigma, rate, np.minimum(rate_max, 1.0), starved, path, used)


def _joint_path(robot: Robot, samples: list, q: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """q(σ_k) through the tool poses of ``samples``: Gauss-Newton on the tool pose from the
    previous point, each step also moving the self-motion toward ``q0`` (the least squares
    ‖q − q₀‖ over a basis of the Jacobian's null space, from its SVD), until both steps vanish."""
    model, data, fid = robot.model, robot.model.createData(), robot.tool_frame_id
    out = np.empty((len(samples), robot.nv))
    qk = q.copy()
    for k, sample in enumerate(samples):
        for _ in range(300 if k == 0 else 40):
            pin.framesForwardKinematics(model, data, qk)
            placement = data.oMf[fid]
            err = np.concatenate(
                [
                    sample.position - placement.translation,
                    pin.log3(sample.rotation @ placement.rotation.T),
                ]
            )
            J = pin.computeFrameJacobian(model, data, qk, fid, _LWA)
            U, S, Vt = np.linalg.svd(J)
            rank = int(np.sum(S > 1e-6 * S[0]))
            Z = Vt[rank:].T  # orthonormal self-motions
            move = Z @ (Z.T @ (q0 - qk))
            qk = qk + Vt[:rank].T @ ((U[:, :rank].T @ err) / S[:rank]) + move
            if float(np.linalg.norm(move)) < 1e-9 and float(np.linalg.norm(err)) < 1e-10:
                break
        pin.framesForwardKinematics(model, data, qk)
        miss = np.linalg.norm(sample.position - data.oMf[fid].translation)
        if miss > 1e-4:
            raise InvalidArgument(
                f"trajectory: the arm cannot reach the path from q (missed by {miss * 1e3:.2f} "
                f"mm at {k} of {len(samples)} points)"
            )
        out[k] = qk
    return out


def _rate_bound(
    static: np.ndarray,
    dynamic: np.ndarray,
    change: np.ndarray,
    limit: np.ndarray,
    options: TimingOptions,
) -> tuple[np.ndarray, np.ndarray]:
    """The largest r ≤ 1 at each point with r² τ_d + τ_u within ``margin`` of the headroom
    (τ_max − τ_s, τ_min − τ_s), τ_u = u M q' the torque of the rate's change; and the points
    where there is no headroom (r = 0 there)."""
    up = limit - static
    down = -limit - static
    starved = np.any((up <= 0.0) | (down >= 0.0), axis=1)
    # never less room than the reserve: where the static torque leaves none, no rate helps
    up = options.margin * np.maximum(up, options.reserve * limit) - change
    down = options.margin * np.minimum(down, -options.reserve * limit) - change
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(
            dynamic > 1e-12,
            np.maximum(up, 0.0) / dynamic,
            np.where(dynamic < -1e-12, np.minimum(down, 0.0) / dynamic, np.inf),
        )
    rate_max = np.sqrt(np.minimum(bound.min(axis=1), 1.0))
    if options.reserve == 0.0:
        rate_max[starved] = 0.0
    return rate_max, starved


def _passes(rate_max: np.ndarray, options: TimingOptions, step: float) -> np.ndarray:
    """The rate under ``rate_max``: falling at ``decel`` at most (backward pass), rising at
    ``accel`` at most (forward pass), never below ``floor``."""
    x = rate_max**2
    for k in range(len(x) - 2, -1, -1):  # slow before what lies ahead
        x[k] = min(x[k], x[k + 1] + 2.0 * options.decel * step)
    for k in range(1, len(x)):  # and rise no faster than accel
        x[k] = min(x[k], x[k - 1] + 2.0 * options.accel * step)
    return np.maximum(np.sqrt(x), options.floor)
