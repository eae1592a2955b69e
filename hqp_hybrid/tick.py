"""One control tick's inputs, with the closed form and the QP made on demand, at most once."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hqp_hybrid import _validate
from hqp_hybrid.bounds import Bounds
from hqp_hybrid.errors import _Singular
from hqp_hybrid.formulation import Formulation, TickProblem
from hqp_hybrid.laws import Reference
from hqp_hybrid.output import Command, new_command
from hqp_hybrid.state import RobotState


class Tick:
    """State, references and bounds of one tick; :attr:`closed_form` and :attr:`problem` are
    computed the first time they are read (a fast-path tick never builds the QP; a QP tick
    without fallback never computes the closed form).

    Both raise the controller's internal singular signal where the model is undefined (tool
    Jacobian out of rank, M not positive definite, a non-finite closed form).
    """

    __slots__ = (
        "_law",
        "_problem",
        "_tau_cf",
        "bounds",
        "formulation",
        "ref",
        "state",
        "torque_margin",
    )

    def __init__(
        self,
        state: RobotState,
        ref: Reference,
        bounds: Bounds,
        law: Callable[[RobotState, Reference], np.ndarray],
        formulation: Formulation,
        torque_margin: float = float("nan"),
    ) -> None:
        self.state = state
        self.torque_margin = torque_margin  # the gravity-torque margin at q (see Command)
        self.ref = ref
        self.bounds = bounds
        self.formulation = formulation
        self._law = law
        self._tau_cf: np.ndarray | None = None
        self._problem: TickProblem | None = None

    @property
    def contact(self) -> bool:
        """Contact mode this tick."""
        return self.ref.normal is not None

    @property
    def closed_form(self) -> np.ndarray:
        """The law's unclipped τ (N·m)."""
        if self._tau_cf is None:
            try:
                tau = self._law(self.state, self.ref)
            except np.linalg.LinAlgError:
                raise _Singular("the closed form is undefined here") from None
            if not _validate.finite(tau):
                raise _Singular("the closed form is not finite here")
            self._tau_cf = tau
        return self._tau_cf

    @property
    def problem(self) -> TickProblem:
        """This tick's QP and its decoding maps."""
        if self._problem is None:
            try:
                self._problem = self.formulation.build(self.state, self.ref, self.bounds)
            except np.linalg.LinAlgError:
                raise _Singular("the QP is undefined here") from None
        return self._problem

    def force_target(self) -> float:
        """f* clipped to [0, f_max]: what the force level can reach within its hard bounds."""
        f_max = np.inf if self.bounds.max_force is None else self.bounds.max_force
        return min(max(self.ref.f_star, 0.0), f_max)

    def command(
        self, tau: np.ndarray, backend: str, status: str, f_cmd: float, **fields: object
    ) -> Command:
        """A :class:`hqp_hybrid.Command` of this tick, its mode and force fields filled in."""
        return new_command(
            tau,
            "contact" if self.contact else "free",
            status=status,
            backend=backend,
            f_n=self.ref.f_n,
            f_star=self.ref.f_star,
            f_cmd=f_cmd,
            torque_margin=self.torque_margin,
            **fields,  # type: ignore[arg-type]
        )
