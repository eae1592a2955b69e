r"""The first step of an active-set solve: the hierarchy with no inequality in its working set.

A primal active-set method starts from a working set; with the empty one, the hierarchy
reduces to equality-constrained least squares, solved exactly by the null-space recursion

    x₀ = E⁺ e,   Z₀ = null(E)
    z_k = (A_k Z_{k−1})⁺ (b_k − A_k x_{k−1}),   x_k = x_{k−1} + Z_{k−1} z_k,
    Z_k = Z_{k−1} null(A_k Z_{k−1})                                        (strict)

or, weighted, one least-squares problem in z over the stacked √w_k A_k Z₀. Each pseudo-inverse
is the minimum-norm one (SVD), which is also what the cascade converges to in directions no
level determines. If that point satisfies every inequality, it is the constrained problem's
lexicographic optimum too (the feasible set only shrank), and the solve stops there: no
backend call. Otherwise the caller runs the full cascade. This is what makes a tick in which
nothing binds cost a few SVDs instead of one QP per level.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from hqp_hybrid import _validate
from hqp_hybrid.qp import _certificate
from hqp_hybrid.qp.guards import Stack
from hqp_hybrid.qp.linalg import rank, svd
from hqp_hybrid.qp.problem import FloatArray

_RANK_TOL = 1e-10
_PIVOT_TOL = 1e-10  # LU pivots smaller than this (relative) mean a singular KKT matrix


def _lstsq_null(
    M: FloatArray, r: FloatArray, need_null: bool, scale: float = 0.0
) -> tuple[FloatArray, FloatArray | None] | None:
    """Minimum-norm z minimising ‖M z − r‖ and an orthonormal basis of null(M) (columns).

    ``scale``: the norm of the level's own rows (M = A Z). When M's largest singular value is
    at most ``_RANK_TOL`` times it, the level has no influence left on the free directions (it
    is decided by the levels above, as in the cascade's skip): z = 0 and the whole basis is
    null. Else the rank counts the singular values above ``_RANK_TOL`` times the largest: taken
    relative to a numerically zero M, that rank was 1, and a step along a direction of rounding
    noise moved x by O(1) and took that direction from the levels below."""
    out = svd(M)
    if out is None:
        return None
    U, S, Vt = out
    k = 0 if not S.size or float(S[0]) <= _RANK_TOL * scale else rank(S, _RANK_TOL)
    z = Vt[:k].T @ ((U[:, :k].T @ r) / S[:k])
    return z, (Vt[k:].T if need_null else None)


def kkt_solution(
    E: FloatArray,
    e: FloatArray,
    A: tuple[FloatArray, ...],
    b: tuple[FloatArray, ...],
    weights: tuple[float, ...],
    strict: bool,
    stack: Stack | None = None,
) -> FloatArray | None:
    """The same point from one KKT solve (LU), when the hierarchy is regular.

    Strict: if E and every level but the last can be met together (their stacked rows R have
    full row rank), each of those levels reaches residual 0, which is its optimum, so the
    lexicographic solution minimises the last level subject to R x = r:

        [ A_Lᵀ A_L   Rᵀ ] [x]   [A_Lᵀ b_L]
        [ R          0  ] [λ] = [   r    ]

    Weighted: the same system with Σ w_k A_kᵀ A_k and R = E. Returns None when that matrix is
    singular (levels in conflict or x not determined): :func:`equality_solution` then runs
    the SVD recursion, which handles every case.

    ``stack``: the same data in a :class:`~hqp_hybrid.qp.guards.Stack` (E, A, b are its
    views). Strict, the system is then solved in its augmented form, with the stacked rows
    S = [R; A_L] and targets s = [r; b_L] as they are and D = diag(0, I) (I on A_L's rows):

        [ D   S ] [y]   [s]
        [ Sᵀ  0 ] [x] = [0]

    whose rows on A_L give y_L = b_L − A_L x, so that Sᵀ y = 0 is A_Lᵀ A_L x + Rᵀ y_R = A_Lᵀ b_L:
    the same x (and λ = y_R), the same singular cases, and no A_Lᵀ A_L to form. Its x is found
    by the null-space method (compiled): the rows of R with one nonzero entry fix their
    variable exactly, a pivoted QR of the other rows gives their solution and null space, and
    the last level is solved by least squares in that null space (see
    ``_certificate.augmented_solution``).
    """
    if stack is not None and strict:
        return _augmented_solution(stack)
    levels = stack.live if stack is not None else [k for k in range(len(A)) if A[k].shape[0]]
    if not levels:
        return None
    if strict:  # (with a stack, solved above in the augmented form's null space)
        last = levels[-1]
        H = A[last].T @ A[last]
        g = A[last].T @ b[last]
        R = np.vstack([E] + [A[k] for k in levels[:-1]])
        r = np.concatenate([e] + [b[k] for k in levels[:-1]])
    elif stack is not None:  # Σ w_k A_kᵀ A_k = Lᵀ W L over the stacked level rows L
        L, b_L = stack.rows[stack.n_eq :], stack.rhs[stack.n_eq :]
        WL = L * stack.row_weights(weights)[:, None]
        H = L.T @ WL
        g = WL.T @ b_L
        R, r = E, e
    else:
        H = sum(weights[k] * (A[k].T @ A[k]) for k in levels)
        g = sum(weights[k] * (A[k].T @ b[k]) for k in levels)
        R, r = E, e
    n, p = H.shape[0], R.shape[0]
    K = np.zeros((n + p, n + p))
    K[:n, :n] = H
    K[:n, n:] = R.T
    K[n:, :n] = R
    rhs = np.empty(n + p)
    rhs[:n] = g
    rhs[n:] = r
    x = _solve(K, rhs, 0)
    return None if x is None else x[:n]


def _augmented_solution(stack: Stack) -> FloatArray | None:
    """:func:`kkt_solution` of the strict hierarchy in ``stack``, in its augmented form, by the
    null-space method (``_certificate.augmented_solution``; None where that system is
    singular)."""
    if not stack.live:
        return None
    last = stack.live[-1]
    return _certificate.augmented_solution(
        stack.products, stack.rhs, stack.starts[last], stack.level_rows[last]
    )


def _solve(K: FloatArray, rhs: FloatArray, skip: int) -> FloatArray | None:
    """The solution of K z = rhs from one LU, without its first ``skip`` entries; None when K is
    (nearly) singular or the solution is not finite."""
    lu, _, sol, info = lapack.dgesv(K, rhs)
    if info != 0:
        return None
    pivots = np.abs(lu.diagonal()).tolist()  # (a few dozen: plain floats are cheaper)
    if min(pivots) <= _PIVOT_TOL * max(pivots):  # (nearly) singular: dependent rows
        return None
    if not all(map(math.isfinite, sol.tolist())):
        return None
    return sol[skip:]


def equality_solution(
    E: FloatArray,
    e: FloatArray,
    A: tuple[FloatArray, ...],
    b: tuple[FloatArray, ...],
    weights: tuple[float, ...],
    strict: bool,
    stack: Stack | None = None,
    kkt: bool = True,
) -> FloatArray | None:
    """x of the hierarchy (E x = e hard; levels A_k x ≈ b_k) ignoring every inequality,
    finite.

    Returns None when a factorisation fails or x is not finite (the caller then runs the full
    cascade). ``stack``: the same data stacked (see :func:`kkt_solution`). ``kkt=False`` skips
    the KKT solve (the caller found its system singular already) for the SVD recursion.
    """
    x = kkt_solution(E, e, A, b, weights, strict, stack) if kkt else None
    if x is not None:
        return x
    n = A[0].shape[1] if A else E.shape[1]
    if E.shape[0]:
        out = _lstsq_null(E, e, True)
        if out is None:
            return None
        x, Z = out
        if np.abs(E @ x - e).max() > 1e-9 * (1.0 + np.abs(e).max()):
            return None  # E x = e has no solution: the cascade reports it
    else:
        x, Z = np.zeros(n), np.eye(n)
    if strict:
        levels = [k for k in range(len(A)) if A[k].shape[0]]
        for i, k in enumerate(levels):
            if Z.shape[1] == 0:
                break
            scale = float(np.linalg.norm(A[k]))  # (Frobenius)
            out = _lstsq_null(A[k] @ Z, b[k] - A[k] @ x, i + 1 < len(levels), scale)
            if out is None:
                return None
            z, Z_next = out
            x = x + Z @ z
            if Z_next is not None:
                Z = Z @ Z_next
        return x if _validate.finite(x) else None
    rows = [np.sqrt(w) * (Ak @ Z) for Ak, w in zip(A, weights, strict=True) if Ak.shape[0]]
    rhs = [
        np.sqrt(w) * (bk - Ak @ x) for Ak, bk, w in zip(A, b, weights, strict=True) if Ak.shape[0]
    ]
    if not rows or Z.shape[1] == 0:
        return x if _validate.finite(x) else None
    out = _lstsq_null(np.vstack(rows), np.concatenate(rhs), False)
    if out is None:
        return None
    x = x + Z @ out[0]
    return x if _validate.finite(x) else None


def satisfies(
    x: FloatArray, C: FloatArray, lo: FloatArray, hi: FloatArray, lb: FloatArray, ub: FloatArray
) -> bool:
    """Whether x meets every inequality side exactly (no tolerance: a point beyond a bound
    by rounding goes to the full cascade, which then names that bound)."""
    if not np.isfinite(x).all():
        return False
    if (x < lb).any() or (x > ub).any():
        return False
    if C.shape[0]:
        cx = C @ x
        if (cx < lo).any() or (cx > hi).any():
            return False
    return True
