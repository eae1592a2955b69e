"""A strict hierarchy in one call of DAQP's own hierarchical mode: a working set to certify.

DAQP solves a prioritised list of constraint groups in one C call (``daqp.solve`` with H and
f given as ``None`` and one break point per group): each group's rows are softened in turn and
their slacks minimised, group after group, the groups above held. Two properties of that mode
decide how a problem is written for it:

- DAQP scales every row to unit norm. For a hard row that changes nothing; for a level's rows
  it changes the objective (‖A x − b‖² becomes a sum weighted by 1/‖A_i‖²), which is not the
  level's least squares (given the levels' rows as they are, the optimum was 0.65 relative away
  from the cascade's at the median of 400 QP-D problems);
- a group's slack is the product of its multiplier and ``rho_soft``, and each group's point is
  a least-distance one, so the slack is minimised only to a tolerance.

So each level's residual is made a variable. With w = A x − b stacked over every level (m
rows), the decision variable is (x, w) ∈ ℝᴺ⁺ᵐ and the groups are

    hard:     E x = e,   l ≤ C x ≤ u,   lb ≤ x ≤ ub,   A_k x − w_k = b_k  (every level k)
    level k:  w_k = 0                                    (unit rows: scaling is a no-op)
    last:     x = 0                                      (the least-norm point among ties)

Minimising ‖w_k‖ with the levels above held is minimising ‖A_k x − b_k‖ with them held: the
strict optimum, in one call of 30–80 µs here. It is not exact, though. With DAQP's default
tolerances (1e-6) 99 of 12 067 problems captured in closed loop (Panda and xArm7, QP-D, 0.18–
0.30× torque limits) ended lexicographically worse than the cascade, one 18 % away; with
``primal_tol`` and ``rho_soft`` at 1e-8 none did (1.9e-6 relative at most), but on QP-K problems
whose motion level is short the posture level still ended up to 10 % above its optimum, and the
hard rows are met only to DAQP's 1e-8 on scaled rows.

DAQP's point is therefore used only for what it is reliable about, its working set: the rows
at a limit there (within :data:`AT_LIMIT`). The solver then solves the hierarchy exactly on
that set and certifies it (:func:`~hqp_hybrid.qp.active_set.certified_at_stack`), or runs the
cascade.
Over those 12 067 problems the certified point matched the cascade to 2e-7 relative (the
backoff band's edge is placed from DAQP's point), and 91.8 % of DAQP's working sets were
certified at once (``benchmarks/daqp_hierarchy.py``).
"""

from __future__ import annotations

import numpy as np

from hqp_hybrid.qp.backends.base import import_module
from hqp_hybrid.qp.cascade import Band
from hqp_hybrid.qp.guards import Stack
from hqp_hybrid.qp.problem import FloatArray

#: A hard row within this (times 1 + |row value|) of a limit at DAQP's point, or beyond it, is
#: in the working set guessed from it (DAQP's own tolerance is 1e-8 on rows scaled
#: to unit norm).
AT_LIMIT = 1e-7

#: DAQP's ``sense`` flags of an equality row (active and immutable).
_EQUALITY = 5


class NativeHierarchy:
    """The arrays of one problem shape in DAQP's hierarchical form, allocated once.

    Args:
        stack: The solver's :class:`~hqp_hybrid.qp.guards.Stack` (its data are read at each
            :meth:`solve`).
        max_iter: DAQP's iteration limit.

    Raises:
        SolverNotFound: DAQP is not installed.
    """

    def __init__(self, stack: Stack, max_iter: int) -> None:
        self._daqp = import_module("daqp", "pip install daqp")
        n, k, p = stack.n_var, stack.n_eq, stack.n_ineq
        m = sum(stack.level_rows)
        big_n = n + m
        top = k + m + p  # E, the levels' definitions, C: rows of the stack's products
        self._n, self._top, self._p = n, top, p
        self._stack = stack
        self.matrix = np.zeros((top + m + n, big_n))
        self.matrix[k : k + m, n:] = -np.eye(m)  # A x − w = b
        self.matrix[top : top + m, n:] = np.eye(m)  # w = 0, level by level
        self.matrix[top + m :, :n] = np.eye(n)  # x = 0, last
        rows = big_n + top + m + n
        # the lower and upper limits as the rows of one array: each fill below is one copy
        self.limits = np.zeros((2, rows))
        self.lower, self.upper = self.limits[0], self.limits[1]
        self.lower[n:big_n] = -np.inf  # w is free
        self.upper[n:big_n] = np.inf
        self.sense = np.zeros(rows, dtype=np.int32)
        self.sense[big_n : big_n + k + m] = _EQUALITY
        breaks = [big_n + top]
        for r in stack.level_rows:
            if r:
                breaks.append(breaks[-1] + r)
        breaks.append(breaks[-1] + n)
        self.breaks = np.array(breaks, dtype=np.int32)
        #: The keyword arguments of every ``daqp.solve`` call (see the module docstring).
        self.daqp_settings: dict[str, float] = {
            "iter_limit": max_iter,
            "eps_prox": 0.0,
            "primal_tol": 1e-8,
            "rho_soft": 1e-8,
        }

    def solve(self) -> tuple[FloatArray | None, int]:
        """DAQP's point of the strict hierarchy in the stack (None when DAQP fails) and its
        iterations."""
        stack, n, top, p = self._stack, self._n, self._top, self._p
        self.matrix[:top, :n] = stack.products[:top]
        big_n = self.matrix.shape[1]
        limits, hard = self.limits, stack.limits  # (2, ·): lower, upper
        limits[:, :n] = hard[:, p:]
        limits[:, big_n : big_n + top - p] = stack.rhs  # (both rows)
        limits[:, big_n + top - p : big_n + top] = hard[:, :p]
        return self._call()

    def solve_rest(self, band: Band) -> tuple[FloatArray | None, int]:
        """After :meth:`solve`, with ``band`` opened in the stack's limits (its variable's
        lower bound raised): DAQP's point of the same hierarchy with the banded level emptied
        (the next :meth:`solve` writes these rows again)."""
        stack, n = self._stack, self._n
        big_n = self.matrix.shape[1]
        row = stack.starts[band.k]  # its definition row, among the general rows
        self.matrix[row, :n] = 0.0
        self.lower[big_n + row] = self.upper[big_n + row] = 0.0
        self.lower[band.j] = stack.hard.lo0[band.row]
        return self._call()

    def _call(self) -> tuple[FloatArray | None, int]:
        x, _, flag, info = self._daqp.solve(  # type: ignore[attr-defined]
            None,
            None,
            self.matrix,
            self.upper,
            self.lower,
            self.sense,
            self.breaks,
            **self.daqp_settings,
        )
        if flag not in (1, 2):
            return None, int(info["iterations"])
        return x[: self._n], int(info["iterations"])
