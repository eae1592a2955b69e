r"""Strict priorities: the lexicographic cascade, solved in the null space of the levels above.

Level k minimises ½‖A_k x − b_k‖² over the set S_{k−1} of points that satisfy the hard
constraints and keep every higher level at its optimum. S_{k−1} is the set of feasible x
with ``A_j x = A_j x_j*`` for every j < k: the optimum of a level is unique in A_j x
because its objective is strictly convex in A_j x. Instead of adding these rows as
equality constraints (dependent rows, and numerically infeasible with active
inequalities), we parametrise them away. With x_{k−1} the current point and Z_k an
orthonormal basis of the directions still free,

    x = x_{k−1} + Z_k z,      Z_k = null([E; A_1; …; A_{k−1}; rows pinned above]),

level k is an inequality-only QP in z:

    min ½ zᵀ (Z_kᵀ A_kᵀ A_k Z_k / s + M) z − (Z_kᵀ A_kᵀ (b_k − A_k x_{k−1}) / s)ᵀ z
    s.t.  lo0 − G0 x_{k−1} ≤ G0 Z_k z ≤ hi0 − G0 x_{k−1},     G0 = [C; I],

with s = max diag(Z_kᵀ A_kᵀ A_k Z_k) (so ‖H‖ ≈ 1 and tolerances are in units of x)
and rows scaled to unit norm. Properties this buys:

- The higher levels' task values are kept exactly (to rounding), not to a tolerance.
- z = 0 is feasible at every level after the first one that solved: the bounds are
  clamped to ``lo ≤ 0 ≤ hi`` so a point within tolerance of a bound stays admissible, so
  a lower level can fail only numerically (iteration cap, degeneracy).
- A row whose multiplier was strictly positive at a higher level is active on the whole
  of S_{k−1} (convex QP: one multiplier vector serves every optimal point), so it is
  *pinned*: added to the rows whose null space Z_{k+1} spans. This removes the
  degenerate vertices (more active rows than free directions) on which DAQP otherwise
  declared 2.4 % of random lower-level QPs infeasible; with pinning 0.07 % (measured on
  3000 random 3-level problems, N = 8).

Regularisation M (backends that need H ≻ 0: DAQP, quadprog). With A_k Z_k / √s =
U Σ Vᵀ, M is μ = 1e-6 on the level's null directions (the unconstrained optimum has no
component there: no bias) and ε = 1e-9 on weak directions (σ² < 1e-6), 0 elsewhere;
with no active row the solve is then exact at once and H + M has condition number
≤ 1e6. (A plain ε I, condition number 1e9, made DAQP declare ~1 feasible level QP in
1000 infeasible or cycle; a failed level is also retried with M ×1e3, twice.) With
active rows the optimum may move far along the null directions, where μ makes
proximal steps short: the level is re-solved, warm, with M = ε I. Any remaining bias
is removed by proximal refinement: re-solve with g − M z (same H and active set: DAQP
reuses its factorisation, one iteration) until the step, extrapolated with the observed
contraction, is below 1e-13 relative; if it stalls (σ² ≪ ε), the KKT system of the
settled active set is solved exactly (:func:`hqp_hybrid.qp.polish.polish_level`, kept only
if certified).
The limit is the exact solution of the unregularised level (minimum-norm in directions
no level determines). ProxQP takes the semidefinite H as is and is polished. Measured
on random hierarchies with no active inequality: error vs the null-space pseudo-inverse
reference ≤ 1e-12 relative (3e-11 on ill-conditioned ones), up to 6e-7 with plain ε I
and no refinement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hqp_hybrid import _validate
from hqp_hybrid.qp import linalg
from hqp_hybrid.qp.backends import QPBackend
from hqp_hybrid.qp.guards import HardRows, constant
from hqp_hybrid.qp.polish import polish_level, refine
from hqp_hybrid.qp.problem import FloatArray

_TINY = float(np.finfo(float).tiny)


@dataclass(frozen=True, slots=True)
class CascadeSettings:
    """Numerical settings of the level reduction (defaults are the measured choices).

    Attributes:
        regularization: ε added on the level's weak directions (σ² < 1e3 ε), relative
            to ‖H‖, when the backend needs H ≻ 0 (or always with ``regularize_all``).
        null_regularization: μ added on the level's null directions (see
            ``_regulariser``).
        refine_iter: Maximum proximal refinement solves per level (0 disables).
        refine_tol: Refinement stops when the predicted remaining bias is below
            refine_tol · (1 + ‖z‖∞). Each solve contracts the bias by ρ = ε/(σ² + ε)
            (σ the smallest nonzero singular value of the scaled A Z; the observed ratio
            of successive steps when it is larger, e.g. with active rows), and leaves
            about δ ρ / (1 − ρ) of it, δ = ‖Δz‖∞ the last step. At ε = 1e-9 one solve
            suffices up to cond(A Z) ≈ 3000 ... and ~6 at 5000.
        rank_tol: Singular values below rank_tol · σ_max count as zero (null spaces) and
            rows of G0 Z shorter than rank_tol · ‖G0 row‖ are constant (dropped).
        mu_tol: A row is pinned when |multiplier| > mu_tol · max(1, ‖g‖∞).
        feas_tol: A level's x is accepted only if no hard row is violated by more than
            feas_tol · (1 + |row value|).
        regularize_all: Add ε I for every backend (not only those that need it).
        polish: Polish every level (``None``: the backend's default, on for ProxQP):
            re-solve the KKT system of the backend's active set exactly, keep it only
            if it is primal feasible and its multipliers have the right signs. A
            polished iterate that passes these KKT checks is accepted even when the
            backend stopped at its iteration cap.
        fallback_tries: Retries of a failed level QP with ε multiplied by 1e3 each time
            (backends that need ε > 0).
    """

    regularization: float = 1e-9
    null_regularization: float = 1e-6
    refine_iter: int = 10
    refine_tol: float = 1e-13
    rank_tol: float = 1e-10
    mu_tol: float = 1e-8
    feas_tol: float = 1e-6
    regularize_all: bool = False
    polish: bool | None = None
    fallback_tries: int = 2

    def __post_init__(self) -> None:
        for name in (
            "regularization",
            "null_regularization",
            "refine_tol",
            "rank_tol",
            "mu_tol",
            "feas_tol",
        ):
            _validate.positive(getattr(self, name), name)
        _validate.count(self.refine_iter, "refine_iter", minimum=0)
        _validate.count(self.fallback_tries, "fallback_tries", minimum=0)


class LevelOutcome(NamedTuple):
    """Result of one level: ``status`` is ``"solved"``, ``"skipped"`` or a failure."""

    status: str
    iterations: int


class Reduction:
    """The cascade's state: current point x, free directions Z (N×d), pinned rows.

    ``feasible`` is true once x has been returned by a QP (or checked) and satisfies
    the hard rows; only then are the bounds of later levels clamped around it.
    """

    __slots__ = ("Z", "any_pinned", "feasible", "pinned", "x")

    def __init__(self, x: FloatArray, Z: FloatArray, m: int) -> None:
        self.x = x
        self.Z = Z
        self.pinned = np.zeros(m, dtype=bool)
        self.any_pinned = False
        self.feasible = False


_IDENTITY: dict[int, FloatArray] = {}


def _identity(n: int) -> FloatArray:
    """A cached read-only identity (the cascade replaces Z, never writes into it)."""
    eye = _IDENTITY.get(n)
    if eye is None:
        eye = np.eye(n)
        eye.setflags(write=False)
        _IDENTITY[n] = eye
    return eye


def initial_reduction(
    E: FloatArray, e: FloatArray, n_var: int, m: int, settings: CascadeSettings
) -> Reduction | None:
    """Minimum-norm solution of ``E x = e`` and an orthonormal basis of null(E).

    Returns ``None`` when ``E x = e`` has no solution (residual above ``feas_tol``).
    """
    if E.shape[0] == 0:
        return Reduction(constant((n_var,), 0.0), _identity(n_var), m)
    svd = linalg.svd(E)
    if svd is None:
        return None
    U, S, Vt = svd
    rank = linalg.rank(S, settings.rank_tol)
    x0 = Vt[:rank].T @ ((U[:, :rank].T @ e) / S[:rank])
    if rank < E.shape[0]:  # dependent rows: E x = e may have no solution
        scale = 1.0 + float(np.abs(e).max()) + float(np.abs(E).max() * np.abs(x0).max())
        if float(np.abs(E @ x0 - e).max()) > settings.feas_tol * scale:
            return None
    return Reduction(x0, np.ascontiguousarray(Vt[rank:].T), m)


def _reduced_rows(
    reduction: Reduction, hard: HardRows, settings: CascadeSettings
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Rows of the level QP in z: (G, lo, hi, dead) with unit-norm live rows."""
    G = np.dot(hard.G0, reduction.Z)
    limits = hard.limits - np.dot(hard.G0, reduction.x)  # (2, m): lower, upper
    lo, hi = limits[0], limits[1]
    if reduction.feasible:
        np.minimum(lo, 0.0, out=lo)
        np.maximum(hi, 0.0, out=hi)
    nr = np.sqrt(np.einsum("ij,ij->i", G, G))
    dead = nr <= settings.rank_tol * hard.row_norms
    if reduction.any_pinned:
        dead |= reduction.pinned
    if dead.any():
        nr[dead] = 1.0
        G /= nr[:, None]
        G[dead] = 0.0
        limits /= nr
        lo[dead] = -np.inf
        hi[dead] = np.inf
    else:
        G /= nr[:, None]
        limits /= nr
    return G, lo, hi, dead


def solve_level(
    reduction: Reduction,
    A: FloatArray,
    b: FloatArray,
    hard: HardRows,
    backend: QPBackend,
    settings: CascadeSettings,
    *,
    reduce_after: bool,
    warm_x: FloatArray | None = None,
    band: Band | None = None,
) -> LevelOutcome:
    """Solve one level in the null space of the levels above; update ``reduction`` in place.

    On success ``reduction.x`` is the level's optimum over S_{k−1} (finite; its hard rows are
    left to the caller to check); with ``reduce_after`` the basis ``reduction.Z`` is shrunk to
    the directions that keep this level optimal as well. On failure ``reduction`` is left
    untouched (the caller keeps the previous level's x).

    Args:
        reduction: Cascade state (modified).
        A, b: Level data, shapes (r, N), (r,).
        hard: Hard rows ``lo0 ≤ G0 x ≤ hi0``.
        backend: QP backend of this level.
        settings: Numerical settings.
        reduce_after: Compute the null space for a following level.
        warm_x: This level's solution at the previous tick (primal warm start).
        band: The level's backoff band (:class:`Band`): when it is short, its variable's
            lower bound in ``hard`` is raised to the band's lower end and the basis is left as
            it is (the levels below may move the variable within the band).
    """
    d = reduction.Z.shape[1]
    if d == 0 or A.shape[0] == 0:
        return LevelOutcome("skipped", 0)
    AZ = np.dot(A, reduction.Z)
    H = np.dot(AZ.T, AZ)
    s = float(H.max())  # = max diag(H): |H_ij| ≤ √(H_ii H_jj) for a Gram matrix
    if not s > settings.rank_tol**2 * float(np.vdot(A, A)):
        # the level has no influence left on the free directions: nothing to optimise
        return LevelOutcome("skipped", 0)
    inv_s = 1.0 / s
    H *= inv_s
    g = np.dot(AZ.T, np.dot(A, reduction.x) - b)
    g *= inv_s
    eps = settings.regularization if (backend.needs_pd or settings.regularize_all) else 0.0
    polish = backend.polish_default if settings.polish is None else settings.polish
    AZ *= math.sqrt(inv_s)
    AZn = AZ
    G, lo, hi, dead = _reduced_rows(reduction, hard, settings)
    z0 = None
    if warm_x is not None and backend.uses_primal_start:
        z0 = np.dot(reduction.Z.T, warm_x - reduction.x)
    svd = linalg.svd(AZn)
    if svd is None:  # not expected with finite data
        return LevelOutcome("failed", 0)
    rank = linalg.rank(svd[1], settings.rank_tol)
    M, rho_prior = _regulariser(svd, rank, d, eps, settings) if eps > 0.0 else (None, 0.0)
    iterations = 0
    # DAQP occasionally declared a feasible level infeasible, or cycled, when H had a
    # condition number ~1e9 (ε I everywhere, before the null-space μ); a larger
    # regularisation (each retry ×1e3) always cured it in our measurements
    for attempt in range(1 + (settings.fallback_tries if M is not None else 0)):
        Mk = None if M is None else M * 1e3**attempt
        out = backend.solve(H if Mk is None else H + Mk, g, G, lo, hi, z0)
        iterations += out.iterations
        if out.z is not None and (out.status == "solved" or (polish and out.status == "max_iter")):
            break
        if out.status == "max_iter":
            return LevelOutcome(out.status, iterations)  # more regularisation won't help
    else:
        return LevelOutcome(out.status, iterations)
    z, duals = out.z, out.duals
    if Mk is not None and settings.refine_iter > 0 and out.status == "solved":
        rho = rho_prior if attempt == 0 else min(1.0, rho_prior * 1e3)
        if rank < d and duals is not None and duals.any():
            # with active rows the optimum may move far along the level's null
            # directions, where μ makes proximal steps ~1/μ short (10 refinements left
            # a weighted level 0.36 off its optimum): re-solve, warm, with ε I instead
            eps_k = eps * 1e3**attempt
            again = backend.solve(H + eps_k * _identity(d), g, G, lo, hi, z)
            iterations += again.iterations
            if again.status == "solved" and again.z is not None:
                z, duals, Mk = again.z, again.duals, eps_k * _identity(d)
                s_min = float(svd[1][rank - 1]) if rank else 1.0
                rho = max(rho, eps_k / (s_min * s_min + eps_k))
        # remove the regularisation's bias: its optimum may hold rows (multipliers ~μ)
        # that the exact level does not, which a polish would then certify
        z, duals, extra, converged = refine(backend, Mk, g, z, duals, rho, settings)
        iterations += extra
        if not converged:
            # slow contraction (a direction with σ² ≪ ε, e.g. weighted levels 1e10
            # apart): the active set is settled by now, solve its KKT system exactly
            zp, certified, kkt_duals = polish_level(H, g, G, lo, hi, z, duals)
            # without a certificate these are multipliers of a still biased problem:
            # do not pin rows on them
            z, duals = (zp, kkt_duals) if certified else (z, None)
    if polish:
        z, certified, kkt_duals = polish_level(H, g, G, lo, hi, z, duals)
        if certified:
            duals = kkt_duals
        elif out.status != "solved":
            return LevelOutcome(out.status, iterations)
    if not math.isfinite(z.sum()):
        return LevelOutcome("failed", iterations)
    # the hard rows are checked by the caller on the final x (and walked back from there
    # if needed), not here: one check per solve instead of one per level
    reduction.x = reduction.x + np.dot(reduction.Z, z)
    reduction.feasible = True
    if band is not None and band.open(reduction.x, hard):
        return LevelOutcome("solved", iterations)  # the levels below move within the band
    if reduce_after:
        _shrink(reduction, AZn, svd, rank, G, g, duals, dead, settings)
    return LevelOutcome("solved", iterations)


class Band(NamedTuple):
    """A level's backoff band (:attr:`~hqp_hybrid.qp.problem.Level.backoff`): the level's index
    ``k``, its variable ``j`` with its bound row ``row`` among the hard rows
    (:class:`~hqp_hybrid.qp.guards.HardRows`), its target t = b/a and the backoff."""

    k: int
    j: int
    row: int
    target: float
    backoff: float

    def width(self, x: FloatArray, lower: float, tol: float = 1e-9) -> float:
        """w = min(backoff · (x_j − lb_j), t − x_j); 0 when it is at most tol · (1 + |t|):
        the level is met (to ``tol`` relative) or x_j sits on its lower bound."""
        xj = float(x[self.j])
        w = min(self.backoff * (xj - lower), self.target - xj)
        return w if w > tol * (1.0 + abs(self.target)) else 0.0

    def open(self, x: FloatArray, hard: HardRows, tol: float = 1e-9) -> bool:
        """Raise the variable's lower bound in ``hard`` to x_j − w if the level is short at
        ``x`` (a band of width w above ``tol``, see :meth:`width`); whether it was."""
        w = self.width(x, float(hard.lo0[self.row]), tol)
        if w == 0.0:
            return False
        hard.lo0[self.row] = float(x[self.j]) - w
        return True


def band_of(k: int, A: FloatArray, b: FloatArray, backoff: float, hard: HardRows) -> Band:
    """The :class:`Band` of level ``k`` (A, b) with ``backoff`` ∈ (0, 1].

    Raises:
        ValueError: A is not one row a e_jᵀ with a > 0, or x_j has no finite lower bound.
    """
    row_a = A[0].tolist() if A.shape[0] == 1 else []
    nonzero = [i for i, a in enumerate(row_a) if a != 0.0]  # (NaN counts as nonzero)
    if len(nonzero) != 1 or not row_a[nonzero[0]] > 0.0:
        raise ValueError(
            f"levels[{k}] has a backoff: it must be one row a e_j^T with a > 0 (one variable)"
        )
    j = nonzero[0]
    row = hard.G0.shape[0] - A.shape[1] + j
    if not math.isfinite(float(hard.lo0[row])):
        raise ValueError(
            f"levels[{k}] has a backoff: its variable x[{j}] needs a finite lower bound"
        )
    return Band(k, j, row, float(b[0]) / row_a[j], backoff)


def _regulariser(
    svd: tuple[FloatArray, FloatArray, FloatArray],
    rank: int,
    d: int,
    eps: float,
    settings: CascadeSettings,
) -> tuple[FloatArray | None, float]:
    """M = V diag(m) Vᵀ making H + M ≻ 0, and the bias contraction ρ it implies.

    With A Z / √s = U Σ Vᵀ: m = μ (``null_regularization``) on the null directions of
    the level (no bias there in the objective: the unconstrained optimum has no
    component in them), m = ε on the weak directions σ² < 1e3 ε (bias ε/(σ² + ε),
    removed by refinement), m = 0 on the others (no bias). So H + M has condition
    number ≤ 1/μ = 1e6 instead of 1/ε = 1e9, and with no active row and no weak
    direction the solve is exact at once. ``None`` when H ≻ 0 needs no help.
    """
    _, S, Vt = svd
    # S is sorted: there is a weak direction iff the smallest nonzero one is weak
    any_weak = rank > 0 and float(S[rank - 1]) ** 2 < 1e3 * eps
    if rank == d and not any_weak:
        return None, 0.0
    Vn = Vt[rank:]
    M = np.dot(Vn.T, Vn)
    M *= settings.null_regularization
    rho = 0.0
    if any_weak:
        weak = S[:rank] * S[:rank] < 1e3 * eps
        Vw = Vt[:rank][weak]
        M += eps * (Vw.T @ Vw)
        rho = float(eps / (float((S[:rank][weak] ** 2).min()) + eps))
    return M, rho


def _shrink(
    reduction: Reduction,
    AZn: FloatArray,
    svd: tuple[FloatArray, FloatArray, FloatArray],
    rank: int,
    G: FloatArray,
    g: FloatArray,
    duals: FloatArray | None,
    dead: FloatArray,
    settings: CascadeSettings,
) -> None:
    """Restrict Z to null([A Z; rows with a strictly positive multiplier]).

    ``svd`` (and its ``rank``) is that of A Z / √s, reused when no row is pinned.
    """
    Vt = svd[2]
    if duals is not None and duals.any():
        thr = settings.mu_tol * max(1.0, float(np.abs(g).max()))
        strong = (np.abs(duals) > thr) & ~dead
        if strong.any():
            reduction.pinned |= strong
            reduction.any_pinned = True
            svd2 = linalg.svd(np.vstack([AZn, G[strong]]))
            if svd2 is None:  # not expected with finite data; keep every direction free
                return
            Vt = svd2[2]
            rank = linalg.rank(svd2[1], settings.rank_tol)
    reduction.Z = np.dot(reduction.Z, Vt[rank:].T)


def _feasibility(
    reduction: Reduction, hard: HardRows, backend: QPBackend, settings: CascadeSettings
) -> LevelOutcome:
    """Project x onto the hard set within its free directions: min ½‖z‖² s.t. rows."""
    d = reduction.Z.shape[1]
    if hard.admits(reduction.x, settings.feas_tol * 1e-3):
        reduction.feasible = True
        return LevelOutcome("skipped", 0)
    if d == 0:
        return LevelOutcome("infeasible", 0)
    G, lo, hi, _ = _reduced_rows(reduction, hard, settings)
    out = backend.solve(np.eye(d), np.zeros(d), G, lo, hi, None)
    if out.status != "solved" or out.z is None:
        return LevelOutcome(out.status, out.iterations)
    x_new = reduction.x + reduction.Z @ out.z
    if not hard.admits(x_new, settings.feas_tol):
        return LevelOutcome("failed", out.iterations)
    reduction.x = x_new
    reduction.feasible = True
    return LevelOutcome("skipped", out.iterations)


def ensure_feasible(
    reduction: Reduction, hard: HardRows, backend: QPBackend, settings: CascadeSettings
) -> LevelOutcome:
    """Make ``reduction.x`` feasible when no level QP did (no level, or all were skipped)."""
    if reduction.feasible:
        return LevelOutcome("skipped", 0)
    return _feasibility(reduction, hard, backend, settings)
