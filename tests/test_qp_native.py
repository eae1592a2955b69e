"""DAQP's hierarchical mode (``SolverSettings.native``): the strict optimum in one call, or the
cascade.

References are independent of it: a null-space least-squares recursion written out in numpy,
the level-by-level cascade (``native=False``), and quadprog level by level (in
``test_qp_cascade.py`` and ``test_controller.py``, which run with the default settings).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_command, binding_controller, binding_tick

import hqp_hybrid as hh
from hqp_hybrid.errors import InvalidArgument
from hqp_hybrid.qp import HierarchicalSolver, Level, Problem, SolverSettings


def counted(fn, calls):
    def wrapper(*args, **kwargs):
        calls[0] += 1
        return fn(*args, **kwargs)

    return wrapper


def certifying(fn, count):
    """``fn`` (the solver's certification step), counting the points it certifies."""

    def wrapper(*args):
        found = fn(*args)
        count[0] += found[0] is not None
        return found

    return wrapper


def null_space_levels(levels, n):
    """The strict hierarchy of equality levels by the null-space recursion (numpy's lstsq)."""
    x, Z = np.zeros(n), np.eye(n)
    for A, b in levels:
        AZ = A @ Z
        z = np.linalg.lstsq(AZ, b - A @ x, rcond=None)[0]
        x = x + Z @ z
        _, S, Vt = np.linalg.svd(AZ)
        Z = Z @ Vt[int(np.sum(S > 1e-10 * S[0])) :].T
    return x


def test_level_rows_of_any_scale_give_the_least_squares_optimum():
    """DAQP scales every row to unit norm, which would change a level's least squares: rows of
    norms 1e-2 to 1e2 in a level with more rows than free directions still give the null-space
    optimum."""
    rng = np.random.default_rng(1)
    n = 4
    for _ in range(10):
        a1, b1 = rng.normal(size=(1, n)), rng.normal(size=1)
        A2 = rng.normal(size=(5, n)) * np.logspace(-2, 2, 5)[:, None]
        b2 = rng.normal(size=5) * 10.0
        levels = [(a1, b1), (A2, b2)]
        res = HierarchicalSolver(n, [1, 5]).solve(
            Problem(levels=[Level(f"L{k}", A, b) for k, (A, b) in enumerate(levels)])
        )
        ref = null_space_levels(levels, n)
        assert res.ok and res.status == "solved"
        assert np.abs(res.x - ref).max() <= 1e-8 * max(1.0, np.abs(ref).max())


@pytest.mark.parametrize("law", ["K", "D"])
def test_controller_binding_ticks_match_the_cascade(robots, law):
    """Panda pressing while a large correction makes 0.3× torque limits bind: DAQP's mode and
    the cascade give the same τ, active sides, levels short and residuals."""
    robot = robots["panda"]
    # (the last tick's working set off: every binding tick goes through DAQP's)
    native, cascade = (
        binding_controller(robot, law, hh.SolverSettings(native=n, warm_working_set=False))
        for n in (True, False)
    )
    calls, certified = [0], [0]
    for solver in native._qp_path.solvers.values():
        solver._native.solve = counted(solver._native.solve, calls)
        solver._native_certified = certifying(solver._native_certified, certified)
    rng = np.random.default_rng(4)
    served = 0
    for t in range(60):
        tick = binding_tick(robot, t, offset=rng.normal(0, 0.01, 3))
        a, b = native.step(*tick), cascade.step(*tick)
        assert_same_command(a, b)
        served += a.status == "qp" and bool(a.active)
    assert served >= 40, f"only {served} of 60 ticks were binding QP ticks"
    assert calls[0] >= served  # DAQP's mode ran on each of them
    assert certified[0] >= 0.8 * served, f"DAQP's working set certified on {certified[0]}"


def binding_problem(rng, n=8):
    levels = [
        Level("L0", rng.normal(size=(3, n)), 3.0 * rng.normal(size=3)),
        Level("L1", rng.normal(size=(n, n)), 3.0 * rng.normal(size=n)),
    ]
    return Problem(levels=levels, lb=np.full(n, -0.3), ub=np.full(n, 0.3))


def test_a_failed_call_falls_back_to_the_cascade():
    rng = np.random.default_rng(3)
    prob = binding_problem(rng)
    native = HierarchicalSolver(8, [3, 8], settings=SolverSettings(equality_first=False))
    reference = HierarchicalSolver(8, [3, 8], settings=SolverSettings(native=False)).solve(prob)
    assert native._native is not None
    native._native._call = lambda: (None, 0)  # as DAQP failing
    res = native.solve(prob)
    assert res.ok and res.status == "solved" and res.iterations > 0  # the cascade's QPs ran
    assert np.abs(res.x - reference.x).max() <= 1e-9
    assert reference.active and res.active == reference.active


def test_a_wrong_point_from_daqp_is_not_returned():
    """A point moved off DAQP's answer (as a wrong working set would give) fails the polish's
    checks: the cascade answers instead."""
    rng = np.random.default_rng(3)
    prob = binding_problem(rng)
    native = HierarchicalSolver(8, [3, 8], settings=SolverSettings(equality_first=False))
    reference = HierarchicalSolver(8, [3, 8], settings=SolverSettings(native=False)).solve(prob)
    call = native._native._call

    def moved():
        x, iterations = call()
        return np.clip(x + 0.05, -0.3, 0.3), iterations  # still within the bounds

    native._native._call = moved
    res = native.solve(prob)
    assert res.ok and res.iterations > 0
    assert np.abs(res.x - reference.x).max() <= 1e-9


def test_native_needs_daqp():
    with pytest.raises(InvalidArgument, match=r"settings\.native"):
        HierarchicalSolver(4, [1, 4], backend="proxqp", settings=SolverSettings(native=True))
    # the default picks the cascade for another backend, DAQP's mode for DAQP
    assert HierarchicalSolver(4, [1, 4], backend="proxqp")._native is None
    assert HierarchicalSolver(4, [1, 4])._native is not None
    assert HierarchicalSolver(4, [1, 4], priorities="weighted")._native is None


# ---------------------------------------------------------------- the compiled fill and call


def stacked(rng, n=6, n_eq=1, n_ineq=3, level_rows=(2, 5, 1)):
    """A solver's Stack filled with a random problem (through the guard, as a solve fills it)."""
    from hqp_hybrid.qp.guards import Stack, validate

    scales = np.logspace(-3, 3, max(level_rows))
    levels = [
        Level(f"L{k}", rng.normal(size=(r, n)) * scales[:r, None], rng.normal(size=r))
        for k, r in enumerate(level_rows)
    ]
    problem = Problem(
        levels=levels,
        E=rng.normal(size=(n_eq, n)),
        e=rng.normal(size=n_eq),
        C=rng.normal(size=(n_ineq, n)),
        l=-np.abs(rng.normal(size=n_ineq)),
        u=np.abs(rng.normal(size=n_ineq)),
        lb=np.full(n, -2.0),
        ub=np.full(n, 3.0),
    )
    stack = Stack(n, level_rows, n_eq, n_ineq)
    checked = validate(problem, n, level_rows, n_eq, n_ineq, stack)
    assert checked.bad is None
    return problem, stack


def test_fill_writes_each_level_as_rows_of_one_norm_with_the_same_least_squares():
    """Each level's rows come out of one norm, and as an orthogonal turn of the level's own rows:
    the same normal equations AᵀA, Aᵀb and ‖b‖ (so the same ‖A x − b‖ at every x); the hard rows,
    bounds and the last level x = 0 are the problem's, in DAQP's order."""
    from hqp_hybrid.qp.native import NativeHierarchy

    rng = np.random.default_rng(11)
    for level_rows in ((2, 5, 1), (1, 7), (4, 0, 3)):
        problem, stack = stacked(rng, level_rows=level_rows)
        native = NativeHierarchy(stack, 100)
        native.solve()  # fills, then calls DAQP
        n, k, p = 6, 1, 3
        M, lo, hi = native.matrix, native.lower, native.upper
        np.testing.assert_array_equal(M[:k], problem.E)
        np.testing.assert_array_equal(M[k : k + p], problem.C)
        np.testing.assert_array_equal(M[-n:], np.eye(n))
        np.testing.assert_array_equal(lo[:n], problem.lb)
        np.testing.assert_array_equal(hi[:n], problem.ub)
        np.testing.assert_array_equal(lo[n : n + k], problem.e)
        np.testing.assert_array_equal(hi[n : n + k], problem.e)
        np.testing.assert_array_equal(lo[n + k : n + k + p], problem.l)
        np.testing.assert_array_equal(hi[n + k : n + k + p], problem.u)
        assert not lo[-n:].any() and not hi[-n:].any()
        row = k + p
        for level in problem.levels:
            r = level.A.shape[0]
            A, b = M[row : row + r], lo[n + row : n + row + r]
            np.testing.assert_array_equal(b, hi[n + row : n + row + r])
            if r:
                norms = np.linalg.norm(A, axis=1)
                np.testing.assert_allclose(norms, norms.mean(), rtol=1e-9)
                scale = np.abs(level.A.T @ level.A).max()
                np.testing.assert_allclose(A.T @ A, level.A.T @ level.A, atol=1e-12 * scale)
                np.testing.assert_allclose(A.T @ b, level.A.T @ level.b, atol=1e-12 * scale)
                np.testing.assert_allclose(np.linalg.norm(b), np.linalg.norm(level.b), rtol=1e-12)
            row += r


def test_fill_leaves_rows_of_one_norm_and_zero_rows_as_they_are():
    from hqp_hybrid.qp import _native

    n = 3
    products = np.zeros((2 + 0 + n, n))  # a level of two zero rows, no hard rows but bounds
    products[2:] = np.eye(n)
    rhs = np.array([0.0, 0.0])
    limits = np.vstack([np.full(n, -1.0), np.full(n, 1.0)])
    matrix, bounds = np.zeros((2 + n, n)), np.zeros((2, n + 2 + n))
    _native.fill(products, rhs, limits, 0, 0, [2], matrix, bounds)
    assert not matrix[:2].any() and np.isfinite(bounds).all()
    products[0], products[1] = [3.0, 4.0, 0.0], [0.0, 0.0, 5.0]  # already one norm
    _native.fill(products, np.array([1.0, 2.0]), limits, 0, 0, [2], matrix, bounds)
    np.testing.assert_array_equal(matrix[:2], products[:2])
    np.testing.assert_array_equal(bounds[:, n : n + 2], [[1.0, 2.0], [1.0, 2.0]])


def test_the_c_call_is_daqps_python_call():
    """Through DAQP's C entry point or through daqp.solve, the same arrays give the same point,
    exit and iterations; and DAQP's hierarchical mode gives the lexicographic optimum of a small
    problem worked by hand: x₀ ≤ 0.2 hard, then x₀ + x₁ = 1, then least ‖x‖: (0.2, 0.8, 0, 0)."""
    import daqp

    from hqp_hybrid.qp import _native
    from hqp_hybrid.qp.native import NativeHierarchy, c_entry_points

    entry = c_entry_points(daqp)
    assert entry is not None  # the pinned DAQP exports its C entry points
    rng = np.random.default_rng(5)
    for _ in range(20):
        _, stack = stacked(rng)
        native = NativeHierarchy(stack, 1000)
        x_c, it_c = native.solve()
        native.entry_points = None  # daqp.solve on the same arrays
        x_py, it_py = native._call()
        assert it_c == it_py
        assert (x_c is None) == (x_py is None)
        if x_c is not None:
            np.testing.assert_array_equal(x_c, x_py)
    # rows: x₀ (hard), x₀ + x₁ (level 1), x (last); no simple bound: the first 4 limits free
    matrix = np.vstack([[1.0, 0, 0, 0], [1.0, 1, 0, 0], np.eye(4)])
    inf = np.inf
    bounds = np.array([[-inf] * 4 + [-inf, 1, 0, 0, 0, 0], [inf] * 4 + [0.2, 1, 0, 0, 0, 0]])
    sense, breaks = np.zeros(10, np.int32), np.array([5, 6, 10], np.int32)
    x, flag, _ = _native.quadprog(*entry, matrix, bounds, sense, breaks, 100, 0.0, 1e-8, 1e-8)
    assert flag in (1, 2)
    np.testing.assert_allclose(x, [0.2, 0.8, 0.0, 0.0], atol=1e-7)


def test_the_compiled_calls_name_bad_arrays():
    import daqp

    from hqp_hybrid.qp import _native
    from hqp_hybrid.qp.native import c_entry_points

    n = 2
    products, rhs = np.vstack([np.ones((1, n)), np.eye(n)]), np.ones(1)
    limits = np.vstack([-np.ones(n), np.ones(n)])
    with pytest.raises(ValueError, match="matrix"):
        _native.fill(products, rhs, limits, 0, 0, [1], np.zeros((2, n)), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="bounds"):
        _native.fill(products, rhs, limits, 0, 0, [1], np.zeros((3, n)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="products"):
        _native.fill(products, rhs, limits, 0, 0, [2], np.zeros((4, n)), np.zeros((2, 6)))
    with pytest.raises(TypeError, match="matrix"):
        _native.fill(
            products, rhs, limits, 0, 0, [1], np.zeros((3, n), np.float32), np.zeros((2, 5))
        )
    entry = c_entry_points(daqp)

    def call(sense, entry=entry):
        matrix, bounds, breaks = np.zeros((3, n)), np.zeros((2, 5)), np.array([3], np.int32)
        return _native.quadprog(*entry, matrix, bounds, sense, breaks, 10, 0.0, 1e-8, 1e-8)

    with pytest.raises(ValueError, match="sense"):
        call(np.zeros(4, np.int32))
    with pytest.raises(TypeError, match="sense"):
        call(np.zeros(5))
    with pytest.raises(ValueError, match="entry point"):
        call(np.zeros(5, np.int32), entry=(0, 0))


def test_another_daqp_version_goes_through_its_python_call(monkeypatch):
    import daqp

    import hqp_hybrid.qp.native as native_module

    monkeypatch.setattr(native_module.importlib.metadata, "version", lambda name: "0.12.0")
    assert native_module.c_entry_points(daqp) is None
    rng = np.random.default_rng(2)
    prob = binding_problem(rng)
    solver = HierarchicalSolver(8, [3, 8], settings=SolverSettings(equality_first=False))
    assert solver._native is not None and solver._native.entry_points is None
    reference = HierarchicalSolver(8, [3, 8], settings=SolverSettings(native=False)).solve(prob)
    calls = [0]
    solver._native._daqp = type("Counted", (), {"solve": staticmethod(counted(daqp.solve, calls))})
    res = solver.solve(prob)
    assert calls[0] >= 1  # DAQP's Python call ran
    assert res.ok and np.abs(res.x - reference.x).max() <= 1e-9


def test_a_daqp_failure_through_the_c_call_gives_no_point():
    """Infeasible hard rows (x₀ ≤ −1 and x₀ ≥ 1) through DAQP's C entry point: its exit flag is
    not an optimum's (1 or 2; here 3, a hierarchy stopped early) and no point comes back; the
    solver then reports the problem infeasible, as the cascade does."""
    import daqp

    from hqp_hybrid.qp import _native
    from hqp_hybrid.qp.native import c_entry_points

    entry = c_entry_points(daqp)
    inf = np.inf
    matrix = np.vstack([[1.0, 0.0], [1.0, 0.0], np.eye(2)])  # two hard rows, then x = 0
    bounds = np.array([[-inf, -inf, -inf, 1.0, 0.0, 0.0], [inf, inf, -1.0, inf, 0.0, 0.0]])
    sense, breaks = np.zeros(6, np.int32), np.array([4, 6], np.int32)
    x, flag, _ = _native.quadprog(*entry, matrix, bounds, sense, breaks, 100, 0.0, 1e-8, 1e-8)
    assert x is None and flag not in (1, 2)
    prob = Problem(
        levels=[Level("L0", np.eye(2), np.zeros(2))],
        C=np.array([[1.0, 0.0], [1.0, 0.0]]),
        l=np.array([-inf, 1.0]),
        u=np.array([-1.0, inf]),
    )
    native = HierarchicalSolver(2, [2], n_ineq=2).solve(prob)
    cascade = HierarchicalSolver(2, [2], n_ineq=2, settings=SolverSettings(native=False)).solve(
        prob
    )
    assert not native.ok and native.status == cascade.status == "infeasible"
