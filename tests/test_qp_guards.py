"""Guards (docs/design.md#faults-and-the-safe-command): bad numbers give ``bad_data`` without a
backend call and without an exception or a print; infeasible data is reported, never a non-finite
x; shapes that do not match the construction raise ``ValueError`` naming the argument."""

from __future__ import annotations

import re

import numpy as np
import pytest

from hqp_hybrid.errors import SolverNotFound
from hqp_hybrid.qp import HierarchicalSolver, Level, Problem, SolverSettings
from hqp_hybrid.qp.backends import QPBackend

BACKENDS = ("daqp", "proxqp", "qpsolvers:quadprog")
N, P, K = 5, 2, 1


def base_problem(**changes) -> Problem:
    rng = np.random.default_rng(0)
    fields = dict(
        levels=[
            Level("a", rng.normal(size=(2, N)), rng.normal(size=2)),
            Level("b", rng.normal(size=(3, N)), rng.normal(size=3)),
        ],
        E=rng.normal(size=(K, N)),
        e=rng.normal(size=K),
        C=rng.normal(size=(P, N)),
        l=np.array([-np.inf, -5.0]),
        u=np.array([5.0, np.inf]),
        lb=np.full(N, -10.0),
        ub=np.full(N, 10.0),
    )
    fields.update(changes)
    return Problem(**fields)


def solver(backend="daqp", **kw) -> HierarchicalSolver:
    return HierarchicalSolver(N, [2, 3], n_eq=K, n_ineq=P, backend=backend, **kw)


class _Spy(QPBackend):
    """Counts backend calls; any call is a failure of the 'no backend call' guard."""

    calls = 0

    def solve(self, *args, **kwargs):  # pragma: no cover - must not be reached
        _Spy.calls += 1
        raise AssertionError("backend called on bad data")


def _with_spy(s: HierarchicalSolver) -> HierarchicalSolver:
    s._backends = [_Spy(N, N + P, 10, 1e-9) for _ in s._backends]
    return s


def test_base_problem_is_solvable():
    for backend in BACKENDS:
        res = solver(backend).solve(base_problem())
        assert res.ok and res.status == "solved", backend


def _poison(field: str, value: float) -> Problem:
    prob = base_problem()
    if field.startswith("levels"):
        k, part = int(field[6]), field[8:]
        lev = prob.levels[k]
        arr = getattr(lev, part).copy()
        arr.flat[0] = value
        levels = list(prob.levels)
        levels[k] = Level(lev.name, **{"A": lev.A, "b": lev.b, part: arr})
        return base_problem(levels=levels)
    arr = getattr(prob, field).copy()
    arr.flat[-1] = value
    return base_problem(**{field: arr})


FINITE_FIELDS = ["levels0.A", "levels0.b", "levels1.A", "levels1.b", "E", "e", "C"]
BOUND_FIELDS = ["l", "u", "lb", "ub"]


@pytest.mark.parametrize("field", FINITE_FIELDS + BOUND_FIELDS)
def test_nan_anywhere_is_bad_data_without_backend_call(field, capfd):
    res = _with_spy(solver()).solve(_poison(field, np.nan))
    assert (res.ok, res.status, res.x) == (False, "bad_data", None)
    assert res.levels_solved == 0 and res.active == ()
    assert all(np.isnan(r) for r in res.level_residuals)
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("field", FINITE_FIELDS)
@pytest.mark.parametrize("value", [np.inf, -np.inf])
def test_inf_in_matrices_and_targets_is_bad_data(field, value):
    res = _with_spy(solver()).solve(_poison(field, value))
    assert res.status == "bad_data" and not res.ok


def test_infinite_limits_are_allowed():
    prob = base_problem(
        l=np.full(P, -np.inf), u=np.full(P, np.inf), lb=np.full(N, -np.inf), ub=np.full(N, np.inf)
    )
    res = solver().solve(prob)
    assert res.ok and res.status == "solved"


@pytest.mark.parametrize("pair", [("l", "u"), ("lb", "ub")])
def test_lower_above_upper_is_bad_data(pair):
    """ProxQP 0.8 reports such a QP 'solved': the guard must catch it first."""
    lo_name, hi_name = pair
    prob = base_problem()
    lo = getattr(prob, lo_name).copy()
    hi = getattr(prob, hi_name).copy()
    lo[1], hi[1] = 1.0, 0.0
    for backend in BACKENDS:
        res = solver(backend).solve(base_problem(**{lo_name: lo, hi_name: hi}))
        assert res.status == "bad_data" and res.x is None, backend


@pytest.mark.parametrize(
    "field,value", [("l", np.inf), ("u", -np.inf), ("lb", np.inf), ("ub", -np.inf)]
)
def test_a_limit_that_can_never_hold_is_bad_data(field, value):
    prob = base_problem()
    arr = getattr(prob, field).copy()
    arr[0] = value
    if field in ("l", "lb"):  # keep l ≤ u so that only the infinite limit is wrong
        other = "u" if field == "l" else "ub"
        hi = getattr(prob, other).copy()
        hi[0] = np.inf
        prob = base_problem(**{field: arr, other: hi})
    else:
        other = "l" if field == "u" else "lb"
        lo = getattr(prob, other).copy()
        lo[0] = -np.inf
        prob = base_problem(**{field: arr, other: lo})
    assert solver().solve(prob).status == "bad_data"


@pytest.mark.parametrize("weight", [np.nan, np.inf, -1.0])
def test_bad_weight_is_bad_data(weight):
    prob = base_problem()
    levels = [Level("a", prob.levels[0].A, prob.levels[0].b, weight), prob.levels[1]]
    res = solver(priorities="weighted").solve(base_problem(levels=levels))
    assert res.status == "bad_data"


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_hard_constraints_are_reported(backend, capfd):
    # x0 + x1 ≥ 5 with |x| ≤ 1: no point
    C = np.zeros((P, N))
    C[0, :2] = 1.0
    prob = base_problem(
        E=np.zeros((K, N)),
        e=np.zeros(K),
        C=C,
        l=np.array([5.0, -np.inf]),
        u=np.array([np.inf, np.inf]),
        lb=-np.ones(N),
        ub=np.ones(N),
    )
    res = solver(backend, settings=SolverSettings(max_iter=200)).solve(prob)
    assert not res.ok and res.x is None
    assert res.status in ("infeasible", "max_iter", "failed")
    assert capfd.readouterr() == ("", "")


@pytest.mark.parametrize("backend", BACKENDS)
def test_inconsistent_equalities_are_infeasible(backend):
    E = np.zeros((K, N))
    res = solver(backend).solve(base_problem(E=E, e=np.ones(K)))
    assert (res.ok, res.status) == (False, "infeasible")


@pytest.mark.parametrize("backend", ("daqp", "proxqp"))
def test_iteration_cap_is_respected_and_reported(backend):
    n = 10
    A = np.eye(n)
    b = 10.0 * (-1.0) ** np.arange(n)  # every bound binds: many active-set changes
    prob = Problem(levels=[Level("t", A, b)], lb=-np.ones(n), ub=np.ones(n))
    capped = HierarchicalSolver(n, [n], backend=backend, settings=SolverSettings(max_iter=2)).solve(
        prob
    )
    # at most: the level QP and the feasibility projection that follows, each capped
    assert capped.iterations <= 2 * 2
    if capped.status == "solved":
        # only ProxQP: its capped iterate was certified optimal by the KKT polish
        assert backend == "proxqp"
        assert np.allclose(capped.x, np.sign(b), atol=1e-9)
    else:
        assert capped.status == "max_iter" and capped.levels_solved == 0
        if capped.ok:  # degraded but feasible: the projection onto the box
            assert np.all(np.abs(capped.x) <= 1.0 + 1e-9)
    full = HierarchicalSolver(n, [n], backend=backend).solve(prob)
    assert full.ok and full.iterations > 2
    assert np.allclose(full.x, np.sign(b), atol=1e-8)
    if backend == "daqp":
        assert capped.status == "max_iter"


def test_wrong_shapes_raise_value_error_naming_the_argument():
    s = solver()
    prob = base_problem()
    with pytest.raises(ValueError, match=r"levels\[1\]\.A \('b'\)"):
        s.solve(base_problem(levels=[prob.levels[0], Level("b", np.ones((2, N)), np.ones(2))]))
    with pytest.raises(ValueError, match=r"levels\[0\]\.b"):
        s.solve(base_problem(levels=[Level("a", prob.levels[0].A, np.ones(3)), prob.levels[1]]))
    with pytest.raises(ValueError, match=r"problem\.levels has 1 levels"):
        s.solve(base_problem(levels=[prob.levels[0]]))
    with pytest.raises(ValueError, match=r"^C has shape"):
        s.solve(base_problem(C=np.ones((P + 1, N))))
    with pytest.raises(ValueError, match=r"^E is None"):
        s.solve(base_problem(E=None))
    with pytest.raises(ValueError, match=r"^lb has shape"):
        s.solve(base_problem(lb=np.ones(N + 1)))
    with pytest.raises(ValueError, match="bound_names has 2 names"):
        s.solve(base_problem(bound_names=["a", "b"]))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"n_var": 0}, "n_var"),
        ({"level_rows": [2, -1]}, "level_rows"),
        ({"n_eq": -1}, "n_eq"),
        ({"priorities": "lexi"}, "priorities='lexi'.*strict, weighted"),
        ({"backend": "gurobi"}, "backend='gurobi'.*daqp"),
    ],
)
def test_constructor_validates_its_arguments(kwargs, match):
    args = {"n_var": N, "level_rows": [2, 3]} | kwargs
    with pytest.raises(ValueError, match=match):
        HierarchicalSolver(**args)


def test_missing_qpsolvers_backend_names_what_to_install():
    with pytest.raises(SolverNotFound, match=r"pip install"):
        HierarchicalSolver(N, [2], backend="qpsolvers:not_a_solver")


@pytest.mark.parametrize("backend", BACKENDS)
def test_solution_is_always_finite_and_feasible_when_ok(backend):
    rng = np.random.default_rng(9)
    s = solver(backend)
    for _ in range(30):
        prob = base_problem(
            levels=[
                Level("a", 1e3 * rng.normal(size=(2, N)), 1e4 * rng.normal(size=2)),
                Level("b", rng.normal(size=(3, N)), rng.normal(size=3)),
            ],
            lb=-rng.uniform(0, 2, N),
            ub=rng.uniform(0, 2, N),
        )
        res = s.solve(prob)
        if res.ok:
            x = res.x
            assert np.isfinite(x).all()
            assert np.all(x >= prob.lb - 1e-6) and np.all(x <= prob.ub + 1e-6)
            assert np.max(np.abs(prob.E @ x - prob.e)) <= 1e-6
        else:
            assert res.x is None


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"max_iter": 0}, "max_iter must be >= 1"),
        ({"eps": np.nan}, "eps must be finite"),
        ({"active_tol": -1.0}, "active_tol must be finite"),
    ],
)
def test_settings_validate_their_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SolverSettings(**kwargs)


# ------------------------------------------------------ the compiled common case of the guard


def _filled(problem, n_eq=K, n_ineq=P):
    from hqp_hybrid.qp.guards import Stack, _validate_into

    stack = Stack(N, [2, 3], n_eq, n_ineq)
    return stack, _validate_into(problem, stack)


def test_the_common_case_copies_the_problem_into_the_stack():
    """A problem that needs no conversion lands in the stack as it is: the stacked rows
    [E; A_1; A_2; C; I], the targets [e; b_1; b_2] and the limits [l, lb; u, ub] equal the
    problem's own arrays (a strided A too); absent limits are ∓inf, absent E, e, C allowed with
    no such rows; the weights come back as floats."""
    prob = base_problem()
    stack, checked = _filled(prob)
    assert checked is not None and checked.bad is None
    A = [lv.A for lv in prob.levels]
    np.testing.assert_array_equal(stack.products, np.vstack([prob.E, *A, prob.C, np.eye(N)]))
    np.testing.assert_array_equal(
        stack.rhs, np.concatenate([prob.e, *(lv.b for lv in prob.levels)])
    )
    np.testing.assert_array_equal(stack.limits, [[*prob.l, *prob.lb], [*prob.u, *prob.ub]])
    assert checked.weights == (1.0, 1.0)
    for got, want in zip((checked.C, checked.l, checked.u, checked.lb, checked.ub),
                         (prob.C, prob.l, prob.u, prob.lb, prob.ub), strict=True):  # fmt: skip
        np.testing.assert_array_equal(got, want)
    wide = np.random.default_rng(1).normal(size=(3, 2 * N))
    strided = base_problem(
        levels=[prob.levels[0], Level("b", wide[:, ::2], prob.levels[1].b, weight=np.float64(2))],
        l=None, u=None, lb=None, ub=None,
    )  # fmt: skip
    stack, checked = _filled(strided)
    assert checked is not None and checked.weights == (1.0, 2.0)
    np.testing.assert_array_equal(stack.products[3:6], wide[:, ::2])
    assert np.all(stack.limits[0] == -np.inf) and np.all(stack.limits[1] == np.inf)
    bare = Problem(levels=prob.levels)
    stack, checked = _filled(bare, n_eq=0, n_ineq=0)
    assert checked is not None and checked.E.shape == (0, N) and checked.C.shape == (0, N)


@pytest.mark.parametrize(
    "changes",
    [
        {"C": np.zeros((P, N), dtype=np.float32)},  # to convert
        {"C": np.zeros((P, N)).astype(">f8")},  # another byte order
        {"C": np.zeros((P, N)).view(type("Subclass", (np.ndarray,), {}))},
        {"C": [[0.0] * N] * P},  # a list
        {"lb": np.full(N + 1, -1.0)},  # a shape to report
        {"e": None},  # E without e
        {"C": np.full((P, N), np.nan)},
        {"E": np.full((K, N), np.inf)},
        {"lb": np.full(N, np.nan)},
        {"l": np.array([1.0, 1.0]), "u": np.array([0.0, 2.0])},  # l > u
        {"lb": np.full(N, np.inf), "ub": np.full(N, np.inf)},  # a bound that can never hold
        {"ub": np.full(N, -np.inf), "lb": np.full(N, -np.inf)},
        {"ineq_names": ["only one"]},
        {"bound_names": ["x"] * (N + 1)},
    ],
)
def test_anything_else_is_left_to_the_full_path(changes):
    """Each of these needs a conversion, a message or a refusal: the compiled case declines
    (None), and the full path gives the same verdict it gives without a stack."""
    from hqp_hybrid.qp.guards import Stack, validate

    prob = base_problem(**changes)
    assert _filled(prob)[1] is None
    try:
        alone = validate(prob, N, [2, 3], K, P)
    except ValueError as exc:
        with pytest.raises(ValueError, match=re.escape(str(exc))):
            validate(prob, N, [2, 3], K, P, Stack(N, [2, 3], K, P))
        return
    staged = validate(prob, N, [2, 3], K, P, Stack(N, [2, 3], K, P))
    assert staged.bad == alone.bad


@pytest.mark.parametrize("weight", [-1.0, np.inf, np.nan, "heavy", None])
def test_a_weight_that_is_not_a_finite_number_is_left_to_the_full_path(weight):
    lv = base_problem().levels
    prob = base_problem(levels=[lv[0], Level("b", lv[1].A, lv[1].b, weight=weight)])
    assert _filled(prob)[1] is None
