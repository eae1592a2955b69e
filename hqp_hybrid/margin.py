"""Torque margin of a posture: a null-space push away from the torque limits.

With joint torque limits τ_max and the gravity torque g(q), the utilisation of joint i is
uᵢ = |gᵢ(q)| / τ_max,i. Above a threshold ρ the posture pays U(q) = ½ Σᵢ max(0, uᵢ − ρ)², and the
posture reference gets −k_m ∇U(q), with ∇U = (∂g/∂q)ᵀ (max(0, u − ρ) · sign(g) / τ_max) from
pinocchio's gravity derivatives. The QP applies the posture reference in the null space of the
task only, so the push costs the tool nothing; while every uᵢ ≤ ρ it is zero and the controller
is the plain law. Gravity alone is used (what the arm needs to hold itself in free space): that
is the margin a lift-off or a retreat needs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hqp_hybrid import _kernels, _validate
from hqp_hybrid.robot import Robot
from hqp_hybrid.state import compiled_dynamics


def gravity_margin(g: np.ndarray, limits: np.ndarray) -> float:
    """min over joints of 1 − |gᵢ| / τ_max,i for the gravity torque g (N·m) and the torque
    limits (N·m): below 0 the arm cannot hold its own weight."""
    return _kernels.gravity_margin(g, limits)


class TorqueMargin:
    """The gravity-torque margin U(q) and its gradient for one arm.

    Args:
        robot: The arm.
        gain: k_m (law D: 1/s², law K: N·m), ≥ 0; 0 turns the push off.
        threshold: ρ ∈ (0, 1), the utilisation above which the posture is pushed.
    """

    def __init__(self, robot: Robot, gain: float, threshold: float = 0.8) -> None:
        self.gain = _validate.nonnegative(gain, "margin_gain")
        self.threshold = _validate.positive(threshold, "margin_threshold")
        if self.threshold >= 1.0:
            raise ValueError(f"margin_threshold must lie in (0, 1), got {threshold}")
        self._model = robot.model
        self._data = robot.model.createData()
        self._dynamics = compiled_dynamics(robot)  # its own data (None: pinocchio's calls)
        #: min over joints of 1 − |gᵢ(q)| / τ_max,i at the last :meth:`push` (< 0: the arm
        #: cannot hold its own weight there); NaN before the first.
        self.value = float("nan")

    def push(self, q: np.ndarray, limits: np.ndarray) -> np.ndarray | None:
        """−k_m ∇U(q) (posture units), or None while no joint is above the threshold (or the
        push is off); sets :attr:`value`, the margin at q, in either case."""
        dyn = self._dynamics
        if dyn is not None:
            g = dyn.gravity(q)
        else:
            g = pin.computeGeneralizedGravity(self._model, self._data, q)
        self.value = gravity_margin(g, limits)
        if self.gain == 0.0 or 1.0 - self.value <= self.threshold:  # no uᵢ above ρ
            return None
        if dyn is not None:
            dg = dyn.gravity_derivatives(q)
        else:
            dg = pin.computeGeneralizedGravityDerivatives(self._model, self._data, q)
        # −k_m (∂g/∂q)ᵀ (max(0, u − ρ) sign(g) / τ_max), in one compiled call (cpp/kernels.cpp)
        return _kernels.margin_push(g, dg, limits, self.threshold, self.gain)
