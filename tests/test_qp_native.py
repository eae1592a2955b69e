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
        x, iterations = fn(*args)
        count[0] += x is not None
        return x, iterations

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
