"""Problem data and result types of the hierarchical least-squares QP.

A problem over the decision variable x ∈ ℝᴺ is

    hard:    E x = e                      (k×N, k may be 0)
             l ≤ C x ≤ u                  (p×N, entries of l, u may be ±inf)
             lb ≤ x ≤ ub                  (N,  ±inf allowed)
    levels:  minimise ½‖A_i x − b_i‖²     (r_i×N, i = 1…L, in priority order)

Levels are either solved as a strict cascade (each level optimal subject to the hard
constraints and to every higher level keeping its optimum) or as one weighted QP
(``Σ_i w_i ½‖A_i x − b_i‖²``); see :mod:`hqp_hybrid.qp.cascade` and
:mod:`hqp_hybrid.qp.weighted`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Every value ``QPResult.status`` can take.
STATUSES: tuple[str, ...] = ("solved", "infeasible", "max_iter", "bad_data", "failed")

#: A row name: one name for the row, or a ``(lower_name, upper_name)`` pair so that
#: ``QPResult.active`` says which side binds (e.g. ``("tau_min[3]", "tau_max[3]")``).
RowName = str | tuple[str, str]


@dataclass(frozen=True, slots=True)
class Level:
    """One task: minimise ½‖A x − b‖² (``weight`` is used only in weighted mode).

    Attributes:
        name: Level name, reported back by the caller (e.g. ``"force"``).
        A: Task matrix, shape (r, N). ``r = 0`` skips the level.
        b: Task target, shape (r,).
        weight: Weight w ≥ 0 of the level in weighted mode (ignored in strict mode).
        backoff: Strict mode, for a one-row level on one variable (A = a e_jᵀ with a > 0, a
            finite lower bound lb_j, the target t = b/a): when the level is short
            (x_j* < t), the levels below keep x_j in [x_j* − w, x_j*] instead of at x_j*,
            w = min(backoff · (x_j* − lb_j), t − x_j*). Maximising one variable is a linear
            program, whose optimum jumps between vertices of the feasible polytope as the
            data move; the band leaves the levels below a neighbourhood of the optimum to
            choose from, so the solution moves continuously with the data. w is 0 when the
            level is met, so nothing changes then. In [0, 1]; 0 (the default): hold x_j*.
    """

    name: str
    A: FloatArray
    b: FloatArray
    weight: float = 1.0
    backoff: float = 0.0


@dataclass(frozen=True, slots=True)
class Problem:
    """One tick's hierarchical QP; ``None`` means "absent" (no rows / no bound).

    Attributes:
        levels: Levels in priority order (highest first).
        E, e: Hard equalities ``E x = e``, shapes (k, N), (k,).
        C, l, u: Hard inequalities ``l ≤ C x ≤ u``, shapes (p, N), (p,), (p,);
            ``l`` / ``u`` default to −inf / +inf when ``C`` is given.
        lb, ub: Variable bounds, shape (N,), default ∓inf.
        ineq_names: One :data:`RowName` per row of ``C`` (default ``"ineq[i]"``).
        bound_names: One :data:`RowName` per variable (default ``"x[i]"``).
    """

    levels: Sequence[Level]
    E: FloatArray | None = None
    e: FloatArray | None = None
    C: FloatArray | None = None
    l: FloatArray | None = None  # noqa: E741 (the math's name)
    u: FloatArray | None = None
    lb: FloatArray | None = None
    ub: FloatArray | None = None
    ineq_names: Sequence[RowName] | None = field(default=None)
    bound_names: Sequence[RowName] | None = field(default=None)


class QPResult(NamedTuple):
    """Outcome of :meth:`HierarchicalSolver.solve`.

    Attributes:
        x: Solution (N,), finite and within every hard constraint when ``ok``; ``None``
            when not ``ok``.
        ok: ``x`` is usable: finite and satisfies every hard constraint (tolerance
            ``feas_tol``). In strict mode a lower level may still have failed: then
            ``ok`` is true, ``status`` says why that level failed and
            ``levels_solved < len(levels)``.
        status: ``"solved"`` when every level was solved; otherwise the reason of the
            first failure: ``"infeasible"``, ``"max_iter"``, ``"bad_data"`` (non-finite
            or inconsistent input, no backend called) or ``"failed"``.
        level_residuals: ‖A_i x − b_i‖ per level (same order as ``levels``); NaN when
            there is no ``x``.
        levels_solved: Number of leading levels solved (strict mode); ``len(levels)``
            or 0 in weighted mode.
        active: Names of inequality rows then bounds at a limit at ``x``.
        iterations: Total backend iterations (0 for backends that do not report them).
        backend: Backend name, e.g. ``"daqp"``.
    """

    x: FloatArray | None
    ok: bool
    status: str
    level_residuals: tuple[float, ...]
    levels_solved: int
    active: tuple[str, ...]
    iterations: int
    backend: str
