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

import operator

import numpy as np

from hqp_hybrid import _kernels
from hqp_hybrid.bounds import Bounds
from hqp_hybrid.formulation.base import (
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


class KTick(TickProblem):
    """QP-K's problem of one tick: x = τ; the normal force −νᵀ W (τ − h)."""

    __slots__ = ("_a_row", "_names", "_nu_Wh", "contact", "qp", "scale_unit")

    def __init__(
        self,
        qp: Problem,
        a_row: np.ndarray | None,
        nu_Wh: float,
        unit: float,
        names: tuple[str, ...] | None = None,
    ) -> None:
        """``a_row``: the contact row νᵀ W (τ's coefficients and s's 0; None in free mode)."""
        self.qp = qp
        self.contact = a_row is not None
        self._a_row = a_row
        self._nu_Wh = nu_Wh
        self.scale_unit = unit
        self._names = names

    def torque_of(self, x: np.ndarray) -> np.ndarray:
        return x[:-1].copy()

    def force_of(self, x: np.ndarray) -> float:
        if self._a_row is None:
            return 0.0
        # νᵀWh − a·x in plain floats: a numpy product costs several times more inside a tick
        return self._nu_Wh - sum(map(operator.mul, self._a_row.tolist(), x.tolist()))

    def decode(self, x: np.ndarray, bounds: Bounds) -> tuple[np.ndarray, float, float]:
        # τ = x[:n] clipped, f = νᵀWh − a·x in contact, s: one compiled call
        return _kernels.decode(
            x, None, None, -1, self._a_row, self._nu_Wh, self.scale_unit,
            bounds.tau_lo, bounds.tau_hi,
        )  # fmt: skip

    def level_names(self) -> tuple[str, ...]:
        return super().level_names() if self._names is None else self._names

    def x_of(self, tau: np.ndarray) -> np.ndarray:
        return np.append(tau, self.scale_unit)


class QPK(Formulation):
    """QP-K (variable τ).

    Its scale level has no backoff band: the posture level N_K acts on τ in the null space of
    the tool wrench, so it cannot see the direction (τ, s) + δ (Jᵀ T c, 1) along which the
    band would slow the motion, and the band would change nothing."""

    def __init__(self, n: int, m: int, priorities: Priorities, qdd_limits: bool) -> None:
        super().__init__(n, m, priorities, qdd_limits)
        self._s_names = [("s_min", "")]
        self._modes: dict[bool, ModeArrays] = {}
        # the motion level and the normal row in one product: Qᵀ [W h, W, w_p − w_d,
        # W h + w_d − c_t S_p F_c] with Q = [T, ν] (T = Reference.T) is [·, A_motion,
        # b_motion] on its first rows and [νᵀ W h, νᵀ W, ·, ·] on its last in contact; the
        # scale's column then divided by −c (``cpp/kernels.cpp``, qp_k_rows)
        self._motion_rows: dict[bool, int] = {}
        # each mode's arrays the build's compiled call writes, in its order (the hard rows:
        # the contact row, also the force level's matrix, then q̈'s)
        self._outputs: dict[bool, tuple[np.ndarray | None, ...]] = {}
        self._contact_row: dict[bool, np.ndarray | None] = {}
        for contact in (False, True):
            dims = self.dims(contact)
            self._motion_rows[contact] = dims.level_rows["motion"]
            arrays = ModeArrays(self, dims)
            A, b = arrays.A, arrays.b
            posture = n > m
            # the contact row νᵀ W (the force level's, also C's first): νᵀWτ low is pushing
            # hard, high pulling
            self._contact_row[contact] = A["force"][0] if contact else None
            self._outputs[contact] = (
                A["motion"], b["motion"],
                A["posture"] if posture else None, b["posture"] if posture else None,
                A["force"] if contact else None, arrays.C[:1] if contact else None,
                b["scale"], arrays.ub, b["force"] if contact else None,
                arrays.l[:1] if contact else None, arrays.u[:1] if contact else None,
            )  # fmt: skip
            arrays.A["scale"][0, n] = 1.0
            arrays.A["scale"].flags.writeable = False
            arrays.lb[n] = 0.0
            self._modes[contact] = arrays

    def dims(self, contact: bool) -> Dims:
        rows = {"force": 1 if contact else 0, "motion": self.m - 1 if contact else self.m}
        rows["scale"] = 1
        rows["posture"] = self.n if self.n > self.m else 0
        n_ineq = (1 if contact else 0) + (self.n if self.qdd_limits else 0)
        return Dims(self.n + 1, self.level_rows(rows), 0, n_ineq)

    def build(self, state: RobotState, ref: Reference, bounds: Bounds) -> KTick:
        n = self.n
        contact = ref.normal is not None
        arrays = self._modes[contact]
        C, l, u = arrays.C, arrays.l, arrays.u  # noqa: E741
        # Tᵀ W τ − s Tᵀ (w_p − w_d) = Tᵀ (W h + w_d − c_t S_p F_c), w_d = −K_d ẋ kept whole;
        # W = (J Jᵀ)⁻¹ J, the motion level, the posture rows, the contact row νᵀ W and the
        # scale's and force's targets and bounds in one compiled call
        found = _kernels.qp_k_rows(
            state.J,
            state.h,
            ref.w_p,
            ref.damping,
            ref.compensation,
            ref.nu if contact else None,
            ref.posture,
            self._motion_rows[contact],
            *self._outputs[contact],
            ref.f_star,
            np.inf if bounds.max_force is None else bounds.max_force,
        )
        if found is None:
            raise np.linalg.LinAlgError("J Jᵀ is singular: the tool Jacobian lost rank")
        unit, nu_Wh = found
        if self.qdd_limits:
            offset = _qdd_offset(state, ref)  # q̈ = M⁻¹τ − offset
            k = 1 if contact else 0
            C[k:, :n] = state.M_inv
            np.add(bounds.qdd_lo, offset, out=l[k:])
            np.add(bounds.qdd_hi, offset, out=u[k:])
        if not arrays.same_bounds(bounds):
            arrays.lb[:n] = bounds.tau_lo
            arrays.ub[:n] = bounds.tau_hi
        qp = arrays.problem(bounds, self._names_contact if contact else self._names_free)
        return KTick(qp, self._contact_row[contact], nu_Wh, unit, arrays.names)

    def qdd_fits(self, state: RobotState, ref: Reference, bounds: Bounds, tau: np.ndarray) -> bool:
        """The QP's q̈ rows at τ (the same arithmetic as :meth:`build`): q̈_lo + o ≤ M⁻¹ τ ≤
        q̈_hi + o with o = M⁻¹ (h − Jᵀ F_c), the measured wrench's model of q̈."""
        if bounds.qdd_lo is None or bounds.qdd_hi is None:
            return True
        offset = _qdd_offset(state, ref)
        v = state.M_inv @ tau
        lo, hi = bounds.qdd_lo + offset, bounds.qdd_hi + offset
        return bool(np.isfinite(v).all() and within(v, lo, hi))

    def _names_free(self, bounds: Bounds) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        """Row names in free mode: the q̈ rows, then the bounds of τ and s."""
        return self._qdd_names(bounds), bounds.tau_pairs + self._s_names

    def _names_contact(self, bounds: Bounds) -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
        """Row names in contact: the contact row and the q̈ rows, then the bounds of τ and s."""
        return [("f_max", "f_n>=0"), *self._qdd_names(bounds)], bounds.tau_pairs + self._s_names

    def _qdd_names(self, bounds: Bounds) -> list[tuple[str, str]]:
        if not self.qdd_limits:
            return []
        return list(zip(bounds.qdd_lo_names, bounds.qdd_hi_names, strict=True))


def _qdd_offset(state: RobotState, ref: Reference) -> np.ndarray:
    """o = M⁻¹ (h − Jᵀ F_c) (rad/s²): q̈ = M⁻¹ τ − o, the measured wrench's model of q̈."""
    return state.M_inv @ (state.h - state.J.T @ ref.F_c)
