"""The two closed-form hybrid laws: the references the QPs must reproduce exactly.

Shared per-tick quantities (:class:`Reference`), then

Law K (kinematic null space)::

    F_cmd = S_p (K_p e + K_d ė) − f* ν − c_t S_p F_c
    τ     = h + Jᵀ F_cmd + N_K τ_post,          N_K = I − Jᵀ (J Jᵀ)⁻¹ J

Law D (operational space, dynamically consistent null space)::

    a_p   = ẍ_d + K_p e + K_d ė,   Λ = (J M⁻¹ Jᵀ)⁻¹
    F_dyn = Λ (S_p a_p − J̇q̇) − f* ν − c_t S_p F_c
    τ     = h + Jᵀ F_dyn + N_Dᵀ M q̈₀,          N_Dᵀ = I − Jᵀ Λ J M⁻¹

with h = rnea(q, q̇, 0) and τ_post = q̈₀ = k_q (q₀ − q) − d_q q̇.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hqp_hybrid import _kernels
from hqp_hybrid.config import Gains, Target
from hqp_hybrid.selection import tangent_basis
from hqp_hybrid.state import RobotState


@dataclass(slots=True)
class Reference:
    """Task-space references of one tick, m = 3 (position) or 6 (pose).

    Attributes:
        normal: Outward unit normal ν (3,) in contact mode, None in free mode.
        nu: ν padded to m (zeros in free mode).
        S_p: Motion selection projector I − ν νᵀ (m×m; I in free mode).
        damping: −K_d ẋ, the part of w_p and a_p that damps the tool's own velocity; the motion
            scale of the QPs scales the rest (feed-forward and stiffness) and keeps this.
        w_p: K_p e + K_d ė, law K's motion wrench before selection (N, N·m), with e = x_d − x
            and ė = ẋ_d − ẋ (rotation rows: log3(R_d Rᵀ) and ω_d − ω).
        a_p: ẍ_d + K_p e + K_d ė, law D's reference acceleration (m/s², rad/s²).
        f_star: Force-loop output f* (N); 0 in free mode.
        F_c: Measured wrench on the tool, first m components (N, N·m).
        f_n: Measured normal force ν·F_c[:3] (N), for the surface normal at the tool.
        posture: τ_post = q̈₀ = k_q (q₀ − q) − d_q q̇ (n,).
        compensation: c_t S_p F_c, the measured tangential force the laws cancel (m,).
    """

    normal: np.ndarray | None
    nu: np.ndarray
    S_p: np.ndarray
    w_p: np.ndarray
    damping: np.ndarray
    a_p: np.ndarray
    f_star: float
    F_c: np.ndarray
    f_n: float
    posture: np.ndarray
    compensation: np.ndarray

    @property
    def T(self) -> np.ndarray:
        """Orthonormal basis of range(S_p), m × (m − 1) in contact (I in free), S_p = T Tᵀ."""
        m = self.nu.shape[0]
        return tangent_basis(self.normal, m)


class ReferenceBuilder:
    """Builds each tick's :class:`Reference`; the gain vectors are made once."""

    def __init__(
        self,
        gains: Gains,
        m: int,
        q_posture: np.ndarray,
        max_error: float | None = None,
        max_rotation_error: float | None = None,
    ) -> None:
        """``max_error`` (m) and ``max_rotation_error`` (rad) clamp the norms of the translation
        and rotation errors before the gains (None: no clamp). The clamp bounds the motion
        demand K_p e after a large error (a limit that bound, a lift-off, a new target) without
        changing the law while the error is below it."""
        self.gains = gains
        self.max_error = max_error
        self.max_rotation_error = max_rotation_error
        self.m = m
        self.q_posture = q_posture
        self.kp = np.array([gains.kp] * 3 + [gains.kr] * (m - 3))
        self.kd = np.array([gains.kd] * 3 + [gains.kw] * (m - 3))

    def build(
        self,
        state: RobotState,
        target: Target,
        normal: np.ndarray | None,
        wrench: np.ndarray,
        f_n: float,
        target_rotation: np.ndarray | None = None,
        posture_push: np.ndarray | None = None,
        integral: float = 0.0,
    ) -> Reference:
        """Errors, a_p, f* and the posture reference for one tick.

        ``normal`` is ν in contact mode and None in free mode; ``wrench`` is F_c (m entries);
        ``posture_push`` is added to the posture reference (the torque-margin push), if given;
        ``integral`` is the force loop's integral term k_i ∫(f_d − f_n) dt (N), added to f* in
        contact. One compiled call (``cpp/kernels.cpp``) computes them all.

        Raises:
            ValueError: m = 6 without ``target_rotation``, or a shape that does not match.
        """
        gains = self.gains
        nu, S_p, w_p, damping, a_p, f_star, posture, compensation = _kernels.reference(
            state.position,
            state.rotation,
            state.twist,
            state.q,
            state.v,
            target.position,
            target.velocity,
            target.acceleration,
            target_rotation if self.m == 6 else None,
            target.angular_velocity,
            normal,
            wrench,
            float(target.force),
            f_n,
            integral,
            self.kp,
            self.kd,
            self.q_posture,
            gains.kq,
            gains.dq,
            gains.kf,
            gains.dn,
            gains.ct,
            math.inf if self.max_error is None else self.max_error,
            math.inf if self.max_rotation_error is None else self.max_rotation_error,
            posture_push,
        )
        return Reference(
            normal=normal,
            nu=nu,
            S_p=S_p,
            w_p=w_p,
            damping=damping,
            a_p=a_p,
            f_star=f_star,
            F_c=wrench,
            f_n=f_n,
            posture=posture,
            compensation=compensation,
        )


def make_reference(
    state: RobotState,
    target: Target,
    gains: Gains,
    normal: np.ndarray | None,
    wrench: np.ndarray,
    f_n: float,
    q_posture: np.ndarray,
    target_rotation: np.ndarray | None = None,
) -> Reference:
    """One-off :meth:`ReferenceBuilder.build` (tests, scripts); the controller keeps a builder."""
    builder = ReferenceBuilder(gains, state.J.shape[0], q_posture)
    return builder.build(state, target, normal, wrench, f_n, target_rotation)


def law_k(state: RobotState, ref: Reference) -> np.ndarray:
    """Law K: τ = h + Jᵀ F_cmd + N_K τ_post (N·m).

    Computed as h + Jᵀ (F_cmd − (J Jᵀ)⁻¹ J τ_post) + τ_post, the same expression expanded, in
    one compiled call (``cpp/kernels.cpp``; J Jᵀ by Cholesky, LU when that fails: a singular
    J Jᵀ gives a non-finite τ).
    """
    return _kernels.law_k(
        state.J, state.h, ref.S_p, ref.w_p, ref.f_star, ref.nu, ref.compensation, ref.posture
    )


def law_d(state: RobotState, ref: Reference) -> np.ndarray:
    """Law D: τ = h + Jᵀ F_dyn + N_Dᵀ M q̈₀ (N·m).

    Computed as h + Jᵀ (Λ (S_p a_p − J̇q̇ − J q̈₀) − f* ν − c_t S_p F_c) + M q̈₀, the same
    expression expanded (Jᵀ Λ J M⁻¹ M q̈₀ = Jᵀ Λ J q̈₀), with one solve by Λ⁻¹ = J M⁻¹ Jᵀ, in
    one compiled call (``cpp/kernels.cpp``; M⁻¹ through the state's Cholesky factor, Λ⁻¹ by
    Cholesky, LU when that fails: a singular system gives a non-finite τ).
    """
    return _kernels.law_d(
        state.J,
        state.M,
        state.M_chol,
        state.h,
        state.dJv,
        ref.S_p,
        ref.a_p,
        ref.f_star,
        ref.nu,
        ref.compensation,
        ref.posture,
    )


#: The closed-form laws by name.
LAWS = {"K": law_k, "D": law_d}
