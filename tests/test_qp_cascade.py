"""Strict cascade: exactness against a numpy null-space reference, lexicographic optimality
against an independent x-space solve with another backend, active rows, degradation."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from hqp_hybrid.qp import HierarchicalSolver, Level, Problem, SolverSettings

BACKENDS = ("daqp", "proxqp", "qpsolvers:quadprog")


def well_conditioned(rng: np.random.Generator, r: int, n: int, cond: float = 5.0) -> np.ndarray:
    """r×n matrix of full rank min(r, n), singular values in [1, cond]."""
    u, _ = np.linalg.qr(rng.normal(size=(r, r)))
    v, _ = np.linalg.qr(rng.normal(size=(n, n)))
    k = min(r, n)
    s = np.zeros((r, n))
    s[np.arange(k), np.arange(k)] = rng.uniform(1.0, cond, k)
    return u @ s @ v.T


def null_space_reference(levels: list[tuple[np.ndarray, np.ndarray]], n: int) -> np.ndarray:
    """x = A1⁺b1 + N1 (A2 N1)⁺ (b2 − A2 x1) + …  (minimum-norm equality hierarchy)."""
    x = np.zeros(n)
    proj = np.eye(n)
    for A, b in levels:
        AN = A @ proj
        pinv = np.linalg.pinv(AN, rcond=1e-10)
        x = x + pinv @ (b - A @ x)
        proj = proj - pinv @ AN
    return x


def problem_of(levels, **hard) -> Problem:
    return Problem(levels=[Level(f"L{i}", A, b) for i, (A, b) in enumerate(levels)], **hard)


def rel_err(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(x - ref)) / max(1.0, float(np.max(np.abs(ref)))))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dims", [(3, 3, 8), (1, 2, 5), (2, 3, 3), (8,), (6, 6)])
def test_equality_hierarchy_matches_null_space_reference(backend, dims):
    rng = np.random.default_rng(sum(dims) + len(backend))
    n = 8
    solver = HierarchicalSolver(n, list(dims), backend=backend)
    for _ in range(10):
        levels = [(well_conditioned(rng, r, n), rng.normal(size=r)) for r in dims]
        res = solver.solve(problem_of(levels))
        assert res.ok and res.status == "solved" and res.levels_solved == len(dims)
        assert rel_err(res.x, null_space_reference(levels, n)) <= 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_rank_deficient_levels_like_the_controller(backend):
    """Force S_f J (rank 1 of 3 rows), motion S_p J (rank 2), posture N_K (rank n − 3)."""
    rng = np.random.default_rng(7)
    n = 7
    solver = HierarchicalSolver(n, [3, 3, n], backend=backend)
    for _ in range(10):
        J = well_conditioned(rng, 3, n)
        nu = rng.normal(size=3)
        nu /= np.linalg.norm(nu)
        Sf = np.outer(nu, nu)
        Sp = np.eye(3) - Sf
        Nk = np.eye(n) - np.linalg.pinv(J) @ J
        levels = [
            (Sf @ J, Sf @ rng.normal(size=3)),
            (Sp @ J, Sp @ rng.normal(size=3)),
            (Nk, Nk @ rng.normal(size=n)),
        ]
        res = solver.solve(problem_of(levels))
        assert res.ok and res.levels_solved == 3
        assert rel_err(res.x, null_space_reference(levels, n)) <= 1e-9
        assert max(res.level_residuals) <= 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_hard_equalities_are_kept_and_levels_live_in_their_null_space(backend):
    rng = np.random.default_rng(3)
    n, k = 9, 2
    E = well_conditioned(rng, k, n)
    e = rng.normal(size=k)
    levels = [
        (well_conditioned(rng, 3, n), rng.normal(size=3)),
        (well_conditioned(rng, 4, n), rng.normal(size=4)),
    ]
    res = HierarchicalSolver(n, [3, 4], n_eq=k, backend=backend).solve(problem_of(levels, E=E, e=e))
    assert res.ok
    ref = null_space_reference([(E, e), *levels], n)
    assert rel_err(res.x, ref) <= 1e-9
    assert np.max(np.abs(E @ res.x - e)) <= 1e-12


def independent_level_value(levels, k, x, C, l, u, lb, ub, solvers):  # noqa: E741
    """min ½‖A_k y − b_k‖² s.t. hard rows and A_j y = A_j x (j < k), in x-space.

    A plain qpsolvers call with the higher levels as equality constraints: none of the
    null-space reduction, pinning, scaling or refinement under test. At lower levels the
    feasible set is often a single point, on which these solvers fail with rounding; the
    hard limits are then relaxed by δ = 1e-10 … 1e-8, which can lower the value by about
    δ · Σ|multipliers|. The first of ``solvers`` that succeeds is used. Returns
    (value, δ).
    """
    A, b = levels[k]
    Aeq = np.vstack([levels[j][0] for j in range(k)]) if k else None
    beq = Aeq @ x if k else None
    G = np.vstack([C, -C])
    keep = np.isfinite(np.concatenate([u, -l]))
    P = A.T @ A + 1e-12 * np.eye(A.shape[1])  # quadprog needs P ≻ 0; bias ~1e-12
    for solver in solvers:
        opts = {"eps_abs": 1e-10, "eps_rel": 0.0, "max_iter": 100_000} if solver == "proxqp" else {}
        for delta in (0.0, 1e-10, 1e-9, 1e-8):
            h = np.concatenate([u, -l]) + delta
            y = qpsolvers.solve_qp(
                P,
                -A.T @ b,
                G[keep],
                h[keep],
                Aeq,
                beq,
                lb - delta,
                ub + delta,
                solver=solver,
                **opts,
            )
            if y is not None:
                return 0.5 * float(np.sum((A @ y - b) ** 2)), delta
    raise AssertionError(f"independent solves of level {k} failed ({solvers})")


def random_constrained(rng, n=8, dims=(3, 3, 8), p=4):
    levels = [(rng.normal(size=(r, n)), 3.0 * rng.normal(size=r)) for r in dims]
    C = rng.normal(size=(p, n))
    l = np.full(p, -np.inf)  # noqa: E741
    u = rng.uniform(0.5, 3.0, p)
    lb = -rng.uniform(0.3, 2.0, n)
    ub = rng.uniform(0.3, 2.0, n)
    return levels, C, l, u, lb, ub


@pytest.mark.parametrize("backend", BACKENDS)
def test_inequalities_are_never_violated_and_each_level_is_lexicographically_optimal(backend):
    rng = np.random.default_rng(11)
    n, dims = 8, (3, 3, 8)
    solver = HierarchicalSolver(n, list(dims), n_ineq=4, backend=backend)
    n_active = 0
    for _ in range(12):
        levels, C, l, u, lb, ub = random_constrained(rng, n, dims)  # noqa: E741
        res = solver.solve(problem_of(levels, C=C, l=l, u=u, lb=lb, ub=ub))
        assert res.ok and res.status == "solved" and res.levels_solved == 3
        x = res.x
        assert np.all(C @ x <= u + 1e-9) and np.all(x >= lb - 1e-9) and np.all(x <= ub + 1e-9)
        n_active += len(res.active)
        for k in range(3):
            ours = 0.5 * res.level_residuals[k] ** 2
            others = (
                ("proxqp", "quadprog")
                if backend == "qpsolvers:quadprog"
                else ("quadprog", "proxqp")
            )
            best, delta = independent_level_value(levels, k, x, C, l, u, lb, ub, others)
            # ours is feasible for the independent problem, so ours >= best up to its
            # tolerance; the slack covers the relaxation δ (measured gap ≤ 150 δ)
            assert ours <= best + (1e-7 + 300.0 * delta) * (1.0 + best), (k, ours, best, delta)
    assert n_active > 12  # the data really binds


@pytest.mark.parametrize("backend", BACKENDS)
def test_active_names_the_binding_rows_and_sides(backend):
    n = 4
    # level: x = (5, −5, 0.5, 0) wanted; bounds ±1 on x0, x1; row x0 + x2 ≤ 1.2
    A = np.eye(n)
    b = np.array([5.0, -5.0, 0.5, 0.0])
    C = np.array([[1.0, 0.0, 1.0, 0.0]])
    prob = Problem(
        levels=[Level("task", A, b)],
        C=C,
        l=np.array([-np.inf]),
        u=np.array([1.2]),
        lb=np.full(n, -1.0),
        ub=np.full(n, 1.0),
        ineq_names=["sum_max"],
        bound_names=[("x_min[0]", "x_max[0]"), ("x_min[1]", "x_max[1]"), "x2", "x3"],
    )
    res = HierarchicalSolver(n, [n], n_ineq=1, backend=backend).solve(prob)
    assert res.ok
    # optimum: x1 = −1 (bound), x0 + x2 = 1.2 with x0 ≤ 1 → x0 = 1 − … project: minimise
    # (x0 − 5)² + (x2 − 0.5)² on x0 + x2 = 1.2, x0 ≤ 1 → x0 = 1, x2 = 0.2
    assert np.allclose(res.x, [1.0, -1.0, 0.2, 0.0], atol=1e-9)
    assert set(res.active) == {"sum_max", "x_max[0]", "x_min[1]"}


def test_active_follows_new_names_on_the_same_sides():
    """Limits that change every tick (a torque-rate limit) rename the same sides from tick to
    tick: one solver, the same numbers, the names of each tick's problem (the same sides at a
    limit), then the first names again."""
    n = 4
    A, b = np.eye(n), np.array([5.0, -5.0, 0.5, 0.0])
    solver = HierarchicalSolver(n, [n], n_ineq=1)
    for ineq, first in (
        ("sum_max", "x_max[0]"),
        ("sum_rate", "x_rate[0]"),
        ("sum_max", "x_max[0]"),
    ):
        prob = Problem(
            levels=[Level("task", A, b)],
            C=np.array([[1.0, 0.0, 1.0, 0.0]]),
            l=np.array([-np.inf]),
            u=np.array([1.2]),
            lb=np.full(n, -1.0),
            ub=np.full(n, 1.0),
            ineq_names=[ineq],
            bound_names=[("x_min[0]", first), ("x_min[1]", "x_max[1]"), "x2", "x3"],
        )
        res = solver.solve(prob)
        assert res.ok and np.allclose(res.x, [1.0, -1.0, 0.2, 0.0], atol=1e-9)
        assert set(res.active) == {ineq, first, "x_min[1]"}


def test_a_lower_level_that_cannot_be_solved_keeps_the_previous_level():
    """Cap the iterations so that only the lower level needs more than allowed."""
    n = 6
    rng = np.random.default_rng(5)
    A1 = np.eye(n)[:1]
    # level 2 wants every coordinate far outside the box: many bounds to activate
    A2 = np.eye(n)
    b2 = 10.0 * np.sign(rng.normal(size=n))
    prob = Problem(
        levels=[Level("one", A1, np.array([0.1])), Level("two", A2, b2)],
        lb=-np.ones(n),
        ub=np.ones(n),
    )
    res = HierarchicalSolver(n, [1, n], backend="daqp", settings=SolverSettings(max_iter=2)).solve(
        prob
    )
    assert res.ok and res.levels_solved == 1 and res.status == "max_iter"
    assert abs(res.x[0] - 0.1) <= 1e-12
    assert np.all(np.abs(res.x) <= 1.0 + 1e-12)
    full = HierarchicalSolver(n, [1, n], backend="daqp").solve(prob)
    assert full.levels_solved == 2 and full.status == "solved"
    assert full.level_residuals[1] < res.level_residuals[1]


@pytest.mark.parametrize("backend", BACKENDS)
def test_empty_levels_are_skipped_and_a_problem_without_levels_is_a_feasibility_projection(backend):
    n = 5
    C = np.ones((1, n))
    prob = Problem(
        levels=[Level("none", np.zeros((0, n)), np.zeros(0))],
        C=C,
        l=np.array([2.0]),
        u=np.array([np.inf]),
        lb=np.full(n, -1.0),
        ub=np.full(n, 1.0),
    )
    res = HierarchicalSolver(n, [0], n_ineq=1, backend=backend).solve(prob)
    assert res.ok and res.levels_solved == 1 and res.status == "solved"
    # minimum-norm point of {Σx ≥ 2, |x| ≤ 1}: x = 0.4 · 1
    assert np.allclose(res.x, 0.4, atol=1e-8)


@pytest.mark.parametrize("backend", BACKENDS)
def test_warm_started_solver_gives_the_cold_answer_on_a_trajectory(backend):
    rng = np.random.default_rng(2)
    n, dims = 8, (3, 3, 8)
    levels, C, l, u, lb, ub = random_constrained(rng, n, dims)  # noqa: E741
    warm = HierarchicalSolver(n, list(dims), n_ineq=4, backend=backend)
    cold = HierarchicalSolver(
        n, list(dims), n_ineq=4, backend=backend, settings=SolverSettings(warm_start=False)
    )
    for t in range(20):
        moved = [(A, b + 0.05 * t * np.sin(np.arange(b.size) + t)) for A, b in levels]
        prob = problem_of(moved, C=C, l=l, u=u, lb=lb, ub=ub)
        rw, rc = warm.solve(prob), cold.solve(prob)
        assert rw.ok and rc.ok
        assert np.allclose(rw.level_residuals, rc.level_residuals, rtol=1e-7, atol=1e-9)


def degenerate_case(rng, t, n=8):
    """Tight boxes and rows that random targets push against: vertices with more active
    rows than free directions, half of them with the controller's rank-deficient levels."""
    levels = [
        (rng.normal(size=(r, n)), 3.0 * rng.normal(size=r))
        for r in [(3, 3, 8), (1, 2, 5), (3, 5, 8)][t % 3]
    ]
    if t % 2:
        J = rng.normal(size=(3, n))
        nu = rng.normal(size=3)
        nu /= np.linalg.norm(nu)
        Sf = np.outer(nu, nu)
        Sp = np.eye(3) - Sf
        Nk = np.eye(n) - np.linalg.pinv(J) @ J
        levels = [
            (Sf @ J, Sf @ (3.0 * rng.normal(size=3))),
            (Sp @ J, Sp @ (3.0 * rng.normal(size=3))),
            (Nk, Nk @ (3.0 * rng.normal(size=n))),
        ]
    C = rng.normal(size=(4, n))
    hard = dict(
        C=C,
        l=np.full(4, -np.inf),
        u=rng.uniform(0.5, 3.0, 4),
        lb=-rng.uniform(0.3, 2.0, n),
        ub=rng.uniform(0.3, 2.0, n),
    )
    return levels, hard


@pytest.mark.parametrize("backend", BACKENDS)
def test_degenerate_vertices_are_solved_at_every_level(backend):
    """Without pinning the rows with a positive multiplier (null-space of the active set),
    quadprog/ProxQP declared 0.5 % of these lower levels infeasible (DAQP 2.4 % before
    the ε fallback existed)."""
    rng = np.random.default_rng(5)
    failures = []
    for t in range(300):
        levels, hard = degenerate_case(rng, t)
        dims = [A.shape[0] for A, _ in levels]
        res = HierarchicalSolver(8, dims, n_ineq=4, backend=backend).solve(
            problem_of(levels, **hard)
        )
        if not (res.ok and res.status == "solved"):
            failures.append((t, res.status, res.levels_solved))
    assert failures == []


def test_daqp_spurious_infeasibility_is_avoided_and_retried():
    """A feasible 4-variable problem (box only) whose second level DAQP declares
    infeasible when its null directions get ε = 1e-9 (H condition number 1e9): the
    null-space μ = 1e-6 avoids it, and so does the ×1e3 retry on its own."""
    from hqp_hybrid.qp import CascadeSettings

    n = 4
    rng = np.random.default_rng(304176867)
    x_feas = rng.normal(size=n)
    levels = []
    for r in (2, 1):
        A = rng.normal(size=(r, n))
        levels.append((A, A @ x_feas + 3.0 * rng.normal(size=r)))
        rng.uniform(0.1, 10.0)  # (the weight this data set was drawn with)
    rng.uniform(0.0, 1.0, size=(2, 0))
    lb = x_feas - rng.uniform(0.0, 1.0, n)
    ub = x_feas + rng.uniform(0.0, 1.0, n)
    prob = problem_of(levels, lb=lb, ub=ub)
    ref = HierarchicalSolver(n, [2, 1], backend="qpsolvers:quadprog").solve(prob)
    for settings, quirk in [
        (CascadeSettings(null_regularization=1e-9, fallback_tries=0), True),
        (CascadeSettings(null_regularization=1e-9), False),
        (CascadeSettings(fallback_tries=0), False),
        (CascadeSettings(), False),
    ]:
        solver = HierarchicalSolver(
            n, [2, 1], backend="daqp", settings=SolverSettings(cascade=settings, native=False)
        )
        res = solver.solve(prob)
        if quirk:
            assert res.status == "infeasible" and res.levels_solved == 1  # the DAQP quirk
        else:
            assert res.ok and res.status == "solved" and res.levels_solved == 2
            assert np.allclose(res.level_residuals, ref.level_residuals, rtol=1e-9, atol=1e-12)
