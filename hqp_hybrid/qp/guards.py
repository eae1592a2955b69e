"""Input and output guards of the QP layer: no crash, no silent NaN
(docs/design.md#faults-and-the-safe-command).

Two kinds of bad input are told apart:

- *programming errors* (a shape that does not match the solver's fixed dimensions, a
  wrong number of levels or names): :func:`validate` raises ``ValueError`` naming the
  argument;
- *bad numbers* (NaN or inf where a finite value is needed, l > u, lb > ub, a bound
  that can never hold such as l = +inf, a negative weight): :func:`validate` returns a
  message and the solver reports ``status="bad_data"`` without calling a backend.

After a solve, :meth:`HardRows.admits` and
:func:`equality_violation` measure how far x is from the hard set, each row's violation
scaled by ``1 + |row value|`` (relative for large values, absolute near 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from hqp_hybrid.qp import _guard
from hqp_hybrid.qp.problem import FloatArray, Problem, RowName

_F64 = np.dtype(np.float64)
_SUM, _MAX, _MIN = np.add.reduce, np.maximum.reduce, np.minimum.reduce
_ALL, _LE = np.logical_and.reduce, np.less_equal


class HardRows:
    """Every hard inequality as one stack ``lo0 ≤ G0 x ≤ hi0`` with ``G0 = [C; I]``.

    Attributes:
        G0: (p + N, N) rows: the p rows of C, then the identity (bounds).
        limits: (2, p + N) lower and upper limits, ±inf allowed.
        lo0, hi0: Views of the two rows of ``limits``.
        row_norms: Euclidean norm of each row of G0 (≥ tiny).
    """

    __slots__ = ("G0", "hi0", "limits", "lo0", "row_norms")

    def __init__(self, G0: FloatArray, limits: FloatArray, row_norms: FloatArray) -> None:
        self.G0 = G0
        self.limits = limits  # (2, m), rows: lower, upper
        self.lo0 = limits[0]
        self.hi0 = limits[1]
        self.row_norms = row_norms

    def admits(self, x: FloatArray, tol: float) -> bool:
        """x is finite and no row is violated by more than tol · (1 + |G0_i x|)."""
        if not np.isfinite(x).all():
            return False
        if self.G0.shape[0] == 0:
            return True
        v = np.dot(self.G0, x)
        return not bool((np.maximum(self.lo0 - v, v - self.hi0) > tol * (1.0 + np.abs(v))).any())


def equality_violation(x: FloatArray, E: FloatArray, e: FloatArray) -> float:
    """Largest scaled residual |E x − e| / (1 + |e_i| + ‖E_i‖∞ ‖x‖∞)."""
    if E.shape[0] == 0:
        return 0.0
    raw = float(np.abs(np.dot(E, x) - e).max())
    if raw <= 1e-12:  # every scale is ≥ 1: the scaled residual is below raw
        return raw
    scale = 1.0 + np.abs(e) + np.abs(E).max(axis=1) * float(np.abs(x).max())
    return float((np.abs(E @ x - e) / scale).max())


def row_names(sides: Sequence[tuple[int, bool, bool]], names: Sequence[RowName]) -> tuple[str, ...]:
    """The names of the rows' sides at a limit, each given as (row of G0, at its lower limit,
    at its upper one), as the solver's compiled test (``_certificate.level_values``) found them.

    A :data:`hqp_hybrid.qp.problem.RowName` pair ``(lower, upper)`` reports the side that binds;
    a plain name is reported once whichever side binds. An empty name is never reported (a side
    that is not a limit, e.g. the motion scale at 1).
    """
    out: list[str] = []
    for i, lo, hi in sides:
        _append_names(out, names[i], lo, hi)
    return tuple(out)


def _append_names(out: list[str], name: RowName, lo: bool, hi: bool) -> None:
    """Append the names of a row's sides at a limit (``lo``, ``hi``) to ``out``."""
    if isinstance(name, tuple):
        if lo and name[0]:
            out.append(name[0])
        if hi and name[1] and not (lo and name[1] == name[0]):
            out.append(name[1])
    elif name:
        out.append(name)


class Checked(NamedTuple):
    """A problem converted to float arrays of the solver's dimensions.

    ``bad`` is ``None`` for usable data, else a message naming the offending field.
    Arrays may be the caller's own, shared read-only constants or views of a solver's
    :class:`Stack`: never write to them.
    """

    A: tuple[FloatArray, ...]
    b: tuple[FloatArray, ...]
    weights: tuple[float, ...]
    E: FloatArray
    e: FloatArray
    C: FloatArray
    l: FloatArray  # noqa: E741
    u: FloatArray
    lb: FloatArray
    ub: FloatArray
    bad: str | None


_CONSTANTS: dict[tuple[tuple[int, ...], float], FloatArray] = {}


def constant(shape: tuple[int, ...], value: float) -> FloatArray:
    """A cached read-only constant array (missing data), never written to."""
    key = (shape, value)
    arr = _CONSTANTS.get(key)
    if arr is None:
        arr = np.full(shape, value)
        arr.setflags(write=False)
        _CONSTANTS[key] = arr
    return arr


def _matrix(value: object, rows: int, n: int, what: object) -> FloatArray:
    if value is None:
        if rows:
            raise ValueError(f"{what} is None but the solver was built for {rows} rows")
        return constant((0, n), 0.0)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (rows, n):
        if arr.ndim == 1 and rows == 1 and arr.shape[0] == n:
            return arr.reshape(1, n)
        raise ValueError(f"{what} has shape {arr.shape}, expected ({rows}, {n})")
    return arr


def _row_vector(
    value: object, rows: int, what: object, fill: FloatArray | None = None
) -> FloatArray:
    if value is None:
        if fill is not None:
            return fill
        if rows:
            raise ValueError(f"{what} is None but the solver was built for {rows} rows")
        return constant((0,), 0.0)
    arr = np.asarray(value, dtype=float)
    if arr.shape != (rows,):
        if arr.ndim == 0 and rows == 1:
            return arr.reshape(1)
        raise ValueError(f"{what} has shape {arr.shape}, expected ({rows},)")
    return arr


class _Field:
    """A lazily formatted field name for error messages (formatted only on error)."""

    __slots__ = ("k", "name", "part")

    def __init__(self, part: str, k: int, name: str) -> None:
        self.part, self.k, self.name = part, k, name

    def __str__(self) -> str:
        return f"levels[{self.k}].{self.part} ({self.name!r})"


class Stack:
    """A solver's copy of one problem's data, in buffers allocated once.

    One flat array holds the stacked rows ``[E; A_1; …; A_L]``, the hard rows ``G0 = [C; I]``
    (see :class:`HardRows`) right below them, and the targets ``[e; b_1; …; b_L]``, so that
    the compiled steps (the guard's copy, the equality-first step, the certificate, a
    solution's residuals and sides) read three arrays, and one product gives every row's
    value at a point.
    The limits ``[l, lb; u, ub]`` are one (2, p + N) array. Every view below is refilled by
    each :func:`validate` given this stack, except for the problem the stack owns
    (:meth:`own`): that problem's arrays are these views, written by its maker, and
    :func:`validate` checks their numbers in place.

    Args:
        n_var: N.
        level_rows: Rows of each level.
        n_eq: Rows of E.
        n_ineq: Rows p of C.

    Attributes:
        data: The flat array ``[rows; G0; rhs]`` (the identity block of G0 written once).
        rows, rhs: ``[E; A_1; …; A_L]`` and ``[e; b_1; …; b_L]``.
        products: ``[rows; G0]``, one matrix.
        E, e, A, b: Views of them: E, e, and each level's A_k, b_k.
        C, l, u, lb, ub: Views of G0's first p rows and of the limits.
        starts: First row of each level in ``rows``.
        live: The levels with rows.
        G0, limits, row_norms: The hard rows, their limits and norms.
        hard: The :class:`HardRows` of these three.
    """

    __slots__ = (
        "A",
        "C",
        "E",
        "G0",
        "_check_args",
        "_checked",
        "_owned",
        "_weights",
        "b",
        "data",
        "e",
        "hard",
        "l",
        "lb",
        "level_rows",
        "limits",
        "live",
        "n_eq",
        "n_ineq",
        "n_var",
        "products",
        "rhs",
        "row_norms",
        "rows",
        "starts",
        "u",
        "ub",
    )

    def __init__(self, n_var: int, level_rows: Sequence[int], n_eq: int, n_ineq: int) -> None:
        self.n_var, self.n_eq, self.n_ineq = n_var, n_eq, n_ineq
        self.level_rows = tuple(level_rows)
        n_rows = n_eq + sum(self.level_rows)
        m = n_ineq + n_var
        end_g0 = (n_rows + m) * n_var
        self.data = np.zeros(end_g0 + n_rows)
        self.products = self.data[:end_g0].reshape(n_rows + m, n_var)
        self.rows = self.products[:n_rows]
        self.G0 = self.products[n_rows:]
        self.rhs = self.data[end_g0 : end_g0 + n_rows]
        self.G0[n_ineq:] = np.eye(n_var)
        self.limits = np.empty((2, m))
        self.row_norms = np.ones(m)
        self.hard = HardRows(self.G0, self.limits, self.row_norms)
        self.E, self.e = self.rows[:n_eq], self.rhs[:n_eq]
        starts, start = [], n_eq
        for r in self.level_rows:
            starts.append(start)
            start += r
        self.starts = tuple(starts)
        self.A = tuple(self.rows[k : k + r] for k, r in zip(starts, self.level_rows, strict=True))
        self.b = tuple(self.rhs[k : k + r] for k, r in zip(starts, self.level_rows, strict=True))
        self.live = tuple(k for k, r in enumerate(self.level_rows) if r > 0)
        self.C = self.G0[:n_ineq]
        self.l, self.u = self.limits[0, :n_ineq], self.limits[1, :n_ineq]
        self.lb, self.ub = self.limits[0, n_ineq:], self.limits[1, n_ineq:]
        self._weights: tuple[tuple[float, ...], FloatArray] | None = None
        self._checked: Checked | None = None
        self._owned: tuple[Problem, Checked] | None = None
        self._check_args = (self.products, self.rhs, self.limits, n_ineq)

    def own(self, problem: Problem) -> None:
        """Take ``problem`` as this stack's own: its arrays are this stack's views (its levels a
        tuple, in this stack's order), so that :func:`validate` checks its numbers where they
        are instead of copying them (the last problem owned; a frozen
        :class:`~hqp_hybrid.qp.problem.Problem` of frozen levels cannot change which arrays it
        holds).

        Raises:
            ValueError: an array of ``problem`` is not this stack's view of it, a weight is not
                finite and ≥ 0, or the names do not fit (the message names the field).
        """
        levels = problem.levels
        if type(levels) is not tuple or len(levels) != len(self.level_rows):
            raise ValueError("problem.levels must be a tuple of one level per row block")
        weights = []
        for k, level in enumerate(levels):
            if level.A is not self.A[k] or level.b is not self.b[k]:
                raise ValueError(f"levels[{k}] ({level.name!r}): A and b must be the stack's")
            w = float(level.weight)
            if not (w >= 0.0 and w < math.inf):
                raise ValueError(f"levels[{k}].weight ({level.name!r}) = {w} is not >= 0")
            weights.append(w)
        for name in ("E", "e", "C", "l", "u", "lb", "ub"):
            if getattr(problem, name) is not getattr(self, name):
                raise ValueError(f"problem.{name} must be the stack's")
        for names, size, what in (
            (problem.ineq_names, self.n_ineq, "ineq_names"),
            (problem.bound_names, self.n_var, "bound_names"),
        ):
            if names is not None and len(names) != size:
                raise ValueError(f"{what} has {len(names)} names, expected {size}")
        self._owned = (problem, self.checked(tuple(weights)))

    @property
    def shared(self) -> bool:
        """Whether this stack owns a problem (see :meth:`own`): its arrays are then that
        problem's, and no other problem may be copied in."""
        return self._owned is not None

    def owned(self, problem: Problem) -> Checked | None:
        """The :class:`Checked` of ``problem`` (views of this stack, its numbers not checked)
        if this stack owns it (see :meth:`own`), else None."""
        owned = self._owned
        return owned[1] if owned is not None and owned[0] is problem else None

    def owned_usable(self, problem: Problem) -> Checked | None:
        """:meth:`owned`, when the numbers in this stack also pass the guard's checks where
        they are: finite rows and targets, each lower limit at most its upper one, none +inf
        below or −inf above (one compiled pass, ``_guard.check_stack``); else None."""
        owned = self._owned
        if owned is None or owned[0] is not problem:
            return None
        return owned[1] if _guard.check_stack(*self._check_args) else None

    def checked(self, weights: tuple[float, ...]) -> Checked:
        """The :class:`Checked` of the data in this stack, as views of it (made again only when
        the weights change)."""
        cached = self._checked
        if cached is None or cached.weights != weights:
            p, lim = self.n_ineq, self.limits
            cached = self._checked = Checked(
                self.A, self.b, weights, self.E, self.e, self.G0[:p],
                lim[0, :p], lim[1, :p], lim[0, p:], lim[1, p:], None,
            )  # fmt: skip
        return cached

    def row_weights(self, weights: tuple[float, ...]) -> FloatArray:
        """Each level row's weight (the level's), rows of E left out; made again only when
        the weights change."""
        if self._weights is None or self._weights[0] != weights:
            per_row = np.repeat(np.asarray(weights, dtype=float), self.level_rows)
            self._weights = (weights, per_row)
        return self._weights[1]

    def fill(self, checked: Checked) -> Checked:
        """Copy usable ``checked`` data in; the same data with A, b, E, e as views of it."""
        for A_k, b_k, A, b in zip(self.A, self.b, checked.A, checked.b, strict=True):
            A_k[...] = A
            b_k[...] = b
        self.E[...] = checked.E
        self.e[...] = checked.e
        self._fill_hard(checked.C, checked.l, checked.u, checked.lb, checked.ub)
        return checked._replace(A=self.A, b=self.b, E=self.E, e=self.e)

    def _fill_hard(
        self,
        C: FloatArray,
        l: FloatArray,  # noqa: E741
        u: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
    ) -> None:
        p, limits = self.n_ineq, self.limits
        if p:
            self.G0[:p] = C
            limits[0, :p] = l
            limits[1, :p] = u
        limits[0, p:] = lb
        limits[1, p:] = ub


def validate(
    problem: Problem,
    n_var: int,
    level_rows: Sequence[int],
    n_eq: int,
    n_ineq: int,
    stack: Stack | None = None,
) -> Checked:
    """Check shapes (``ValueError``) and values (``Checked.bad``) of one tick's problem.

    Args:
        problem: The problem to check.
        n_var: N, the solver's number of variables.
        level_rows: Row count of each level, fixed at construction.
        n_eq: Rows of E.
        n_ineq: Rows of C.
        stack: A :class:`Stack` of these dimensions to copy usable data into; then the
            returned A, b, E and e are views of it (the same numbers).
    """
    levels = problem.levels
    if len(levels) != len(level_rows):
        raise ValueError(
            f"problem.levels has {len(levels)} levels, the solver was built with "
            f"level_rows={list(level_rows)}"
        )
    if stack is not None:
        if stack.owned(problem) is not None:  # the stack's arrays: their numbers checked there
            usable = stack.owned_usable(problem)
            if usable is not None:
                return usable
            return validate(problem, n_var, level_rows, n_eq, n_ineq)  # (its message)
        if stack.shared:
            raise ValueError(
                "problem: this solver's stack holds the arrays of the problem it owns (a "
                "formulation's); another problem copied in would overwrite them: solve it "
                "with a solver of its own"
            )
        fast = _validate_into(problem, stack)
        if fast is not None:
            return fast
        checked = validate(problem, n_var, level_rows, n_eq, n_ineq)
        return checked if checked.bad is not None else stack.fill(checked)
    fast = _validate_fast(problem, n_var, level_rows, n_eq, n_ineq)
    if fast is not None:
        return fast
    As, bs, ws = [], [], []
    for k, (lev, r) in enumerate(zip(levels, level_rows, strict=True)):
        As.append(_matrix(lev.A, r, n_var, _Field("A", k, lev.name)))
        bs.append(_row_vector(lev.b, r, _Field("b", k, lev.name)))
        ws.append(float(lev.weight))
    E = _matrix(problem.E, n_eq, n_var, "E")
    e = _row_vector(problem.e, n_eq, "e")
    C = _matrix(problem.C, n_ineq, n_var, "C")
    l = _row_vector(problem.l, n_ineq, "l", constant((n_ineq,), -np.inf))  # noqa: E741
    u = _row_vector(problem.u, n_ineq, "u", constant((n_ineq,), np.inf))
    lb = _row_vector(problem.lb, n_var, "lb", constant((n_var,), -np.inf))
    ub = _row_vector(problem.ub, n_var, "ub", constant((n_var,), np.inf))
    if problem.ineq_names is not None and len(problem.ineq_names) != n_ineq:
        raise ValueError(f"ineq_names has {len(problem.ineq_names)} names, expected {n_ineq}")
    if problem.bound_names is not None and len(problem.bound_names) != n_var:
        raise ValueError(f"bound_names has {len(problem.bound_names)} names, expected {n_var}")
    bad = _bad_values(As, bs, ws, levels, E, e, C, l, u, lb, ub)
    return Checked(tuple(As), tuple(bs), tuple(ws), E, e, C, l, u, lb, ub, bad)


def _exact(value: object, shape: tuple[int, ...]) -> bool:
    """``value`` is already a float64 array of ``shape`` (nothing to convert)."""
    return type(value) is np.ndarray and value.dtype is _F64 and value.shape == shape


def _validate_fast(
    problem: Problem, n_var: int, level_rows: Sequence[int], n_eq: int, n_ineq: int
) -> Checked | None:
    """The common case of :func:`validate` in a few operations, or ``None``.

    Applies when every given array is already a float64 array of the solver's shape,
    every number is finite (one reduction per array: NaN and ±inf propagate into the
    sum), every weight is finite and ≥ 0 and every lower limit is ≤ its upper one;
    anything else (conversion, a shape to report, a message to write) is left to the
    full path, which gives the same answer.
    """
    As, bs, ws = [], [], []
    total = 0.0
    for lev, r in zip(problem.levels, level_rows, strict=True):
        A, b, w = lev.A, lev.b, lev.weight
        if not (_exact(A, (r, n_var)) and _exact(b, (r,))):
            return None
        w = float(w)
        if not (w >= 0.0 and w < math.inf):
            return None
        total += _SUM(A, None) + _SUM(b, None)
        As.append(A)
        bs.append(b)
        ws.append(w)
    E, e, C = problem.E, problem.e, problem.C
    if E is None and e is None and n_eq == 0:
        E, e = constant((0, n_var), 0.0), constant((0,), 0.0)
    elif not (_exact(E, (n_eq, n_var)) and _exact(e, (n_eq,))):
        return None
    else:
        total += _SUM(E, None) + _SUM(e, None)
    if C is None and n_ineq == 0:
        C = constant((0, n_var), 0.0)
    elif not _exact(C, (n_ineq, n_var)):
        return None
    else:
        total += _SUM(C, None)
    if not math.isfinite(total):
        return None
    limits = _exact_limits(problem, n_var, n_ineq)
    if limits is None:
        return None
    l, u, lb, ub = limits  # noqa: E741
    for lo, hi in ((l, u), (lb, ub)):
        # NaN fails every comparison, so this also catches NaN limits
        if lo.size and not (_ALL(_LE(lo, hi)) and _MAX(lo) < math.inf and _MIN(hi) > -math.inf):
            return None
    return Checked(tuple(As), tuple(bs), tuple(ws), E, e, C, l, u, lb, ub, None)


def _exact_limits(
    problem: Problem, n_var: int, n_ineq: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None:
    """The fast paths' check of the limits and row names: ``(l, u, lb, ub)``, each already a
    float64 array of its shape or absent (then ∓inf), with names of the right lengths; None
    otherwise (left to the full path)."""
    l, u, lb, ub = problem.l, problem.u, problem.lb, problem.ub  # noqa: E741
    for value, rows in ((l, n_ineq), (u, n_ineq), (lb, n_var), (ub, n_var)):
        if value is not None and not _exact(value, (rows,)):
            return None
    if problem.ineq_names is not None and len(problem.ineq_names) != n_ineq:
        return None
    if problem.bound_names is not None and len(problem.bound_names) != n_var:
        return None
    return (
        constant((n_ineq,), -np.inf) if l is None else l,
        constant((n_ineq,), np.inf) if u is None else u,
        constant((n_var,), -np.inf) if lb is None else lb,
        constant((n_var,), np.inf) if ub is None else ub,
    )


def _validate_into(problem: Problem, stack: Stack) -> Checked | None:
    """``_validate_fast`` copying the data into ``stack``, compiled (``cpp/guard.cpp``): the
    same cases are accepted, every array already a float64 ``numpy.ndarray`` of the solver's
    shape (absent E, e, C, limits as in ``_validate_fast``), its numbers finite, the weights
    finite and ≥ 0, each lower limit ≤ its upper one and the names of the right lengths;
    anything else gives None, left to the full path. The numbers are checked one by one as
    they are copied, where ``_validate_fast`` sums each array: huge finite data whose sum
    overflows pass here. The :class:`Checked` returned holds views of the stack (the same
    numbers)."""
    weights = _guard.fill_stack(
        problem, stack.products, stack.rhs, stack.limits, stack.n_eq, stack.n_ineq,
        stack.level_rows,
    )  # fmt: skip
    return None if weights is None else stack.checked(weights)


def _finite(arr: FloatArray) -> bool:
    # one reduction instead of an elementwise pass: NaN and ±inf propagate into the sum
    # (an overflow to inf of huge-but-finite data also counts as bad, which it is)
    return math.isfinite(arr.sum())


def _bad_values(As, bs, ws, levels, E, e, C, l, u, lb, ub) -> str | None:  # noqa: E741
    for k, (A, b, w) in enumerate(zip(As, bs, ws, strict=True)):
        name = levels[k].name
        if not _finite(A):
            return f"levels[{k}].A ({name!r}) is not finite"
        if not _finite(b):
            return f"levels[{k}].b ({name!r}) is not finite"
        if not (w >= 0.0 and w < np.inf):
            return f"levels[{k}].weight ({name!r}) = {w} is not a finite weight >= 0"
    for what, arr in (("E", E), ("e", e), ("C", C)):
        if not _finite(arr):
            return f"{what} is not finite"
    for lo_name, hi_name, lo, hi in (("l", "u", l, u), ("lb", "ub", lb, ub)):
        # NaN fails every comparison (and is the max / min of an array holding it), so
        # these three tests also catch NaN
        if lo.size and not ((lo <= hi).all() and lo.max() < np.inf and hi.min() > -np.inf):
            return _bound_message(lo_name, hi_name, lo, hi)
    return None


def _bound_message(lo_name: str, hi_name: str, lo: FloatArray, hi: FloatArray) -> str:
    if np.isnan(lo).any() or np.isnan(hi).any():
        return f"{lo_name} or {hi_name} contains NaN"
    if (lo == np.inf).any() or (hi == -np.inf).any():
        return f"{lo_name} = +inf or {hi_name} = -inf: a row that can never hold"
    i = int(np.flatnonzero(lo > hi)[0])
    return f"{lo_name}[{i}] = {lo[i]} > {hi_name}[{i}] = {hi[i]}"
