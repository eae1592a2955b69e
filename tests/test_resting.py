"""A tool that must rest on the surface: letting go (target force at or below the release level)
with an arm that cannot hold its own weight within its torque limits.

The QP's usual order (force above motion) answers such a tick with f = 0 and the motion level
missed: a point that lets the tool leave the surface, only for the arm to fall back onto it
(contact chatter on every lift of a capped arm). The controller re-solves it with the motion level
above the force level: the least normal force with which the arm holds its motion. These tests
check that answer against an independent linear program (scipy's HiGHS): minimise f over the
points that meet the motion level at some motion scale, within every hard row.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

import hqp_hybrid as hh

#: A cap at which the Panda cannot hold itself at its home pose (its elbow needs about
#: 21.6 N·m at rest there; 0.18 × 87 N·m is 15.7 N·m).
CAP = 0.18


def _setup(
    robots,
    cap: float,
    force: float,
    priorities: str = "strict",
    height: float = 0.0,
    contact: hh.ContactOptions | None = None,
):
    """The Panda at home with its tool centre ``height`` (m) above a table."""
    robot = robots["panda"]
    q, v = robot.q_home.copy(), np.zeros(robot.nv)
    pose = robot.tool_pose(q)
    table = hh.Plane(point=pose.translation - (0.0, 0.0, height), normal=(0.0, 0.0, 1.0))
    ctrl = hh.HybridController(
        robot,
        table,
        hh.Gains(kp=3950, kd=126, kf=1, dn=60, kr=3950, kw=126, kq=10, dq=4, ct=1),
        law="D",
        task="pose",
        priorities=priorities,
        torque_limits=cap * robot.effort_limit,
        contact=contact,
    )
    target = hh.Target(position=pose.translation, rotation=pose.rotation, force=force)
    wrench = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])  # resting on the table: contact mode
    return robot, ctrl, q, v, wrench, target


def _least_force(qp) -> float:
    """min f over {x : E x = e, A_motion x = b_motion, l ≤ C x ≤ u, lb ≤ x ≤ ub}: the least
    normal force (f is the variable before the last, the motion scale) that meets the motion."""
    motion = next(level for level in qp.levels if level.name == "motion")
    n_var = motion.A.shape[1]
    cost = np.zeros(n_var)
    cost[n_var - 2] = 1.0
    out = linprog(
        cost,
        A_ub=np.vstack((qp.C, -qp.C)),
        b_ub=np.concatenate((qp.u, -qp.l)),
        A_eq=np.vstack((qp.E, motion.A)),
        b_eq=np.concatenate((qp.e, motion.b)),
        bounds=list(zip(qp.lb, np.where(np.isinf(qp.ub), None, qp.ub), strict=True)),
        method="highs",
    )
    assert out.status == 0, out.message
    return float(out.fun)


def test_letting_go_with_an_arm_that_cannot_hold_itself_rests_on_the_surface(robots) -> None:
    robot, ctrl, q, v, wrench, target = _setup(robots, CAP, force=0.0)
    cmd = ctrl.step(q, v, wrench, target)
    assert cmd.mode == "contact" and cmd.status == "qp"
    assert cmd.fault == "motion_level"  # reported on the tick it starts
    assert "force" in cmd.degraded
    problem = ctrl._qp_path.last_problem.qp
    f_least = _least_force(problem)
    assert f_least > 0.5  # the arm does need the table here: the case is not trivial
    assert cmd.f_cmd == pytest.approx(f_least, rel=1e-6, abs=1e-6)
    # the torque lies within the limits and meets the motion level (at some scale)
    tol = 1e-6 * robot.effort_limit
    assert np.all(cmd.tau <= CAP * robot.effort_limit + tol)
    assert np.all(cmd.tau >= -CAP * robot.effort_limit - tol)
    assert cmd.residuals["motion"] <= 1e-6 * (1.0 + np.linalg.norm(problem.levels[1].b))


def test_pressing_keeps_the_force_above_the_motion(robots) -> None:
    """With a force to hold (10 N, above the release level) the force level stays first: the QP
    keeps f = f* and reports the motion it cannot carry, as before."""
    _, ctrl, q, v, wrench, target = _setup(robots, CAP, force=10.0)
    cmd = ctrl.step(q, v, wrench, target)
    assert cmd.fault != "motion_level"
    assert cmd.f_cmd == pytest.approx(cmd.f_star, abs=1e-9)


def test_an_arm_that_holds_itself_lets_go(robots) -> None:
    """Within the URDF's limits the arm holds itself: letting go is the QP's (here the closed
    form's) f = 0, no fault."""
    _, ctrl, q, v, wrench, target = _setup(robots, 1.0, force=0.0)
    cmd = ctrl.step(q, v, wrench, target)
    assert cmd.fault is None
    assert cmd.f_cmd == pytest.approx(max(cmd.f_star, 0.0), abs=1e-9)


def test_weighted_priorities_have_no_level_order_to_change(robots) -> None:
    _, ctrl, q, v, wrench, target = _setup(robots, CAP, force=0.0, priorities="weighted")
    cmd = ctrl.step(q, v, wrench, target)
    assert cmd.fault != "motion_level"


@pytest.mark.parametrize(
    "height, rest_height, held",
    [
        (0.0005, None, True),  # a bounce off the table, below the default 1 mm: contact mode
        (0.0015, None, False),  # higher: contact mode would let the arm fall from there
        (0.0005, 0.0, False),  # rest_height 0: only a tool in the surface rests on it
        (0.0015, 0.002, True),
    ],
)
def test_a_release_within_the_rest_height_is_refused(robots, height, rest_height, held) -> None:
    """The tool leaves the table (f_n drops to 0 after a tick in contact) a little above it,
    where free mode cannot hold the capped arm: within ``rest_height`` the release is refused
    (the arm would only fall back and bounce, a mode switch per bounce); above it, it goes
    through."""
    contact = None if rest_height is None else hh.ContactOptions(rest_height=rest_height)
    _, ctrl, q, v, wrench, target = _setup(robots, CAP, 0.0, height=height, contact=contact)
    assert ctrl.step(q, v, wrench, target).mode == "contact"
    cmds = [ctrl.step(q, v, np.zeros(6), target) for _ in range(100)]  # the filter's delay
    refused = ["release_held" in cmd.flags for cmd in cmds]
    assert any(refused) == held
    assert cmds[-1].mode == ("contact" if held else "free")


def test_torque_margin_is_the_gravity_torque_share_left(robots) -> None:
    """``cmd.torque_margin`` against pinocchio's inverse dynamics at rest (g(q) = rnea(q, 0, 0),
    an independent computation): below 0 at the cap where the elbow cannot hold the arm, above
    0 within the URDF's limits; NaN on a safe command without a usable q."""
    import pinocchio as pin

    for cap in (CAP, 1.0):
        robot, ctrl, q, v, wrench, target = _setup(robots, cap, force=10.0)
        cmd = ctrl.step(q, v, wrench, target)
        zero = np.zeros(robot.nv)
        g = pin.rnea(robot.model, robot.model.createData(), q, zero, zero)
        expected = 1.0 - float(np.max(np.abs(g) / (cap * robot.effort_limit)))
        assert cmd.torque_margin == pytest.approx(expected, abs=1e-9)
        assert (cmd.torque_margin < 0.0) == (cap == CAP)
    bad = ctrl.step(np.full(robot.nq, np.nan), v, wrench, target)
    assert bad.fault == "nonfinite_q" and np.isnan(bad.torque_margin)
    safe = ctrl.step(q, np.full(robot.nv, np.nan), wrench, target)
    assert safe.fault == "nonfinite_v" and safe.torque_margin == pytest.approx(expected)


def test_a_bounce_of_an_arm_that_cannot_hold_itself_is_not_a_release(robots) -> None:
    """Right after a touchdown the tool bounces: f_n falls to 0 while it moves up, on the
    surface. Free mode's check at that instant passes (its damping alone asks for a downward
    acceleration that gravity gives for free), yet the capped arm cannot hold its weight
    anywhere here (torque margin < 0) and would fall back: a release and a re-touch per bounce.
    The release is refused on the margin; with the margin check blinded (a stub that reports a
    positive margin) the same ticks release, so the free-mode check alone would let it go."""

    class Blind:
        value = 1.0

        def push(self, q, limits):
            return None

    outcomes = {}
    for blind in (False, True):
        _, ctrl, q, v, wrench, target = _setup(robots, CAP, force=10.0)
        assert ctrl.step(q, v, wrench, target).mode == "contact"
        if blind:
            ctrl._margin = Blind()
        J = ctrl._states.compute(q, v).J[:3]
        up = np.linalg.pinv(J) @ np.array([0.0, 0.0, 0.05])  # the tool rising at 5 cm/s
        cmds = [ctrl.step(q, up, np.zeros(6), target) for _ in range(30)]
        outcomes[blind] = [cmd.mode for cmd in cmds]
        if not blind:
            assert all(cmd.torque_margin < 0.0 for cmd in cmds)
            assert any("release_held" in cmd.flags for cmd in cmds)
    assert set(outcomes[False]) == {"contact"}
    assert "free" in outcomes[True]
