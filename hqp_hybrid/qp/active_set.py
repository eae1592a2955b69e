r"""A guessed working set, solved exactly and certified: the cascade's shortcut on ticks where
limits bind.

Limits that bind tend to keep binding from one tick to the next. Given a working set W (hard
rows held at one of their limits, e.g. the previous tick's active rows), the hierarchy with W
added to the hard equalities is plain equality-constrained least squares, solved exactly by the
null-space recursion (the minimum-norm least-squares solution at each level). Its point x_W is the
lexicographic optimum of the inequality-constrained problem when both of these hold:

- **primal**: x_W meets every hard row (to ``tol`` · (1 + |row value|));
- **dual**, at every level k: x_W is optimal for level k over S_{k−1} = {x feasible :
  E x = e, A_j x = A_j x_W for j < k}. Linear constraints need no qualification, so the KKT
  conditions are necessary and sufficient: with g_k = A_kᵀ (A_k x_W − b_k), N_k an orthonormal
  basis of null([E; A_1; …; A_{k−1}]) and s_i = +1 (upper limit) or −1 (lower) the side of
  each held row c_i, there must be λ ≥ 0 with N_kᵀ (g_k + Σ_i s_i c_i λ_i) = 0. That is a
  non-negative least-squares problem of |W| unknowns (Lawson–Hanson); its residual must
  vanish (relative ``tol``).

The optimum is used only when it is unique, i.e. [E; A_1; …; A_L] has full column rank
(as in both of the controller's formulations); otherwise the cascade's minimum-norm choice in
the undetermined directions would differ. Anything else (a guess that fails either check, a
singular system) returns None and the caller runs the cascade: this is a shortcut to the same
answer, never a different one.

If a check fails, a primal-dual active-set step proposes the next set (``rounds`` > 1: add the
rows x_W violates, or release the row with the most negative multiplier); the controller's
solver makes one round (measured: on the Panda's binding ticks in closed loop the previous
tick's set is the optimum's on ≈ 9 ticks in 10, and a further round costs about as much as
the cascade saves). Strict priorities only: with weighted ones the cascade is one QP already.

The numerics are compiled (``cpp/certificate.cpp``, the extension module
``hqp_hybrid.qp._certificate``, built with the package): ranks, null spaces and minimum-norm
solutions from Householder QR with column pivoting (a pivot counts above 1e-10 of the largest),
and the non-negative least squares. The same steps in numpy and scipy took about 5× as long
(254 against 47 µs per call on the binding problems of the tick benchmark); this module only
passes the arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hqp_hybrid.qp import _certificate
from hqp_hybrid.qp.guards import Checked, HardRows, Stack
from hqp_hybrid.qp.problem import FloatArray


class WorkingSet(NamedTuple):
    """Hard rows (indices into ``HardRows.G0``) held at a limit, and which one (True: upper)."""

    rows: np.ndarray
    upper: np.ndarray


def working_set(at_lo: np.ndarray, at_hi: np.ndarray) -> WorkingSet | None:
    """The rows at a limit (masks of the rows at their lower and at their upper limit); None
    when there is none. A row at both limits (l = u) is held at its upper one."""
    rows = np.flatnonzero(at_lo | at_hi)
    if not rows.size:
        return None
    return WorkingSet(rows, at_hi[rows])


def certified_solution(
    checked: Checked,
    hard: HardRows,
    ws: WorkingSet,
    tol: float,
    rounds: int = 1,
) -> tuple[FloatArray, WorkingSet] | None:
    """The lexicographic optimum and its working set, if ``ws`` or one of the ``rounds`` − 1
    working sets it leads to is the optimal one (see the module docstring), else None.

    A working set that fails a check is changed as a primal-dual active-set method would: the
    hard rows the point violates are added (at the side they cross); else the held row whose
    multiplier is most negative at the first level whose KKT conditions fail is released.
    Every returned point has passed both checks, so the rounds change the cost, never the
    answer.
    """
    levels = _levels(checked)
    if levels is None:
        return None
    found = _certificate.certify(
        checked.E, checked.e, *levels, hard.G0, hard.lo0, hard.hi0, ws.rows, ws.upper, tol, rounds
    )
    return None if found is None else (found[0], WorkingSet(found[1], found[2]))


def certified_at(
    checked: Checked,
    hard: HardRows,
    x0: FloatArray,
    at_tol: float,
    tol: float,
    rounds: int = 1,
) -> tuple[FloatArray, WorkingSet] | None:
    """:func:`certified_solution` from the working set a point x0 suggests (such as DAQP's
    tolerance-accurate one): the rows within ``at_tol`` · (1 + |G0_i x0|) of a limit or beyond
    it, a row at both limits held at its lower one."""
    levels = _levels(checked)
    if levels is None:
        return None
    found = _certificate.certify_at(
        x0, at_tol, checked.E, checked.e, *levels, hard.G0, hard.lo0, hard.hi0, tol, rounds
    )
    return None if found is None else (found[0], WorkingSet(found[1], found[2]))


def certified_stack(
    stack: Stack, ws: WorkingSet, tol: float, spans: list[int], rounds: int = 1
) -> tuple[FloatArray, WorkingSet] | None:
    """:func:`certified_solution` of the data in a solver's
    :class:`~hqp_hybrid.qp.guards.Stack` (see :func:`certified_at_stack`)."""
    found = _certificate.certify_stack(
        stack.products, stack.rhs, stack.limits, stack.n_eq, spans, ws.rows, ws.upper, tol, rounds
    )
    return None if found is None else (found[0], WorkingSet(found[1], found[2]))


def certified_at_stack(
    stack: Stack,
    x0: FloatArray,
    at_tol: float,
    tol: float,
    spans: list[int],
    rounds: int = 1,
) -> tuple[FloatArray, WorkingSet] | None:
    """:func:`certified_at` of the data in a solver's :class:`~hqp_hybrid.qp.guards.Stack` (as
    :func:`~hqp_hybrid.qp.guards.validate` filled it; its limits as they are now), the levels
    given by ``spans``: the (first row, rows) pairs of those with rows in ``stack.rows``, flat.
    The same answer, from three arrays instead of a dozen."""
    found = _certificate.certify_at_stack(
        x0, at_tol, stack.products, stack.rhs, stack.limits, stack.n_eq, spans, tol, rounds
    )
    return None if found is None else (found[0], WorkingSet(found[1], found[2]))


def _levels(checked: Checked) -> tuple[list[FloatArray], list[FloatArray]] | None:
    """The rows and targets of the levels that have rows (None: no level)."""
    A = [Ak for Ak in checked.A if Ak.shape[0]]
    if not A:
        return None
    return A, [bk for Ak, bk in zip(checked.A, checked.b, strict=True) if Ak.shape[0]]
