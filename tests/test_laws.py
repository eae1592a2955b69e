"""The closed-form laws checked physically with pinocchio's own algorithms (ABA, FK)."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROBOTS, random_rotation, random_state

from hqp_hybrid.config import Gains, Target
from hqp_hybrid.laws import law_d, law_k, make_reference
from hqp_hybrid.state import StateComputer

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
TASKS = {"position": 3, "pose": 6}


def tool_wrench_as_fext(robot, data, q, wrench6):
    """The wrench F_c (world-aligned, at the tool point) as pinocchio's per-joint fext list."""
    pin.framesForwardKinematics(robot.model, data, q)
    frame = robot.model.frames[robot.tool_frame_id]
    at_tool = pin.SE3(np.eye(3), data.oMf[robot.tool_frame_id].translation)
    f_world = at_tool.act(pin.Force(wrench6[:3], wrench6[3:]))
    fext = [pin.Force.Zero() for _ in range(robot.model.njoints)]
    fext[frame.parentJoint] = data.oMi[frame.parentJoint].actInv(f_world)
    return fext


def random_setup(robot, m, rng, gains):
    q, v = random_state(robot, rng)
    states = StateComputer(robot, m)
    st = states.compute(q, v)
    nu = rng.normal(size=3)
    nu /= np.linalg.norm(nu)
    F_c = np.zeros(m)
    F_c[:3] = rng.uniform(2, 15) * nu + rng.normal(size=3)  # a pressing force plus friction
    target = Target(
        position=st.position + rng.normal(scale=0.01, size=3),
        velocity=rng.normal(scale=0.05, size=3),
        acceleration=rng.normal(scale=0.2, size=3),
        rotation=random_rotation(rng) if m == 6 else None,
        angular_velocity=rng.normal(scale=0.1, size=3),
        force=rng.uniform(1, 20),
    )
    rot = None
    if m == 6:  # a small rotation error
        rot = pin.exp3(rng.normal(scale=0.1, size=3)) @ st.rotation
    ref = make_reference(st, target, gains, nu, F_c, float(nu @ F_c[:3]), robot.q_home, rot)
    return q, v, st, ref


GAINS = Gains(kp=300, kd=30, kf=2, dn=10, kr=80, kw=9, kq=5, dq=1, ct=0.7)


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("name", ROBOTS)
def test_law_d_tool_acceleration_through_aba(robots, name, task):
    """τ of law D, applied with the contact force f* ν and the tangential force it compensates,
    gives the tool acceleration S_p a_p; the posture gains do not change it."""
    robot = robots[name]
    m = TASKS[task]
    rng = np.random.default_rng(10)
    data = robot.model.createData()
    for _ in range(10):
        q, v, st, ref = random_setup(robot, m, rng, GAINS)
        tau = law_d(st, ref)
        # the environment's wrench that the law assumes: f* ν plus the compensated c_t S_p F_c
        env = np.zeros(6)
        env[:m] = ref.f_star * ref.nu + ref.compensation
        qdd = pin.aba(robot.model, data, q, v, tau, tool_wrench_as_fext(robot, data, q, env))
        pin.forwardKinematics(robot.model, data, q, v, qdd)
        acc = pin.getFrameClassicalAcceleration(robot.model, data, robot.tool_frame_id, LWA)
        expected = ref.S_p @ ref.a_p
        assert np.allclose(acc.vector[:m], expected, atol=1e-8 * (1 + np.abs(expected).max()))
        # the posture term is dynamically consistent: other posture gains, same tool acceleration
        ref.posture = rng.normal(scale=3.0, size=robot.nv)
        tau2 = law_d(st, ref)
        assert np.abs(tau2 - tau).max() > 1e-3 or robot.nv == m
        qdd2 = pin.aba(robot.model, data, q, v, tau2, tool_wrench_as_fext(robot, data, q, env))
        pin.forwardKinematics(robot.model, data, q, v, qdd2)
        acc2 = pin.getFrameClassicalAcceleration(robot.model, data, robot.tool_frame_id, LWA)
        assert np.allclose(acc2.vector[:m], expected, atol=1e-8 * (1 + np.abs(expected).max()))


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("name", ROBOTS)
def test_law_k_wrench_and_null_space(robots, name, task):
    """Law K's τ produces the wrench F_cmd, and its posture term produces no task wrench."""
    robot = robots[name]
    m = TASKS[task]
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, v, st, ref = random_setup(robot, m, rng, GAINS)
        out = law_k(st, ref)
        rnea = pin.rnea(robot.model, robot.model.createData(), q, v, np.zeros(robot.nv))
        data = robot.model.createData()
        J = pin.computeFrameJacobian(robot.model, data, q, robot.tool_frame_id, LWA)[:m]
        # F(τ) = (J Jᵀ)⁻¹ J (τ − rnea), with pinocchio's own rnea and Jacobian
        F = np.linalg.solve(J @ J.T, J @ (out - rnea))
        F_cmd = ref.S_p @ ref.w_p - ref.f_star * ref.nu - ref.compensation
        assert np.allclose(F, F_cmd, atol=1e-9 * (1 + np.abs(F_cmd).max()))
        assert np.isclose(-ref.nu @ F, ref.f_star)  # pushes with f* along −ν
        posture = ref.posture.copy()
        ref.posture = np.zeros(robot.nv)
        d_tau = out - law_k(st, ref)
        assert np.allclose(J @ d_tau, 0, atol=1e-9 * (1 + np.abs(d_tau).max()))
        if robot.nv > m:
            assert np.abs(d_tau).max() > 1e-6 * np.abs(posture).max()


def test_force_loop_matches_design(robots):
    """f* = f_d + k_f (f_d − f_n) + d_n ν·ẋ, and ``Gains()`` gives (1 + k_f) f_d at f_n = 0."""
    robot = robots["panda"]
    st = StateComputer(robot, 3).compute(robot.q_home, np.full(7, 0.1))
    nu = np.array([0.0, 0.0, 1.0])
    target = Target(position=st.position, force=10.0)
    home = robot.q_home
    ref = make_reference(
        st,
        target,
        Gains(kp=200, kd=40, kf=50, dn=0, kr=0, kw=0, kq=0, dq=0, ct=0),
        nu,
        np.zeros(3),
        0.0,
        home,
    )
    assert ref.f_star == pytest.approx(51 * 10.0)
    g = Gains(kf=1.0, dn=60.0, kp=200, kd=40, kr=0, kw=0, kq=0, dq=0, ct=0)
    ref = make_reference(st, target, g, nu, np.zeros(3), 7.0, home)
    assert ref.f_star == pytest.approx(10 + 1.0 * 3 + 60.0 * (nu @ st.twist))
    free = make_reference(st, target, g, None, np.zeros(3), 7.0, home)
    assert free.f_star == 0.0 and np.array_equal(free.S_p, np.eye(3))


def _reference_by_numpy(st, target, gains, normal, F_c, f_n, q0, rot, clamp, push, integral):
    """The references of one tick written out in numpy from their definitions (laws.py)."""
    m = st.twist.shape[0]
    kp = np.array([gains.kp] * 3 + [gains.kr] * (m - 3))
    kd = np.array([gains.kd] * 3 + [gains.kw] * (m - 3))
    e = np.zeros(m)
    e[:3] = target.position - st.position
    edot = -st.twist.copy()
    if target.velocity is not None:
        edot[:3] += target.velocity
    if m == 6:
        e[3:] = pin.log3(rot @ st.rotation.T)
        if target.angular_velocity is not None:
            edot[3:] += target.angular_velocity
    for part, limit in ((slice(0, 3), clamp[0]), (slice(3, 6), clamp[1])):
        norm = np.linalg.norm(e[part])
        if limit is not None and norm > limit and e[part].size:
            e[part] *= limit / norm
    w_p = kp * e + kd * edot
    a_p = w_p.copy()
    if target.acceleration is not None:
        a_p[:3] += target.acceleration
    nu = np.zeros(m)
    f_star = 0.0
    if normal is not None:
        nu[:3] = normal
        f_d = target.force
        f_star = f_d + gains.kf * (f_d - f_n) + gains.dn * normal @ st.twist[:3] + integral
    S_p = np.eye(m) - np.outer(nu, nu)
    posture = gains.kq * (q0 - st.q) - gains.dq * st.v + (0 if push is None else push)
    return {
        "nu": nu,
        "S_p": S_p,
        "w_p": w_p,
        "damping": -kd * st.twist,
        "a_p": a_p,
        "f_star": f_star,
        "posture": posture,
        "compensation": gains.ct * S_p @ F_c,
    }


@pytest.mark.parametrize("task", TASKS)
def test_reference_matches_its_definitions(robots, task):
    """The compiled references against numpy and pinocchio's log3, with and without contact,
    the target's optional parts, the error clamps, the posture push and the integral."""
    from hqp_hybrid.laws import ReferenceBuilder

    robot = robots["panda"]
    m = TASKS[task]
    rng = np.random.default_rng(12)
    states = StateComputer(robot, m)
    for trial in range(40):
        q, v = random_state(robot, rng)
        st = states.compute(q, v)
        optional = trial % 2 == 0
        target = Target(
            position=st.position + rng.normal(scale=0.05, size=3),
            velocity=rng.normal(scale=0.1, size=3) if optional else None,
            acceleration=rng.normal(scale=0.5, size=3) if optional else None,
            angular_velocity=rng.normal(scale=0.2, size=3) if optional else None,
            force=rng.uniform(0, 20),
        )
        rot = pin.exp3(rng.normal(scale=1.0, size=3)) @ st.rotation if m == 6 else None
        normal = None
        if trial % 3:
            normal = rng.normal(size=3)
            normal /= np.linalg.norm(normal)
        F_c = rng.normal(scale=5.0, size=m)
        f_n = float(rng.uniform(0, 15))
        clamp = (0.02, 0.3) if trial % 4 == 1 else (None, None)
        push = rng.normal(size=robot.nv) if trial % 5 == 0 else None
        integral = float(rng.normal())
        builder = ReferenceBuilder(GAINS, m, robot.q_home, *clamp)
        ref = builder.build(st, target, normal, F_c, f_n, rot, push, integral)
        want = _reference_by_numpy(
            st, target, GAINS, normal, F_c, f_n, robot.q_home, rot, clamp, push, integral
        )
        for name, value in want.items():
            got = getattr(ref, name)
            assert np.allclose(got, value, rtol=1e-12, atol=1e-12), (trial, name)
        assert ref.normal is normal and ref.F_c is F_c and ref.f_n == f_n


def test_rotation_error_near_a_half_turn(robots):
    """log(R_d Rᵀ) where the rotation error approaches π (and at 0): pinocchio's log3."""
    from hqp_hybrid.laws import ReferenceBuilder

    robot = robots["panda"]
    st = StateComputer(robot, 6).compute(robot.q_home, np.zeros(robot.nv))
    target = Target(position=st.position)
    gains = Gains(kp=0, kd=0, kr=1, kw=0, kq=0, dq=0, kf=0, dn=0, ct=0)
    builder = ReferenceBuilder(gains, 6, robot.q_home)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for angle in (0.0, 1e-9, 1e-4, 1.0, 3.0, np.pi - 1e-6, np.pi - 1e-9):
        rot = pin.exp3(angle * axis) @ st.rotation
        ref = builder.build(st, target, None, np.zeros(6), 0.0, rot)
        want = pin.log3(rot @ st.rotation.T)
        assert np.allclose(ref.w_p[3:], want, atol=1e-9), angle


def test_compiled_laws_name_a_bad_argument(robots):
    """A wrong shape or dtype reaching the compiled laws raises, naming the argument."""
    from hqp_hybrid import _kernels

    robot = robots["panda"]
    rng = np.random.default_rng(13)
    _, _, st, ref = random_setup(robot, 6, rng, GAINS)
    args = dict(
        J=st.J, M=st.M, M_chol=st.M_chol, h=st.h, dJv=st.dJv, S_p=ref.S_p, a_p=ref.a_p,
        f_star=ref.f_star, nu=ref.nu, compensation=ref.compensation, posture=ref.posture,
    )  # fmt: skip
    assert np.allclose(_kernels.law_d(**args), law_d(st, ref))
    with pytest.raises(ValueError, match="posture"):
        _kernels.law_d(**{**args, "posture": ref.posture[:3]})
    with pytest.raises(ValueError, match="S_p"):
        _kernels.law_d(**{**args, "S_p": np.eye(3)})
    with pytest.raises(TypeError, match="dJv"):
        _kernels.law_d(**{**args, "dJv": ref.nu.astype(np.float32)})
    with pytest.raises(TypeError, match="M"):
        _kernels.law_d(**{**args, "M": [[1.0]]})
    with pytest.raises(ValueError, match="R_d"):
        from hqp_hybrid.laws import ReferenceBuilder

        ReferenceBuilder(GAINS, 6, robot.q_home).build(
            st, Target(position=st.position), None, np.zeros(6), 0.0, None
        )


def test_law_d_without_a_cholesky_factor_and_when_singular(robots):
    """Without M's Cholesky factor law D solves with M itself (the same τ); a tool Jacobian
    out of rank gives a non-finite τ, which the tick reports as singular."""
    from hqp_hybrid.errors import _Singular
    from hqp_hybrid.state import RobotState
    from hqp_hybrid.tick import Tick

    robot = robots["panda"]
    rng = np.random.default_rng(14)
    for _ in range(5):
        _, _, st, ref = random_setup(robot, 6, rng, GAINS)
        plain = RobotState(st.q, st.v, st.M, None, st.h, st.J, st.dJv, st.position,
                           st.rotation, st.twist)  # fmt: skip
        tau = law_d(st, ref)
        assert np.allclose(law_d(plain, ref), tau, rtol=1e-9, atol=1e-9)
    J = st.J.copy()
    J[5] = 0.0  # out of rank
    broken = RobotState(st.q, st.v, st.M, st.M_chol, st.h, J, st.dJv, st.position,
                        st.rotation, st.twist)  # fmt: skip
    for law in (law_d, law_k):
        assert not np.isfinite(law(broken, ref)).all()
        tick = Tick(broken, ref, None, law, None)  # type: ignore[arg-type]
        with pytest.raises(_Singular):
            _ = tick.closed_form
