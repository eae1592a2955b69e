"""The certified working-set shortcut: it returns the cascade's answer or nothing.

The shortcut is tried only with DAQP's hierarchical mode off (``native=False``). References are
independent of the shortcut: the cascade itself (``warm_working_set=False``,
every level a backend QP) and, for the multipliers, the KKT conditions written out in numpy.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_command, binding_controller, binding_tick

import hqp_hybrid as hh
from hqp_hybrid.qp import HierarchicalSolver, Level, Problem, SolverSettings
from hqp_hybrid.qp.active_set import WorkingSet, certified_at, certified_solution, working_set
from hqp_hybrid.qp.guards import HardRows, Stack, _append_names, validate

N = 8
DIMS = (1, 3, N)  # a force-like row, a motion-like level, a full-rank posture-like level
P = 4


# ---------------------------------------------------------------- references for the side test
def at_limits(x: np.ndarray, hard: HardRows, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the rows of G0 at their lower and at their upper limit at x:
    |G0_i x − limit| ≤ tol · (1 + |G0_i x|), in numpy (the solver's test is compiled)."""
    v = np.dot(hard.G0, x)
    band = (np.abs(v) + 1.0) * tol
    return v <= hard.lo0 + band, v >= hard.hi0 - band


def names_within(v, hard: HardRows, tol: float, names) -> tuple[str, ...] | None:
    """The names of the sides at a limit at the row values v = G0 x, or None when a row at a
    limit lies beyond it, in plain floats (the solver's test is compiled)."""
    out: list[str] = []
    values = zip(v.tolist(), hard.lo0.tolist(), hard.hi0.tolist(), names, strict=True)
    for vi, lo, hi, name in values:
        band = tol * (1.0 + abs(vi))
        if vi <= lo + band or vi >= hi - band:
            if vi < lo or vi > hi:
                return None
            _append_names(out, name, vi <= lo + band, vi >= hi - band)
    return tuple(out)


def trajectory_problem(rng: np.random.Generator, t: int, base) -> Problem:
    """A smooth sequence of problems whose limits bind (targets drift with t)."""
    levels, C, u, lb, ub = base
    moved = [
        Level(f"L{k}", A, b + 0.03 * t * np.sin(np.arange(b.size) + 0.3 * t))
        for k, (A, b) in enumerate(levels)
    ]
    return Problem(levels=moved, C=C, l=np.full(P, -np.inf), u=u, lb=lb, ub=ub)


def base_problem(rng: np.random.Generator):
    levels = [(rng.normal(size=(r, N)), 3.0 * rng.normal(size=r)) for r in DIMS]
    C = rng.normal(size=(P, N))
    return levels, C, rng.uniform(0.5, 3.0, P), -rng.uniform(0.3, 2.0, N), rng.uniform(0.3, 2.0, N)


def hard_rows(checked) -> HardRows:
    G0 = np.vstack([checked.C, np.eye(N)])
    limits = np.vstack(
        [np.concatenate([checked.l, checked.lb]), np.concatenate([checked.u, checked.ub])]
    )
    return HardRows(G0, limits, np.linalg.norm(G0, axis=1))


def test_warm_solver_gives_the_cascade_answer_on_a_trajectory():
    rng = np.random.default_rng(21)
    warm = HierarchicalSolver(N, list(DIMS), n_ineq=P, settings=SolverSettings(native=False))
    cold = HierarchicalSolver(
        N, list(DIMS), n_ineq=P, settings=SolverSettings(warm_working_set=False, native=False)
    )
    shortcut = 0
    for trial in range(4):
        base = base_problem(rng)
        for t in range(30):
            prob = trajectory_problem(rng, t, base)
            w, c = warm.solve(prob), cold.solve(prob)
            assert (w.ok, w.status, w.levels_solved) == (c.ok, c.status, c.levels_solved)
            assert w.active == c.active
            scale = max(1.0, float(np.abs(c.x).max()))
            assert float(np.abs(w.x - c.x).max()) <= 1e-9 * scale, (trial, t)
            assert np.allclose(w.level_residuals, c.level_residuals, rtol=1e-9, atol=1e-12)
            shortcut += w.iterations == 0 and bool(c.active) and c.iterations > 0
    assert shortcut >= 20, f"the shortcut served only {shortcut} binding solves"


def kkt_multipliers_exist(levels, x, held_rows, signs) -> bool:
    """Level by level: g_k = A_kᵀ(A_k x − b_k) = −Σ_j<k A_jᵀ μ_j − Σ s_i c_i λ_i with λ ≥ 0,
    checked by a bounded least-squares solve in x-space (scipy's lsq_linear)."""
    from scipy.optimize import lsq_linear

    for k, (A, b) in enumerate(levels):
        g = A.T @ (A @ x - b)
        upper = [levels[j][0].T for j in range(k)]
        cols = np.hstack([*upper, (signs[:, None] * held_rows).T])
        n_free = sum(u.shape[1] for u in upper)
        lo = np.concatenate([np.full(n_free, -np.inf), np.zeros(held_rows.shape[0])])
        sol = lsq_linear(cols, -g, bounds=(lo, np.inf), method="bvls", tol=1e-14)
        if np.abs(cols @ sol.x + g).max() > 1e-7 * (1.0 + np.abs(g).max()):
            return False
    return True


def test_certified_point_is_the_cascade_optimum_and_wrong_sets_are_refused():
    rng = np.random.default_rng(4)
    cold = HierarchicalSolver(
        N, list(DIMS), n_ineq=P, settings=SolverSettings(equality_first=False, native=False)
    )
    checked_sets = refused = 0
    for _ in range(40):
        levels, C, u, lb, ub = base_problem(rng)
        prob = Problem(
            levels=[Level(f"L{k}", A, b) for k, (A, b) in enumerate(levels)],
            C=C,
            l=np.full(P, -np.inf),
            u=u,
            lb=lb,
            ub=ub,
        )
        ref = cold.solve(prob)
        if not (ref.ok and ref.status == "solved" and ref.active):
            continue
        checked = validate(prob, N, DIMS, 0, P)
        hard = hard_rows(checked)
        ws = working_set(*at_limits(ref.x, hard, 1e-9))
        found = certified_solution(checked, hard, ws, 1e-9)
        assert found is not None
        x, _ = found
        assert np.abs(x - ref.x).max() <= 1e-9 * max(1.0, np.abs(ref.x).max())
        signs = np.where(ws.upper, 1.0, -1.0)
        assert kkt_multipliers_exist(levels, x, hard.G0[ws.rows], signs)
        # the same from the point: the set it suggests is the rows at a limit there
        at = certified_at(checked, hard, ref.x, 1e-9, 1e-9)
        assert at is not None
        assert np.abs(at[0] - ref.x).max() <= 1e-9 * max(1.0, np.abs(ref.x).max())
        assert at[1].rows.tolist() == ws.rows.tolist()
        assert at[1].upper.tolist() == ws.upper.tolist()
        checked_sets += 1
        # a wrong working set: the optimum's minus one held row, or plus a free row
        for wrong in _wrong_sets(ws, hard.G0.shape[0]):
            out = certified_solution(checked, hard, wrong, 1e-9)
            if out is None:
                refused += 1
            else:  # accepted only if it certifies the same point (a weakly active row)
                assert np.abs(out[0] - ref.x).max() <= 1e-9 * max(1.0, np.abs(ref.x).max())
    assert checked_sets >= 10 and refused >= 10


def _wrong_sets(ws: WorkingSet, m: int):
    yield WorkingSet(ws.rows[1:], ws.upper[1:])
    free = [i for i in range(m) if i not in set(ws.rows.tolist())]
    yield WorkingSet(np.append(ws.rows, free[0]), np.append(ws.upper, True))


def test_active_set_rounds_recover_from_a_wrong_guess():
    """With more rounds, a guess one row off leads to the optimal set (add or release)."""
    rng = np.random.default_rng(9)
    cold = HierarchicalSolver(
        N, list(DIMS), n_ineq=P, settings=SolverSettings(equality_first=False, native=False)
    )
    recovered = 0
    for _ in range(40):
        levels, C, u, lb, ub = base_problem(rng)
        prob = Problem(
            levels=[Level(f"L{k}", A, b) for k, (A, b) in enumerate(levels)],
            C=C,
            l=np.full(P, -np.inf),
            u=u,
            lb=lb,
            ub=ub,
        )
        ref = cold.solve(prob)
        if not (ref.ok and ref.status == "solved" and len(ref.active) >= 2):
            continue
        checked = validate(prob, N, DIMS, 0, P)
        hard = hard_rows(checked)
        ws = working_set(*at_limits(ref.x, hard, 1e-9))
        for wrong in _wrong_sets(ws, hard.G0.shape[0]):
            out = certified_solution(checked, hard, wrong, 1e-9, rounds=4)
            if out is not None:
                assert np.abs(out[0] - ref.x).max() <= 1e-9 * max(1.0, np.abs(ref.x).max())
                recovered += 1
    assert recovered >= 10


def test_non_unique_optimum_is_left_to_the_cascade():
    """Two levels of 2 rows in 6 unknowns leave directions free: no certificate."""
    rng = np.random.default_rng(2)
    n = 6
    levels = [Level(f"L{k}", rng.normal(size=(2, n)), rng.normal(size=2)) for k in range(2)]
    prob = Problem(levels=levels, lb=np.full(n, -0.05), ub=np.full(n, 0.05))
    checked = validate(prob, n, (2, 2), 0, 0)
    G0 = np.eye(n)
    hard = HardRows(G0, np.vstack([checked.lb, checked.ub]), np.ones(n))
    res = HierarchicalSolver(n, [2, 2]).solve(prob)
    assert res.ok and res.active
    ws = working_set(*at_limits(res.x, hard, 1e-9))
    assert certified_solution(checked, hard, ws, 1e-9) is None


@pytest.mark.parametrize("law", ["K", "D"])
def test_controller_binding_ticks_match_the_cascade(robots, law):
    """Panda pressing while a large correction makes 0.3× torque limits bind, on a smooth
    sequence of states: the same τ, active sides, levels short and residuals."""
    robot = robots["panda"]
    warm, cold = (
        binding_controller(robot, law, hh.SolverSettings(warm_working_set=w, native=False))
        for w in (True, False)
    )
    shortcut = 0
    for t in range(60):
        tick = binding_tick(robot, t)
        a, b = warm.step(*tick), cold.step(*tick)
        assert_same_command(a, b)
        shortcut += a.status == "qp" and a.iterations == 0 and bool(a.active)
    assert shortcut >= 40, f"the shortcut served only {shortcut} of 60 binding ticks"


def test_a_held_row_outside_the_free_directions_certifies_nothing():
    """The motion scale s at its bound, held, while a level above fixes s: s's row has no
    component in the directions the lowest level is free to use, only rounding (≈1e-17).
    With one free direction, a multiplier of ≈1e16 on that rounding would cancel any gradient;
    a point held at another bound where it is not optimal must not be certified."""
    n = 5  # x0..x3, s = x4
    for seed in range(40):
        rng = np.random.default_rng(seed)
        a_s = rng.uniform(1.0, 50.0)
        scale = np.zeros((1, n))
        scale[0, 4] = a_s
        levels = [
            Level("upper", rng.normal(size=(3, n)), rng.normal(size=3)),
            Level("scale", scale, np.array([a_s])),  # s = 1, its upper bound
            Level("posture", np.hstack([np.eye(4), np.zeros((4, 1))]), rng.normal(size=4) * 3),
        ]
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        lb[4], ub[4] = 0.0, 1.0
        cascade = SolverSettings(native=False, equality_first=False)
        free = HierarchicalSolver(n, [3, 1, 4], settings=cascade).solve(
            Problem(levels=levels, lb=lb, ub=ub)
        )
        lb[0] = free.x[0] - 0.5  # a bound the optimum does not touch
        prob = Problem(levels=levels, lb=lb, ub=ub)
        ref = HierarchicalSolver(n, [3, 1, 4], settings=cascade).solve(prob)
        assert ref.ok and "x[0]" not in ref.active
        checked = validate(prob, n, (3, 1, 4), 0, 0)
        hard = HardRows(np.eye(n), np.vstack([lb, ub]), np.ones(n))
        held = WorkingSet(np.array([0, 4]), np.array([False, True]))  # x0 at lb, s at ub
        out = certified_solution(checked, hard, held, 1e-9)
        assert out is None or np.abs(out[0] - ref.x).max() <= 1e-9 * max(1.0, np.abs(ref.x).max())


def test_compiled_nnls_matches_scipy():
    """The certificate's non-negative least squares (compiled, Lawson–Hanson) against scipy's
    on random problems: tall, wide (more multipliers than free directions, where the residual
    is often 0 with large multipliers), with repeated and zero columns, and sign-mixed targets."""
    from scipy.optimize import nnls

    from hqp_hybrid.qp import _certificate

    rng = np.random.default_rng(5)
    for trial in range(600):
        d, w = int(rng.integers(1, 9)), int(rng.integers(1, 12))
        B = rng.normal(size=(d, w)) * rng.uniform(0.01, 100.0)
        if trial % 3 == 0 and w > 1:
            B[:, 1] = B[:, 0]  # a repeated column
        if trial % 5 == 0:
            B[:, -1] = 0.0  # a column zeroed (a held row that cannot trade)
        c = rng.normal(size=d) * 10.0 ** rng.uniform(-6, 3)
        ours = _certificate.nnls_residual(B, c)
        ref = nnls(B, c)[1]
        scale = 1e-9 * (1.0 + np.linalg.norm(c))
        assert abs(ours - ref) <= scale, (trial, ours, ref)
    # a strided view is copied to a contiguous array on the way in, not misread
    B = rng.normal(size=(6, 8))
    c = rng.normal(size=3)
    view = B[::2, 1::2]
    assert _certificate.nnls_residual(view, c) == _certificate.nnls_residual(view.copy(), c)
    assert abs(_certificate.nnls_residual(view, c) - nnls(view, c)[1]) <= 1e-12


def test_a_level_the_working_set_decides_is_left_as_it_is():
    """A level whose rows the held rows already decide (3 aᵀx = 3t with aᵀx ≤ c held, a a
    random unit vector: A Z is rounding, not zero): the certificate holds the level where the
    working set leaves it and certifies the projection of the last level's target onto
    aᵀx = c, written out here; on each of 100 random directions. (It used to take that
    rounding's rank and step along it, off the held row (to aᵀx = 0.31 on the first
    direction), and give up: such ticks went to the cascade.)"""
    from hqp_hybrid.qp import _certificate

    rng = np.random.default_rng(0)
    n, c, t = 6, 0.1, 0.5
    for _ in range(100):
        a = rng.normal(size=n)
        a /= np.linalg.norm(a)
        x_d = rng.normal(size=n)
        x_d += a * (1.0 - a @ x_d)  # aᵀx_d = 1 > c: the last level wants the row past c
        A, b = [3.0 * a[None, :], np.eye(n)], [np.array([3.0 * t]), x_d]
        out = _certificate.certify(
            np.zeros((0, n)), np.zeros(0), A, b, a[None, :], np.array([-np.inf]),
            np.array([c]), np.array([0]), np.array([True]), 1e-9, 1,
        )  # fmt: skip
        assert out is not None
        np.testing.assert_allclose(out[0], x_d - a * (a @ x_d - c), rtol=0, atol=1e-12)


def test_compiled_certificate_refuses_non_finite_data():
    """The solver's guard keeps non-finite data away from the certificate; should some reach
    it anyway, it certifies nothing (None), it does not crash or return a NaN point; a NaN
    point to read a working set from suggests none."""
    from hqp_hybrid.qp import _certificate

    rng = np.random.default_rng(3)
    A = [rng.normal(size=(3, N)), rng.normal(size=(N, N))]
    b = [rng.normal(size=3), rng.normal(size=N)]
    G0 = np.vstack([rng.normal(size=(P, N)), np.eye(N)])
    lo, hi = -np.ones(P + N), np.ones(P + N)
    E, e = np.zeros((0, N)), np.zeros(0)
    rows, upper = np.array([0, 5]), np.array([True, False])
    for where in ("A", "b", "G0", "hi"):
        bad = {"A": [a.copy() for a in A], "b": [v.copy() for v in b], "G0": G0.copy(), "hi": hi}
        if where == "A":
            bad["A"][1][2, 3] = np.nan
        elif where == "b":
            bad["b"][0][1] = np.inf
        elif where == "G0":
            bad["G0"][5, 0] = np.nan
        else:
            bad["hi"] = hi.copy()
            bad["hi"][0] = np.nan
        out = _certificate.certify(
            E, e, bad["A"], bad["b"], bad["G0"], lo, bad["hi"], rows, upper, 1e-9, 3
        )
        assert out is None, where
        x0 = np.full(N, np.nan)  # no row is at a limit at a NaN point: the empty set is tried
        out = _certificate.certify_at(x0, 1e-7, E, e, A, b, G0, lo, hi, 1e-9, 1)
        assert out is None or np.isfinite(out[0]).all()


@pytest.mark.parametrize("native", [None, False])
def test_active_names_follow_each_ticks_sides_and_names(native):
    """The rows reported at a limit, tick after tick, as the sides that bind change (a variable
    clipped at its lower bound, then at its upper one, then free) and as the name objects change:
    a box-clipped least-squares level x = b in lb ≤ x ≤ ub, whose optimum is clip(b) and whose
    active sides are read off b alone (and the next working-set guess must be the new one)."""
    rng = np.random.default_rng(5)
    n = 4
    lb, ub = -np.ones(n), np.ones(n)
    names = [
        [(f"{tag}lo{i}", f"{tag}hi{i}") for i in range(n)] for tag in ("a", "b")
    ]  # two sets of names, alternated: the same sides must be reported under each tick's own
    solver = HierarchicalSolver(n, [n], settings=SolverSettings(native=native))
    for t in range(120):
        side = rng.integers(-1, 2, size=n)  # −1: below lb, 0: inside, +1: above ub
        b = 1.5 * side.astype(float)
        bound_names = names[(t // 3) % 2]
        res = solver.solve(
            Problem([Level("L", np.eye(n), b)], lb=lb, ub=ub, bound_names=bound_names)
        )
        assert res.ok and res.status == "solved"
        np.testing.assert_allclose(res.x, np.clip(b, lb, ub), atol=1e-9)
        expected = tuple(
            bound_names[i][0] if s < 0 else bound_names[i][1] for i, s in enumerate(side) if s
        )
        assert res.active == expected


def test_compiled_sides_match_the_guards_tests():
    """``_certificate.sides`` against the side tests written out here on the same row values:
    the masks of :func:`at_limits` (bits 1 and 2) and, for the rows at a limit, whether one
    lies beyond it, where :func:`names_within` gives up (bit 4); on
    values placed exactly on the tolerance band's edges and one ulp either side of them, on
    infinite limits and on NaN values."""
    from hqp_hybrid.qp import _certificate

    rng = np.random.default_rng(11)
    tol = 1e-9
    m = 64
    for trial in range(200):
        lo = -rng.uniform(0.0, 3.0, m)
        hi = lo + rng.uniform(0.0, 3.0, m)  # (some rows with l = u, nearly)
        hi[rng.random(m) < 0.1] = lo[rng.random(m) < 0.1].mean()  # (some rows l > u)
        lo[rng.random(m) < 0.1] = -np.inf
        hi[rng.random(m) < 0.1] = np.inf
        v = rng.uniform(-4.0, 4.0, m)
        pick = rng.integers(0, 6, m)
        for i in range(m):  # on the edges lo + tol (1 + |v|) and hi − tol (1 + |v|), or a limit
            target = (lo[i], hi[i])[pick[i] % 2]
            if not np.isfinite(target) or pick[i] >= 4:
                continue
            if pick[i] < 2:
                v[i] = target
            else:  # the band's edge at v ≈ target, then one ulp either side
                edge = target + (1 if pick[i] % 2 == 0 else -1) * tol * (1.0 + abs(target))
                v[i] = np.nextafter(edge, rng.choice([-np.inf, np.inf])) if trial % 2 else edge
        if trial % 5 == 0:
            v[rng.integers(0, m, 3)] = np.nan
        flags = np.frombuffer(_certificate.sides(v, lo, hi, tol), dtype=np.uint8)
        band = (np.abs(v) + 1.0) * tol
        with np.errstate(invalid="ignore"):
            at_lo, at_hi = v <= lo + band, v >= hi - band
            beyond = (at_lo | at_hi) & ((v < lo) | (v > hi))
        np.testing.assert_array_equal(flags & 1 > 0, at_lo)
        np.testing.assert_array_equal(flags & 2 > 0, at_hi)
        np.testing.assert_array_equal(flags & 4 > 0, beyond)
        finite = np.isfinite(v)
        if finite.all():  # the reference functions above (G0 = I: the row values are x)
            hard = HardRows(np.eye(m), np.vstack([lo, hi]), np.ones(m))
            g_lo, g_hi = at_limits(v, hard, tol)
            np.testing.assert_array_equal(flags & 1 > 0, g_lo)
            np.testing.assert_array_equal(flags & 2 > 0, g_hi)
            names = [(f"lo{i}", f"hi{i}") for i in range(m)]
            assert (names_within(v, hard, tol, names) is None) == bool((flags & 4).any())


@pytest.mark.parametrize("n_eq", [0, 1])
def test_certificate_on_the_stack_is_the_certificate_on_the_levels(n_eq):
    """``certified_at_stack`` and ``certified_stack`` (the solver's stack and the levels' spans)
    return what ``certified_at`` and ``certified_solution`` return given the levels as arrays,
    bit for bit, with every level or one
    left out (a band that opened), a level without rows among them, limits that bind; and it
    refuses spans outside the stack."""
    from hqp_hybrid.qp import _certificate
    from hqp_hybrid.qp.active_set import certified_at_stack, certified_stack

    rng = np.random.default_rng(21 + n_eq)
    rows = (1, 0, 3, N)
    stack = Stack(N, rows, n_eq, P)
    compared = certified = 0
    for _ in range(60):
        levels = [
            Level(f"L{k}", rng.normal(size=(r, N)), 3.0 * rng.normal(size=r))
            for k, r in enumerate(rows)
        ]
        E = rng.normal(size=(n_eq, N)) if n_eq else None
        e = rng.normal(size=n_eq) if n_eq else None
        problem = Problem(
            levels=levels,
            E=E,
            e=e,
            C=rng.normal(size=(P, N)),
            l=np.full(P, -np.inf),
            u=rng.uniform(0.5, 3.0, P),
            lb=-rng.uniform(0.3, 2.0, N),
            ub=rng.uniform(0.3, 2.0, N),
        )
        checked = validate(problem, N, rows, n_eq, P, stack)
        assert checked.bad is None
        res = HierarchicalSolver(N, rows, n_eq, P, settings=SolverSettings(native=False)).solve(
            problem
        )
        x0 = res.x + 1e-9 * rng.normal(size=N)  # a point near the optimum: its working set
        for left_out in (None, 0, 2, 3):
            keep = [k for k in range(len(rows)) if k != left_out]
            sub = checked._replace(
                A=tuple(checked.A[k] for k in keep), b=tuple(checked.b[k] for k in keep)
            )
            spans = [i for k in keep if rows[k] for i in (stack.starts[k], rows[k])]
            ws = working_set(*at_limits(res.x, stack.hard, 1e-9))
            for ours, ref in (
                (
                    certified_at_stack(stack, x0, 1e-7, 1e-9, spans, 2),
                    certified_at(sub, stack.hard, x0, 1e-7, 1e-9, 2),
                ),
                (
                    certified_stack(stack, ws, 1e-9, spans, 2) if ws else None,
                    certified_solution(sub, stack.hard, ws, 1e-9, 2) if ws else None,
                ),
            ):
                assert (ours is None) == (ref is None)
                compared += 1
                if ref is not None:
                    certified += 1
                    assert np.array_equal(ours[0], ref[0])
                    assert np.array_equal(ours[1].rows, ref[1].rows)
                    assert np.array_equal(ours[1].upper, ref[1].upper)
    assert certified > compared // 4  # (most are certified: the comparison is not vacuous)
    with pytest.raises(ValueError):  # a level beyond the stack's rows
        _certificate.certify_at_stack(
            x0, 1e-7, stack.products, stack.rhs, stack.limits, n_eq, [n_eq, 99], 1e-9, 1
        )
    if n_eq:
        with pytest.raises(ValueError):  # a level over E's rows
            _certificate.certify_at_stack(
                x0, 1e-7, stack.products, stack.rhs, stack.limits, n_eq, [0, 1], 1e-9, 1
            )


@pytest.mark.parametrize("n_eq", [0, 1])
def test_level_values_are_the_residuals_and_the_sides_at_x(n_eq):
    """``_certificate.level_values`` on a solver's stack: each level's ‖A_k x − b_k‖ against
    numpy's norm of the level's own arrays (0 for a level without rows), and the hard rows'
    bytes against ``sides`` of G0 x (tested above against the side tests written out here),
    with rows placed on their limits."""
    from hqp_hybrid.qp import _certificate

    rng = np.random.default_rng(12)
    rows = (1, 0, 3, N)
    for _ in range(50):
        levels = [Level(f"L{k}", rng.normal(size=(r, N)), rng.normal(size=r)) for k, r in
                  enumerate(rows)]  # fmt: skip
        x = rng.normal(size=N)
        C = rng.normal(size=(P, N))
        v = C @ x
        l, u = v - rng.uniform(0, 1, P), v + rng.uniform(0, 1, P)  # noqa: E741
        l[0], u[1] = v[0], v[1]  # two rows on a limit
        prob = Problem(
            levels=levels,
            E=rng.normal(size=(n_eq, N)) if n_eq else None,
            e=rng.normal(size=n_eq) if n_eq else None,
            C=C, l=l, u=u, lb=x - 1.0, ub=np.where(rng.random(N) < 0.3, x, x + 1.0),
        )  # fmt: skip
        stack = Stack(N, rows, n_eq, P)
        assert validate(prob, N, rows, n_eq, P, stack).bad is None
        residuals, code = _certificate.level_values(
            stack.products, stack.rhs, stack.limits, x, n_eq, rows, 1e-9
        )
        want = [float(np.linalg.norm(lv.A @ x - lv.b)) for lv in levels]
        np.testing.assert_allclose(residuals, want, rtol=1e-13, atol=1e-15)
        assert residuals[1] == 0.0
        # (G0 x by Eigen, not numpy: the same within an ulp, which may flip "beyond" (bit 4) of
        # a row placed exactly on its limit, never "at" within the 1e-9 band)
        flags = np.frombuffer(code, dtype=np.uint8)
        want_flags = np.frombuffer(
            _certificate.sides(stack.G0 @ x, stack.limits[0], stack.limits[1], 1e-9), np.uint8
        )
        np.testing.assert_array_equal(flags & 3, want_flags & 3)
        np.testing.assert_array_equal((flags & 4)[2:], (want_flags & 4)[2:])
        assert flags[0] & 1 and flags[1] & 2  # the two rows placed on their limits


def test_the_equality_first_step_is_the_null_space_recursion():
    """The strict equality-first step on a solver's stack (the compiled null-space method)
    against the null-space recursion written out in numpy (lstsq and SVD), with a hard
    equality and a level without rows; and it declines (None) where the augmented system is
    singular: levels above the last that cannot all be met (dependent rows), or a last level
    that leaves x undetermined."""
    from hqp_hybrid.qp.unconstrained import _augmented_solution

    def recursion(E, e, levels):
        x, Z = np.linalg.lstsq(E, e, rcond=None)[0], np.eye(N)
        _, S, Vt = np.linalg.svd(E)
        Z = Vt[int(np.sum(S > 1e-10 * S[0])) :].T
        for A, b in levels:
            AZ = A @ Z
            x = x + Z @ np.linalg.lstsq(AZ, b - A @ x, rcond=None)[0]
            _, S, Vt = np.linalg.svd(AZ)
            Z = Z @ Vt[int(np.sum(S > 1e-10 * S[0])) :].T
        return x

    rng = np.random.default_rng(13)
    rows = (1, 0, 3, N)
    for _ in range(40):
        levels = [(rng.normal(size=(r, N)), rng.normal(size=r)) for r in rows]
        E, e = rng.normal(size=(1, N)), rng.normal(size=1)
        prob = Problem(levels=[Level(f"L{k}", A, b) for k, (A, b) in enumerate(levels)], E=E, e=e)
        stack = Stack(N, rows, 1, 0)
        assert validate(prob, N, rows, 1, 0, stack).bad is None
        x = _augmented_solution(stack)
        want = recursion(E, e, [lv for lv in levels if lv[0].shape[0]])
        np.testing.assert_allclose(x, want, rtol=1e-9, atol=1e-9)
    # dependent rows above the last level: E repeated in level 0
    full = Level("L1", rng.normal(size=(N, N)), e.repeat(N))
    dependent = Problem(levels=[Level("L0", E, e), full], E=E, e=e)
    stack = Stack(N, (1, N), 1, 0)
    assert validate(dependent, N, (1, N), 1, 0, stack).bad is None
    assert _augmented_solution(stack) is None
    # the last level leaves x undetermined (rank 2 of N)
    thin = rng.normal(size=(2, N))
    loose = Problem(
        levels=[Level("L0", rng.normal(size=(1, N)), e), Level("L1", thin, e.repeat(2))]
    )
    stack = Stack(N, (1, 2), 0, 0)
    assert validate(loose, N, (1, 2), 0, 0, stack).bad is None
    assert _augmented_solution(stack) is None


def test_the_equality_first_step_past_its_fixed_capacity():
    """With 20 variables (past the 16 of the step's allocation-free matrices) the step is the
    same null-space method: against the recursion written out in numpy (lstsq and SVD)."""
    from hqp_hybrid.qp.unconstrained import _augmented_solution

    n, rows = 20, (1, 6, 1, 20)
    rng = np.random.default_rng(16)
    for _ in range(10):
        levels = [[rng.normal(size=(r, n)), rng.normal(size=r)] for r in rows]
        levels[2][0] = np.eye(n)[[n - 1]]  # a row on one variable
        E, e = rng.normal(size=(2, n)), rng.normal(size=2)
        prob = Problem(levels=[Level(f"L{k}", A, b) for k, (A, b) in enumerate(levels)], E=E, e=e)
        stack = Stack(n, rows, 2, 0)
        assert validate(prob, n, rows, 2, 0, stack).bad is None
        x = _augmented_solution(stack)
        held = np.vstack([E] + [A for A, _ in levels[:3]])
        target = np.concatenate([e] + [b for _, b in levels[:3]])
        x0 = np.linalg.lstsq(held, target, rcond=None)[0]
        Z = np.linalg.svd(held)[2][held.shape[0] :].T
        A, b = levels[3]
        want = x0 + Z @ np.linalg.lstsq(A @ Z, b - A @ x0, rcond=None)[0]
        np.testing.assert_allclose(x, want, rtol=1e-9, atol=1e-9)


def test_rows_on_one_variable_fix_it_exactly_in_the_equality_first_step():
    """Rows above the last level with one nonzero entry (such as the motion scale's "s = 1")
    fix their variable to its target exactly, to the last bit, and the other variables are the
    null-space recursion's (numpy, the fixed variables substituted); two such rows on one
    variable, or a row of zeros, make the system singular: None (the SVD recursion runs)."""
    from hqp_hybrid.qp.unconstrained import _augmented_solution

    rng = np.random.default_rng(15)
    rows = (1, 3, 1, N - 2)
    for trial in range(30):
        c = rng.uniform(0.5, 80.0)
        singleton = np.zeros((1, N))
        singleton[0, N - 1] = rng.uniform(0.5, 2.0)  # a_ij s = t: s = t / a_ij
        dense = rng.normal(size=(3, N))
        last = rng.normal(size=(N - 2, N))
        E, e = rng.normal(size=(1, N)), rng.normal(size=1)
        E[0, N - 1] = 0.0
        force = np.zeros((1, N))
        force[0, 0] = 1.0
        b = [rng.normal(size=1), rng.normal(size=3), np.array([c]), rng.normal(size=N - 2)]
        A = [force, dense, singleton, last]
        prob = Problem(levels=[Level(f"L{k}", A[k], b[k]) for k in range(4)], E=E, e=e)
        stack = Stack(N, rows, 1, 0)
        assert validate(prob, N, rows, 1, 0, stack).bad is None
        x = _augmented_solution(stack)
        assert x[N - 1] == c / singleton[0, N - 1] and x[0] == b[0][0], trial
        # the rest: x_F = argmin ‖A_F x_F − (b − A_fix x_fix)‖ subject to the coupled rows
        fix = [0, N - 1]
        F = [j for j in range(N) if j not in fix]
        H = np.vstack([E, dense])
        h = np.concatenate([e, b[1]]) - H[:, fix] @ x[fix]
        x0 = np.linalg.lstsq(H[:, F], h, rcond=None)[0]
        Z = np.linalg.svd(H[:, F])[2][H.shape[0] :].T
        t = b[3] - last[:, fix] @ x[fix] - last[:, F] @ x0
        want = x0 + Z @ np.linalg.lstsq(last[:, F] @ Z, t, rcond=None)[0]
        np.testing.assert_allclose(x[F], want, rtol=1e-9, atol=1e-9)
    # two rows fixing one variable (consistent or not), and a row of zeros: singular
    twice = Problem(levels=[Level(f"L{k}", A[k], b[k]) for k in range(4)], E=singleton, e=e)
    stack = Stack(N, rows, 1, 0)
    assert validate(twice, N, rows, 1, 0, stack).bad is None
    assert _augmented_solution(stack) is None
    zero = Problem(levels=[Level(f"L{k}", A[k], b[k]) for k in range(4)], E=0 * E, e=0 * e)
    stack = Stack(N, rows, 1, 0)
    assert validate(zero, N, rows, 1, 0, stack).bad is None
    assert _augmented_solution(stack) is None


def test_the_merged_equality_first_call_is_its_two_steps():
    """``_certificate.equality_first`` gives bit for bit the augmented solution and the level
    values at it of the two separate calls, with inequalities some of which bind at that x,
    and None where the augmented system is singular (dependent rows): the solver then takes
    the SVD recursion (next test)."""
    from hqp_hybrid.qp import _certificate
    from hqp_hybrid.qp.unconstrained import _augmented_solution

    rng = np.random.default_rng(14)
    rows = (1, 0, 3, N)
    for trial in range(40):
        levels = [Level(f"L{k}", rng.normal(size=(r, N)), rng.normal(size=r)) for k, r in
                  enumerate(rows)]  # fmt: skip
        C = rng.normal(size=(P, N))
        l, u = -np.ones(P), np.ones(P) * rng.uniform(0.2, 3.0)  # noqa: E741
        prob = Problem(levels=levels, E=rng.normal(size=(1, N)), e=rng.normal(size=1), C=C,
                       l=l, u=u)  # fmt: skip
        stack = Stack(N, rows, 1, P)
        assert validate(prob, N, rows, 1, P, stack).bad is None
        last = stack.live[-1]
        found = _certificate.equality_first(
            stack.products, stack.rhs, stack.limits, 1, rows, stack.starts[last], rows[last],
            1e-9,
        )  # fmt: skip
        x = _augmented_solution(stack)
        residuals, code = _certificate.level_values(
            stack.products, stack.rhs, stack.limits, x, 1, rows, 1e-9
        )
        assert found[0].tolist() == x.tolist(), trial
        assert found[1] == residuals and found[2] == code, trial
    # dependent rows (E repeated as level 0): the merged call declines
    E, e = rng.normal(size=(1, N)), rng.normal(size=1)
    below = Level("L1", rng.normal(size=(N, N)), rng.normal(size=N))
    dependent = Problem(levels=[Level("L0", E, e), below], E=E, e=e)
    stack = Stack(N, (1, N), 1, 0)
    assert validate(dependent, N, (1, N), 1, 0, stack).bad is None
    none = _certificate.equality_first(
        stack.products, stack.rhs, stack.limits, 1, (1, N), stack.starts[1], N, 1e-9
    )
    assert none is None and _augmented_solution(stack) is None


@pytest.mark.parametrize("seed", range(5))
def test_a_level_decided_above_does_not_move_the_equality_first_x(seed):
    """Where the augmented system is singular, the SVD recursion runs: a level that the levels
    above already decide (E repeated as level 0: its rows have no influence left, A Z ≈ 1e-16)
    leaves x and the basis as they are, and the level below reaches its optimum in null(E),
    against the recursion written out in numpy; the solver answers the same point. (A rank
    taken relative to the rounding noise of A Z once moved x by O(1) there and took a direction
    from the level below: residual 2.37 against the optimum's 0.063 at seed 14.)"""
    from hqp_hybrid.qp.unconstrained import equality_solution

    rng = np.random.default_rng(100 + seed)
    E, e = rng.normal(size=(1, N)), rng.normal(size=1)
    A1, b1 = rng.normal(size=(N, N)), rng.normal(size=N)
    Z = np.linalg.svd(E)[2][1:].T
    x0 = np.linalg.lstsq(E, e, rcond=None)[0]
    want = x0 + Z @ np.linalg.lstsq(A1 @ Z, b1 - A1 @ x0, rcond=None)[0]
    x = equality_solution(E, e, (E, A1), (e, b1), (1.0, 1.0), True)
    np.testing.assert_allclose(x, want, rtol=1e-9, atol=1e-9)
    dependent = Problem(levels=[Level("L0", E, e), Level("L1", A1, b1)], E=E, e=e)
    result = HierarchicalSolver(N, (1, N), n_eq=1, n_ineq=0).solve(dependent)
    assert result.ok and result.status == "solved"
    np.testing.assert_allclose(result.x, want, rtol=1e-9, atol=1e-9)
