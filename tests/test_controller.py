"""HybridController behaviour: limits, priorities, the unilateral force, hysteresis, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import hqp_hybrid as hh
from hqp_hybrid.qp import HierarchicalSolver, Problem

TABLE = hh.Plane(point=(0.0, 0.0, 0.0), normal=(0, 0, 1))


@pytest.fixture(scope="module")
def panda():
    return hh.Robot.load("panda")


def table_at_tool(robot):
    """A table through the tool tip at home, so f_n is along +z."""
    x = robot.tool_pose(robot.q_home).translation
    return hh.Plane(point=x, normal=(0, 0, 1)), x


def pressing_tick(robot, x, force=10.0, f_n=10.0, dx=(0.0, 0.0, 0.0), v=None):
    v = np.zeros(robot.nv) if v is None else v
    wrench = np.array([0.0, 0.0, f_n, 0.0, 0.0, 0.0])
    target = hh.Target(position=x + np.asarray(dx), force=force)
    return robot.q_home.copy(), v, wrench, target


# ---------------------------------------------------------------- torque limits and priorities
@pytest.mark.parametrize("law", ["K", "D"])
@pytest.mark.parametrize("priorities", ["strict", "weighted"])
def test_tight_limits_are_never_exceeded(panda, law, priorities):
    surface, x = table_at_tool(panda)
    limits = 0.25 * panda.effort_limit
    gains = hh.Gains(kp=3000, kd=100, kf=1, kq=10, dq=4, dn=0, kr=0, kw=0, ct=0)
    ctrl = hh.HybridController(
        panda, surface, gains, law=law, priorities=priorities, torque_limits=limits, task="position"
    )
    rng = np.random.default_rng(0)
    bound_seen = False
    for _ in range(60):
        q, v, wrench, target = pressing_tick(panda, x, dx=rng.normal(scale=0.05, size=3))
        v = rng.normal(scale=0.5, size=7)
        cmd = ctrl.step(q + rng.normal(scale=0.1, size=7), v, wrench, target)
        assert cmd.fault in (None, "force_level", "motion_level")
        assert np.all(np.abs(cmd.tau) <= limits + 1e-9)
        bound_seen |= any(a.startswith("tau_") for a in cmd.active)
    assert bound_seen, "the test should make the torque limits bind"


def lexicographic_reference(problem: Problem, k: int, fixed: list[np.ndarray]) -> float:
    """Level k's optimal residual given the levels above at their values, solved with quadprog
    (the cascade under test runs DAQP). The higher levels' values are kept to 1e-9 relative to
    their rows' scale (as two-sided rows: exact equalities with active bounds are numerically
    infeasible)."""
    import qpsolvers

    n = problem.C.shape[1]
    lvl = problem.levels[k]
    H = lvl.A.T @ lvl.A
    H += 1e-10 * max(1.0, np.abs(H).max()) * np.eye(n)
    g = -lvl.A.T @ lvl.b
    G = [problem.C, -problem.C, np.eye(n), -np.eye(n)]
    h = [problem.u, -problem.l, problem.ub, -problem.lb]
    for j in range(k):
        A_j = problem.levels[j].A
        scale = np.abs(A_j).sum(axis=1) * max(
            1.0, float(np.abs(problem.ub[np.isfinite(problem.ub)]).max())
        )
        slack = 1e-9 * (1.0 + np.abs(fixed[j]) + scale)
        G += [problem.levels[j].A, -problem.levels[j].A]
        h += [fixed[j] + slack, -fixed[j] + slack]
    G = np.vstack(G)
    h = np.concatenate(h)
    finite = np.isfinite(h)
    E = problem.E if problem.E.shape[0] else None
    e = problem.e if problem.E.shape[0] else None
    ref = qpsolvers.Problem(H, g, G[finite], h[finite], E, e)
    x = qpsolvers.solve_problem(ref, solver="quadprog").x
    assert x is not None, f"reference solve of level {lvl.name} failed"
    assert np.all(G[finite] @ x <= h[finite] + 1e-7 * (1 + np.abs(h[finite])))
    return float(np.linalg.norm(lvl.A @ x - lvl.b))


@pytest.mark.parametrize("law", ["K", "D"])
def test_cascade_is_lexicographically_optimal(panda, law):
    surface, x = table_at_tool(panda)
    limits = 0.3 * panda.effort_limit
    gains = hh.Gains(kp=3000, kd=100, kf=1, kq=10, dq=4, dn=0, kr=0, kw=0, ct=0)
    ctrl = hh.HybridController(
        panda, surface, gains, law=law, torque_limits=limits, task="position"
    )
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(40):
        q, _, wrench, target = pressing_tick(panda, x, dx=rng.normal(scale=0.05, size=3))
        cmd = ctrl.step(q, rng.normal(scale=0.5, size=7), wrench, target)
        problem = None if ctrl.last_problem is None else ctrl.last_problem.qp
        if cmd.status != "qp" or problem is None:
            continue
        sol = ctrl.last_solution
        fixed = []
        for k, level in enumerate(problem.levels):
            best = lexicographic_reference(problem, k, fixed)
            ours = float(np.linalg.norm(level.A @ sol - level.b))
            tol = 1e-5 * (1 + np.linalg.norm(level.b) + best)  # the reference has slack
            # a short level with a backoff (the motion scale of law D) may give up to its band
            # w = min(backoff · σ*, unit − σ*) below its optimum σ* = unit − best, not more
            unit = float(level.b[0]) if level.backoff else 0.0
            band = min(level.backoff * (unit - best), best) if level.backoff else 0.0
            assert best - tol <= ours <= best + band + tol, (level.name, ours, best, band)
            fixed.append(level.A @ sol)
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("law", ["K", "D"])
def test_force_is_kept_before_motion(panda, law):
    """Limits that cannot carry both: the default order keeps the force and degrades the motion;
    putting motion first degrades the force instead."""
    surface, x = table_at_tool(panda)
    limits = 0.3 * panda.effort_limit
    gains = hh.Gains(kp=5000, kd=100, kf=1, kq=10, dq=4, dn=0, kr=0, kw=0, ct=0)
    tick = pressing_tick(panda, x, dx=(0.08, 0.05, 0.0))
    ctrl = hh.HybridController(
        panda,
        surface,
        gains,
        law=law,
        torque_limits=limits,
        task="position",
        safety=hh.SafetyOptions(force_fallback=False),
    )
    cmd = ctrl.step(*tick)
    assert cmd.mode == "contact"
    assert "motion" in cmd.degraded and "force" not in cmd.degraded
    assert cmd.f_cmd == pytest.approx(cmd.f_star, abs=1e-6)
    assert any(a.startswith("tau_") for a in cmd.active)
    swapped = hh.HybridController(
        panda,
        surface,
        gains,
        law=law,
        torque_limits=limits,
        task="position",
        priorities=hh.Strict(order=("motion", "force", "posture")),
        safety=hh.SafetyOptions(force_fallback=False),
    )
    cmd2 = swapped.step(*tick)
    assert "force" in cmd2.degraded
    assert abs(cmd2.f_cmd - cmd2.f_star) > 1e-3


@pytest.mark.parametrize("law", ["K", "D"])
def test_unilateral_force_binds_when_the_loop_asks_to_pull(panda, law):
    surface, x = table_at_tool(panda)
    gains = hh.Gains(kp=200, kd=40, kf=5, dn=0, kr=0, kw=0, kq=0, dq=0, ct=0)
    ctrl = hh.HybridController(panda, surface, gains, law=law, task="position")
    cf = hh.HybridController(panda, surface, gains, law=law, solver="closed-form", task="position")
    tick = pressing_tick(panda, x, force=2.0, f_n=30.0)  # f* = 2 + 5 (2 − 30) < 0
    ref = cf.step(*tick)
    assert ref.f_star < 0 and ref.f_cmd < 0  # the textbook law would pull on the surface
    cmd = ctrl.step(*tick)
    assert "f_n>=0" in cmd.active
    assert cmd.f_cmd == pytest.approx(0.0, abs=1e-7)
    assert cmd.fault == "force_level" or "force" in cmd.degraded


def test_max_force_is_a_hard_bound(panda):
    surface, x = table_at_tool(panda)
    ctrl = hh.HybridController(
        panda,
        surface,
        hh.Gains(kf=1, kp=200, kd=40, dn=0, kr=0, kw=0, kq=0, dq=0, ct=0),
        law="D",
        max_force=12.0,
        task="position",
    )
    cmd = ctrl.step(*pressing_tick(panda, x, force=10.0, f_n=2.0))  # f* = 18 N
    assert cmd.f_star == pytest.approx(18.0)
    assert "f_max" in cmd.active and cmd.f_cmd == pytest.approx(12.0, abs=1e-7)


def test_torque_rate_limit(panda):
    surface, x = table_at_tool(panda)
    ctrl = hh.HybridController(
        panda,
        surface,
        law="D",
        task="position",
        limits=[hh.TorqueRateLimit(100.0)],
        safety=hh.SafetyOptions(force_fallback=False),
    )
    first = ctrl.step(*pressing_tick(panda, x, f_n=0.0))
    second = ctrl.step(*pressing_tick(panda, x, f_n=10.0, force=20.0))
    assert np.all(np.abs(second.tau - first.tau) <= 100.0 * 1e-3 + 1e-9)
    assert any(a.startswith("tau_rate") for a in second.active)


# ---------------------------------------------------------------- contact hysteresis
def test_contact_hysteresis(panda):
    surface, x = table_at_tool(panda)
    # sensing=None: the monitor on the reading as it is (the low-pass would smooth the steps)
    ctrl = hh.HybridController(
        panda, surface, contact_threshold=2.0, law="K", task="position", sensing=None
    )
    modes = []
    for f_n in [0.0, 1.5, 2.0, 2.1, 1.5, 1.01, 0.99, 1.5, 2.5]:
        modes.append(ctrl.step(*pressing_tick(panda, x, f_n=f_n)).mode)
    assert modes == [
        "free",
        "free",
        "free",
        "contact",
        "contact",
        "contact",
        "free",
        "free",
        "contact",
    ]


def test_free_mode_controls_position_in_every_direction(panda):
    """In free mode the target's normal component is tracked too (S_p = I, no force term)."""
    surface, x = table_at_tool(panda)
    cf = hh.HybridController(panda, surface, law="K", solver="closed-form", task="position")
    up = cf.step(*pressing_tick(panda, x, f_n=0.0, dx=(0, 0, 0.01)))
    down = cf.step(*pressing_tick(panda, x, f_n=0.0, dx=(0, 0, -0.01)))
    assert up.mode == "free" and up.f_star == 0.0
    assert not np.allclose(up.tau, down.tau)


# ------------------------------------- bad input (docs/design.md#faults-and-the-safe-command)
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(law="X"), "law must be one of"),
        (dict(task="wrench"), "task must be one of"),
        (dict(solver="magic"), "solver must be"),
        (dict(priorities="some"), "priorities must be"),
        (dict(torque_limits=np.ones(3)), r"torque_limits must have shape \(7,\)"),
        (dict(torque_limits=-np.ones(7)), "torque_limits must be a vector of positive"),
        (dict(max_force=-1.0), "max_force must be finite and > 0"),
        (dict(contact_threshold=0.0), "contact_threshold must be finite and > 0"),
        (dict(q_posture=np.zeros(6)), r"q_posture must have shape \(7,\)"),
        (dict(qp=hh.QPOptions(backend="nope")), "backend"),
    ],
)
def test_bad_construction(panda, kwargs, match):
    with pytest.raises(ValueError, match=match):
        hh.HybridController(panda, TABLE, **kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(kp=-1), "gains.kp must be finite and >= 0"),
        (dict(kd=np.nan), "gains.kd must be finite"),
        (dict(ct=1.5), r"gains.ct must lie in \[0, 1\]"),
    ],
)
def test_bad_gains(kwargs, match):
    with pytest.raises(ValueError, match=match):
        hh.Gains(**kwargs)


def test_bad_robot_inputs(panda):
    with pytest.raises(ValueError, match="name 'nao' is not a known robot"):
        hh.Robot.load("nao")
    with pytest.raises(ValueError, match="tool_frame 'nowhere'"):
        hh.Robot(panda.model, "nowhere")
    with pytest.raises(ValueError, match="locked_joints"):
        hh.Robot.from_urdf(panda.urdf_path, tool_frame="panda_hand", locked_joints=("elbow",))


def test_bad_step_shapes(panda):
    surface, x = table_at_tool(panda)
    ctrl = hh.HybridController(panda, surface, law="K", task="position")
    q, v, wrench, target = pressing_tick(panda, x)
    with pytest.raises(ValueError, match=r"q must have shape \(7,\)"):
        ctrl.step(q[:6], v, wrench, target)
    with pytest.raises(ValueError, match=r"wrench must have shape \(3,\) or \(6,\)"):
        ctrl.step(q, v, wrench[:4], target)
    with pytest.raises(ValueError, match=r"target\.force must be >= 0"):
        ctrl.step(q, v, wrench, hh.Target(position=x, force=-1.0))
    pose = hh.HybridController(panda, surface, task="pose", law="K")
    with pytest.raises(ValueError, match=r"target\.rotation is required"):
        pose.step(q, v, wrench, target)


@pytest.mark.parametrize("law", ["K", "D"])
@pytest.mark.parametrize("which", ["q", "v", "wrench", "target"])
def test_nonfinite_input_gives_the_safe_command(panda, law, which):
    """Without the wrench conditioning (``sensing=None``) a NaN wrench too gives the safe
    command at once; with it the last good wrench is held first (the next test)."""
    surface, x = table_at_tool(panda)
    limits = 0.5 * panda.effort_limit
    ctrl = hh.HybridController(
        panda,
        surface,
        hh.Gains(kp=200, kd=40, kf=50, dn=0, kr=0, kw=0, kq=0, dq=0, ct=0),
        law=law,
        torque_limits=limits,
        task="position",
        sensing=None,
    )
    q, v, wrench, target = pressing_tick(panda, x)
    v = np.full(7, 0.2)
    ctrl.step(q, v, wrench, target)  # a good tick first: now in contact
    if which == "q":
        q = q.copy()
        q[2] = np.nan
    elif which == "v":
        v = v.copy()
        v[1] = np.inf
    elif which == "wrench":
        wrench = wrench.copy()
        wrench[2] = np.nan
    else:
        target = hh.Target(position=x + np.array([np.nan, 0, 0]), force=10.0)
    cmd = ctrl.step(q, v, wrench, target)
    assert cmd.fault == f"nonfinite_{which}"
    assert cmd.status == "safe"
    assert np.all(np.isfinite(cmd.tau)) and np.all(np.abs(cmd.tau) <= limits)
    # gravity compensation plus inertia-scaled joint damping, from pinocchio directly
    import pinocchio as pin

    data = panda.model.createData()
    g = pin.computeGeneralizedGravity(panda.model, data, panda.q_home)
    M = pin.crba(panda.model, data, panda.q_home)
    v_ok = np.where(np.isfinite(v), v, 0.0)
    assert np.allclose(cmd.tau, np.clip(g - 10.0 * M @ v_ok, -limits, limits), atol=1e-9)
    # a NaN wrench is never read as zero: that would push with (1 + k_f) f_d
    good_target = hh.Target(position=x, force=10.0)
    push = ctrl.step(panda.q_home, v_ok, np.zeros(6), good_target)
    assert not np.allclose(push.tau, cmd.tau)


def test_solver_failure_is_flagged_and_safe(panda, monkeypatch):
    surface, x = table_at_tool(panda)
    limits = 0.3 * panda.effort_limit
    gains = hh.Gains(kp=5000, kd=100, kf=1, dn=0, kr=0, kw=0, kq=0, dq=0, ct=0)
    ctrl = hh.HybridController(
        panda, surface, gains, law="D", torque_limits=limits, task="position"
    )

    original = HierarchicalSolver.solve

    def broken(self, problem):
        result = original(self, problem)
        return (
            type(result)(**{**result._asdict(), "ok": False, "status": "failed", "x": None})
            if hasattr(result, "_asdict")
            else result
        )

    monkeypatch.setattr(HierarchicalSolver, "solve", broken)
    cmd = ctrl.step(*pressing_tick(panda, x, dx=(0.08, 0.05, 0.0)))
    assert cmd.fault == "solver_failure"
    assert np.all(np.isfinite(cmd.tau)) and np.all(np.abs(cmd.tau) <= limits)


@pytest.mark.parametrize("law", ["K", "D"])
def test_joint_limits_bind(panda, law):
    """With joint limits on, a joint running into its position limit is braked in time: the q̈
    that the command produces (pinocchio's ABA) keeps q + q̇ H + ½ q̈ H² ≤ q_max over the
    horizon H and |q̇ + q̈ H| ≤ v_max; without the rows the same tick would not."""
    import pinocchio as pin

    surface, x = table_at_tool(panda)
    gains = hh.Gains(kp=3000, kd=100, kf=50, dn=0, kr=0, kw=0, kq=0, dq=0, ct=0)
    wide = 10.0 * panda.effort_limit  # only the joint limit binds
    ctrl = hh.HybridController(
        panda,
        surface,
        gains,
        law=law,
        task="position",
        torque_limits=wide,
        limits=[hh.JointLimits()],
    )
    free = hh.HybridController(panda, surface, gains, law=law, task="position", torque_limits=wide)
    q, v, wrench, target = pressing_tick(panda, x, f_n=0.0)
    q[3] = panda.position_upper[3] - 0.002
    v[3] = 1.0  # elbow heading for its upper limit
    horizon = 0.02  # JointLimits' default
    data = panda.model.createData()

    def predicted(tau):
        qdd = pin.aba(panda.model, data, q, v, tau)
        return q + v * horizon + 0.5 * qdd * horizon**2, v + qdd * horizon

    cmd = ctrl.step(q, v, wrench, target)
    q_h, v_next = predicted(cmd.tau)
    assert cmd.mode == "free" and any(a.startswith(("q_", "v_")) for a in cmd.active)
    assert q_h[3] <= panda.position_upper[3] + 1e-9
    assert np.all(np.abs(v_next) <= panda.velocity_limit + 1e-9)
    q_h_free, _ = predicted(free.step(q, v, wrench, target).tau)
    if law == "D":  # (law K's own command brakes the elbow on this tick)
        assert q_h_free[3] > panda.position_upper[3]


def test_safe_command_survives_a_reused_input_buffer(panda):
    """A caller that reuses one q buffer and writes NaN into it still gets the last good tick's
    gravity compensation, not NaN (the controller keeps its own copy)."""
    surface, x = table_at_tool(panda)
    ctrl = hh.HybridController(panda, surface, law="D", task="position")
    q, v, wrench, target = pressing_tick(panda, x)
    buffer = q.copy()
    good = ctrl.step(buffer, v, wrench, target)
    assert good.fault is None
    buffer[:] = np.nan
    cmd = ctrl.step(buffer, v, wrench, target)
    assert cmd.fault == "nonfinite_q"
    assert np.all(np.isfinite(cmd.tau))


# ---------------------------------------------------------------- joint speed
@pytest.mark.parametrize("solver", ["qp", "closed-form"])
def test_a_joint_above_its_urdf_speed_limit_is_flagged(panda, solver):
    """``joint_speed`` names a tick whose q̇ exceeds the URDF's speed limit of some joint
    (Panda: 2.175 rad/s on joints 1-4, 2.61 rad/s on 5-7), whichever joint and direction; not
    just below the limit, nor on a NaN speed (that tick's fault is ``nonfinite_v``)."""
    surface, x = table_at_tool(panda)
    limit = np.array([2.175] * 4 + [2.61] * 3)  # the Panda's datasheet, not the model's copy
    for joint, sign in ((0, 1.0), (3, -1.0), (6, 1.0)):
        for factor, flagged in ((1.001, True), (0.999, False)):
            ctrl = hh.HybridController(panda, surface, law="D", task="position", solver=solver)
            v = np.zeros(panda.nv)
            v[joint] = sign * factor * limit[joint]
            q, v, wrench, target = pressing_tick(panda, x, v=v)
            cmd = ctrl.step(q, v, wrench, target)
            assert ("joint_speed" in cmd.flags) == flagged, (joint, factor, cmd.flags)
    ctrl = hh.HybridController(panda, surface, law="D", task="position", solver=solver)
    q, v, wrench, target = pressing_tick(panda, x, v=np.full(panda.nv, np.nan))
    cmd = ctrl.step(q, v, wrench, target)
    assert cmd.fault == "nonfinite_v" and "joint_speed" not in cmd.flags
    # the safe command of a lost wrench is flagged too: the arm is still too fast
    ctrl = hh.HybridController(panda, surface, law="D", task="position", solver=solver)
    v = np.zeros(panda.nv)
    v[1] = 3.0
    cmd = ctrl.step(panda.q_home.copy(), v, np.full(6, np.nan), target)
    assert cmd.fault is not None and "joint_speed" in cmd.flags, (cmd.fault, cmd.flags)


@pytest.mark.parametrize("solver", ["qp", "closed-form"])
def test_a_joint_outside_its_urdf_position_limits_is_flagged(panda, solver):
    """``joint_position`` names a tick whose q lies outside the URDF's position limits of some
    joint (the Panda's datasheet: ±2.8973 rad on joints 1, 3, 5, 7; [−1.7628, 1.7628] on 2,
    [−3.0718, −0.0698] on 4, [−0.0175, 3.7525] on 6), either side, and not just inside them;
    with ``joint_speed`` when both hold; never on a NaN q (that tick's fault is
    ``nonfinite_q``)."""
    surface, x = table_at_tool(panda)
    lower = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
    upper = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
    for joint in (0, 3, 5):
        for limit, out in ((lower[joint], -1e-3), (upper[joint], 1e-3)):
            for step, flagged in ((out, True), (-out, False)):
                ctrl = hh.HybridController(panda, surface, law="D", task="position", solver=solver)
                q, v, wrench, target = pressing_tick(panda, x)
                q = q.copy()
                q[joint] = limit + step
                cmd = ctrl.step(q, v, wrench, target)
                assert ("joint_position" in cmd.flags) == flagged, (joint, limit, step, cmd.flags)
                assert "joint_speed" not in cmd.flags
    ctrl = hh.HybridController(panda, surface, law="D", task="position", solver=solver)
    q, v, wrench, target = pressing_tick(panda, x, v=np.full(panda.nv, 3.0))
    q = q.copy()
    q[0] = 3.0
    cmd = ctrl.step(q, v, wrench, target)
    assert {"joint_speed", "joint_position"} <= set(cmd.flags), cmd.flags
    ctrl = hh.HybridController(panda, surface, law="D", task="position", solver=solver)
    q = np.full(panda.nq, np.nan)
    cmd = ctrl.step(q, np.zeros(panda.nv), wrench, target)
    assert cmd.fault == "nonfinite_q" and "joint_position" not in cmd.flags


def test_joint_flags_match_their_definition():
    """The compiled check of both flags against numpy's comparisons, NaN entries and infinite
    limits included (neither ever flags)."""
    from hqp_hybrid import _kernels

    rng = np.random.default_rng(9)
    lo, hi = -rng.uniform(0.5, 2.0, 7), rng.uniform(0.5, 2.0, 7)
    lo[2], hi[4] = -np.inf, np.inf
    v_max = rng.uniform(1.0, 3.0, 7)
    v_max[5] = np.inf
    for _ in range(300):
        q = rng.uniform(-2.5, 2.5, 7)
        v = rng.uniform(-3.5, 3.5, 7)
        q[rng.integers(7)] = rng.choice([np.nan, 0.0])
        v[rng.integers(7)] = rng.choice([np.nan, 0.0])
        with np.errstate(invalid="ignore"):
            speed = bool((np.abs(v) > v_max).any())
            position = bool(((q < lo) | (q > hi)).any())
        assert _kernels.joint_flags(q, v, lo, hi, v_max) == int(speed) | 2 * int(position)
    with pytest.raises(ValueError, match="q_max must have 7 entries"):
        _kernels.joint_flags(q, v, lo, hi[:3], v_max)
