"""QP-K: the kinematic law's QP in the torque τ ∈ ℝⁿ.

With W = (J Jᵀ)⁻¹ J, the wrench that τ produces is F(τ) = W (τ − h). Levels:

- force   νᵀ F(τ) = νᵀ F_cmd = −f*                    (1 row, contact only)
- motion  Tᵀ F(τ) = Tᵀ (s w_p − c_t S_p F_c)          (m − 1 rows; m in free mode)
- scale   s = 1                                       (1 row)
- posture N_K (τ − h − τ_post) = 0                    (n rows of rank n − m; none if n = m)

The variables are x = (τ, s), with the motion scale s ∈ [0, 1] (see
:class:`~hqp_hybrid.formulation.TickProblem`).

T is an orthonormal basis of range(S_p), so the force and motion levels have full row rank and
‖Tᵀ r‖ = ‖S_p r‖ (the solver reduces the rank-deficient posture level itself). Their common
solution is law K. Hard: τ bounds (torque and
torque-rate limits), 0 ≤ −νᵀ F(τ) ≤ f_max in contact, and optionally joint position/velocity
limits through q̈ = M⁻¹ (τ − h + Jᵀ F_c).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from hqp_hybrid.bounds import Bounds
from hqp_hybrid.formulation.base import Dims, Formulation, TickProblem, column_norm
from hqp_hybrid.laws import Reference
from hqp_hybrid.options import Priorities
from hqp_hybrid.qp import Problem
from hqp_hybrid.state import RobotState


class KTick(TickProblem):
    """QP-K's problem of one tick: x = τ; the normal force −νᵀ W (τ − h)."""

    __slots__ = ("_a_n", "_nu_Wh", "contact", "qp", "scale_unit")

    def __init__(self, qp: Problem, a_n: np.ndarray | None, nu_Wh: float, unit: float) -> None:
        self.qp = qp
        self.contact = a_n is not None
        self._a_n = a_n
        self._nu_Wh = nu_Wh
        self.scale_unit = unit

    def torque_of(self, x: np.ndarray) -> np.ndarray:
        return x[:-1].copy()

    def force_of(self, x: np.ndarray) -> float:
        return 0.0 if self._a_n is None else float(self._nu_Wh - self._a_n[0] @ x)

    def x_of(self, tau: np.ndarray) -> np.ndarray:
        return np.append(tau, self.scale_unit)


class QPK(Formulation):
    """QP-K (variable τ).

    Its scale level has no backoff band: the posture level N_K acts on τ in the null space of
    the tool wrench, so it cannot see the direction (τ, s) + δ (Jᵀ T c, 1) along which the
    band would slow the motion, and the band would change nothing."""

    def __init__(self, n: int, m: int, priorities: Priorities, qdd_limits: bool) -> None:
        super().__init__(n, m, priorities, qdd_limits)
        self._eye = np.eye(n)
        self._no_rows = np.zeros((0, n + 1))
        self._scale_row = np.zeros((1, n + 1))
        self._scale_row[0, n] = 1.0
        self._scale_row.flags.writeable = False
        self._s_lo = np.zeros(1)
        self._s_names = [("s_min", "")]

    def dims(self, contact: bool) -> Dims:
        rows = {"force": 1 if contact else 0, "motion": self.m - 1 if contact else self.m}
        rows["scale"] = 1
        rows["posture"] = self.n if self.n > self.m else 0
        n_ineq = (1 if contact else 0) + (self.n if self.qdd_limits else 0)
        return Dims(self.n + 1, self.level_rows(rows), 0, n_ineq)

    def build(self, state: RobotState, ref: Reference, bounds: Bounds) -> KTick:
        n = self.n
        J = state.J
        _, W, info = lapack.dposv(J @ J.T, J)  # W = (J Jᵀ)⁻¹ J by a Cholesky solve
        if info != 0:
            raise np.linalg.LinAlgError("J Jᵀ is singular: the tool Jacobian lost rank")
        Wh = W @ state.h
        levels: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        rows_c: list[np.ndarray] = []
        lo: list[float | np.ndarray] = []
        hi: list[float | np.ndarray] = []
        names: list[tuple[str, str]] = []
        a_n, nu_Wh = None, 0.0
        if ref.normal is not None:
            a_n = np.zeros((1, n + 1))
            a_n[0, :n] = ref.nu @ W
            nu_Wh = float(ref.nu @ Wh)
            levels["force"] = (a_n, np.array([nu_Wh - ref.f_star]))
            rows_c.append(a_n)
            lo.append(nu_Wh - (np.inf if bounds.max_force is None else bounds.max_force))
            hi.append(nu_Wh)
            names.append(("f_max", "f_n>=0"))  # νᵀWτ low: pushing hard; high: pulling
        Tt = ref.T.T
        motion = np.empty((Tt.shape[0], n + 1))
        motion[:, :n] = Tt @ W
        # Tᵀ W τ − s Tᵀ (w_p − w_d) = Tᵀ (W h + w_d − c_t S_p F_c), w_d = −K_d ẋ kept whole
        column = Tt @ (ref.w_p - ref.damping)
        unit = column_norm(column)
        motion[:, n] = column / -unit
        levels["motion"] = (motion, Tt @ (Wh + ref.damping - ref.compensation))
        levels["scale"] = (self._scale_row, np.array([unit]))
        if n > self.m:
            N_K = np.zeros((n, n + 1))
            N_K[:, :n] = self._eye - J.T @ W  # = Z Zᵀ: ‖N_K r‖ = ‖Zᵀ r‖, one product
            levels["posture"] = (N_K, N_K[:, :n] @ (state.h + ref.posture))
        if self.qdd_limits:
            offset = state.M_inv @ (state.h - J.T @ ref.F_c)  # q̈ = M⁻¹τ − offset
            rows = np.zeros((n, n + 1))
            rows[:, :n] = state.M_inv
            rows_c.append(rows)
            lo.append(bounds.qdd_lo + offset)
            hi.append(bounds.qdd_hi + offset)
            names.extend(zip(bounds.qdd_lo_names, bounds.qdd_hi_names, strict=True))
        if not rows_c:
            C, c_lo, c_hi = self._no_rows, self._no_limits, self._no_limits
        elif len(rows_c) == 1 and not self.qdd_limits:  # the contact row alone
            C, c_lo, c_hi = rows_c[0], np.array(lo), np.array(hi)
        else:
            C, c_lo, c_hi = np.vstack(rows_c), np.hstack(lo), np.hstack(hi)
        qp = Problem(
            levels=self.ordered(levels),
            E=self._no_rows,
            e=self._no_limits,
            C=C,
            l=c_lo,
            u=c_hi,
            lb=np.concatenate((bounds.tau_lo, self._s_lo)),
            ub=np.concatenate((bounds.tau_hi, (unit,))),
            ineq_names=names,
            bound_names=bounds.tau_pairs + self._s_names,
        )
        return KTick(qp, a_n, nu_Wh, unit)
