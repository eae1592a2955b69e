"""QP-D: the operational-space law's QP in x = (q̈, f, s).

The dynamics M q̈ + h = τ + Jᵀ ν f + c_t Jᵀ S_p F_c are eliminated exactly:
τ(x) = M q̈ − Jᵀ ν f + τ_b with τ_b = h − c_t Jᵀ S_p F_c, so the torque limits become rows of x.
In free mode x = (q̈, s) (no contact force). Levels:

- force   f = f*                                       (1 row, contact only)
- motion  Tᵀ (J q̈ + J̇q̇ − s a_p) = 0                   (m − 1 rows; m in free mode)
- scale   s = 1                                        (1 row: the motion scale s ∈ [0, 1];
                                                      short, it leaves the levels below a band
                                                      under its optimum: SCALE_BACKOFF)
- posture L_Mᵀ (q̈ − q̈₀) = 0, M = L_M L_Mᵀ             (n rows: the M-metric, strict)
          L_Mᵀ N̄ (q̈ − q̈₀) = 0, N̄ = I − J̄ J          (weighted: projected, so still exact)

Hard: the contact row νᵀ (J q̈ + J̇q̇) = 0 (contact only), τ_lo ≤ τ(x) ≤ τ_hi, 0 ≤ f ≤ f_max,
optional q̈ bounds from joint position/velocity limits. The strict cascade's unconstrained optimum
is q̈ = J̄ (S_p a_p − J̇q̇) + N̄ q̈₀, f = f*, whose τ(x) is law D term by term.
"""

from __future__ import annotations

import numpy as np

from hqp_hybrid import _kernels
from hqp_hybrid.bounds import Bounds
from hqp_hybrid.formulation.base import (
    SCALE_BACKOFF,
    Dims,
    Formulation,
    ModeArrays,
    TickProblem,
    within,
)
from hqp_hybrid.laws import Reference
from hqp_hybrid.options import Priorities
from hqp_hybrid.qp import Problem
from hqp_hybrid.state import RobotState


class DTick(TickProblem):
    """QP-D's problem of one tick: x = (q̈, f, s) in contact, (q̈, s) in free mode;
    τ(x) = C x + τ_b."""

    __slots__ = ("_names", "_nu", "_state", "_tau_b", "contact", "qp", "scale_unit")

    def __init__(
        self,
        qp: Problem,
        state: RobotState,
        tau_b: np.ndarray,
        nu: np.ndarray | None,
        unit: float,
        names: tuple[str, ...] | None = None,
    ) -> None:
        self.qp = qp
        self.contact = nu is not None
        self._state = state
        self._tau_b = tau_b
        self._nu = nu
        self.scale_unit = unit
        self._names = names

    def torque_of(self, x: np.ndarray) -> np.ndarray:
        # C x + τ_b, C = [M, −Jᵀν] in contact, M in free mode (one compiled call: a BLAS
        # product and an addition cost several times more inside a tick)
        return _kernels.affine(self.qp.C, x, self._tau_b)

    def force_of(self, x: np.ndarray) -> float:
        return float(x[-2]) if self.contact else 0.0

    def decode(self, x: np.ndarray, bounds: Bounds) -> tuple[np.ndarray, float, float]:
        # C x + τ_b clipped, f = x[n] in contact, s: one compiled call
        force_index = self._tau_b.shape[0] if self.contact else -1
        return _kernels.decode(
            x, self.qp.C, self._tau_b, force_index, None, 0.0, self.scale_unit,
            bounds.tau_lo, bounds.tau_hi,
        )  # fmt: skip

    def level_names(self) -> tuple[str, ...]:
        return super().level_names() if self._names is None else self._names

    def x_of(self, tau: np.ndarray) -> np.ndarray:
        """(q̈, f, σ) that ``tau`` produces against the rigid surface of the model: the dynamics and
        the contact row give f = −(νᵀJ̇q̇ + νᵀJ M⁻¹ (τ − τ_b)) / (νᵀJ M⁻¹ Jᵀν)."""
        state = self._state  # (one compiled call: the response with σ appended)
        return _kernels.response(
            state.J, state.M, state.M_chol, state.dJv, self._tau_b, self._nu, tau, self.scale_unit
        )[0]


class QPD(Formulation):
    """QP-D (variables q̈ and, in contact, the normal force f)."""

    scale_backoff = SCALE_BACKOFF

    def __init__(self, n: int, m: int, priorities: Priorities, qdd_limits: bool) -> None:
        super().__init__(n, m, priorities, qdd_limits)
        self._no_names = [("", "")] * n
        self._modes: dict[bool, ModeArrays] = {}
        # the motion level in one product: the first rows of Qᵀ [J, 0, a_p − a_d, a_d − J̇q̇] are
        # [A_motion, b_motion] (the zero column is f's, in contact), the scale's column then
        # divided by −c (with Q = [T, ν], T = Reference.T: the last row is νᵀ J, in
        # contact, the contact row)
        self._motion_rows: dict[bool, int] = {}
        # each mode's arrays the build's compiled call writes, in its order
        self._outputs: dict[bool, tuple[np.ndarray | None, ...]] = {}
        strict = not self.weighted
        for contact in (False, True):
            dims = self.dims(contact)
            self._motion_rows[contact] = dims.level_rows["motion"]
            arrays = ModeArrays(self, dims)
            A, b = arrays.A, arrays.b
            self._outputs[contact] = (
                A["motion"], b["motion"],
                A["posture"] if strict else None, b["posture"] if strict else None,
                arrays.C, arrays.E, arrays.e, arrays.l, arrays.u,
                b["scale"], b["force"] if contact else None, arrays.ub,
            )  # fmt: skip
            arrays.A["scale"][0, -1] = 1.0  # s = 1 (as σ = c s: σ = c)
            arrays.lb[-1] = 0.0
            if contact:
                arrays.A["force"][0, n] = 1.0  # f = f*
                arrays.lb[n] = 0.0
            for const in (arrays.A["scale"], arrays.A.get("force")):
                if const is not None:
                    const.flags.writeable = False
            self._modes[contact] = arrays

    def dims(self, contact: bool) -> Dims:
        rows = {
            "force": 1 if contact else 0,
            "motion": self.m - 1 if contact else self.m,
            "scale": 1,
            "posture": self.n,
        }
        n_var = self.n + (2 if contact else 1)
        return Dims(n_var, self.level_rows(rows), 1 if contact else 0, self.n)

    def build(self, state: RobotState, ref: Reference, bounds: Bounds) -> DTick:
        n = self.n
        contact = ref.normal is not None
        arrays = self._modes[contact]
        A, b = arrays.A, arrays.b
        J, M = state.J, state.M
        L_t = state.M_chol  # upper U with M = Uᵀ U, i.e. L_Mᵀ
        if L_t is None:
            raise np.linalg.LinAlgError("M(q) is not positive definite")
        qdd0 = ref.posture
        # Tᵀ (J q̈ + J̇q̇ − s (a_p − a_d) − a_d) = 0, a_d = −K_d ẋ: s scales all but the damping;
        # the motion level [A | b] as one product Qᵀ [J, 0, a_p − a_d, a_d − J̇q̇], the posture,
        # C = [M, −Jᵀν], the contact row, the torque rows' limits and the scale's and force's
        # targets and bounds in one compiled call
        strict = not self.weighted
        unit, tau_b = _kernels.qp_d_rows(
            J,
            M,
            L_t,
            state.dJv,
            ref.a_p,
            ref.damping,
            qdd0,
            state.h,
            ref.compensation,
            ref.nu if contact else None,
            bounds.tau_lo,
            bounds.tau_hi,
            self._motion_rows[contact],
            *self._outputs[contact],
            ref.f_star,
        )
        if not strict:  # the posture projected: L_Mᵀ N̄, N̄ = I − J̄ J (the f and s columns stay 0)
            JMi = J @ state.M_inv
            Lam_JMi = np.linalg.solve(JMi @ J.T, JMi)  # Λ J M⁻¹ = J̄ᵀ
            P = L_t - (L_t @ Lam_JMi.T) @ J
            A["posture"][:, :n] = P
            b["posture"][:] = P @ qdd0
        if not arrays.same_bounds(bounds):
            ub = arrays.ub
            if contact:
                ub[n] = np.inf if bounds.max_force is None else bounds.max_force
            if self.qdd_limits:
                arrays.lb[:n] = bounds.qdd_lo
                ub[:n] = bounds.qdd_hi
        qp = arrays.problem(bounds, self._names_contact if contact else self._names_free)
        return DTick(qp, state, tau_b, ref.nu if contact else None, unit, arrays.names)

    def qdd_fits(self, state: RobotState, ref: Reference, bounds: Bounds, tau: np.ndarray) -> bool:
        """q̈(τ) of :meth:`DTick.x_of` (the same function of the tick) within the q̈ bounds."""
        if bounds.qdd_lo is None or bounds.qdd_hi is None:
            return True
        nu = None if ref.normal is None else ref.nu
        qdd, _ = _response(state, _bias(state, ref), nu, tau)
        return bool(np.isfinite(qdd).all() and within(qdd, bounds.qdd_lo, bounds.qdd_hi))

    def _names_free(self, bounds: Bounds) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        """Row names in free mode: the torque rows, then the bounds of q̈ and s."""
        return bounds.tau_pairs, [*self._qdd_names(bounds), ("s_min", "")]

    def _names_contact(self, bounds: Bounds) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        """Row names in contact: the torque rows, then the bounds of q̈, f and s."""
        return bounds.tau_pairs, [*self._qdd_names(bounds), ("f_n>=0", "f_max"), ("s_min", "")]

    def _qdd_names(self, bounds: Bounds) -> list[tuple[str, str]]:
        if not self.qdd_limits:
            return self._no_names
        return list(zip(bounds.qdd_lo_names, bounds.qdd_hi_names, strict=True))


def _bias(state: RobotState, ref: Reference) -> np.ndarray:
    """τ_b = h − c_t Jᵀ S_p F_c (N·m): τ(x) = M q̈ − Jᵀ ν f + τ_b (the same compiled arithmetic
    as :meth:`QPD.build`'s, ``cpp/kernels.cpp``)."""
    return _kernels.qp_d_bias(state.h, state.J, ref.compensation)


def _response(
    state: RobotState, tau_b: np.ndarray, nu: np.ndarray | None, tau: np.ndarray
) -> tuple[np.ndarray, float]:
    """(q̈, f) that ``tau`` produces against the rigid surface of the model (f = 0 in free
    mode, ``nu`` None): f = −(νᵀJ̇q̇ + νᵀJ M⁻¹ (τ − τ_b)) / (νᵀJ M⁻¹ Jᵀν), M⁻¹ applied
    through its Cholesky factor (LU of M without one), in one compiled call
    (``cpp/kernels.cpp``)."""
    return _kernels.response(state.J, state.M, state.M_chol, state.dJv, tau_b, nu, tau)
