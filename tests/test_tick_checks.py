"""The tick's compiled checks (``cpp/kernels.cpp``) against their numpy definitions: finiteness
of the inputs, the continuity of the stream, the gravity-torque margin, the QP levels left short."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_hybrid import _kernels, _validate
from hqp_hybrid.margin import gravity_margin
from hqp_hybrid.sensing import Continuity

BAD = (np.nan, np.inf, -np.inf)


@pytest.mark.parametrize("shape", [(1,), (3,), (7,), (3, 3), (6, 7)])
def test_finite_matches_numpy_on_every_entry(shape):
    rng = np.random.default_rng(1)
    a = rng.normal(size=shape) * 1e300  # large but finite: no overflow in a check
    assert _validate.finite(a)
    for index in np.ndindex(*shape):
        for bad in BAD:
            b = a.copy()
            b[index] = bad
            assert _validate.finite(b) == bool(np.isfinite(b).all()) is False


def test_finite_on_strided_views_and_several_arrays():
    a = np.arange(12.0).reshape(3, 4)
    a[1, 1] = np.nan
    assert not _validate.finite(a.T)  # not contiguous
    assert _validate.finite(a[:, ::3])  # the NaN is not in this view
    assert not _validate.finite(a[:, 1])
    assert _kernels.all_finite(np.ones(3), None, np.eye(3), None)
    assert not _kernels.all_finite(np.ones(3), None, a)
    assert _kernels.all_finite()  # nothing to check
    with pytest.raises(TypeError, match="float64"):
        _kernels.all_finite(np.ones(3, dtype=np.float32))


def _continuity_by_numpy(qs, vs, dt, tol):
    out, prev = [], None
    for q, v in zip(qs, vs, strict=True):
        out.append(prev is not None and bool(np.max(np.abs(q - prev)) <= tol))
        prev = q + v * dt
    return out


def test_continuity_matches_its_definition():
    rng = np.random.default_rng(2)
    dt, tol = 1e-3, 1e-2
    qs = [rng.normal(size=7)]
    vs = [rng.normal(size=7) for _ in range(40)]
    for i in range(39):  # steps that follow the prediction, some off by more than tol
        off = rng.choice([0.0, 0.5 * tol, 2 * tol]) * rng.choice([-1, 1])
        qs.append(qs[-1] + vs[i] * dt + off * (np.arange(7) == i % 7))
    check = Continuity(tol, dt)
    got = [check.check(q, v) for q, v in zip(qs, vs, strict=True)]
    assert got == _continuity_by_numpy(qs, vs, dt, tol)
    assert any(got) and not all(got[1:])


def test_continuity_at_the_tolerance_after_reset_and_with_nan():
    check = Continuity(0.1, 0.01)
    q, v = np.zeros(3), np.array([1.0, -2.0, 0.0])
    assert not check.check(q, v)  # the first tick
    q1 = q + v * 0.01 + np.array([0.0, 0.0, 0.1])  # exactly at the tolerance
    assert check.check(q1, v)
    q2 = q1 + v * 0.01 + np.array([0.0, 0.1000001, 0.0])
    assert not check.check(q2, v)
    check.reset()
    assert not check.check(q2 + v * 0.01, v)
    assert not check.check(np.full(3, np.nan), v)
    buffer = q2.copy()
    check.check(buffer, v)
    buffer += 5.0  # the caller's buffer reused: the prediction is the check's own copy
    assert check.check(q2 + v * 0.01, v)


def test_gravity_margin_matches_numpy():
    rng = np.random.default_rng(3)
    for _ in range(20):
        g, limits = rng.normal(scale=30, size=7), rng.uniform(5, 90, size=7)
        assert gravity_margin(g, limits) == pytest.approx(1 - np.max(np.abs(g) / limits), 1e-15)
    with pytest.raises(ValueError, match="limits"):
        gravity_margin(np.ones(7), np.ones(6))


def _short_by_numpy(levels, residuals, x_ref):
    """The definition: r > 1e-6 and r > ‖A x_ref − b‖ + 1e-6 (1 + ‖b‖)."""
    out = []
    for lv in levels:
        r = residuals[lv.name]
        tol = 1e-6 * (1.0 + np.linalg.norm(lv.b))
        if r > 1e-6 and r > tol and r > np.linalg.norm(lv.A @ x_ref - lv.b) + tol:
            out.append(lv.name)
    return tuple(out)


def test_short_levels_match_their_definition():
    """Levels of 0 to 6 rows, residuals drawn below, at and above the reference's (their sum
    with the tolerance), against the numpy definition."""
    from hqp_hybrid.qp import Level

    rng = np.random.default_rng(4)
    for trial in range(200):
        n = 9
        x_ref = rng.normal(size=n)
        levels, residuals = [], {}
        for k, rows in enumerate(rng.integers(0, 7, size=4)):
            A = rng.normal(size=(rows, n))
            b = rng.normal(size=rows) * (10.0 ** rng.integers(-8, 3))
            name = f"level{k}"
            levels.append(Level(name, A, b))
            at_ref = np.linalg.norm(A @ x_ref - b)
            tol = 1e-6 * (1.0 + np.linalg.norm(b))
            residuals[name] = float(
                rng.choice([0.0, 5e-7, at_ref, at_ref + 0.5 * tol, at_ref + 2 * tol, 3 * at_ref])
            )
        got = _kernels.short_levels(levels, residuals, x_ref)
        assert got == _short_by_numpy(levels, residuals, x_ref), trial
    # a strided A (a view) reads the same as its copy
    A = rng.normal(size=(6, 2 * n))[:, ::2]
    lv = Level("view", A, np.zeros(6))
    r = {"view": float(np.linalg.norm(A @ x_ref)) + 1e-3}
    assert _kernels.short_levels([lv], r, x_ref) == ("view",)
    assert _kernels.short_levels([Level("view", A.copy(), np.zeros(6))], r, x_ref) == ("view",)
    with pytest.raises(TypeError, match="x_ref"):
        _kernels.short_levels([lv], r, x_ref[:4].astype(np.float32))


def test_clip_is_numpys_clip_with_its_nan_rules():
    rng = np.random.default_rng(5)
    lo, hi = -rng.uniform(0.5, 2.0, size=7), rng.uniform(0.5, 2.0, size=7)
    lo[2], hi[4] = -np.inf, np.inf
    for _ in range(50):
        tau = rng.normal(scale=2.0, size=7)
        tau[rng.integers(7)] = rng.choice([np.nan, np.inf, -np.inf, 0.0])
        expected = np.minimum(np.maximum(tau, lo), hi)
        np.testing.assert_array_equal(_kernels.clip(tau, lo, hi), expected)
        assert np.array_equal(np.clip(tau, lo, hi), expected, equal_nan=True)
    tau = np.ones(7)
    out = _kernels.clip(tau, lo, hi)
    assert out is not tau and tau.tolist() == [1.0] * 7  # a new array, the input untouched
    with pytest.raises(ValueError, match="hi must have 7 entries"):
        _kernels.clip(tau, lo, hi[:3])
    with pytest.raises(TypeError, match="tau"):
        _kernels.clip(tau.astype(np.float32), lo, hi)


def test_affine_matches_the_product():
    rng = np.random.default_rng(6)
    for rows, cols in ((7, 9), (7, 8), (1, 1), (6, 13)):
        C, x, offset = rng.normal(size=(rows, cols)), rng.normal(size=cols), rng.normal(size=rows)
        np.testing.assert_allclose(
            _kernels.affine(C, x, offset), C @ x + offset, rtol=0, atol=1e-14
        )
    C = rng.normal(size=(7, 18))[:, ::2]  # a strided view
    x, offset = rng.normal(size=9), np.zeros(7)
    np.testing.assert_allclose(_kernels.affine(C, x, offset), C @ x, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="x must have 9 entries"):
        _kernels.affine(C, x[:4], offset)
    with pytest.raises(ValueError, match="offset must have 7 entries"):
        _kernels.affine(C, x, offset[:2])


def _decode_by_numpy(x, C, offset, force_index, a, f0, unit, lo, hi):
    tau = (x[: lo.size] if C is None else C @ x) + (0.0 if offset is None else offset)
    if force_index >= 0:
        f = float(x[force_index])
    else:
        f = 0.0 if a is None else f0 - float(a @ x)
    return np.minimum(np.maximum(tau, lo), hi), f, min(1.0, max(0.0, float(x[-1]) / unit))


def test_decode_matches_its_definition():
    """The torque (affine or a prefix of x, clipped with numpy's NaN rules), the force (an entry,
    an affine row, or none) and the scale held to [0, 1] (a NaN scale reads 0), against numpy."""
    rng = np.random.default_rng(7)
    lo, hi = -rng.uniform(0.5, 2.0, size=7), rng.uniform(0.5, 2.0, size=7)
    lo[1], hi[3] = -np.inf, np.inf
    for trial in range(100):
        x = rng.normal(scale=2.0, size=9)
        x[-1] = rng.choice([-0.3, 0.0, 0.4, 1.7, 2.5, np.nan])
        unit = float(rng.uniform(0.5, 2.0))
        C = rng.normal(size=(7, 9))
        offset = rng.normal(size=7)
        a = rng.normal(size=9)
        for args in (
            (x, C, offset, 7, None, 0.0, unit, lo, hi),  # QP-D in contact
            (x, C, offset, -1, None, 0.0, unit, lo, hi),  # QP-D in free mode
            (x, None, None, -1, a, 3.5, unit, lo, hi),  # QP-K in contact
            (x, None, None, -1, None, 0.0, unit, lo, hi),  # QP-K in free mode
        ):
            tau, f, s = _kernels.decode(*args)
            tau_np, f_np, s_np = _decode_by_numpy(*args)
            np.testing.assert_allclose(tau, tau_np, rtol=0, atol=1e-13, err_msg=str(trial))
            assert f == pytest.approx(f_np, abs=1e-13, nan_ok=True) and s == s_np, trial
            assert 0.0 <= s <= 1.0
    with pytest.raises(ValueError, match="force_index"):
        _kernels.decode(x, C, offset, 9, None, 0.0, 1.0, lo, hi)
    with pytest.raises(ValueError, match="C must be 7x9"):
        _kernels.decode(x, C[:, :4], offset, -1, None, 0.0, 1.0, lo, hi)
    with pytest.raises(ValueError, match="too short"):
        _kernels.decode(x[:3], None, None, -1, None, 0.0, 1.0, lo, hi)
    with pytest.raises(ValueError, match="a must have 9 entries"):
        _kernels.decode(x, None, None, -1, a[:2], 0.0, 1.0, lo, hi)


def _recorded_ticks(path) -> list:
    """The ticks handed to ``path.command`` from now on (the method wrapped on the instance)."""
    ticks, command = [], path.command

    def recorded(tick, letting_go=False):
        ticks.append(tick)
        return command(tick, letting_go)

    path.command = recorded
    return ticks


@pytest.mark.parametrize("law", ["D", "K"])
@pytest.mark.parametrize("contact", [False, True])
def test_each_formulation_decodes_as_its_three_maps(law, contact):
    """On real ticks of both laws and modes, limits binding on half of them: a formulation's
    compiled decode gives bit for bit the clipped ``torque_of``, ``force_of`` and the scale
    held to [0, 1] of the generic decode, at the QP's solution and at perturbed points; the
    command's torque is the decode of the controller's ``last_solution`` (also on a tick solved
    again in the resting order)."""
    import hqp_hybrid as hh
    from hqp_hybrid.formulation.base import TickProblem

    robot = hh.Robot.load("panda")
    x0 = robot.tool_pose(robot.q_home).translation
    table = hh.Plane(point=x0, normal=(0, 0, 1))
    rng = np.random.default_rng(8)
    seen = 0
    for trial in range(12):
        limits = 0.3 * robot.effort_limit if trial % 2 else None
        ctrl = hh.HybridController(
            robot, table, law=law, task="pose", torque_limits=limits,  # the law's gains
            qp=hh.QPOptions(fast_path=False),
        )  # fmt: skip
        q = robot.q_home + rng.normal(scale=0.05, size=robot.nq)
        v = rng.normal(scale=0.1, size=robot.nv)
        pose = robot.tool_pose(q)
        target = hh.Target(
            position=pose.translation + rng.normal(scale=0.03, size=3),
            rotation=pose.rotation,
            force=10.0,
        )
        wrench = np.array([0.0, 0.0, 12.0 if contact else 0.0, 0.0, 0.0, 0.0])
        path = ctrl._qp_path
        ticks = _recorded_ticks(path)
        cmd = ctrl.step(q, v, wrench, target)
        assert cmd.mode == ("contact" if contact else "free") and cmd.status == "qp"
        problem, x, bounds = path.last_problem, path.last_solution, ticks[-1].bounds
        for point in (x, x + rng.normal(scale=0.5, size=x.size)):
            got = problem.decode(point, bounds)
            want = TickProblem.decode(problem, point, bounds)
            assert got[0].tolist() == want[0].tolist(), trial
            assert got[1:] == want[1:], trial
        np.testing.assert_array_equal(cmd.tau, problem.decode(x, bounds)[0])
        seen += bool(cmd.active)
    assert seen >= 3  # some ticks bind
