"""The wrench conditioning and the force integral, tick by tick
(hqp_hybrid/sensing.py, hqp_hybrid/force_integral.py; docs/design.md#wrench-conditioning)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

import hqp_hybrid as hh
from hqp_hybrid.sensing import LowPass


@pytest.fixture(scope="module")
def panda():
    return hh.Robot.load("panda")


def table_at_tool(robot):
    x = robot.tool_pose(robot.q_home).translation
    return hh.Plane(point=x, normal=(0, 0, 1)), x


def tick(robot, x, f_n=10.0, force=10.0, height=0.0):
    """A still arm at home; the table ``height`` m below the tool centre."""
    wrench = np.array([0.0, 0.0, f_n, 0.0, 0.0, 0.0])
    target = hh.Target(position=x, force=force)
    return robot.q_home.copy(), np.zeros(robot.nv), wrench, target


def good_flags(cmd) -> bool:
    """No flag of the wrench conditioning (the integral may be frozen by a binding limit)."""
    return not [f for f in cmd.flags if f.startswith("wrench")]


def controller(robot, surface, **kw):
    return hh.HybridController(robot, surface, law="D", task="position", **kw)


# ---------------------------------------------------------------- the low-pass
@pytest.mark.parametrize("order", [1, 2])
def test_the_low_pass_is_scipys_filter_sample_by_sample(order):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 6))
    lp = LowPass(50.0, order, 1e-3)
    ours = np.array([lp(row) for row in x])
    b, a = signal.butter(order, 50.0, fs=1000.0)
    theirs = signal.lfilter(b, a, x, axis=0)
    assert np.abs(ours - theirs).max() < 1e-12


def test_the_stated_delay_is_the_lag_of_a_ramp():
    lp = LowPass(50.0, 1, 1e-3, channels=1)
    t = np.arange(2000) * 1e-3
    out = np.array([lp(np.array([v]))[0] for v in t])  # a ramp of 1/s
    lag = t[-1] - out[-1]  # s: the steady lag of a unit ramp is the low-frequency delay
    assert lag == pytest.approx(1.0 / (2 * np.pi * 50.0), rel=0.02)  # the RC value 3.18 ms
    assert lag == pytest.approx(lp.delay, rel=1e-3)


@pytest.mark.parametrize("order", [1, 2, 4])
def test_plain_float_samples_are_scipys_filter_too(order):
    """channels=0 (the force integral's f_d): floats in, floats out, the same recurrence; from
    a reset at x₀, scipy's filter started at its own steady state (lfilter_zi)."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=300)
    lp = LowPass(40.0, order, 1e-3, channels=0)
    lp.reset(x[0])
    ours = [lp(v) for v in x]
    assert all(type(y) is float for y in ours)
    sos = signal.butter(order, 40.0, fs=1000.0, output="sos")
    theirs, _ = signal.sosfilt(sos, x, zi=signal.sosfilt_zi(sos) * x[0])
    assert np.abs(np.array(ours) - theirs).max() < 1e-12
    lp.reset(3)  # an int is a sample too
    assert lp(3) == pytest.approx(3.0, abs=1e-12)


def test_reset_puts_the_filter_in_steady_state():
    lp = LowPass(30.0, 2, 1e-3)
    x = np.arange(6.0)
    lp.reset(x)
    for _ in range(5):
        assert np.allclose(lp(x), x, atol=1e-12)


# ---------------------------------------------------------------- hold-last, outliers, stale
def test_a_short_nan_holds_the_last_estimate_then_the_safe_command(panda):
    surface, x = table_at_tool(panda)
    ctrl = controller(panda, surface)
    good = ctrl.step(*tick(panda, x, f_n=9.0))
    assert good.mode == "contact" and good.f_n == pytest.approx(9.0)
    q, v, _, target = tick(panda, x)
    nan = np.full(6, np.nan)
    held = [ctrl.step(q, v, nan, target) for _ in range(30)]  # hold_time 30 ms = 30 ticks
    for cmd in held:
        assert cmd.status != "safe" and cmd.fault == "nonfinite_wrench"
        assert "wrench_held" in cmd.flags and cmd.f_n == pytest.approx(9.0)
        assert np.allclose(cmd.tau, held[0].tau, atol=1e-9)  # pressing as before
    lost = ctrl.step(q, v, nan, target)
    assert lost.status == "safe" and lost.fault == "nonfinite_wrench"
    assert "wrench_lost" in lost.flags


def test_an_outlier_is_not_believed_for_a_few_ticks(panda):
    surface, x = table_at_tool(panda)
    ctrl = controller(panda, surface)
    q, v, wrench, target = tick(panda, x, f_n=10.0)
    ctrl.step(q, v, wrench, target)
    spike = wrench + np.array([0.0, 0.0, 50.0, 0, 0, 0])
    limit = hh.SensingOptions().outlier_ticks
    for k in range(limit):
        cmd = ctrl.step(q, v, spike + 1e-6 * k, target)  # a live sensor: never twice the same
        assert "wrench_outlier" in cmd.flags and cmd.f_n == pytest.approx(10.0)
        assert cmd.mode == "contact"
    believed = ctrl.step(q, v, spike, target)  # a real step after outlier_ticks
    assert good_flags(believed) and believed.f_n == pytest.approx(60.0)
    assert good_flags(ctrl.step(q, v, spike + 1e-3, target))


@pytest.mark.parametrize("below", [0.0, 0.02])
def test_an_impact_where_a_touchdown_is_possible_is_believed_at_once(panda, below):
    """In free mode a 40 N jump with the table at the tool (within ``free_distance``) is the
    touchdown's impact: believed on its first tick, contact mode at once. With the table 2 cm
    below, contact is impossible per the model: the same jump is an outlier."""
    x = panda.tool_pose(panda.q_home).translation
    surface = hh.Plane(point=x - np.array([0.0, 0.0, below]), normal=(0, 0, 1))
    ctrl = controller(panda, surface)
    q, v, _, target = tick(panda, x, force=10.0)
    for k in range(5):  # free, a live sensor near zero
        cmd = ctrl.step(q, v, np.array([0.0, 0.0, 1e-4 * k, 0, 0, 0]), target)
        assert cmd.mode == "free" and good_flags(cmd)
    cmd = ctrl.step(q, v, np.array([0.0, 0.0, 40.0, 0, 0, 0]), target)
    if below == 0.0:
        assert good_flags(cmd) and cmd.f_n == pytest.approx(40.0) and cmd.mode == "contact"
    else:
        assert "wrench_outlier" in cmd.flags and cmd.mode == "free"
        assert cmd.f_n == pytest.approx(0.0, abs=1e-3)


def test_identical_readings_in_contact_are_a_stale_stream(panda):
    surface, x = table_at_tool(panda)
    ctrl = controller(panda, surface, sensing=hh.SensingOptions(stale_ticks=3))
    q, v, wrench, target = tick(panda, x, f_n=10.0)
    first = ctrl.step(q, v, wrench, target)
    second = ctrl.step(q, v, wrench, target)
    third = ctrl.step(q, v, wrench, target)
    assert first.flags == () and second.flags == ()
    assert "wrench_stale" in third.flags and third.fault == "stale_wrench"
    fresh = ctrl.step(q, v, wrench + 0.01, target)
    assert fresh.flags == () and fresh.fault is None


def test_unrelated_states_pass_the_reading_as_it_is(panda):
    """A tick whose q does not follow from the last one restarts the conditioning: no filter,
    no outlier test (the exactness tests feed such ticks)."""
    surface, x = table_at_tool(panda)
    ctrl = controller(panda, surface)
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = panda.q_home + rng.normal(scale=0.05, size=7)
        f_n = float(rng.uniform(0.0, 80.0))
        cmd = ctrl.step(q, np.zeros(7), np.array([0, 0, f_n, 0, 0, 0]), hh.Target(x, force=5.0))
        normal = surface.normal(panda.tool_pose(q).translation)
        assert cmd.f_n == pytest.approx(f_n * normal[2]) and good_flags(cmd)


# ---------------------------------------------------------------- bias and noise
def test_the_bias_is_learned_where_contact_is_impossible_and_tare_sets_it(panda):
    x = panda.tool_pose(panda.q_home).translation
    table = hh.Plane(point=x - [0, 0, 0.02], normal=(0, 0, 1))  # 2 cm below: no contact
    options = hh.SensingOptions(bias_time=0.05)
    ctrl = controller(panda, table, sensing=options)
    q, v, _, target = tick(panda, x, force=0.0)
    offset = np.array([0.3, -0.2, 1.0, 0.0, 0.0, 0.01])
    for _ in range(300):
        cmd = ctrl.step(q, v, offset, target)
    # the first tick starts the filter at the reading; the bias, from 0, is learned from the
    # second tick on: b = (1 − (1 − α)^299) · offset after 300 ticks
    alpha = 1e-3 / (0.05 + 1e-3)
    expected = (1 - (1 - alpha) ** 299) * offset
    assert np.allclose(ctrl.sensor_bias, expected, atol=1e-9)
    assert cmd.mode == "free" and abs(cmd.f_n) < 0.01  # (1 − α)^299 = 0.0024 left
    ctrl.step(q, v, offset + np.array([0, 0, 0.5, 0, 0, 0]), target)
    ctrl.tare()  # the filtered reading: the filter's steady state at 1.0 N, then one 1.5 N sample
    b, a = signal.butter(1, 50.0, fs=1000.0)
    zi = signal.lfilter_zi(b, a) * 1.0
    smoothed, _ = signal.lfilter(b, a, [1.5], zi=zi)
    assert ctrl.sensor_bias[2] == pytest.approx(smoothed[0], abs=1e-9)


def test_no_learning_in_reach_of_the_surface(panda):
    surface, x = table_at_tool(panda)  # the tool touches it: contact possible
    ctrl = controller(panda, surface)
    q, v, _, target = tick(panda, x, force=0.0)
    for _ in range(200):
        ctrl.step(q, v, np.array([0.0, 0.0, 0.5, 0, 0, 0]), target)
    assert np.all(ctrl.sensor_bias == 0.0)


def test_noise_raises_the_contact_threshold(panda):
    x = panda.tool_pose(panda.q_home).translation
    table = hh.Plane(point=x - [0, 0, 0.02], normal=(0, 0, 1))
    ctrl = controller(panda, table)
    q, v, _, target = tick(panda, x, force=0.0)
    rng = np.random.default_rng(3)
    modes = []
    for _ in range(3000):
        noise = np.r_[rng.normal(scale=1.0, size=3), np.zeros(3)]
        modes.append(ctrl.step(q, v, noise, target).mode)
    assert "contact" not in modes[500:]  # the learned σ ≈ 0.4 N sets the threshold to ≈ 2 N
    assert ctrl.contact.threshold > 1.5


# ---------------------------------------------------------------- the force integral
def test_the_integral_grows_at_ki_times_the_error_and_is_bounded(panda):
    surface, x = table_at_tool(panda)
    gains = hh.Gains(kp=3950, kd=126, kf=1, dn=0, kr=0, kw=0, kq=10, dq=4, ct=1, ki=100.0)
    options = hh.IntegralOptions(limit=0.5, settle_time=0.0)
    ctrl = controller(panda, surface, gains=gains, integral=options, sensing=None)
    q, v, wrench, target = tick(panda, x, f_n=9.0, force=10.0)
    values = []
    for _ in range(100):
        cmd = ctrl.step(q, v, wrench, target)
        values.append(ctrl.force_integral)
    assert values[0] == pytest.approx(100.0 * 1.0 * 1e-3)
    assert values[3] == pytest.approx(4 * 0.1)
    assert max(values) == pytest.approx(0.5)  # the anti-windup bound
    assert cmd.f_star == pytest.approx(10.0 + 1.0 * 1.0 + 0.5)  # f_d + k_f e + I
    free = ctrl.step(q, v, np.zeros(6), hh.Target(x, force=0.0))
    assert free.mode == "free" and ctrl.force_integral == 0.0


def test_the_integral_is_frozen_while_a_limit_binds(panda):
    surface, x = table_at_tool(panda)
    gains = hh.Gains(kp=3950, kd=126, kf=1, dn=0, kr=0, kw=0, kq=10, dq=4, ct=1, ki=100.0)
    ctrl = controller(
        panda,
        surface,
        gains=gains,
        sensing=None,
        integral=hh.IntegralOptions(settle_time=0.0),
        max_force=5.0,  # f* = 12 N > 5 N: the f_max side binds every tick
    )
    q, v, wrench, target = tick(panda, x, f_n=8.0, force=10.0)
    for _ in range(20):
        cmd = ctrl.step(q, v, wrench, target)
        assert "integral_frozen" in cmd.flags
    assert ctrl.force_integral == 0.0


# ---------------------------------------------------------------- settings
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(cutoff_hz=np.nan), "sensing.cutoff_hz"),
        (dict(cutoff_hz=-5.0), "sensing.cutoff_hz"),
        (dict(order=3), "sensing.order"),
        (dict(hold_time=-0.01), "sensing.hold_time"),
        (dict(outlier_force=0.0), "sensing.outlier_force"),
        (dict(stale_ticks=1), "sensing.stale_ticks"),
        (dict(free_distance=-1e-3), "sensing.free_distance"),
        (dict(bias_time=np.inf), "sensing.bias_time"),
        (dict(noise_margin=-1.0), "sensing.noise_margin"),
    ],
)
def test_bad_sensing_settings_name_the_setting(kwargs, match):
    with pytest.raises(ValueError, match=match):
        hh.SensingOptions(**kwargs)


def test_inconsistent_settings_are_refused(panda):
    surface, _ = table_at_tool(panda)
    with pytest.raises(ValueError, match=r"sensing.hold_time.*shorter than one tick"):
        controller(panda, surface, sensing=hh.SensingOptions(hold_time=5e-4))
    with pytest.raises(ValueError, match=r"sensing.cutoff_hz must be below half"):
        controller(panda, surface, sensing=hh.SensingOptions(cutoff_hz=600.0))
    with pytest.raises(ValueError, match=r"integral\.limit"):
        hh.IntegralOptions(limit=-1.0)
    with pytest.raises(ValueError, match=r"gains\.ki"):
        hh.Gains(ki=np.nan)


# ---------------------------------------------------------------- the contact-loss policy
def test_a_lost_contact_is_searched_along_minus_nu_at_bounded_speed_and_depth(panda):
    from hqp_hybrid.contact_loss import ContactLossPolicy

    options = hh.ContactLossOptions(speed=0.01, depth=0.003, guard=0.002)
    policy = ContactLossPolicy(options, 1e-3)
    nu = np.array([0.0, 0.0, 1.0])
    x = np.zeros(3)
    target = hh.Target(position=np.array([0.01, 0.0, 0.0]), force=10.0)
    args = (np.zeros(6), x, nu, (0.0, 0.0))
    first = policy.adjust(target, *args, (True, False), 1.0)  # contact → free: lost
    assert "contact_lost" in first.flags and policy.searching
    heights = [first.target.position[2]]
    for _ in range(900):  # 300 ticks down to −3 mm, 500 up to +2 mm, then down again
        out = policy.adjust(target, *args, (False, False), 1.0)
        heights.append(out.target.position[2])
        assert out.target.position[0] == pytest.approx(0.01)  # the tangential target stays
    steps = np.diff(heights)
    assert np.abs(steps).max() <= 0.01 * 1e-3 + 1e-12  # 10 mm/s at most
    assert min(heights) == pytest.approx(-0.003) and max(heights[300:]) == pytest.approx(0.002)
    assert "surface_missing" in out.flags
    touched = policy.adjust(target, *args, (False, True), 1.0)  # re-touch: f_d ramps
    assert not policy.searching and touched.target.force == pytest.approx(1.0)
    later = [policy.adjust(target, *args, (True, True), 1.0).target.force for _ in range(250)]
    assert np.all(np.diff(later) >= 0) and later[-1] == 10.0 and later[100] < 10.0
    free = policy.adjust(hh.Target(position=x, force=0.5), *args, (True, False), 1.0)
    assert free.flags == ()  # f_d at or below the threshold: nothing asked, nothing lost


def test_an_unknown_face_is_not_pushed_into(panda):
    from hqp_hybrid.contact_loss import ContactLossPolicy

    policy = ContactLossPolicy(hh.ContactLossOptions(), 1e-3)
    nu = np.array([0.0, 0.0, 1.0])
    x = np.zeros(3)
    wall = np.array([-12.0, 0.0, 10.0, 0.0, 0.0, 0.0])  # 12 N back from a wall at +x
    target = hh.Target(position=np.array([0.02, 0.01, 0.0]), velocity=np.array([0.05, 0, 0]))
    out = policy.adjust(target, wall, x, nu, (0.0, 0.0), (True, True), 1.0)
    assert "unknown_face" in out.flags
    assert out.target.position[0] == pytest.approx(0.0) and out.target.position[1] == 0.01
    assert out.target.velocity[0] == pytest.approx(0.0)
    assert out.wrench[0] == pytest.approx(0.0) and out.wrench[2] == pytest.approx(10.0)
    friction = np.array([-2.0, 0.0, 10.0, 0.0, 0.0, 0.0])  # μ = 0.2: the table's own
    calm = ContactLossPolicy(hh.ContactLossOptions(), 1e-3)
    assert calm.adjust(target, friction, x, nu, (0.0, 0.0), (True, True), 1.0).flags == ()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(speed=0.0), r"contact_loss\.speed"),
        (dict(depth=-1e-3), r"contact_loss\.depth"),
        (dict(guard=np.nan), r"contact_loss\.guard"),
        (dict(face_angle=90.0), r"contact_loss\.face_angle"),
        (dict(retouch_time=-1.0), r"contact_loss\.retouch_time"),
        (dict(depth=0.0, guard=0.0), r"contact_loss\.depth and contact_loss\.guard"),
    ],
)
def test_bad_contact_loss_settings_name_the_setting(kwargs, match):
    with pytest.raises(ValueError, match=match):
        hh.ContactLossOptions(**kwargs)


# ---------------------------------------------------------------- the surface-normal estimate
def test_the_normal_estimate_removes_friction_along_the_motion():
    from hqp_hybrid.normal_estimate import NormalEstimator

    tilt = np.radians(5.0)
    real = np.array([np.sin(tilt), 0.0, np.cos(tilt)])  # the real table, 5° off the model's z
    model = np.array([0.0, 0.0, 1.0])
    est = NormalEstimator(hh.NormalEstimateOptions(time_constant=0.01), 1e-3)
    assert est.update(real * 10.0, np.zeros(3), model, in_contact=False) is None
    for k in range(200):
        direction = np.array([np.cos(0.03 * k), np.sin(0.03 * k), 0.0])
        v = direction - (direction @ real) * real  # sliding on the real surface
        v *= 0.1 / np.linalg.norm(v)
        force = 10.0 * real - 2.0 * v / np.linalg.norm(v)  # normal force plus friction μ = 0.2
        est.update(force, v, model, in_contact=True)
    assert np.allclose(est.estimate, real, atol=1e-9)
    assert est.angle(model) == pytest.approx(5.0, abs=1e-6)
    narrow = NormalEstimator(hh.NormalEstimateOptions(max_angle=2.0), 1e-3)
    narrow.update(10.0 * real, np.zeros(3), model, in_contact=True)
    assert narrow.angle(model) == pytest.approx(2.0, abs=1e-9)  # clamped to the bound
    with pytest.raises(ValueError, match=r"normal_estimate\.max_angle"):
        hh.NormalEstimateOptions(max_angle=95.0)


def test_the_controller_reports_its_normal_estimate(panda):
    surface, x = table_at_tool(panda)
    ctrl = controller(panda, surface, normal_estimate=hh.NormalEstimateOptions())
    assert ctrl.normal_estimate is None
    ctrl.step(*tick(panda, x, f_n=10.0))
    assert np.allclose(ctrl.normal_estimate, [0.0, 0.0, 1.0])
    assert controller(panda, surface).normal_estimate is None  # off by default


def test_the_integral_compares_with_f_d_through_the_same_low_pass():
    from hqp_hybrid.force_integral import ForceIntegral

    options = hh.IntegralOptions(settle_time=0.0, limit=100.0)
    fi = ForceIntegral(100.0, options, 1e-3, lowpass=(50.0, 1))
    fi.update(10.0, 10.0, True, False)  # the filter starts at the first f_d: no error
    assert abs(fi.value) < 1e-12
    b, a = signal.butter(1, 50.0, fs=1000.0)
    zi = signal.lfilter_zi(b, a) * 10.0
    ramp = 10.0 + 0.01 * np.arange(1, 51)  # f_d ramps; f_n follows the same filter exactly
    filtered, _ = signal.lfilter(b, a, ramp, zi=zi)
    for f_d, f_n in zip(ramp, filtered, strict=True):
        fi.update(float(f_d), float(f_n), True, False)
    assert abs(fi.value) < 1e-9  # the lag of the ramp is not integrated
    fi.update(20.0, 0.0, True, True)  # frozen
    assert abs(fi.value) < 1e-9
