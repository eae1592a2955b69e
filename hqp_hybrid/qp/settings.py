"""Numerical settings of :class:`~hqp_hybrid.qp.HierarchicalSolver` (defaults are the measured
choices; most users never change them)."""

from __future__ import annotations

from dataclasses import dataclass, field

from hqp_hybrid import _validate
from hqp_hybrid.qp.cascade import CascadeSettings


@dataclass(frozen=True, slots=True)
class SolverSettings:
    """How each tick's hierarchical QP is solved.

    Attributes:
        max_iter: Iteration cap of every backend solve (bounded tick time).
        eps: Backend tolerance on the scaled level QP (units of x): DAQP primal tolerance,
            ProxQP absolute residual.
        active_tol: A row is reported in ``active`` when within active_tol · max(1, |limit|)
            of a limit.
        warm_start: Warm-start each level from the previous call.
        equality_first: Start like a primal active-set method with an empty working set: solve
            the hierarchy with its equalities only (:mod:`~hqp_hybrid.qp.unconstrained`) and
            return that point when it meets every inequality (it is then the optimum);
            otherwise go on to ``native`` or the cascade. ``False`` skips this step.
        warm_working_set: Strict priorities: after a tick whose optimum had active rows,
            first try that working set: solve the hierarchy with those rows held
            (:mod:`~hqp_hybrid.qp.active_set`) and return the point if it is certified optimal
            (primal and level-by-level KKT); else go on (``native``, the cascade). While
            fewer than half of the recent guesses hit, only one tick in 8 tries. Used only
            with ``equality_first``. In closed loop it is usually the optimum's and costs no
            backend call.
        certify_tol: Tolerance of that certificate (relative primal and dual residuals).
        native: Strict priorities: when the equality-first step (and the last tick's
            working set) did not give the optimum, take the working set from one call of
            DAQP's own hierarchical mode (:mod:`~hqp_hybrid.qp.native`), solve the hierarchy
            exactly on it and certify it (:mod:`~hqp_hybrid.qp.active_set`); the
            level-by-level cascade runs only when DAQP fails or the set is not certified.
            The answer is the cascade's (to 2e-7 relative, measured); a binding tick unlike
            the last one takes 0.7-0.8× its time with the cascade alone. ``None`` (the
            default): on when the backend is DAQP, off otherwise; ``True`` with another
            backend is refused.
        cascade: Numerical settings of the level reduction (:class:`CascadeSettings`).
    """

    max_iter: int = 1000
    eps: float = 1e-9
    active_tol: float = 1e-9
    warm_start: bool = True
    equality_first: bool = True
    warm_working_set: bool = True
    certify_tol: float = 1e-9
    native: bool | None = None
    cascade: CascadeSettings = field(default_factory=CascadeSettings)

    def __post_init__(self) -> None:
        _validate.count(self.max_iter, "max_iter")
        _validate.positive(self.eps, "eps")
        _validate.positive(self.active_tol, "active_tol")
        _validate.positive(self.certify_tol, "certify_tol")
        _validate.instance(self.cascade, CascadeSettings, "cascade")
        if self.native is not None:
            _validate.instance(self.native, bool, "native")
