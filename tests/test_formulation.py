"""The formulations fill their problem arrays in place each tick: a build must write every number
its problem depends on, whatever the formulation built before (another state, the other contact
mode, other bounds). Checked against a new formulation building the same tick once."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hqp_hybrid as hh
from hqp_hybrid import _kernels
from hqp_hybrid.bounds import BoundsBuilder
from hqp_hybrid.formulation import FORMULATIONS
from hqp_hybrid.laws import make_reference
from hqp_hybrid.limits import ForceLimit, JointLimits, TorqueLimit, TorqueRateLimit
from hqp_hybrid.state import StateComputer


@pytest.fixture(scope="module")
def panda(robots):
    return robots["panda"]


GAINS = hh.Gains(kp=400, kd=40, kf=1.0, dn=20, kr=100, kw=15, kq=10, dq=2, ct=0.5)


def tick_inputs(robot, rng, contact, bounds):
    """State, reference and bounds of a random tick near home (pose task)."""
    q = robot.q_home + rng.normal(scale=0.2, size=robot.nq)
    v = rng.normal(scale=0.3, size=robot.nv)
    state = StateComputer(robot, 6).compute(q, v)
    normal = None
    if contact:
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
    target = hh.Target(
        position=state.position + rng.normal(scale=0.01, size=3),
        rotation=pin.exp3(rng.normal(scale=0.05, size=3)) @ state.rotation,
        force=8.0,
    )
    wrench = rng.normal(scale=2.0, size=6)
    f_n = 0.0 if normal is None else float(normal @ wrench[:3])
    ref = make_reference(
        state, target, GAINS, normal, wrench, f_n, robot.q_home, target_rotation=target.rotation
    )
    return state, ref, bounds(state, rng.normal(scale=5.0, size=robot.nv))


def arrays(problem):
    """Every array and name of a hierarchical problem, as plain values."""
    qp = problem.qp
    levels = [(lv.name, lv.A.copy(), lv.b.copy(), lv.weight, lv.backoff) for lv in qp.levels]
    hard = [np.asarray(a).copy() for a in (qp.E, qp.e, qp.C, qp.l, qp.u, qp.lb, qp.ub)]
    return levels, hard, list(qp.ineq_names), list(qp.bound_names), problem.scale_unit


def assert_same(got, want):
    (levels, hard, ineq, bound, unit), (levels_w, hard_w, ineq_w, bound_w, unit_w) = got, want
    assert [lv[0] for lv in levels] == [lv[0] for lv in levels_w]
    for lv, lw in zip(levels, levels_w, strict=True):
        assert np.array_equal(lv[1], lw[1]) and np.array_equal(lv[2], lw[2]), lv[0]
        assert lv[3:] == lw[3:]
    for a, w in zip(hard, hard_w, strict=True):
        assert a.shape == w.shape and np.array_equal(a, w)
    assert (ineq, bound, unit) == (ineq_w, bound_w, unit_w)


@pytest.mark.parametrize("priorities", [hh.Strict(), hh.Weighted()])
@pytest.mark.parametrize("limits", ["static", "rate", "joint"])
@pytest.mark.parametrize("law", ["K", "D"])
def test_a_build_does_not_depend_on_the_builds_before_it(panda, law, limits, priorities):
    """Static limits give every tick the same bounds object (what depends on it alone is
    written once); a torque-rate or joint limit, new bounds each tick."""
    joint_limits = limits == "joint"
    sides = [TorqueLimit(0.5 * panda.effort_limit), ForceLimit(40.0)]
    if limits != "static":
        sides.append(TorqueRateLimit(500.0))
    if joint_limits:
        sides.append(JointLimits())
    bounds = BoundsBuilder(panda, sides, 1e-3)
    make = FORMULATIONS[law]
    reused = make(panda.nv, 6, priorities, joint_limits)
    rng = np.random.default_rng(3)
    for contact in (True, False, False, True, True, False):
        tick = tick_inputs(panda, rng, contact, bounds)
        problem = reused.build(*tick)
        got = arrays(problem)
        assert_same(got, arrays(make(panda.nv, 6, priorities, joint_limits).build(*tick)))
        # a build in the other mode leaves this tick's problem as it was
        reused.build(*tick_inputs(panda, rng, not contact, bounds))
        assert_same(arrays(problem), got)


@pytest.mark.parametrize("law", ["K", "D"])
def test_qdd_fits_agrees_with_the_built_problem(panda, law):
    """The fast path's q̈ check without the QP (``Formulation.qdd_fits``) against the q̈ rows
    of the built problem at x_of(τ) (QP-D: the bounds on x's q̈ part; QP-K: the rows
    M⁻¹ τ of C against l, u), in both modes, for torques spread so that some ticks fit and
    some do not. Verdicts agree wherever no q̈ row is within rounding of its limit."""
    bounds = BoundsBuilder(panda, [TorqueLimit(10.0 * panda.effort_limit), JointLimits()], 1e-3)
    formulation = FORMULATIONS[law](panda.nv, 6, hh.Strict(), True)
    n = panda.nv
    rng = np.random.default_rng(11)
    outcomes = {True: 0, False: 0}
    for trial in range(200):
        contact = trial % 2 == 0
        state, ref, b = tick_inputs(panda, rng, contact, bounds)
        problem = formulation.build(state, ref, b)
        qp = problem.qp
        tau = rng.normal(scale=10.0 ** rng.uniform(-1, 2), size=n) + state.h
        x = problem.x_of(tau)
        if law == "D":
            value, lo, hi = x[:n], qp.lb[:n], qp.ub[:n]
        else:
            k = 1 if contact else 0
            value, lo, hi = qp.C[k:] @ x, qp.l[k:], qp.u[k:]
        want = bool(np.all(value >= lo) and np.all(value <= hi))
        got = formulation.qdd_fits(state, ref, b, tau)
        if got != want:  # only where a row sits at its limit to rounding
            gap = np.minimum(np.abs(value - lo), np.abs(value - hi)).min()
            assert gap <= 1e-9 * (1.0 + np.abs(value).max()), (trial, gap)
        outcomes[want] += 1
    assert outcomes[True] >= 20 and outcomes[False] >= 20, outcomes


def test_joint_limits_sides_match_their_definition(robots):
    """JointLimits' q̈ sides against the definition written out in numpy: velocity rows
    (±v_max − q̇)/H (one tick when H is shorter), position rows 2 (q_lim − q − q̇ H)/H², the
    tighter named, velocity only on a joint beyond a position limit; an infinite position limit
    (a continuous joint) too."""
    from types import SimpleNamespace

    panda = robots["panda"]
    rng = np.random.default_rng(21)
    n, dt, H = panda.nv, 1e-3, 0.02
    lower, upper = panda.position_lower.copy(), panda.position_upper.copy()
    lower[6], upper[6] = -np.inf, np.inf
    robot = SimpleNamespace(
        nv=n, velocity_limit=panda.velocity_limit, position_lower=lower, position_upper=upper
    )
    seen_beyond = seen_position = 0
    for trial in range(300):
        H = 0.02 if trial % 3 else 0.5e-3  # a horizon shorter than the tick: dt
        limit = JointLimits(horizon=H)
        q = rng.uniform(lower[:6].min() - 0.2, upper[:6].max() + 0.2, n)
        q = np.where(rng.random(n) < 0.7, np.clip(q, lower + 1e-3, upper - 1e-3), q)
        q[6] = rng.normal()
        v = rng.normal(scale=1.5, size=n)
        sides = limit.sides(robot, SimpleNamespace(q=q, v=v), None, dt)
        T_v = max(H, dt)
        v_lo, v_hi = (-robot.velocity_limit - v) / T_v, (robot.velocity_limit - v) / T_v
        p_lo, p_hi = 2 * (lower - q - v * H) / H**2, 2 * (upper - q - v * H) / H**2
        beyond = np.maximum(v_lo, p_lo) > np.minimum(v_hi, p_hi)
        use_lo, use_hi = (p_lo >= v_lo) & ~beyond, (p_hi <= v_hi) & ~beyond
        assert np.array_equal(sides.lo, np.where(use_lo, p_lo, v_lo))
        assert np.array_equal(sides.hi, np.where(use_hi, p_hi, v_hi))
        assert sides.lo_names == tuple(
            f"q_min[{i}]" if use_lo[i] else f"v_min[{i}]" for i in range(n)
        )
        assert sides.hi_names == tuple(
            f"q_max[{i}]" if use_hi[i] else f"v_max[{i}]" for i in range(n)
        )
        seen_beyond += int(beyond.any())
        seen_position += int(use_lo.any() or use_hi.any())
    assert seen_beyond > 10 and seen_position > 10  # both cases were exercised


def test_qp_d_response_is_the_rigid_contact_dynamics(robots):
    """QP-D's (q̈, f) of a torque: with the force f along ν at the tool, pinocchio's ABA gives
    that q̈, and the tool's acceleration along ν vanishes (the rigid surface); in free mode f = 0
    and q̈ is ABA's own; without M's Cholesky factor the same numbers."""
    from hqp_hybrid.formulation.qp_d import _response
    from hqp_hybrid.state import RobotState

    panda = robots["panda"]
    model, data = panda.model, panda.model.createData()
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    states = StateComputer(panda, 6)
    rng = np.random.default_rng(31)
    for _ in range(20):
        q = panda.q_home + rng.uniform(-0.3, 0.3, panda.nq)
        v = rng.normal(scale=0.3, size=panda.nv)
        st = states.compute(q, v)
        nu = np.zeros(6)
        nu[:3] = rng.normal(size=3)
        nu[:3] /= np.linalg.norm(nu[:3])
        tau_b = st.h + rng.normal(scale=0.5, size=panda.nv)  # h minus a compensation
        tau = rng.normal(scale=5.0, size=panda.nv)
        qdd, f = _response(st, tau_b, nu, tau)
        # M q̈ + τ_b = τ + Jᵀ ν f: ABA with the extra torque τ − τ_b + h and the force as Jᵀ ν f
        tau_net = tau - tau_b + st.h + st.J.T @ nu * f
        want = pin.aba(model, data, q, v, tau_net)
        assert np.allclose(qdd, want, rtol=1e-9, atol=1e-9)
        pin.forwardKinematics(model, data, q, v, qdd)
        acc = pin.getFrameClassicalAcceleration(model, data, panda.tool_frame_id, lwa).vector
        assert abs(float(nu @ acc)) < 1e-8 * (1 + np.abs(acc).max())
        qdd_free, f_free = _response(st, tau_b, None, tau)
        assert f_free == 0.0
        assert np.allclose(qdd_free, pin.aba(model, data, q, v, tau - tau_b + st.h), atol=1e-9)
        plain = RobotState(st.q, st.v, st.M, None, st.h, st.J, st.dJv, st.position,
                           st.rotation, st.twist)  # fmt: skip
        qdd2, f2 = _response(plain, tau_b, nu, tau)
        assert np.allclose(qdd2, qdd, rtol=1e-9, atol=1e-9) and abs(f2 - f) < 1e-9 * (1 + abs(f))
        # with a scale σ the same call returns QP-D's variables (q̈, f, σ) / (q̈, σ)
        x, f3 = _kernels.response(st.J, st.M, st.M_chol, st.dJv, tau_b, nu, tau, 0.7)
        assert x.tolist() == [*qdd.tolist(), f, 0.7] and f3 == f
        x_free, _ = _kernels.response(st.J, st.M, st.M_chol, st.dJv, tau_b, None, tau, 0.7)
        assert x_free.tolist() == [*qdd_free.tolist(), 0.7]


@pytest.mark.parametrize("priorities", [hh.Strict(), hh.Weighted()])
def test_qp_d_rows_are_their_definition(panda, priorities):
    """QP-D's built problem, row by row, against its definition written out in numpy (contact
    and free mode, random ticks): the motion level Tᵀ(J q̈ + J̇q̇ − s (a_p − a_d) − a_d) = 0 with
    σ = c s, the scale level σ = c, the posture level (U, U q̈₀ strict; L_Mᵀ N̄ weighted), the
    force level f = f*, the contact row, and the torque rows M q̈ − Jᵀν f + τ_b ∈ [τ_lo, τ_hi]."""
    formulation = FORMULATIONS["D"](panda.nv, 6, priorities, qdd_limits=False)
    builder = BoundsBuilder(panda, (TorqueLimit(0.5 * panda.effort_limit),), 1e-3)
    rng = np.random.default_rng(8)
    n = panda.nv
    for contact in (True, False, True, False):
        state, ref, bounds = tick_inputs(panda, rng, contact, builder)
        qp = formulation.build(state, ref, bounds).qp
        levels = {lv.name: (lv.A, lv.b) for lv in qp.levels}
        n_var = n + (2 if contact else 1)
        J, M, U = state.J, state.M, state.M_chol
        T = ref.T if contact else np.eye(6)
        col = T.T @ (ref.a_p - ref.damping)
        c = np.linalg.norm(col) if np.linalg.norm(col) > 1e-9 else 1.0
        A_m = np.zeros((T.shape[1], n_var))
        A_m[:, :n] = T.T @ J
        A_m[:, -1] = -col / c
        b_m = T.T @ (ref.damping - state.dJv)
        np.testing.assert_allclose(levels["motion"][0], A_m, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(levels["motion"][1], b_m, rtol=1e-12, atol=1e-12)
        e_s = np.zeros((1, n_var))
        e_s[0, -1] = 1.0
        np.testing.assert_array_equal(levels["scale"][0], e_s)
        assert levels["scale"][1][0] == pytest.approx(c, rel=1e-14)
        assert qp.ub[-1] == pytest.approx(c, rel=1e-14) and qp.lb[-1] == 0.0
        if isinstance(priorities, hh.Strict):
            P = U
        else:
            Mi = np.linalg.inv(M)
            J_bar_T = np.linalg.solve(J @ Mi @ J.T, J @ Mi)  # J̄ᵀ = Λ J M⁻¹
            P = U @ (np.eye(n) - J_bar_T.T @ J)
        A_p = np.zeros((n, n_var))
        A_p[:, :n] = P
        np.testing.assert_allclose(levels["posture"][0], A_p, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(levels["posture"][1], P @ ref.posture, rtol=1e-9, atol=1e-9)
        tau_b = state.h - J.T @ ref.compensation
        C = np.zeros((n, n_var))
        C[:, :n] = M
        if contact:
            C[:, n] = -J.T @ ref.nu
            np.testing.assert_allclose(qp.E, [[*(ref.nu @ J), 0.0, 0.0]], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(qp.e, [-ref.nu @ state.dJv], rtol=1e-12, atol=1e-12)
            f_row = np.zeros((1, n_var))
            f_row[0, n] = 1.0
            np.testing.assert_array_equal(levels["force"][0], f_row)
            assert levels["force"][1][0] == ref.f_star
        else:
            assert "force" not in levels and qp.E.shape[0] == 0
        np.testing.assert_allclose(qp.C, C, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(qp.l, bounds.tau_lo - tau_b, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(qp.u, bounds.tau_hi - tau_b, rtol=1e-12, atol=1e-9)


def test_qp_d_rows_kernel_names_bad_arrays(panda):
    from hqp_hybrid import _kernels

    formulation = FORMULATIONS["D"](panda.nv, 6, hh.Strict(), qdd_limits=False)
    builder = BoundsBuilder(panda, (TorqueLimit(panda.effort_limit),), 1e-3)
    state, ref, bounds = tick_inputs(panda, np.random.default_rng(2), True, builder)
    formulation.build(state, ref, bounds)  # (the arrays as a build leaves them)
    arrays = formulation._modes[True]
    args = dict(
        J=state.J, M=state.M, U=state.M_chol, dJv=state.dJv, a_p=ref.a_p, damping=ref.damping,
        qdd0=ref.posture, h=state.h,
        compensation=ref.compensation, nu=ref.nu, tau_lo=bounds.tau_lo, tau_hi=bounds.tau_hi,
        rows=5, A_motion=arrays.A["motion"], b_motion=arrays.b["motion"],
        A_post=arrays.A["posture"],
        b_post=arrays.b["posture"], C=arrays.C, E=arrays.E, e=arrays.e, l=arrays.l, u=arrays.u,
        b_scale=arrays.b["scale"], b_force=arrays.b["force"], ub=arrays.ub, f_star=ref.f_star,
    )  # fmt: skip
    _kernels.qp_d_rows(**args)
    with pytest.raises(ValueError, match="A_motion"):
        _kernels.qp_d_rows(**{**args, "A_motion": np.zeros((6, 9))})
    with pytest.raises(ValueError, match="b_motion"):
        _kernels.qp_d_rows(**{**args, "b_motion": np.zeros(6)})
    with pytest.raises(TypeError, match="C"):
        _kernels.qp_d_rows(**{**args, "C": arrays.C.T})  # not C-contiguous
    with pytest.raises(ValueError, match="tau_lo"):
        _kernels.qp_d_rows(**{**args, "tau_lo": bounds.tau_lo[:3]})
    with pytest.raises(ValueError, match="rows"):
        _kernels.qp_d_rows(**{**args, "rows": 7})
    with pytest.raises(TypeError, match="nu"):
        _kernels.qp_d_rows(**{**args, "nu": ref.nu.astype(np.float32)})
    with pytest.raises(ValueError, match="J must have at most 6 rows"):  # (the task's Q is 6×6)
        _kernels.qp_d_rows(**{**args, "J": np.zeros((7, panda.nv)), "nu": np.zeros(7)})


def test_qp_k_rows_are_their_definition(panda):
    """QP-K's built problem against its definition in numpy, with W = (J Jᵀ)⁻¹ J written as a
    least-squares solve: motion Tᵀ W τ − σ Tᵀ (w_p − w_d) / c = Tᵀ (W h + w_d − comp), scale
    σ = c, posture N_K = I − Jᵀ W with N_K (h + τ_post), force νᵀ W τ = νᵀ W h − f* (its
    row also the hard contact row, limited by νᵀ W h − f_max and νᵀ W h)."""
    formulation = FORMULATIONS["K"](panda.nv, 6, hh.Strict(), qdd_limits=False)
    builder = BoundsBuilder(panda, (TorqueLimit(0.5 * panda.effort_limit),), 1e-3)
    rng = np.random.default_rng(9)
    n = panda.nv
    for contact in (True, False, True):
        state, ref, bounds = tick_inputs(panda, rng, contact, builder)
        qp = formulation.build(state, ref, bounds).qp
        levels = {lv.name: (lv.A, lv.b) for lv in qp.levels}
        J, h = state.J, state.h
        W = np.linalg.lstsq(J @ J.T, J, rcond=None)[0]
        T = ref.T if contact else np.eye(6)
        col = T.T @ (ref.w_p - ref.damping)
        c = np.linalg.norm(col)
        A_m = np.hstack([T.T @ W, (-col / c)[:, None]])
        b_m = T.T @ (W @ h + ref.damping - ref.compensation)
        np.testing.assert_allclose(levels["motion"][0], A_m, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(levels["motion"][1], b_m, rtol=1e-9, atol=1e-9)
        assert levels["scale"][1][0] == pytest.approx(c, rel=1e-12)
        N_K = np.eye(n) - J.T @ W
        np.testing.assert_allclose(levels["posture"][0][:, :n], N_K, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(levels["posture"][0][:, n], 0.0)
        np.testing.assert_allclose(
            levels["posture"][1], N_K @ (h + ref.posture), rtol=1e-9, atol=1e-9
        )
        if contact:
            nu_W = ref.nu @ W
            np.testing.assert_allclose(levels["force"][0], [[*nu_W, 0.0]], rtol=1e-9, atol=1e-9)
            assert levels["force"][1][0] == pytest.approx(nu_W @ h - ref.f_star, abs=1e-9)
            np.testing.assert_allclose(qp.C[:1], [[*nu_W, 0.0]], rtol=1e-9, atol=1e-9)
            assert qp.u[0] == pytest.approx(nu_W @ h, abs=1e-9) and qp.l[0] == -np.inf
        else:
            assert "force" not in levels
        np.testing.assert_array_equal(qp.lb[:n], bounds.tau_lo)
        np.testing.assert_array_equal(qp.ub[:n], bounds.tau_hi)
        assert qp.ub[n] == pytest.approx(c, rel=1e-12)  # σ = c s ≤ c


@pytest.mark.parametrize("n", [7, 14])
def test_qp_k_rows_kernel_is_its_definition_at_any_size(n):
    """The compiled QP-K rows against numpy on random data, at 7 joints and at 14 (past the
    kernel's fixed capacity of n + 3 ≤ 16 columns): every array it writes, and (c, νᵀ W h)."""
    from hqp_hybrid.selection import tangent_basis

    rng = np.random.default_rng(n)
    J, h, posture = rng.normal(size=(6, n)), rng.normal(size=n), rng.normal(size=n)
    w_p, damping, comp = rng.normal(size=(3, 6))
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    nu = np.concatenate([normal, np.zeros(3)])
    out = dict(
        A_motion=np.zeros((5, n + 1)), b_motion=np.zeros(5), A_post=np.zeros((n, n + 1)),
        b_post=np.zeros(n), contact_row=np.zeros((1, n + 1)), contact_C=np.zeros((1, n + 1)),
        b_scale=np.zeros(1), ub=np.full(n + 1, np.inf), b_force=np.zeros(1), l=np.zeros(1),
        u=np.zeros(1),
    )  # fmt: skip
    c, nu_Wh = _kernels.qp_k_rows(
        J=J, h=h, w_p=w_p, damping=damping, compensation=comp, nu=nu, posture=posture, rows=5,
        f_star=3.0, f_max=50.0, **out,
    )  # fmt: skip
    W = np.linalg.lstsq(J @ J.T, J, rcond=None)[0]
    T = tangent_basis(normal, 6)
    col = T.T @ (w_p - damping)
    want_c = np.linalg.norm(col)
    N_K = np.eye(n) - J.T @ W
    assert c == pytest.approx(want_c, rel=1e-12) and nu_Wh == pytest.approx(nu @ W @ h)
    close = dict(rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out["A_motion"], np.hstack([T.T @ W, (-col / c)[:, None]]), **close)
    np.testing.assert_allclose(out["b_motion"], T.T @ (W @ h + damping - comp), **close)
    np.testing.assert_allclose(out["A_post"][:, :n], N_K, **close)
    np.testing.assert_allclose(out["b_post"], N_K @ (h + posture), **close)
    for row in (out["contact_row"], out["contact_C"]):
        np.testing.assert_allclose(row, [[*(nu @ W), 0.0]], **close)
    assert out["b_scale"][0] == c and out["ub"][n] == c and np.all(out["ub"][:n] == np.inf)
    assert out["b_force"][0] == nu_Wh - 3.0 and out["l"][0] == nu_Wh - 50.0
    assert out["u"][0] == nu_Wh


def test_qp_k_rows_report_a_jacobian_out_of_rank(panda):
    formulation = FORMULATIONS["K"](panda.nv, 6, hh.Strict(), qdd_limits=False)
    builder = BoundsBuilder(panda, (TorqueLimit(panda.effort_limit),), 1e-3)
    state, ref, bounds = tick_inputs(panda, np.random.default_rng(3), True, builder)
    J = state.J.copy()
    J[5] = J[4]  # two equal task rows: J Jᵀ singular
    state.J = J
    with pytest.raises(np.linalg.LinAlgError, match="lost rank"):
        formulation.build(state, ref, bounds)
