"""A strict hierarchy in one call of DAQP's own hierarchical mode: a working set to certify.

DAQP solves a prioritised list of constraint groups in one C call (``daqp_quadprog`` with H
and f null and one break point per group): each group's rows are softened in turn and their
slacks minimised, group after group, the groups above held. Two properties of that mode decide
how a problem is written for it:

- DAQP scales every row to unit norm. For a hard row that changes nothing; for a level's rows
  it changes the objective (‖A x − b‖² becomes a sum weighted by 1/‖A_i‖²), which is not the
  level's least squares (given the levels' rows as they are, the optimum was 0.65 relative away
  from the cascade's at the median of 400 QP-D problems);
- a group's slack is the product of its multiplier and ``rho_soft``, and each group's point is
  a least-distance one, so the slack is minimised only to a tolerance.

So each level's rows are first turned into rows of one norm: (U A_k, U b_k) for an orthogonal U
found by Givens rotations (the Schur–Horn construction: at most r_k − 1 rotations). The level's
least squares ‖U (A_k x − b_k)‖ = ‖A_k x − b_k‖ is unchanged, and DAQP's scaling divides every
row by the same number, which leaves its minimiser as it is. The groups are then

    hard:     E x = e,   l ≤ C x ≤ u,   lb ≤ x ≤ ub
    level k:  U A_k x = U b_k        (rows of one norm)
    last:     x = 0                  (the least-norm point among ties)

An earlier form made each level's residual a variable (w_k = A_k x − b_k as hard rows, w_k = 0
as the level): the same optimum on N + Σ r_k unknowns, at 1.6–3× the time of this one.

DAQP's point is not exact (its tolerances are 1e-8 here, on scaled rows), so it is used only
for what it is reliable about, its working set: the rows at a limit there (within
:data:`AT_LIMIT`). The solver then solves the hierarchy exactly on that set and certifies it
(:func:`~hqp_hybrid.qp.active_set.certified_at_stack`), or runs the cascade
(``benchmarks/daqp_hierarchy.py`` measures how close DAQP's point is and how often its working
set is certified).

The arrays are filled and DAQP is called in compiled code (``cpp/native.cpp``, the extension
module ``hqp_hybrid.qp._native``): the fill through numpy's C API, the call through DAQP's own
C entry point, whose address this module takes from the installed ``daqp`` extension with
``ctypes`` for the DAQP version whose structures it was written against. With another
version the same arrays go through ``daqp.solve``, the same C function behind DAQP's Python
wrapper (about 15 µs more per call here).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from typing import Any

import numpy as np

from hqp_hybrid.qp import _native
from hqp_hybrid.qp.backends.base import import_module
from hqp_hybrid.qp.cascade import Band
from hqp_hybrid.qp.guards import Stack
from hqp_hybrid.qp.problem import FloatArray

#: A hard row within this (times 1 + |row value|) of a limit at DAQP's point, or beyond it, is
#: in the working set guessed from it. DAQP's tolerance is 1e-8 on rows scaled to unit norm,
#: but its point can sit further inside: 7.7e-7 N·m below a torque row the optimum holds, on a
#: QP-K tick of the tick benchmark. At 1e-7, 14 of its 600 QP-K binding problems (0.2-0.5×
#: limits) went to the cascade; at 1e-6 none, and DAQP's set was certified at once on 93.1 %
#: of the closed-loop problems of ``benchmarks/daqp_hierarchy.py`` (92.4 % at 1e-7). A row
#: guessed in that the optimum does not hold fails the certificate (the cascade answers).
AT_LIMIT = 1e-6

#: DAQP's ``sense`` flags of an equality row (active and immutable).
_EQUALITY = 5

#: The DAQP version whose C structures ``cpp/native.cpp`` declares.
DAQP_C_VERSION = "0.11.0"


def c_entry_points(daqp: Any) -> tuple[int, int] | None:
    """The addresses of ``daqp_quadprog`` and ``daqp_default_settings`` in the installed DAQP
    extension module, or None when its version is not :data:`DAQP_C_VERSION` (or they are not
    exported)."""
    try:
        if importlib.metadata.version("daqp") != DAQP_C_VERSION:
            return None
        library = ctypes.CDLL(daqp.__file__)
        entry = ctypes.cast(library.daqp_quadprog, ctypes.c_void_p).value
        defaults = ctypes.cast(library.daqp_default_settings, ctypes.c_void_p).value
    except (importlib.metadata.PackageNotFoundError, OSError, AttributeError):
        return None
    return (entry, defaults) if entry and defaults else None


class NativeHierarchy:
    """The arrays of one problem shape in DAQP's hierarchical form, allocated once.

    Args:
        stack: The solver's :class:`~hqp_hybrid.qp.guards.Stack` (its data are read at each
            :meth:`solve`).
        max_iter: DAQP's iteration limit.

    Attributes:
        daqp_settings: DAQP's settings of every call: ``iter_limit``, ``eps_prox``,
            ``primal_tol`` and ``rho_soft``.
        entry_points: The addresses of DAQP's C functions (None: through ``daqp.solve``).

    Raises:
        SolverNotFound: DAQP is not installed.
    """

    def __init__(self, stack: Stack, max_iter: int) -> None:
        self._daqp = import_module("daqp", "pip install daqp")
        self.entry_points = c_entry_points(self._daqp)
        n, k, p = stack.n_var, stack.n_eq, stack.n_ineq
        m = sum(stack.level_rows)
        self._n, self._k, self._p = n, k, p
        self._stack = stack
        self._levels = [r for r in stack.level_rows if r]
        rows = k + p + m + n
        self.matrix = np.zeros((rows, n))
        self.matrix[k + p + m :] = np.eye(n)  # x = 0, last (fill leaves it)
        # the lower and upper limits, simple bounds first, as the rows of one array
        self.bounds = np.zeros((2, n + rows))
        self.lower, self.upper = self.bounds[0], self.bounds[1]
        self.sense = np.zeros(n + rows, dtype=np.int32)
        self.sense[n : n + k] = _EQUALITY
        breaks = [n + k + p]
        for r in self._levels:
            breaks.append(breaks[-1] + r)
        breaks.append(breaks[-1] + n)
        self.breaks = np.array(breaks, dtype=np.int32)
        self.daqp_settings: dict[str, float] = {
            "iter_limit": max_iter,
            "eps_prox": 0.0,
            "primal_tol": 1e-8,
            "rho_soft": 1e-8,
        }

    def solve(self) -> tuple[FloatArray | None, int]:
        """DAQP's point of the strict hierarchy in the stack (None when DAQP fails) and its
        iterations."""
        stack = self._stack
        _native.fill(
            stack.products,
            stack.rhs,
            stack.limits,
            self._k,
            self._p,
            self._levels,
            self.matrix,
            self.bounds,
        )
        return self._call()

    def solve_rest(self, band: Band) -> tuple[FloatArray | None, int]:
        """After :meth:`solve`, with ``band`` opened in the stack's limits (its variable's
        lower bound raised): DAQP's point of the same hierarchy with the banded level emptied
        (its one row; the next :meth:`solve` writes it again)."""
        row = self._p + self._stack.starts[band.k]  # among the matrix's rows
        self.matrix[row] = 0.0
        self.lower[self._n + row] = self.upper[self._n + row] = 0.0
        self.lower[band.j] = self._stack.hard.lo0[band.row]
        return self._call()

    def _call(self) -> tuple[FloatArray | None, int]:
        settings = self.daqp_settings
        if self.entry_points is not None:
            x, _, iterations = _native.quadprog(
                *self.entry_points,
                self.matrix,
                self.bounds,
                self.sense,
                self.breaks,
                int(settings["iter_limit"]),
                float(settings["eps_prox"]),
                float(settings["primal_tol"]),
                float(settings["rho_soft"]),
            )
            return x, iterations
        x, _, flag, info = self._daqp.solve(  # type: ignore[attr-defined]
            None, None, self.matrix, self.upper, self.lower, self.sense, self.breaks, **settings
        )
        return (x if flag in (1, 2) else None), int(info["iterations"])
