"""``HierarchicalSolver``: the entry point of the QP layer (one instance per QP shape).

Dimensions are fixed at construction, which builds every backend object once (one per
cascade level, plus one for the rare feasibility projection), so :meth:`solve` only
fills and solves them. :meth:`solve` never raises for bad numbers and never prints; it
raises ``ValueError`` only for shapes that do not match the construction (a
programming error).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hqp_hybrid.qp.backends import QPBackend, make_backend
from hqp_hybrid.qp.cascade import (
    CascadeSettings,
    ensure_feasible,
    initial_reduction,
    solve_level,
)
from hqp_hybrid.qp.guards import (
    Checked,
    HardRows,
    active_rows,
    equality_violation,
    validate,
)
from hqp_hybrid.qp.problem import FloatArray, Problem, QPResult, RowName
from hqp_hybrid.qp.unconstrained import equality_solution, satisfies
from hqp_hybrid.qp.weighted import solve_weighted

MODES: tuple[str, ...] = ("strict", "weighted")


def _norm(v: FloatArray) -> float:
    return math.sqrt(float(np.dot(v, v)))


class HierarchicalSolver:
    """Hierarchical least squares under hard constraints, strict or weighted.

    Args:
        n_var: N, number of decision variables.
        level_rows: Rows r_k of each level, in priority order (0 is allowed: skipped).
        n_eq: Rows k of the hard equalities E x = e.
        n_ineq: Rows p of the hard inequalities l ≤ C x ≤ u.
        mode: ``"strict"`` (cascade, :mod:`~hqp_hybrid.qp.cascade`) or ``"weighted"``
            (one QP, :mod:`~hqp_hybrid.qp.weighted`).
        backend: ``"daqp"``, ``"proxqp"`` or ``"qpsolvers:<name>"``.
        max_iter: Iteration cap of every backend solve (bounded tick time).
        eps: Backend tolerance on the scaled level QP (units of x): DAQP primal
            tolerance, ProxQP absolute residual.
        regularization: Relative ε of the ε I term for backends that need H ≻ 0.
        refine_iter: Proximal refinement solves per level that remove ε's bias.
        feas_tol: Hard constraint tolerance of the output checks, relative to
            max(1, |limit|).
        active_tol: A row is reported in ``active`` when within active_tol ·
            max(1, |limit|) of a limit.
        warm_start: Warm-start each level from the previous call.
        equality_first: Start like a primal active-set method with an empty working set:
            solve the hierarchy with its equalities only (:mod:`~hqp_hybrid.qp.unconstrained`)
            and return that point when it meets every inequality (it is then the optimum);
            otherwise run the cascade. ``False`` always runs the backend's cascade.

    Raises:
        ValueError: an argument is out of range (the message names it).
        SolverNotFound: the backend is not installed.
    """

    def __init__(
        self,
        n_var: int,
        level_rows: Sequence[int],
        n_eq: int = 0,
        n_ineq: int = 0,
        mode: str = "strict",
        backend: str = "daqp",
        max_iter: int = 1000,
        eps: float = 1e-9,
        *,
        regularization: float = 1e-9,
        refine_iter: int = 10,
        feas_tol: float = 1e-6,
        active_tol: float = 1e-9,
        warm_start: bool = True,
        equality_first: bool = True,
    ) -> None:
        if int(n_var) != n_var or n_var < 1:
            raise ValueError(f"n_var must be a positive integer, got {n_var!r}")
        rows = tuple(int(r) for r in level_rows)
        if any(r < 0 for r in rows) or rows != tuple(level_rows):
            raise ValueError(f"level_rows must be integers >= 0, got {list(level_rows)!r}")
        for arg, val in (("n_eq", n_eq), ("n_ineq", n_ineq)):
            if int(val) != val or val < 0:
                raise ValueError(f"{arg} must be an integer >= 0, got {val!r}")
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is not a priority mode; valid: {', '.join(MODES)}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
        for arg, val in (("eps", eps), ("feas_tol", feas_tol), ("active_tol", active_tol)):
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"{arg} must be finite and > 0, got {val!r}")
        if not (np.isfinite(regularization) and regularization > 0):
            raise ValueError(f"regularization must be finite and > 0, got {regularization!r}")
        if int(refine_iter) != refine_iter or refine_iter < 0:
            raise ValueError(f"refine_iter must be an integer >= 0, got {refine_iter!r}")
        self.n_var = int(n_var)
        self.level_rows = rows
        self.n_eq = int(n_eq)
        self.n_ineq = int(n_ineq)
        self.mode = mode
        self.max_iter = int(max_iter)
        self.eps = float(eps)
        self.active_tol = float(active_tol)
        self.warm_start = bool(warm_start)
        self.equality_first = bool(equality_first)
        self._last_active = False
        self.settings = CascadeSettings(
            regularization=float(regularization),
            refine_iter=int(refine_iter),
            feas_tol=float(feas_tol),
        )
        m = self.n_ineq + self.n_var
        n_slots = len(rows) if mode == "strict" else 1
        self._backends: list[QPBackend] = [
            make_backend(backend, self.n_var, m, self.max_iter, self.eps)
            for _ in range(n_slots + 1)  # + 1: feasibility projection
        ]
        self.backend = self._backends[0].name
        # hard rows [C; I]: the identity block is written once, C every solve
        self._G0 = np.zeros((m, self.n_var))
        self._G0[self.n_ineq :] = np.eye(self.n_var)
        self._row_norms = np.ones(m)
        self._limits = np.empty((2, m))
        self._default_ineq = tuple(f"ineq[{i}]" for i in range(self.n_ineq))
        self._default_bounds = tuple(f"x[{i}]" for i in range(self.n_var))
        self._warm: list[FloatArray | None] = [None] * n_slots

    def reset(self) -> None:
        """Forget the warm starts (e.g. after a contact-mode switch)."""
        self._warm = [None] * len(self._warm)
        self._last_active = False

    def solve(self, problem: Problem) -> QPResult:
        """Solve one tick's problem (see :class:`~hqp_hybrid.qp.problem.QPResult`).

        Raises:
            ValueError: a shape does not match the dimensions given at construction.
        """
        chk = validate(problem, self.n_var, self.level_rows, self.n_eq, self.n_ineq)
        n_levels = len(self.level_rows)
        if chk.bad is not None:
            return self._result(None, "bad_data", chk, 0, (), 0)
        G0, norms, p = self._G0, self._row_norms, self.n_ineq
        if p:
            G0[:p] = chk.C
            np.sqrt(np.einsum("ij,ij->i", chk.C, chk.C), out=norms[:p])
            np.maximum(norms[:p], 1e-300, out=norms[:p])
        limits = self._limits  # (HardRows keeps a view only for this call)
        limits[0, :p] = chk.l
        limits[0, p:] = chk.lb
        limits[1, :p] = chk.u
        limits[1, p:] = chk.ub
        hard = HardRows(G0, limits, norms)
        # active-set start with an empty working set; skipped right after a tick whose optimum
        # had active rows (limits that bind tend to keep binding: the step would be wasted)
        if self.equality_first and not self._last_active:
            x = equality_solution(chk.E, chk.e, chk.A, chk.b, chk.weights, self.mode == "strict")
            if x is not None and satisfies(x, chk.C, chk.l, chk.u, chk.lb, chk.ub):
                active = active_rows(x, hard, self._names(problem), self.active_tol)
                return self._result(x, "solved", chk, n_levels, active, 0)
        red = initial_reduction(chk.E, chk.e, self.n_var, G0.shape[0], self.settings)
        if red is None:
            return self._result(None, "infeasible", chk, 0, (), 0)
        status, solved, iterations = "solved", 0, 0
        history: list[tuple[int, FloatArray]] = []  # (levels solved, x) after each QP
        if self.mode == "strict":
            last = max((k for k, r in enumerate(self.level_rows) if r > 0), default=-1)
            for k in range(n_levels):
                out = solve_level(
                    red,
                    chk.A[k],
                    chk.b[k],
                    hard,
                    self._backends[k],
                    self.settings,
                    reduce_after=k < last,
                    warm_x=self._warm[k] if self.warm_start else None,
                )
                iterations += out.iterations
                if out.status not in ("solved", "skipped"):
                    status = out.status
                    break
                solved += 1
                if out.status == "solved":
                    self._warm[k] = red.x
                    history.append((solved, red.x))
        else:
            out = solve_weighted(
                red,
                chk.A,
                chk.b,
                chk.weights,
                hard,
                self._backends[0],
                self.settings,
                self._warm[0] if self.warm_start else None,
            )
            iterations += out.iterations
            if out.status in ("solved", "skipped"):
                solved = n_levels
                self._warm[0] = red.x
                history.append((solved, red.x))
            else:
                status = out.status
        if not red.feasible:  # no level QP ran (or the first one failed): project
            feas = ensure_feasible(red, hard, self._backends[-1], self.settings)
            iterations += feas.iterations
            if feas.status != "skipped":
                return self._result(
                    None, status if status != "solved" else feas.status, chk, 0, (), iterations
                )
            history.append((solved, red.x))
        x = self._accept(history, hard, chk)
        if x is None:
            return self._result(None, "failed", chk, 0, (), iterations)
        if x is not red.x:  # a later level's x failed the output check: walk back
            solved = next(n for n, xk in history if xk is x)
            status = "failed"
        names = self._names(problem)
        active = active_rows(x, hard, names, self.active_tol)
        self._last_active = bool(active)
        return self._result(x, status, chk, solved, active, iterations)

    def _accept(
        self, history: list[tuple[int, FloatArray]], hard: HardRows, chk: Checked
    ) -> FloatArray | None:
        """The last x of ``history`` that passes the output check (finite, hard rows)."""
        tol = self.settings.feas_tol
        for _, x in reversed(history):
            if hard.admits(x, tol) and equality_violation(x, chk.E, chk.e) <= tol:
                return x
        return None

    def _names(self, problem: Problem) -> tuple[RowName, ...]:
        ineq = self._default_ineq if problem.ineq_names is None else tuple(problem.ineq_names)
        bounds = self._default_bounds if problem.bound_names is None else tuple(problem.bound_names)
        return ineq + bounds

    def _result(
        self,
        x: FloatArray | None,
        status: str,
        chk: Checked,
        solved: int,
        active: tuple[str, ...],
        iterations: int,
    ) -> QPResult:
        if x is None or chk.bad is not None:
            residuals = tuple(float("nan") for _ in self.level_rows)
        else:
            residuals = tuple(_norm(A @ x - b) for A, b in zip(chk.A, chk.b, strict=True))
        return QPResult(
            x=x,
            ok=x is not None,
            status=status,
            level_residuals=residuals,
            levels_solved=solved,
            active=active,
            iterations=iterations,
            backend=self.backend,
        )
