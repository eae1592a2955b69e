"""A level's backoff band (the motion scale's): its optimum against an independent LP and QP,
its effect on continuity, the working-set shortcut agreeing with the cascade, bad use."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
from scipy.optimize import linprog

from hqp_hybrid.qp import HierarchicalSolver, Level, Problem

BACKOFF = 0.2


def banded_reference(A1, b1, A3, b3, C, l, u, lb, ub, backoff):  # noqa: E741
    """The band's semantics computed from scratch: s* = max x_s by an LP (HiGHS) over the hard
    set and the exact first level, w = min(backoff · (s* − lb_s), 1 − s*), then the last level
    as one QP (quadprog) with x_s ≥ s* − w. Returns (x, s*), or None without a short level."""
    n = A1.shape[1]
    cost = np.zeros(n)
    cost[-1] = -1.0
    lp = linprog(
        cost,
        A_ub=np.vstack([C, -C]),
        b_ub=np.concatenate([u, -l]),
        A_eq=A1,
        b_eq=b1,
        bounds=list(zip(lb, ub, strict=True)),
        method="highs",
    )
    if lp.status != 0:
        return None
    s_star = float(lp.x[-1])
    if s_star > 1.0 - 1e-6:
        return None
    w = min(backoff * (s_star - lb[-1]), 1.0 - s_star)
    lo = lb.copy()
    lo[-1] = s_star - w
    x = qpsolvers.solve_qp(
        A3.T @ A3,
        -A3.T @ b3,
        G=np.vstack([C, -C]),
        h=np.concatenate([u, -l]),
        A=A1,
        b=b1,
        lb=lo,
        ub=ub,
        solver="quadprog",
    )
    return x, s_star


def random_case(rng: np.random.Generator, n: int = 5, p: int = 8):
    """A motion-like first level that holds exactly (b1 = A1 x_f for a feasible x_f), the scale
    x_s = 1, a full-rank last level, and hard rows that keep x_s below 1."""
    A1 = rng.normal(size=(2, n))
    C = rng.normal(size=(p, n))
    x_f = rng.normal(scale=0.3, size=n)
    x_f[-1] = 0.3
    v = C @ x_f
    lo, hi = v - rng.uniform(0.05, 0.5, p), v + rng.uniform(0.05, 0.5, p)
    lb, ub = np.full(n, -10.0), np.full(n, 10.0)
    lb[-1], ub[-1] = 0.0, 1.0
    A3 = rng.normal(size=(n, n)) + 3.0 * np.eye(n)
    b3 = rng.normal(size=n)
    return A1, A1 @ x_f, A3, b3, C, lo, hi, lb, ub


def problem(A1, b1, A3, b3, C, l, u, lb, ub, backoff):  # noqa: E741
    n = A1.shape[1]
    scale = np.zeros((1, n))
    scale[0, -1] = 1.0
    levels = [
        Level("motion", A1, b1),
        Level("scale", scale, np.array([1.0]), backoff=backoff),
        Level("posture", A3, b3),
    ]
    return Problem(levels=levels, C=C, l=l, u=u, lb=lb, ub=ub)


def test_band_optimum_matches_an_independent_lp_and_qp():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(80):
        case = random_case(rng)
        ref = banded_reference(*case, BACKOFF)
        if ref is None:
            continue
        x_ref, s_star = ref
        solver = HierarchicalSolver(5, [2, 1, 5], n_ineq=8)
        res = solver.solve(problem(*case, BACKOFF))
        assert res.ok, res.status
        scale = 1.0 + np.abs(x_ref).max()
        assert np.abs(res.x - x_ref).max() <= 1e-6 * scale
        # the band was used: the scale moved off its maximum, by at most the band's width
        w = min(BACKOFF * s_star, 1.0 - s_star)
        assert s_star - w - 1e-7 <= res.x[-1] <= s_star + 1e-7
        checked += 1
    assert checked >= 20, f"only {checked} random cases had a short scale level"


def test_without_backoff_the_scale_is_held_at_its_maximum():
    rng = np.random.default_rng(11)
    for _ in range(40):
        case = random_case(rng)
        ref = banded_reference(*case, BACKOFF)
        if ref is None:
            continue
        res = HierarchicalSolver(5, [2, 1, 5], n_ineq=8).solve(problem(*case, 0.0))
        assert res.x[-1] == pytest.approx(ref[1], abs=1e-7)


def sweep(backoff: float) -> np.ndarray:
    """x(t) over t ∈ [0.9, 1.1] of: motion q1 + q2 = 2 s, scale s = 1, posture min q1² + q2²,
    with |q1|, |q2| ≤ 1 and q1 + t q2 ≤ 1. Maximising s alone puts x at the vertex (1 − t, 1)
    for t < 1 and (1, 0) for t > 1: a jump at t = 1."""
    A1 = np.array([[1.0, 1.0, -2.0]])
    A3 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    scale = np.array([[0.0, 0.0, 1.0]])
    lb, ub = np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0])
    solver = HierarchicalSolver(3, [1, 1, 2], n_ineq=1)
    xs = []
    for t in np.linspace(0.9, 1.1, 201):
        prob = Problem(
            levels=[
                Level("motion", A1, np.zeros(1)),
                Level("scale", scale, np.ones(1), backoff=backoff),
                Level("posture", A3, np.zeros(2)),
            ],
            C=np.array([[1.0, t, 0.0]]),
            l=np.array([-np.inf]),
            u=np.array([1.0]),
            lb=lb,
            ub=ub,
        )
        res = solver.solve(prob)
        assert res.ok
        xs.append(res.x)
    return np.array(xs)


def test_band_makes_the_solution_continuous_where_the_scales_vertex_jumps():
    plain, banded = sweep(0.0), sweep(BACKOFF)
    step_plain = np.abs(np.diff(plain, axis=0)).max()
    step_banded = np.abs(np.diff(banded, axis=0)).max()
    assert step_plain > 0.4  # the vertex jump of the plain cascade (an edge case to fail on)
    assert step_banded < 0.01  # Δt = 0.001: Lipschitz, no jump
    # the band only slows: s stays within w of the LP's maximum (2 − t)/2 for t ≤ 1, 1/2 after
    t = np.linspace(0.9, 1.1, 201)
    s_star = np.where(t <= 1.0, (2.0 - t) / 2.0, 0.5)
    w = np.minimum(BACKOFF * s_star, 1.0 - s_star)
    assert np.all(banded[:, 2] >= s_star - w - 1e-7)
    assert np.all(banded[:, 2] <= s_star + 1e-7)


def test_a_met_level_keeps_its_value_exactly():
    """s* = 1 reachable: no band, the same point as without a backoff."""
    A1 = np.array([[1.0, 1.0, -2.0]])
    scale = np.array([[0.0, 0.0, 1.0]])
    A3 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    out = []
    for backoff in (0.0, BACKOFF):
        prob = Problem(
            levels=[
                Level("motion", A1, np.zeros(1)),
                Level("scale", scale, np.ones(1), backoff=backoff),
                Level("posture", A3, np.zeros(2)),
            ],
            lb=np.array([-5.0, -5.0, 0.0]),
            ub=np.array([5.0, 5.0, 1.0]),
        )
        out.append(HierarchicalSolver(3, [1, 1, 2]).solve(prob).x)
    np.testing.assert_allclose(out[1], out[0], atol=1e-12)
    assert out[1][2] == pytest.approx(1.0, abs=1e-12)


def test_a_backoff_on_a_level_that_is_not_one_variable_is_refused():
    A1 = np.array([[1.0, 1.0, -2.0]])
    prob = Problem(
        levels=[
            Level("motion", A1, np.zeros(1)),
            Level("scale", np.array([[0.0, 1.0, 1.0]]), np.ones(1), backoff=BACKOFF),
            Level("posture", np.eye(3), np.zeros(3)),
        ],
        lb=np.array([-1.0, -1.0, 0.0]),
        ub=np.array([1.0, 1.0, 1.0]),
    )
    with pytest.raises(ValueError, match="backoff"):
        HierarchicalSolver(3, [1, 1, 3]).solve(prob)


@pytest.mark.parametrize("backoff", [-0.1, 1.5, float("nan")])
def test_a_backoff_outside_zero_one_is_refused(backoff):
    scale = np.array([[0.0, 0.0, 1.0]])
    prob = Problem(
        levels=[
            Level("motion", np.array([[1.0, 1.0, -2.0]]), np.zeros(1)),
            Level("scale", scale, np.ones(1), backoff=backoff),
            Level("posture", np.eye(3), np.zeros(3)),
        ],
        lb=np.array([-1.0, -1.0, 0.0]),
        ub=np.array([1.0, 1.0, 1.0]),
    )
    with pytest.raises(ValueError, match="backoff must lie in"):
        HierarchicalSolver(3, [1, 1, 3]).solve(prob)


def test_the_band_checked_once_is_the_band_checked_each_time():
    """The solver checks the band level once while the levels are the same objects and the
    band level's matrix is read-only: the answers of a sequence of ticks with the same levels
    (new targets, limits and a coefficient of 2 on the scale) equal a fresh solver's on each;
    a matrix that stays writable is checked every tick (a change to it is seen); a lower
    bound of the scale that turns infinite is refused on that very tick."""
    rng = np.random.default_rng(5)
    n = 5
    scale = np.zeros((1, n))
    scale[0, -1] = 2.0
    scale.flags.writeable = False
    A1, A3 = rng.normal(size=(2, n)), rng.normal(size=(n, n)) + 3.0 * np.eye(n)
    b1, b3, b_s = np.zeros(2), np.zeros(n), np.array([2.0])
    C, l, u = rng.normal(size=(8, n)), np.zeros(8), np.zeros(8)  # noqa: E741
    lb, ub = np.full(n, -10.0), np.full(n, 10.0)
    lb[-1], ub[-1] = 0.0, 1.0
    levels = [Level("motion", A1, b1), Level("scale", scale, b_s, backoff=BACKOFF),
              Level("posture", A3, b3)]  # fmt: skip
    prob = Problem(levels=levels, C=C, l=l, u=u, lb=lb, ub=ub)
    solver = HierarchicalSolver(n, [2, 1, n], n_ineq=8)
    shorts = 0
    for _ in range(30):  # new numbers in the same arrays, as the controller's formulation does
        case = random_case(rng)
        b1[:], b3[:], b_s[0] = case[1], case[3], rng.uniform(1.5, 2.0)
        A1[:], A3[:], C[:], l[:], u[:] = case[0], case[2], case[4], case[5], case[6]
        res = solver.solve(prob)
        ref = HierarchicalSolver(n, [2, 1, n], n_ineq=8).solve(prob)
        assert res.ok and ref.ok
        np.testing.assert_allclose(res.x, ref.x, rtol=1e-9, atol=1e-9)
        shorts += res.x[-1] < b_s[0] / 2.0 - 1e-6
    assert shorts >= 10, f"the scale was short on {shorts} ticks only"
    assert solver._band_of is not None and solver._band_of[1][0] == 1  # (the band, kept)
    # a writable band matrix: checked on every tick, so a change to it is refused at once
    writable = scale.copy()
    prob_w = Problem(levels=[levels[0], Level("scale", writable, b_s, backoff=BACKOFF),
                             levels[2]], C=C, l=l, u=u, lb=lb, ub=ub)  # fmt: skip
    assert solver.solve(prob_w).ok
    writable[0, 0] = 1.0  # two variables: no longer a band level
    with pytest.raises(ValueError, match="backoff"):
        solver.solve(prob_w)
    lb[-1] = -np.inf
    with pytest.raises(ValueError, match="finite lower bound"):
        solver.solve(prob)


def test_a_band_level_given_as_lists_is_solved_and_checked_every_tick():
    """A band level whose matrix is a list (converted by the guard's full path) is solved like
    the array, tick after tick, and not kept as checked (its caller may change it)."""
    band = Level("s", [[0.0, 0.0, 1.0]], [1.0], backoff=0.5)
    levels = [Level("m", [[1.0, 1.0, -2.0]], [0.0]), band, Level("p", np.eye(3), np.zeros(3))]
    bounds = dict(lb=np.array([-1.0, -1.0, 0.0]), ub=np.array([1.0, 1.0, 0.5]))
    as_arrays = [Level(lv.name, np.asarray(lv.A, float), np.asarray(lv.b, float), lv.weight,
                       lv.backoff) for lv in levels]  # fmt: skip
    want = HierarchicalSolver(3, [1, 1, 3]).solve(Problem(levels=as_arrays, **bounds))
    solver = HierarchicalSolver(3, [1, 1, 3])
    for _ in range(3):
        res = solver.solve(Problem(levels=levels, **bounds))
        assert res.ok and np.allclose(res.x, want.x, atol=1e-9)
        assert solver._band_of is None


def counted(fn, name: str, calls: list[str]):
    """``fn``, appending ``name`` to ``calls`` on each call."""

    def wrapper(*args):
        calls.append(name)
        return fn(*args)

    return wrapper


def counting_solver(n: int, level_rows: list[int], n_ineq: int):
    """A strict solver with DAQP's hierarchical mode (the default), and the list its calls of
    DAQP append to: ``"solve"`` for the hierarchy, ``"rest"`` for the rest of a band."""
    solver = HierarchicalSolver(n, level_rows, n_ineq=n_ineq)
    native = solver._native
    assert native is not None  # (DAQP's hierarchical mode: the default)
    calls: list[str] = []
    native.solve_rest = counted(native.solve_rest, "rest", calls)
    native.solve = counted(native.solve, "solve", calls)
    return solver, calls


def test_a_band_opened_through_daqp_is_guessed_warm_on_the_next_tick():
    """After a tick whose band opened at DAQP's point, the next tick of the same problem is
    answered from the last working sets (the banded level's optimum's, as DAQP found it, and
    the final one's), without calling DAQP, at the independent LP and QP's optimum; on each
    case where the first tick went through DAQP with its band open."""
    rng = np.random.default_rng(11)
    warm = 0
    for _ in range(80):
        case = random_case(rng)
        ref = banded_reference(*case, BACKOFF)
        if ref is None:
            continue
        solver, calls = counting_solver(5, [2, 1, 5], 8)
        first = solver.solve(problem(*case, BACKOFF))
        if not (first.ok and calls[:1] == ["solve"] and isinstance(solver._band_set, bytes)):
            continue  # (not a tick whose band opened at DAQP's point)
        calls.clear()
        second = solver.solve(problem(*case, BACKOFF))
        assert second.ok and calls == [], calls
        scale = 1.0 + np.abs(ref[0]).max()
        assert np.abs(second.x - ref[0]).max() <= 1e-6 * scale
        np.testing.assert_allclose(second.x, first.x, rtol=0, atol=1e-6 * scale)
        warm += 1
    assert warm >= 10, f"only {warm} cases opened their band through DAQP"


def edge_case(rng: np.random.Generator):
    """A motion x0 = s capped by a hard row x0 ≤ c (so s* = c) and a last level that pulls every
    variable toward 0 but x1: the rest's optimum holds s at its band's edge s* − w alone."""
    c = rng.uniform(0.2, 0.8)
    A1, b1 = rng.uniform(0.5, 2.0) * np.array([[1.0, 0.0, -1.0]]), np.zeros(1)
    A3, b3 = np.diag(rng.uniform(0.5, 2.0, 3)), np.array([0.0, rng.normal(), 0.0])
    C, l, u = np.array([[1.0, 0.0, 0.0]]), np.array([-10.0]), np.array([c])  # noqa: E741
    lb, ub = np.array([-10.0, -10.0, 0.0]), np.array([10.0, 10.0, 1.0])
    return A1, b1, A3, b3, C, l, u, lb, ub


def test_a_band_opened_through_daqp_tries_its_edge_before_daqp_again():
    """When the band opens at DAQP's point, the rest is first certified with the banded
    variable held at its raised bound alone: where that is the rest's optimum (every case of
    :func:`edge_case`), DAQP is not called a second time; where it is not (random cases with
    other rows at a limit), DAQP's second call answers. Both at the independent LP and QP's
    optimum."""
    rng = np.random.default_rng(11)
    outcomes: dict[str, list[list[str]]] = {"edge": [], "random": []}
    for i in range(120):
        kind = "edge" if i % 2 else "random"
        case = edge_case(rng) if kind == "edge" else random_case(rng)
        ref = banded_reference(*case, BACKOFF)
        if ref is None:
            continue
        n, p = case[0].shape[1], case[4].shape[0]
        solver, calls = counting_solver(n, [1 if kind == "edge" else 2, 1, n], p)
        res = solver.solve(problem(*case, BACKOFF))
        if not (res.ok and calls[:1] == ["solve"] and isinstance(solver._band_set, bytes)):
            continue  # (not a tick whose band opened at DAQP's point)
        scale = 1.0 + np.abs(ref[0]).max()
        assert np.abs(res.x - ref[0]).max() <= 1e-6 * scale, (kind, calls)
        outcomes[kind].append(calls)
    edge, other = outcomes["edge"], outcomes["random"]
    assert len(edge) >= 30 and all(c == ["solve"] for c in edge), edge
    assert any(c == ["solve", "rest"] for c in other), "no band needed DAQP's second call"
