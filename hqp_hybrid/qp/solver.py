"""``HierarchicalSolver``: the entry point of the QP layer (one instance per QP shape).

Dimensions are fixed at construction, which builds every backend object once (one per
cascade level, plus one for the rare feasibility projection), so
:meth:`HierarchicalSolver.solve` only fills and solves them. Before any backend runs, it tries
the exact shortcuts of an active-set method: the hierarchy with no inequality held
(:mod:`~hqp_hybrid.qp.unconstrained`), then, in strict mode, a working set held
(:mod:`~hqp_hybrid.qp.active_set`): right after a tick whose optimum had active rows, that
working set; then the one DAQP's hierarchical mode ends on (:mod:`~hqp_hybrid.qp.native`, the
default with DAQP). Each is returned only when it is certified the optimum; otherwise the
level-by-level cascade (:mod:`~hqp_hybrid.qp.cascade`) solves the tick. It never raises for
bad numbers and never prints; it raises ``ValueError`` only for shapes that do not match the
construction (a programming error).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence

import numpy as np

from hqp_hybrid import _validate
from hqp_hybrid.errors import InvalidArgument
from hqp_hybrid.qp import _certificate
from hqp_hybrid.qp.active_set import (
    WorkingSet,
    certified_at_stack,
    certified_stack,
    working_set,
)
from hqp_hybrid.qp.backends import QPBackend, make_backend
from hqp_hybrid.qp.cascade import (
    Band,
    band_of,
    ensure_feasible,
    initial_reduction,
    solve_level,
)
from hqp_hybrid.qp.guards import (
    Checked,
    HardRows,
    Stack,
    equality_violation,
    row_names,
    validate,
)
from hqp_hybrid.qp.native import AT_LIMIT, NativeHierarchy
from hqp_hybrid.qp.problem import FloatArray, Level, Problem, QPResult, RowName
from hqp_hybrid.qp.settings import SolverSettings
from hqp_hybrid.qp.unconstrained import equality_solution
from hqp_hybrid.qp.weighted import solve_weighted

#: Working-set guesses: the running hit rate's gain per guess, and the probe period (ticks)
#: while the rate is below one half.
_RATE_GAIN, _PROBE = 0.1, 8

#: DAQP's hierarchical mode: a backoff band narrower than this (times 1 + the level's target)
#: is taken as none (DAQP's point is within about 1e-7 of the optimum).
_NO_BAND = 1e-6

#: At most this many patterns of sides at a limit are remembered (their names, working set).
_AT_CACHE = 1024

#: The rows at a limit, each as (row of G0, at its lower limit, at its upper one).
_RowSides = tuple[tuple[int, bool, bool], ...]

#: The priority modes: a strict cascade, or one weighted QP.
PRIORITIES: tuple[str, ...] = ("strict", "weighted")


class HierarchicalSolver:
    """Hierarchical least squares under hard constraints, strict or weighted.

    Args:
        n_var: N, number of decision variables.
        level_rows: Rows r_k of each level, in priority order (0 is allowed: skipped).
        n_eq: Rows k of the hard equalities E x = e.
        n_ineq: Rows p of the hard inequalities l ≤ C x ≤ u.
        priorities: ``"strict"`` (cascade, :mod:`~hqp_hybrid.qp.cascade`) or ``"weighted"``
            (one QP, :mod:`~hqp_hybrid.qp.weighted`).
        backend: ``"daqp"``, ``"proxqp"`` or ``"qpsolvers:<name>"``.
        settings: Numerical settings (:class:`~hqp_hybrid.qp.SolverSettings`); None for the
            defaults.
        stack: The buffers to solve from (a :class:`~hqp_hybrid.qp.guards.Stack` of these
            dimensions), shared with the problems that it owns (their arrays are its views:
            their numbers are checked where they are, not copied); the solver then solves only
            those. None: its own, each problem copied in.

    Raises:
        InvalidArgument: an argument is out of range (the message names it).
        SolverNotFound: the backend is unknown or not installed.
    """

    def __init__(
        self,
        n_var: int,
        level_rows: Sequence[int],
        n_eq: int = 0,
        n_ineq: int = 0,
        priorities: str = "strict",
        backend: str = "daqp",
        settings: SolverSettings | None = None,
        stack: Stack | None = None,
    ) -> None:
        self.n_var = _validate.count(n_var, "n_var")
        rows = tuple(level_rows)
        for r in rows:
            _validate.count(r, "level_rows[i]", minimum=0)
        self.n_eq = _validate.count(n_eq, "n_eq", minimum=0)
        self.n_ineq = _validate.count(n_ineq, "n_ineq", minimum=0)
        if priorities not in PRIORITIES:
            raise InvalidArgument(
                f"priorities={priorities!r} is not a priority mode; valid: {', '.join(PRIORITIES)}"
            )
        settings = SolverSettings() if settings is None else settings
        _validate.instance(settings, SolverSettings, "settings")
        self.level_rows = tuple(int(r) for r in rows)
        self.priorities = priorities
        self.settings = settings
        self._cascade = settings.cascade
        self._last_active = False
        m = self.n_ineq + self.n_var
        n_slots = len(rows) if priorities == "strict" else 1
        self._backends: list[QPBackend] = [
            make_backend(backend, self.n_var, m, settings.max_iter, settings.eps)
            for _ in range(n_slots + 1)  # + 1: feasibility projection
        ]
        self.backend = self._backends[0].name
        native = settings.native
        if native and self.backend != "daqp":
            raise InvalidArgument(
                f"settings.native=True needs backend='daqp' (DAQP's hierarchical mode), "
                f"got backend={backend!r}"
            )
        if native is None:
            native = self.backend == "daqp"
        # each solve's data, copied in by the guard: the stacked levels and the hard rows
        # [C; I] (the identity block written once) with their limits
        if stack is None:
            stack = Stack(self.n_var, self.level_rows, self.n_eq, self.n_ineq)
        else:
            _validate.instance(stack, Stack, "stack")
            shape = (stack.n_var, stack.level_rows, stack.n_eq, stack.n_ineq)
            if shape != (self.n_var, self.level_rows, self.n_eq, self.n_ineq):
                raise InvalidArgument(
                    f"stack has n_var, level_rows, n_eq, n_ineq = {shape}, the solver "
                    f"{(self.n_var, self.level_rows, self.n_eq, self.n_ineq)}"
                )
        self._stack = stack
        self._native = (
            NativeHierarchy(self._stack, settings.max_iter)
            if native and priorities == "strict"
            else None
        )
        self._nan_residuals = tuple(float("nan") for _ in self.level_rows)
        self._names_of: tuple[object, object, tuple[RowName, ...]] | None = None
        # the levels whose backoffs were last checked, and their band's (k, j, row, a, backoff)
        # (k = −1: none), kept while the band level's matrix cannot change (read-only, its own)
        # (and the levels' tuple itself, when they came as one)
        self._band_of: (
            tuple[tuple[Level, ...], tuple[int, int, int, float, float], object] | None
        ) = None
        self._default_ineq = tuple(f"ineq[{i}]" for i in range(self.n_ineq))
        self._default_bounds = tuple(f"x[{i}]" for i in range(self.n_var))
        self._warm: list[FloatArray | None] = [None] * n_slots
        self._working_set: WorkingSet | None = None  # the last optimum's active rows
        # with a backoff band open: the active rows at the banded level's own optimum
        # or the sides of the hard rows at DAQP's point there (read on the guess's tick)
        self._band_set: WorkingSet | bytes | None = None
        # each row of G0 alone, held at its lower limit (a band's variable at its raised bound)
        self._band_edge = [
            WorkingSet(np.array([i], dtype=np.int64), np.zeros(1, dtype=bool))
            for i in range(self.n_ineq + self.n_var)
        ]
        self._hit_rate = 1.0  # running share of working-set guesses that were the optimum's
        self._since_probe = 0
        # the certificate's levels (those with rows) as (first row, rows) pairs in the stack,
        # flat, made once: all of them, and without each level k (a band that opened)
        stack = self._stack
        spans = [(stack.starts[k], r) for k, r in enumerate(self.level_rows)]
        self._spans = _flat(spans)
        self._spans_without = tuple(
            _flat(spans[:k] + spans[k + 1 :]) for k in range(len(self.level_rows))
        )
        # the sides at a limit (the bytes of :meth:`_values`) -> the rows at a limit with their
        # sides, their working set and whether a row lies beyond a limit (the patterns repeat
        # from tick to tick); and -> their names, for the names in _at_names (limits that
        # change every tick, such as a torque-rate limit, give new names every tick)
        self._at_cache: dict[bytes, tuple[_RowSides, WorkingSet | None, bool]] = {}
        self._at_names: tuple[RowName, ...] | None = None
        self._named: dict[bytes, tuple[str, ...]] = {}
        self._raised: tuple[int, float] | None = None  # a band's variable's lower limit, kept
        # the sides at the last equality-first x: (code, the names' objects, active, beyond)
        self._eq_sides: tuple[bytes, object, object, tuple[str, ...], bool] = (
            b"",
            None,
            None,
            (),
            False,
        )
        # the compiled equality-first step's arguments (strict, some level with rows)
        self._eq_args: tuple | None = None
        if self._stack.live:
            last = self._stack.live[-1]
            self._eq_args = (
                self._stack.products, self._stack.rhs, self._stack.limits, self.n_eq,
                self.level_rows, self._stack.starts[last], self.level_rows[last],
                settings.active_tol,
            )  # fmt: skip

    def solve(self, problem: Problem) -> QPResult:
        """Solve one tick's problem (see :class:`~hqp_hybrid.qp.problem.QPResult`). The
        problem's numbers are left as they were (a band that opens raises its variable's lower
        bound in the stack for this call only).

        Raises:
            ValueError: a shape does not match the dimensions given at construction; or the
                solver's stack is shared (``stack`` given) and does not own ``problem``.
        """
        self._raised = None
        try:
            return self._solve(problem)
        finally:
            if self._raised is not None:  # (row of G0, lower limit): as the problem gives it
                row, lower = self._raised
                self._stack.hard.lo0[row] = lower

    def _make_band(
        self, problem: Problem, checked: Checked, hard: HardRows, known: bool
    ) -> Band | None:
        """``_band``, its variable's lower limit kept for :meth:`solve` to put back."""
        band = self._band(problem, checked, hard, known)
        if band is not None:
            self._raised = (band.row, float(hard.lo0[band.row]))
        return band

    def _solve(self, problem: Problem) -> QPResult:
        """:meth:`solve`'s work."""
        stack = self._stack  # (HardRows and checked keep views of it only for this call)
        checked = stack.owned_usable(problem)  # (a problem built in the stack: checked there)
        if checked is None:
            checked = validate(problem, self.n_var, self.level_rows, self.n_eq, self.n_ineq, stack)
        n_levels = len(self.level_rows)
        if checked.bad is not None:
            return self._result(None, "bad_data", checked, 0, (), 0)
        hard = stack.hard
        ws = self._working_set
        strict = self.priorities == "strict"
        # the band (strict): checked now for levels not seen before, else made only on the
        # ticks that read it (the equality-first step does not)
        band: Band | None = None
        band_made = not strict
        if strict and not self._band_known(problem.levels, hard):
            band, band_made = self._make_band(problem, checked, hard, known=False), True
        if strict and self.settings.equality_first and self._last_active and ws is not None:
            # the last optimum's working set, while such guesses mostly hit (a miss costs
            # about what a hit saves); when they mostly miss (states that jump from tick to
            # tick), one probe every _PROBE ticks
            self._since_probe += 1
            if self.settings.warm_working_set and (
                self._hit_rate >= 0.5 or self._since_probe >= _PROBE
            ):
                self._since_probe = 0
                if not band_made:
                    band, band_made = self._make_band(problem, checked, hard, known=True), True
                found = self._certified(hard, ws, band)
                self._hit_rate += _RATE_GAIN * (float(found is not None) - self._hit_rate)
                if found is not None:
                    x, band_set = found
                    return self._finish(
                        x, "solved", checked, problem, hard, n_levels, 0, band_set=band_set
                    )
        # active-set start with an empty working set; skipped right after a tick whose optimum
        # had active rows (limits that bind tend to keep binding: the step would be wasted)
        if self.settings.equality_first and not self._last_active:
            found = self._equality_first(checked, strict)
            if found is not None:  # (x finite) the levels' residuals and the sides at x
                x, residuals, code = found
                memo = self._eq_sides  # the last such tick's sides, named (they repeat)
                names = (problem.ineq_names, problem.bound_names)
                if memo[0] == code and memo[1] is names[0] and memo[2] is names[1]:
                    active, beyond = memo[3], memo[4]
                else:
                    active, _, beyond = self._sides(code, self._names(problem))
                    self._eq_sides = (code, *names, active, beyond)
                if not beyond:  # (no row leaves its limits): the optimum
                    return QPResult(x, True, "solved", residuals, n_levels, active, 0, self.backend)
        iterations = 0
        if not band_made:
            band = self._make_band(problem, checked, hard, known=True)
        band_lower = float(hard.lo0[band.row]) if band is not None else 0.0
        G0, norms, p, native = stack.G0, stack.row_norms, self.n_ineq, self._native
        if native is not None:
            x, iterations, band_set = self._native_certified(hard, band)
            if x is not None:
                return self._finish(
                    x, "solved", checked, problem, hard, n_levels, iterations, band_set=band_set
                )
            if band is not None:  # (the cascade opens the band itself)
                hard.lo0[band.row] = band_lower
        if p:  # the row norms only the cascade reads (filled in place: ``hard`` holds them)
            np.sqrt(np.einsum("ij,ij->i", checked.C, checked.C), out=norms[:p])
            np.maximum(norms[:p], 1e-300, out=norms[:p])
        reduction = initial_reduction(checked.E, checked.e, self.n_var, G0.shape[0], self._cascade)
        if reduction is None:
            return self._result(None, "infeasible", checked, 0, (), 0)
        status, solved = "solved", 0
        history: list[tuple[int, FloatArray]] = []  # (levels solved, x) after each QP
        x_band: FloatArray | None = None  # the optimum of a level whose band opened
        if self.priorities == "strict":
            last = max((k for k, r in enumerate(self.level_rows) if r > 0), default=-1)
            for k in range(n_levels):
                out = solve_level(
                    reduction,
                    checked.A[k],
                    checked.b[k],
                    hard,
                    self._backends[k],
                    self._cascade,
                    reduce_after=k < last,
                    warm_x=self._warm[k] if self.settings.warm_start else None,
                    band=band if band is not None and k == band.k else None,
                )
                iterations += out.iterations
                if out.status not in ("solved", "skipped"):
                    status = out.status
                    break
                solved += 1
                if out.status == "solved":
                    self._warm[k] = reduction.x
                    history.append((solved, reduction.x))
                    if band is not None and k == band.k and hard.lo0[band.row] > band_lower:
                        x_band = reduction.x  # the band opened
        else:
            out = solve_weighted(
                reduction,
                checked.A,
                checked.b,
                checked.weights,
                hard,
                self._backends[0],
                self._cascade,
                self._warm[0] if self.settings.warm_start else None,
            )
            iterations += out.iterations
            if out.status in ("solved", "skipped"):
                solved = n_levels
                self._warm[0] = reduction.x
                history.append((solved, reduction.x))
            else:
                status = out.status
        if not reduction.feasible:  # no level QP ran (or the first one failed): project
            feas = ensure_feasible(reduction, hard, self._backends[-1], self._cascade)
            iterations += feas.iterations
            if feas.status != "skipped":
                return self._result(
                    None, status if status != "solved" else feas.status, checked, 0, (), iterations
                )
            history.append((solved, reduction.x))
        x = self._accept(history, hard, checked)
        if x is None:
            return self._result(None, "failed", checked, 0, (), iterations)
        if x is not reduction.x:  # a later level's x failed the output check: walk back
            solved = next(n for n, xk in history if xk is x)
            status = "failed"
        band_set = None if x_band is None else self._row_sides(self._values(x_band)[1])[1]
        return self._finish(x, status, checked, problem, hard, solved, iterations, band_set)

    def _equality_first(
        self, checked: Checked, strict: bool
    ) -> tuple[FloatArray, tuple[float, ...], bytes] | None:
        """The hierarchy's x with no inequality held (:mod:`~hqp_hybrid.qp.unconstrained`),
        with the levels' residuals and the hard rows' sides there (as ``_values`` gives them); None
        when that step fails. Strict, in one compiled call (the augmented KKT system and the
        values at its x, ``_certificate.equality_first``), the SVD recursion only when that
        system is singular."""
        stack = self._stack
        kkt = True
        if strict and self._eq_args is not None:
            found = _certificate.equality_first(*self._eq_args)
            if found is not None:
                return found
            kkt = False  # (singular: the same system would be solved again)
        x = equality_solution(
            checked.E, checked.e, checked.A, checked.b, checked.weights, strict, stack, kkt
        )
        if x is None:
            return None
        residuals, code = self._values(x)
        return x, residuals, code

    def _certified(
        self, hard: HardRows, ws: WorkingSet, band: Band | None
    ) -> tuple[FloatArray, WorkingSet | None] | None:
        """The optimum from the last optimum's working set, certified (see
        :mod:`hqp_hybrid.qp.active_set`), and, if its band opened, the working set of the
        banded level's optimum.

        A level with a backoff that is short at the certified optimum x* opens its band: the
        hierarchy is then the same one without that level and with the band's lower end as
        its variable's bound (the levels above keep their optima: x* lies in the band), which
        is certified again from the working set of the last banded optimum."""
        tol = self.settings.certify_tol
        guess = ws if band is None or self._band_set is None else self._band_set
        if isinstance(guess, bytes):  # DAQP's point's sides: their working set
            guess = self._row_sides(guess)[1] or ws
        first = certified_stack(self._stack, guess, tol, self._spans) if self._spans else None
        if first is None or band is None:
            return None if first is None else (first[0], None)
        x_star, k = first[0], band.k
        lower = float(hard.lo0[band.row])
        if not band.open(x_star, hard):
            return x_star, None
        spans = self._spans_without[k]
        second = certified_stack(self._stack, ws, tol, spans) if spans else None
        if second is None:
            hard.lo0[band.row] = lower  # the cascade opens the band itself
            return None
        return second[0], first[1]

    def _native_certified(
        self, hard: HardRows, band: Band | None
    ) -> tuple[FloatArray | None, int, bytes | None]:
        """The optimum found through DAQP's hierarchical mode, and DAQP's iterations; None when
        DAQP fails or its working set is not certified. Third, when a band opened: the sides
        of the hard rows at DAQP's first point (within
        :data:`~hqp_hybrid.qp.native.AT_LIMIT`, as ``_values`` gives them), at the banded
        level's own optimum: the next tick's guess of its working set.

        DAQP's point only guesses the working set (the hard rows at a limit there); the point
        returned is the one :mod:`hqp_hybrid.qp.active_set` solves exactly on that set and
        certifies (primal and level-by-level KKT), never DAQP's own. A level with a backoff
        that is short at DAQP's point opens its band there, and DAQP solves the rest (the
        level emptied, its variable's lower bound raised) for the working set to certify: the
        band's edge is DAQP's, within its tolerance (about 1e-7) of the cascade's."""
        native = self._native
        assert native is not None
        tol = self.settings.certify_tol
        x, iterations = native.solve()
        if x is None:
            return None, iterations, None
        # the band's edge from DAQP's point (within its tolerance of the exact one); a band
        # narrower than that tolerance is none
        k_band: int | None = None  # the level emptied (its band opened)
        band_code: bytes | None = None
        if band is not None and band.open(x, hard, _NO_BAND):
            # (the banded variable sits a band's width above its raised bound: not at it)
            band_code = self._values(x, AT_LIMIT)[1]
            spans = self._spans_without[band.k]
            # the rest's likeliest working set, before DAQP is asked: the banded variable held
            # at its raised bound, alone (the levels below trade it down to the band's edge)
            if spans:
                at_edge = certified_stack(self._stack, self._band_edge[band.row], tol, spans)
                if at_edge is not None:
                    return at_edge[0], iterations, band_code
            x, more = native.solve_rest(band)
            iterations += more
            if x is None:
                return None, iterations, None
            k_band = band.k
        spans = self._spans if k_band is None else self._spans_without[k_band]
        if not spans:  # (no level: nothing to certify)
            return None, iterations, None
        found = certified_at_stack(self._stack, x, AT_LIMIT, tol, spans)
        return (None if found is None else found[0]), iterations, band_code

    def _finish(
        self,
        x: FloatArray,
        status: str,
        checked: Checked,
        problem: Problem,
        hard: HardRows,
        solved: int,
        iterations: int,
        band_set: WorkingSet | bytes | None = None,
    ) -> QPResult:
        """The result of a cascade (or certified) solution x; remembers its working set (and
        ``band_set``, that of the optimum of a level whose band opened, if it did, or the
        sides there as ``_values`` gives them)."""
        residuals, code = self._values(x)
        if hard.G0.shape[0] == 0:
            active: tuple[str, ...] = ()
            self._working_set = self._band_set = None
        else:
            names = self._names(problem)
            active, ws, _ = self._sides(code, names)
            self._working_set = ws if active else None
            self._band_set = self._working_set if band_set is None else band_set
        self._last_active = bool(active)
        return self._result(x, status, checked, solved, active, iterations, residuals)

    def _values(self, x: FloatArray, tol: float | None = None) -> tuple[tuple[float, ...], bytes]:
        """At x, in one compiled pass over the stack (``_certificate.level_values``): each
        level's ‖A_k x − b_k‖ (0 for a level without rows), and the hard rows' sides: one byte
        per row of G0, bit 0 at its lower limit (v_i ≤ lo_i + tol (1 + |v_i|), v = G0 x), bit 1
        at its upper one (v_i ≥ hi_i − tol (1 + |v_i|)), bit 2 when a row at a limit lies
        beyond it (tol: ``settings.active_tol`` unless given)."""
        stack = self._stack
        tol = self.settings.active_tol if tol is None else tol
        return _certificate.level_values(
            stack.products, stack.rhs, stack.limits, x, self.n_eq, self.level_rows, tol
        )

    def _row_sides(self, code: bytes) -> tuple[_RowSides, WorkingSet | None, bool]:
        """The sides ``code`` of ``_values`` as the rows at a limit with their sides, their
        working set (None: no row) and whether a row at a limit lies beyond it; made once per
        pattern of sides."""
        found = self._at_cache.get(code)
        if found is None:
            flags = np.frombuffer(code, dtype=np.uint8)
            at_lo, at_hi = (flags & 1).astype(bool), (flags & 2).astype(bool)
            ws = working_set(at_lo, at_hi)
            sides: _RowSides = ()
            if ws is not None:
                ws.rows.setflags(write=False)
                ws.upper.setflags(write=False)
                sides = tuple((i, bool(at_lo[i]), bool(at_hi[i])) for i in ws.rows.tolist())
            found = (sides, ws, bool((flags & 4).any()))
            if len(self._at_cache) >= _AT_CACHE:
                self._at_cache.clear()
            self._at_cache[code] = found
        return found

    def _sides(
        self, code: bytes, names: tuple[RowName, ...]
    ) -> tuple[tuple[str, ...], WorkingSet | None, bool]:
        """``_row_sides``, the rows named: the names of the sides at a limit (made once per
        pattern of sides and names)."""
        sides, ws, beyond = self._row_sides(code)
        if names is not self._at_names:
            self._at_names = names
            self._named = {}
        active = self._named.get(code)
        if active is None:
            active = row_names(sides, names)
            if len(self._named) >= _AT_CACHE:
                self._named.clear()
            self._named[code] = active
        return active, ws, beyond

    def _accept(
        self, history: list[tuple[int, FloatArray]], hard: HardRows, checked: Checked
    ) -> FloatArray | None:
        """The last x of ``history`` that passes the output check (finite, hard rows)."""
        tol = self._cascade.feas_tol
        for _, x in reversed(history):
            if hard.admits(x, tol) and equality_violation(x, checked.E, checked.e) <= tol:
                return x
        return None

    def _band_known(self, levels: Sequence[Level], hard: HardRows) -> bool:
        """Whether ``_band`` has checked these levels (the objects last checked, its answer
        kept) and the band's variable still has a finite lower bound: then the band is made
        only on the ticks that read it (the equality-first step never does)."""
        cached = self._band_of
        if cached is None:
            return False
        if levels is not cached[2]:  # (a tuple of frozen levels is the same levels)
            if len(levels) != len(cached[0]) or not all(map(operator.is_, levels, cached[0])):
                return False
        k, row = cached[1][0], cached[1][2]
        return k < 0 or math.isfinite(float(hard.lo0[row]))

    def _band(self, problem: Problem, checked: Checked, hard: HardRows, known: bool) -> Band | None:
        """The module's ``_band``, its checks skipped when ``known`` (``_band_known`` said so
        this tick: the levels are the objects last checked, frozen, with the same backoffs, and
        the band level's own matrix is read-only, the same variable and coefficient): then only
        the target b/a is new."""
        levels = problem.levels
        if known:
            k, j, row, a, backoff = self._band_of[1]  # type: ignore[index]
            return None if k < 0 else Band(k, j, row, float(checked.b[k][0]) / a, backoff)
        band = _band(problem, checked, hard)
        self._band_of = None
        same = levels if type(levels) is tuple else None  # (a list may change in place)
        if band is None:
            self._band_of = (tuple(levels), (-1, 0, 0, 0.0, 0.0), same)
        else:
            A = levels[band.k].A
            # (read-only and its own, or a read-only view of a problem the stack owns, whose
            # maker never writes it)
            if (
                type(A) is np.ndarray
                and not A.flags.writeable
                and (A.base is None or self._stack.owned(problem) is not None)
            ):
                a = float(A[0, band.j])
                self._band_of = (tuple(levels), (band.k, band.j, band.row, a, band.backoff), same)
        return band

    def _names(self, problem: Problem) -> tuple[RowName, ...]:
        """The names of the rows of G0 (made again only when the name sequences are other
        objects than last time)."""
        cached = self._names_of
        if (
            cached is not None
            and problem.ineq_names is cached[0]
            and problem.bound_names is cached[1]
        ):
            return cached[2]
        ineq = self._default_ineq if problem.ineq_names is None else tuple(problem.ineq_names)
        bounds = self._default_bounds if problem.bound_names is None else tuple(problem.bound_names)
        self._names_of = (problem.ineq_names, problem.bound_names, ineq + bounds)
        return ineq + bounds

    def _result(
        self,
        x: FloatArray | None,
        status: str,
        checked: Checked,
        solved: int,
        active: tuple[str, ...],
        iterations: int,
        residuals: tuple[float, ...] | None = None,
    ) -> QPResult:
        """The result of x (None: none); ``residuals``: the levels' at x, if made."""
        if x is None or checked.bad is not None:
            residuals = self._nan_residuals
        elif residuals is None:
            residuals = self._values(x)[0]
        # (x, ok, status, level_residuals, levels_solved, active, iterations, backend)
        ok = x is not None
        return QPResult(x, ok, status, residuals, solved, active, iterations, self.backend)


def _flat(spans: list[tuple[int, int]]) -> list[int]:
    """The (first row, rows) pairs of the levels with rows, flat (the certificate's spans)."""
    return [i for start, rows in spans if rows for i in (start, rows)]


def _band(problem: Problem, checked: Checked, hard: HardRows) -> Band | None:
    """The :class:`~hqp_hybrid.qp.cascade.Band` of the first level with a backoff; None without
    one.

    Raises:
        ValueError: a backoff outside [0, 1], or a level with one that is not one row on one
            variable, or whose variable has no finite lower bound (the message names it).
    """
    for k, level in enumerate(problem.levels):
        if not 0.0 <= level.backoff <= 1.0:
            raise ValueError(
                f"levels[{k}] ({level.name!r}): backoff must lie in [0, 1], got {level.backoff}"
            )
        if level.backoff > 0.0 and checked.A[k].shape[0]:
            return band_of(k, checked.A[k], checked.b[k], level.backoff, hard)
    return None
