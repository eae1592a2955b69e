"""The two closed-form hybrid laws (DESIGN §2): the references the QPs must reproduce exactly.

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

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hqp_hybrid.config import Gains, Target
from hqp_hybrid.selection import padded_normal, tangent_basis
from hqp_hybrid.state import RobotState


@dataclass
class Reference:
    """Task-space references of one tick, m = 3 (position) or 6 (pose).

    Attributes:
        normal: Outward unit normal ν (3,) in contact mode, None in free mode.
        nu: ν padded to m (zeros in free mode).
        T: Orthonormal basis of range(S_p) (m × (m−1) in contact, I in free), S_p = T Tᵀ.
        S_p: Motion selection projector (m×m).
        error, error_rate: e = x_d − x and ė = ẋ_d − ẋ (rotation rows: log3(R_d Rᵀ), ω_d − ω).
        w_p: K_p e + K_d ė, law K's motion wrench before selection (N, N·m).
        a_p: ẍ_d + K_p e + K_d ė, law D's reference acceleration (m/s², rad/s²).
        f_star: Force-loop output f* (N); 0 in free mode.
        F_c: Measured wrench on the tool, first m components (N, N·m).
        f_n: Measured normal force ν·F_c[:3] (N), for the surface normal at the tool.
        posture: τ_post = q̈₀ = k_q (q₀ − q) − d_q q̇ (n,).
        ct: Tangential compensation gain c_t.
    """

    normal: np.ndarray | None
    nu: np.ndarray
    T: np.ndarray
    S_p: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    w_p: np.ndarray
    a_p: np.ndarray
    f_star: float
    F_c: np.ndarray
    f_n: float
    posture: np.ndarray
    ct: float

    @property
    def compensation(self) -> np.ndarray:
        """c_t S_p F_c, the measured tangential force the laws cancel (m,)."""
        return self.ct * (self.S_p @ self.F_c)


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
    """Errors, a_p, f* and the posture reference for one tick.

    ``normal`` is ν in contact mode and None in free mode; ``wrench`` is F_c with m entries.
    """
    m = state.J.shape[0]
    x_d = target.position
    xd_d = target.velocity
    xdd_d = target.acceleration
    e = np.empty(m)
    edot = np.empty(m)
    e[:3] = x_d - state.position
    edot[:3] = (0.0 if xd_d is None else xd_d) - state.twist[:3]
    kp = np.full(m, gains.kp)
    kd = np.full(m, gains.kd)
    a_ff = np.zeros(m)
    if xdd_d is not None:
        a_ff[:3] = xdd_d
    if m == 6:
        e[3:] = pin.log3(target_rotation @ state.rotation.T)
        w_d = target.angular_velocity
        edot[3:] = (0.0 if w_d is None else w_d) - state.twist[3:]
        kp[3:] = gains.kr
        kd[3:] = gains.kw
    w_p = kp * e + kd * edot
    if normal is None:
        nu = np.zeros(m)
        T = np.eye(m)
        S_p = np.eye(m)
        f_star = 0.0
    else:
        nu = padded_normal(normal, m)
        T = tangent_basis(normal, m)
        S_p = T @ T.T
        f_d = float(target.force)
        f_star = f_d + gains.kf * (f_d - f_n) + gains.dn * float(normal @ state.twist[:3])
    posture = gains.kq * (q_posture - state.q) - gains.dq * state.v
    return Reference(
        normal=normal,
        nu=nu,
        T=T,
        S_p=S_p,
        error=e,
        error_rate=edot,
        w_p=w_p,
        a_p=a_ff + w_p,
        f_star=f_star,
        F_c=wrench,
        f_n=f_n,
        posture=posture,
        ct=gains.ct,
    )


@dataclass
class LawOutput:
    """A closed-form law's torque and the wrench it commands."""

    tau: np.ndarray
    wrench: np.ndarray


def law_k(state: RobotState, ref: Reference) -> LawOutput:
    """Law K: τ = h + Jᵀ F_cmd + N_K τ_post (DESIGN §2)."""
    J = state.J
    F_cmd = ref.S_p @ ref.w_p - ref.f_star * ref.nu - ref.compensation
    W = np.linalg.solve(J @ J.T, J)  # (J Jᵀ)⁻¹ J
    null_k = np.eye(J.shape[1]) - J.T @ W
    tau = state.h + J.T @ F_cmd + null_k @ ref.posture
    return LawOutput(tau=tau, wrench=F_cmd)


def law_d(state: RobotState, ref: Reference) -> LawOutput:
    """Law D: τ = h + Jᵀ F_dyn + N_Dᵀ M q̈₀ (DESIGN §2)."""
    J = state.J
    JMi = J @ state.M_inv
    Lam = np.linalg.inv(JMi @ J.T)
    Lam = 0.5 * (Lam + Lam.T)
    F_dyn = Lam @ (ref.S_p @ ref.a_p - state.dJv) - ref.f_star * ref.nu - ref.compensation
    null_dT = np.eye(J.shape[1]) - J.T @ Lam @ JMi
    tau = state.h + J.T @ F_dyn + null_dT @ (state.M @ ref.posture)
    return LawOutput(tau=tau, wrench=F_dyn)


LAWS = {"K": law_k, "D": law_d}
