"""The planned speed profile (``hqp_hybrid.timing``): its joint path reaches the path, the
torque at the planned rate (recomputed with pinocchio's full inverse dynamics) stays within the
limits and meets the margin where the rate is bounded, the rate slows before a hard stretch,
nothing changes when the limits carry the nominal timing, and bad input is named."""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest

import hqp_hybrid as hh
from hqp_hybrid.paths import Circle, PathFollower, SurfaceTrajectory

ROBOT = hh.Robot.load("panda")
TIP = ROBOT.tool_pose(ROBOT.q_home)
TABLE = hh.Plane(point=TIP.translation, normal=(0, 0, 1))
FORCE = 10.0


def trajectory(freq: float = 2.0, duration: float = 2.0) -> SurfaceTrajectory:
    return SurfaceTrajectory(
        TABLE, Circle(0.05, freq), TIP.translation, duration=duration, rotation0=TIP.rotation
    )


@cache
def profile(cap: float, freq: float = 2.0) -> hh.SpeedProfile:
    return hh.SpeedProfile.plan(
        ROBOT, cap * ROBOT.effort_limit, trajectory(freq), ROBOT.q_home, FORCE
    )


def inverse_dynamics(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """τ = rnea(q, q̇, q̈) − J_vᵀ ν f_d: the arm's torque while it presses with f_d."""
    data = ROBOT.model.createData()
    J = pin.computeFrameJacobian(
        ROBOT.model, data, q, ROBOT.tool_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )
    return pin.rnea(ROBOT.model, data, q, dq, ddq) - J[:3].T @ (FORCE * np.array([0, 0, 1.0]))


def test_the_joint_path_puts_the_tool_on_the_trajectory() -> None:
    p, traj = profile(0.4), trajectory()
    data = ROBOT.model.createData()
    for k in range(0, len(p.sigma), 20):
        pin.framesForwardKinematics(ROBOT.model, data, p.q[k])
        placement = data.oMf[ROBOT.tool_frame_id]
        sample = traj.sample(float(p.sigma[k]))
        assert np.linalg.norm(placement.translation - sample.position) < 1e-6
        assert np.linalg.norm(pin.log3(placement.rotation.T @ sample.rotation)) < 1e-6


def test_the_planned_rate_keeps_the_torque_within_the_margin_and_uses_it() -> None:
    """At the planned rate r (σ̇ = r, σ̈ = u = r r'), τ from the full inverse dynamics stays
    within the limits; where the rate is bounded, the path's part of it at r_max (with the rate
    change the bound was made with) reaches the margin's share of the headroom on some joint."""
    options = hh.TimingOptions()
    p = profile(0.4)
    limit = 0.4 * ROBOT.effort_limit
    step = p.sigma[1] - p.sigma[0]
    dq = np.gradient(p.q, step, axis=0)
    ddq = np.gradient(dq, step, axis=0)
    slope = np.gradient(p.rate, step)
    bounded = 0
    for k in range(1, len(p.sigma) - 1):
        r, u = p.rate[k], p.rate[k] * slope[k]
        tau = inverse_dynamics(p.q[k], r * dq[k], r * r * ddq[k] + u * dq[k])
        assert np.all(np.abs(tau) <= limit + 1e-6), (k, tau / limit)
        if p.rate_max[k] < 0.999 and not p.starved[k]:
            static = inverse_dynamics(p.q[k], 0 * dq[k], 0 * dq[k])
            rm = p.rate_max[k]
            u = p.rate_change[k]
            part = inverse_dynamics(p.q[k], rm * dq[k], rm * rm * ddq[k] + u * dq[k]) - static
            room = np.where(part > 0, limit - static, -limit - static) * options.margin
            used = float(np.max(part / room))
            assert used == pytest.approx(1.0, abs=1e-6), (k, used)
            bounded += 1
    assert bounded > 50  # the case binds on much of the circle


def test_the_rate_slows_before_the_hard_stretch_within_its_deceleration() -> None:
    options = hh.TimingOptions()
    p = profile(0.4)
    step = p.sigma[1] - p.sigma[0]
    x = p.rate**2
    assert np.all(x[:-1] - x[1:] <= 2 * options.decel * step + 1e-12)  # falls at decel at most
    assert np.all(x[1:] - x[:-1] <= 2 * options.accel * step + 1e-12)  # rises at accel at most
    assert np.all(p.rate <= p.rate_max + 1e-12) and np.all(p.rate >= options.floor)
    first = int(np.argmax(p.rate_max < 0.999))  # where the limits first bind
    assert first > 0 and p.rate_max[first - 1] >= 0.999
    assert p.rate[first - 1] < p.rate_max[first - 1] - 1e-3  # already slowing before it
    assert p.duration > p.nominal_duration


def test_nothing_binding_nothing_changes() -> None:
    p = profile(1.0)
    assert np.all(p.rate == 1.0) and not p.starved.any()
    assert p.duration == pytest.approx(p.nominal_duration)
    traj = trajectory()
    plain = PathFollower(traj, FORCE, time_scaling=True)
    planned = PathFollower(traj, FORCE, time_scaling=True, profile=p)
    for _ in range(700):
        a, b = plain.target(), planned.target()
        assert np.array_equal(a.velocity, b.velocity)
        assert np.array_equal(a.acceleration, b.acceleration)
        plain.advance(1e-3, 0.9)
        planned.advance(1e-3, 0.9)
    assert plain.progress == planned.progress


def test_where_the_static_torque_is_beyond_the_limits_it_is_flagged_and_passed() -> None:
    """Starved points (the static torque alone beyond a limit, recomputed here) are flagged;
    by default the path passes them with the reserve's share of the limit for its dynamics,
    with ``reserve=0`` it crawls through them at the floor."""
    p = profile(0.24)
    assert p.starved.any() and not p.starved.all()
    limit = 0.24 * ROBOT.effort_limit
    for k in range(0, len(p.sigma), 10):
        static = inverse_dynamics(p.q[k], np.zeros(ROBOT.nv), np.zeros(ROBOT.nv))
        assert p.starved[k] == bool(np.any(np.abs(static) >= limit)), k
    options = hh.TimingOptions()
    step = p.sigma[1] - p.sigma[0]
    dq = np.gradient(p.q, step, axis=0)
    ddq = np.gradient(dq, step, axis=0)
    checked = 0
    for k in np.flatnonzero(p.starved & (p.rate_max > 0))[::3]:  # 0: the rate change alone
        rm, u = p.rate_max[k], p.rate_change[k]
        static = inverse_dynamics(p.q[k], 0 * dq[k], 0 * dq[k])
        part = inverse_dynamics(p.q[k], rm * dq[k], rm * rm * ddq[k] + u * dq[k]) - static
        room = np.where(
            part > 0,
            np.maximum(limit - static, options.reserve * limit),
            np.minimum(-limit - static, -options.reserve * limit),
        )
        assert np.max(part / (options.margin * room)) <= 1.0 + 1e-6, k
        checked += 1
    assert checked > 10
    crawl = hh.SpeedProfile.plan(
        ROBOT, limit, trajectory(), ROBOT.q_home, FORCE, options=hh.TimingOptions(reserve=0.0)
    )
    assert np.array_equal(crawl.starved, p.starved)
    assert np.all(crawl.rate[crawl.starved] == pytest.approx(options.floor))
    assert p.rate[p.starved].mean() > 1.2 * options.floor  # passed, not crawled
    assert crawl.duration > 1.2 * p.duration
    follower = PathFollower(trajectory(), FORCE, time_scaling=True, profile=p)
    follower.progress = float(p.sigma[int(np.argmax(p.starved))])
    assert follower.starved
    follower.progress = float(p.sigma[int(np.argmin(p.starved))])
    assert not follower.starved


def test_the_follower_advances_by_the_planned_rate_times_the_scale() -> None:
    """σ̇ = r(σ)·s; the target's velocity r x'(σ) and acceleration s r (r x'' + r' x')."""
    p, traj = profile(0.4), trajectory()
    follower = PathFollower(traj, FORCE, time_scaling=True, profile=p)
    sigma, lowest = 0.0, 1.0
    for _ in range(1500):
        r_before = p.rate_at(sigma)
        lowest = min(lowest, 0.5 * r_before)
        follower.advance(1e-3, 0.5)
        sigma += 0.5 * r_before * 1e-3
        assert follower.progress == pytest.approx(sigma, abs=1e-12)
        assert follower.rate == pytest.approx(0.5 * r_before)
        target, sample = follower.target(), traj.sample(sigma)
        r, slope = p.rate_at(sigma), p.slope_at(sigma)
        assert np.allclose(target.velocity, r * sample.velocity, rtol=0, atol=1e-12)
        expected = 0.5 * r * (r * sample.acceleration + slope * sample.velocity)
        assert np.allclose(target.acceleration, expected, rtol=0, atol=1e-12)
    assert p.min_rate < 0.9 and sigma < 0.75  # the stretch slowed: 1.5 s went 0.75 s at most
    assert follower.min_scale == pytest.approx(lowest)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        (dict(margin=0.0), "margin"),
        (dict(margin=1.5), "margin"),
        (dict(decel=-1.0), "decel"),
        (dict(accel=np.nan), "accel"),
        (dict(floor=0.0), "floor"),
        (dict(floor=2.0), "floor"),
        (dict(step=0.0), "step"),
        (dict(reserve=-0.1), "reserve"),
        (dict(reserve=1.0), "reserve"),
    ],
)
def test_bad_timing_options_name_the_argument(options: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        hh.TimingOptions(**options)


def test_bad_plans_and_followers_name_the_argument() -> None:
    traj = trajectory()
    limit = ROBOT.effort_limit
    with pytest.raises(ValueError, match="torque_limits"):
        hh.SpeedProfile.plan(ROBOT, limit[:3], traj, ROBOT.q_home, FORCE)
    with pytest.raises(ValueError, match="torque_limits"):
        hh.SpeedProfile.plan(ROBOT, 0 * limit, traj, ROBOT.q_home, FORCE)
    with pytest.raises(ValueError, match="q"):
        hh.SpeedProfile.plan(ROBOT, limit, traj, np.full(ROBOT.nq, np.nan), FORCE)
    with pytest.raises(ValueError, match="force"):
        hh.SpeedProfile.plan(ROBOT, limit, traj, ROBOT.q_home, -1.0)
    far = hh.Plane(point=(2.0, 0.0, 0.1), normal=(0, 0, 1))
    away = SurfaceTrajectory(far, Circle(0.05, 1.0), (2.0, 0.0, 0.1), duration=2.0)
    with pytest.raises(ValueError, match="trajectory: the arm cannot reach"):
        hh.SpeedProfile.plan(ROBOT, limit, away, ROBOT.q_home, FORCE)
    with pytest.raises(TypeError, match="trajectory must be a SurfaceTrajectory"):
        hh.SpeedProfile.plan(ROBOT, limit, Circle(0.05, 1.0), ROBOT.q_home, FORCE)
    with pytest.raises(TypeError, match="options must be TimingOptions"):
        hh.SpeedProfile.plan(ROBOT, limit, traj, ROBOT.q_home, FORCE, options={"margin": 0.5})
    p = profile(1.0)
    with pytest.raises(ValueError, match=r"profile.*time_scaling"):
        PathFollower(traj, FORCE, profile=p)
    with pytest.raises(ValueError, match="profile: planned for a path of"):
        PathFollower(trajectory(duration=3.0), FORCE, time_scaling=True, profile=p)


def test_a_scenario_names_a_bad_timing() -> None:
    from hqp_hybrid.sim import Scenario

    with pytest.raises(TypeError, match="timing must be TimingOptions or None"):
        Scenario(time_scaling=True, timing={"margin": 0.6})
    assert Scenario(time_scaling=True).timing == hh.TimingOptions()
