r"""A guessed working set, solved exactly and certified: the cascade's shortcut on ticks where
limits bind.

Limits that bind tend to keep binding from one tick to the next. Given a working set W (hard
rows held at one of their limits, e.g. the previous tick's active rows), the hierarchy with W
added to the hard equalities is plain equality-constrained least squares, solved exactly by the
SVD null-space recursion (the minimum-norm pseudo-inverse at each level). Its point x_W is the
lexicographic optimum of the inequality-constrained problem when both of these hold:

- **primal**: x_W meets every hard row (to ``tol`` · (1 + |row value|));
- **dual**, at every level k: x_W is optimal for level k over S_{k−1} = {x feasible :
  E x = e, A_j x = A_j x_W for j < k}. Linear constraints need no qualification, so the KKT
  conditions are necessary and sufficient: with g_k = A_kᵀ (A_k x_W − b_k), N_k an orthonormal
  basis of null([E; A_1; …; A_{k−1}]) and s_i = +1 (upper limit) or −1 (lower) the side of
  each held row c_i, there must be λ ≥ 0 with N_kᵀ (g_k + Σ_i s_i c_i λ_i) = 0. That is a
  non-negative least-squares problem of |W| unknowns (``scipy.optimize.nnls``); its residual
  must vanish (relative ``tol``).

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
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import nnls

from hqp_hybrid.qp.guards import Checked, HardRows
from hqp_hybrid.qp.linalg import rank, svd
from hqp_hybrid.qp.problem import FloatArray

_RANK_TOL = 1e-10


class WorkingSet(NamedTuple):
    """Hard rows (indices into ``HardRows.G0``) held at a limit, and which one (True: upper)."""

    rows: np.ndarray
    upper: np.ndarray


def working_set(at_lo: np.ndarray, at_hi: np.ndarray) -> WorkingSet | None:
    """The rows at a limit (masks from :func:`~hqp_hybrid.qp.guards.at_limits`); None when
    there is none. A row at both limits (l = u) is held at its upper one."""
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
    hierarchy = _Hierarchy.of(checked)
    if hierarchy is None:
        return None
    for _ in range(rounds):
        outcome = hierarchy.attempt(hard, ws, tol)
        if isinstance(outcome, WorkingSet):
            ws = outcome
            continue
        if outcome is None:
            return None
        return outcome, ws
    return None


class _Hierarchy:
    """The levels with what does not depend on the working set: N_k = null([E; A_<k]) and
    N_kᵀ A_kᵀ of each level that still has free directions (made on the first dual check)."""

    __slots__ = ("E", "N", "NtAt", "e", "levels", "n", "unique")

    def __init__(
        self, E: FloatArray, e: FloatArray, levels: list[tuple[FloatArray, FloatArray]], n: int
    ) -> None:
        self.E, self.e, self.levels, self.n = E, e, levels, n
        self.N: list[FloatArray] = []
        self.NtAt: list[FloatArray] = []
        self.unique: bool | None = None  # not yet known

    @classmethod
    def of(cls, checked: Checked) -> _Hierarchy | None:
        """The hierarchy of ``checked`` (None without a level)."""
        levels = [(A, b) for A, b in zip(checked.A, checked.b, strict=True) if A.shape[0]]
        if not levels:
            return None
        return cls(checked.E, checked.e, levels, levels[0][0].shape[1])

    def _null_spaces(self) -> bool:
        """Fill N and NtAt; whether the optimum is unique ([E; A_1; …; A_L] of full column
        rank; False also when a factorisation fails)."""
        if self.unique is not None:
            return self.unique
        self.unique = False
        E = self.E
        N = _null_basis(E) if E.shape[0] else np.eye(self.n)
        for A, _ in self.levels:
            if N is None:
                return False
            if N.shape[1] == 0:
                break  # no freedom left: the lower levels hold trivially
            NtAt = np.dot(A, N).T
            self.N.append(N)
            self.NtAt.append(NtAt)
            if float(np.abs(NtAt).max()) <= _RANK_TOL * float(np.abs(A).max()):
                continue  # the level has no influence left on the free directions
            N_next = _null_basis(NtAt.T)
            N = None if N_next is None else np.dot(N, N_next)
        # directions no level determines: the optimum is not unique
        self.unique = N is not None and N.shape[1] == 0
        return self.unique

    def attempt(self, hard: HardRows, ws: WorkingSet, tol: float) -> FloatArray | WorkingSet | None:
        """x_W if certified; else the next working set to try; None to give up."""
        G = hard.G0[ws.rows]
        # finite: a row counts as at a limit only within a band of a finite one
        limits = np.where(ws.upper, hard.hi0[ws.rows], hard.lo0[ws.rows])
        x = self._point(np.vstack([self.E, G]), np.concatenate([self.e, limits]))
        if x is None:
            return None
        v = np.dot(hard.G0, x)
        band = tol * (1.0 + np.abs(v))
        over = v - hard.hi0 > band
        under = hard.lo0 - v > band
        if over.any() or under.any():
            return _changed(ws, add=np.flatnonzero(over | under), upper=over)
        if not self._null_spaces():
            return None
        signed = np.where(ws.upper[:, None], G, -G)  # s_i c_i
        norms = np.sqrt(np.einsum("ij,ij->i", G, G))
        for (A, b), N, NtAt in zip(self.levels, self.N, self.NtAt, strict=False):
            r = np.dot(A, x) - b
            g = np.dot(NtAt, r)
            scale = float(np.abs(NtAt).max()) * (1.0 + float(np.abs(r).max()))
            if float(np.abs(g).max()) <= tol * scale:
                continue  # the level is met: nothing to trade
            if ws.rows.shape[0] == 0:
                return None
            B = np.dot(signed, N).T  # (d, |W|)
            # a held row with no component in the level's free directions cannot trade: its
            # column is rounding (1e-17 measured), which NNLS would scale by a multiplier of
            # 1e16 to cancel any gradient and so certify a point that is not optimal
            B[:, np.einsum("ij,ij->j", B, B) <= (_RANK_TOL * norms) ** 2] = 0.0
            try:
                _, residual = nnls(B, -g)
            except (RuntimeError, ValueError):  # not expected with finite data
                return None
            if not residual <= tol * scale:
                lam = _min_norm(B, -g)
                if lam is None:
                    return None
                i = int(np.argmin(lam))
                return None if lam[i] >= 0.0 else _changed(ws, drop=i)
        return x

    def _point(self, K: FloatArray, k: FloatArray) -> FloatArray | None:
        """The equality hierarchy's point with K x = k hard (null-space recursion)."""
        n = K.shape[1]
        if K.shape[0] == 0:
            x, Z = np.zeros(n), np.eye(n)
        else:
            out = svd(K)
            if out is None:
                return None
            U, S, Vt = out
            r = rank(S, _RANK_TOL)
            x = np.dot(Vt[:r].T, np.dot(U[:, :r].T, k) / S[:r])
            if r < K.shape[0]:  # dependent rows: K x = k may have no solution
                scale = 1.0 + float(np.abs(k).max()) + float(np.abs(K).max() * np.abs(x).max())
                if float(np.abs(np.dot(K, x) - k).max()) > 1e-9 * scale:
                    return None
            Z = Vt[r:].T
        for A, b in self.levels:
            if Z.shape[1] == 0:
                break
            AZ = np.dot(A, Z)
            out = svd(AZ)
            if out is None:
                return None
            U, S, Vt = out
            r = rank(S, _RANK_TOL)
            if r == 0:
                continue
            z = np.dot(Vt[:r].T, np.dot(U[:, :r].T, b - np.dot(A, x)) / S[:r])
            x = x + np.dot(Z, z)
            Z = np.dot(Z, Vt[r:].T)
        return x if np.isfinite(x).all() else None


def _min_norm(M: FloatArray, r: FloatArray) -> FloatArray | None:
    """The minimum-norm least-squares solution of M y = r (SVD); None if the SVD fails."""
    out = svd(M)
    if out is None:
        return None
    U, S, Vt = out
    k = rank(S, _RANK_TOL)
    return np.dot(Vt[:k].T, np.dot(U[:, :k].T, r) / S[:k])


def _null_basis(M: FloatArray) -> FloatArray | None:
    """Orthonormal basis of null(M) as columns (M has at least one row); None if the SVD fails."""
    out = svd(M)
    if out is None:
        return None
    _, S, Vt = out
    return np.ascontiguousarray(Vt[rank(S, _RANK_TOL) :].T)


def _changed(
    ws: WorkingSet,
    add: np.ndarray | None = None,
    upper: np.ndarray | None = None,
    drop: int | None = None,
) -> WorkingSet:
    """``ws`` with the rows ``add`` (sides from the mask ``upper``) added, or row ``drop``
    (a position in ``ws.rows``) released."""
    if drop is not None:
        keep = np.ones(ws.rows.shape[0], dtype=bool)
        keep[drop] = False
        return WorkingSet(ws.rows[keep], ws.upper[keep])
    assert add is not None and upper is not None
    fresh = add[~np.isin(add, ws.rows)]
    return WorkingSet(np.concatenate([ws.rows, fresh]), np.concatenate([ws.upper, upper[fresh]]))
