"""A formulation's arrays are a solver's stack: the controller's solvers take each tick's problem
where the build wrote it (its numbers checked in place, nothing copied). Checked against the
same problems copied into a solver of their own, and against the full guard's verdicts."""

from __future__ import annotations

import numpy as np
import pytest

import hqp_hybrid as hh
from hqp_hybrid.bounds import BoundsBuilder
from hqp_hybrid.formulation import FORMULATIONS
from hqp_hybrid.limits import TorqueLimit
from hqp_hybrid.qp import HierarchicalSolver, Level, Problem
from hqp_hybrid.qp.guards import Stack, validate
from tests.test_formulation import tick_inputs


@pytest.fixture(scope="module")
def panda(robots):
    return robots["panda"]


def solvers(formulation, contact):
    """A solver built on the formulation's stack of one mode, and one with a stack of its own."""
    dims = formulation.dims(contact)
    shape = dict(
        n_var=dims.n_var, level_rows=list(dims.level_rows.values()), n_eq=dims.n_eq,
        n_ineq=dims.n_ineq,
    )  # fmt: skip
    return (
        HierarchicalSolver(**shape, stack=formulation.stack(contact)),
        HierarchicalSolver(**shape),
    )


@pytest.mark.parametrize("law", ["D", "K"])
def test_a_problem_solved_where_it_was_built_is_the_copied_one(panda, law):
    """Limits that bind (0.2× the URDF's) and limits that do not, both modes, in sequence: the
    solver on the formulation's stack gives bit for bit the x, status, active rows and
    residuals of a solver that copies the same problem in; and the problem's numbers are the
    same after the solve as before it, a band that opened included (QP-D raises its scale's
    lower bound while the band is open)."""
    formulation = FORMULATIONS[law](panda.nv, 6, hh.Strict(), qdd_limits=False)
    pairs = {contact: solvers(formulation, contact) for contact in (False, True)}
    rng = np.random.default_rng(4)
    banded = 0
    for scale in (0.2, 1.0):
        builder = BoundsBuilder(panda, (TorqueLimit(scale * panda.effort_limit),), 1e-3)
        for trial in range(30):
            contact = bool(trial % 3)
            state, ref, bounds = tick_inputs(panda, rng, contact, builder)
            problem = formulation.build(state, ref, bounds)
            qp = problem.qp
            before = [a.copy() for a in (qp.E, qp.e, qp.C, qp.l, qp.u, qp.lb, qp.ub)]
            before += [lv.A.copy() for lv in qp.levels] + [lv.b.copy() for lv in qp.levels]
            shared, own = pairs[contact]
            got, want = shared.solve(qp), own.solve(qp)
            assert got.status == want.status and got.ok == want.ok, trial
            assert got.x.tolist() == want.x.tolist(), (scale, trial)
            assert got.active == want.active and got.level_residuals == want.level_residuals
            after = [a for a in (qp.E, qp.e, qp.C, qp.l, qp.u, qp.lb, qp.ub)]
            after += [lv.A for lv in qp.levels] + [lv.b for lv in qp.levels]
            for a, b in zip(after, before, strict=True):
                np.testing.assert_array_equal(a, b)
            if law == "D" and problem.scale_of(got.x) < 1.0 - 1e-9:
                # an open band leaves s strictly inside (s*, s* − w]: not at its lower bound
                banded += got.x[-1] > qp.lb[-1] + 1e-9
    if law == "D":
        assert banded > 0  # (some band opened: its bound was raised and put back)


@pytest.mark.parametrize(
    "spoil",
    [
        lambda a: a.A["motion"].__setitem__((0, 0), np.nan),
        lambda a: a.b["posture"].__setitem__(3, np.inf),
        lambda a: a.E.__setitem__((0, 1), np.nan),
        lambda a: a.C.__setitem__((2, 2), -np.inf),
        lambda a: a.u.__setitem__(1, a.l[1] - 1.0),  # l > u
        lambda a: a.lb.__setitem__(0, np.inf),  # a bound that can never hold
        lambda a: a.ub.__setitem__(0, np.nan),
    ],
)
def test_bad_numbers_where_the_build_wrote_them_are_bad_data(panda, spoil):
    """A bad number in an owned problem's arrays is caught where it is: ``bad_data``, no
    backend called, where the full guard (no stack) finds the same problem bad."""
    formulation = FORMULATIONS["D"](panda.nv, 6, hh.Strict(), qdd_limits=False)
    builder = BoundsBuilder(panda, (TorqueLimit(panda.effort_limit),), 1e-3)
    state, ref, bounds = tick_inputs(panda, np.random.default_rng(5), True, builder)
    problem = formulation.build(state, ref, bounds)
    shared, _ = solvers(formulation, True)
    assert shared.solve(problem.qp).status == "solved"
    spoil(formulation._modes[True])
    result = shared.solve(problem.qp)
    dims = formulation.dims(True)
    alone = validate(problem.qp, dims.n_var, list(dims.level_rows.values()), dims.n_eq, dims.n_ineq)
    assert alone.bad is not None
    assert result.status == "bad_data" and not result.ok and result.iterations == 0


def test_a_shared_stack_solves_only_the_problem_it_owns(panda):
    """Another problem would be copied over the formulation's arrays: refused, naming it."""
    formulation = FORMULATIONS["D"](panda.nv, 6, hh.Strict(), qdd_limits=False)
    builder = BoundsBuilder(panda, (TorqueLimit(panda.effort_limit),), 1e-3)
    state, ref, bounds = tick_inputs(panda, np.random.default_rng(6), False, builder)
    qp = formulation.build(state, ref, bounds).qp
    shared, _ = solvers(formulation, False)
    copy = Problem(
        levels=[Level(lv.name, lv.A.copy(), lv.b.copy()) for lv in qp.levels],
        E=qp.E, e=qp.e, C=qp.C, l=qp.l, u=qp.u, lb=qp.lb, ub=qp.ub,
    )  # fmt: skip
    with pytest.raises(ValueError, match="problem"):
        shared.solve(copy)
    assert shared.solve(qp).ok  # (its own is still solved)


def test_a_stack_owns_only_a_problem_made_of_its_views():
    """``Stack.own`` names what is not the stack's: a copied array, a list of levels, a bad
    weight, names of the wrong length; and a solver refuses a stack of other dimensions."""
    stack = Stack(3, (2, 1), 1, 2)

    def problem(**changes):
        fields = dict(
            levels=(Level("a", stack.A[0], stack.b[0]), Level("b", stack.A[1], stack.b[1])),
            E=stack.E, e=stack.e, C=stack.C, l=stack.l, u=stack.u, lb=stack.lb, ub=stack.ub,
        )  # fmt: skip
        fields.update(changes)
        return Problem(**fields)

    stack.own(problem())
    for changes, match in (
        ({"C": stack.C.copy()}, "problem.C"),
        ({"ub": stack.ub.copy()}, "problem.ub"),
        ({"levels": [Level("a", stack.A[0], stack.b[0]), Level("b", stack.A[1], stack.b[1])]},
         "tuple"),
        ({"levels": (Level("a", stack.A[0].copy(), stack.b[0]),
                     Level("b", stack.A[1], stack.b[1]))}, "levels\\[0\\]"),
        ({"levels": (Level("a", stack.A[0], stack.b[0]),
                     Level("b", stack.A[1], stack.b[1], weight=-1.0))}, "levels\\[1\\].weight"),
        ({"bound_names": ["x"]}, "bound_names"),
    ):  # fmt: skip
        with pytest.raises(ValueError, match=match):
            stack.own(problem(**changes))
    with pytest.raises(hh.InvalidArgument, match="stack"):
        HierarchicalSolver(3, (2, 2), 1, 2, stack=stack)
