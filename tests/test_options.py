"""The controller's option objects: each one taken, each invalid value and contradiction refused
with an error naming the argument, defaults that are safe, and setters that take effect."""

from __future__ import annotations

import numpy as np
import pytest

import hqp_hybrid as hh
from hqp_hybrid.errors import HqpHybridError


@pytest.fixture(scope="module")
def panda():
    return hh.Robot.load("panda")


@pytest.fixture(scope="module")
def setup(panda):
    tip = panda.tool_pose(panda.q_home)
    table = hh.Plane(point=tip.translation, normal=(0, 0, 1))
    target = hh.Target(position=tip.translation, rotation=tip.rotation, force=10.0)
    return table, target


def tick(panda, target, f_n=9.5, v=None):
    v = np.zeros(panda.nv) if v is None else v
    return panda.q_home, v, np.array([0.0, 0.0, f_n, 0.0, 0.0, 0.0]), target


@pytest.mark.parametrize(
    "options",
    [
        dict(priorities=hh.Strict(order=("motion", "force", "posture"))),
        dict(priorities=hh.Weighted(weights={"force": 1e3, "motion": 10.0, "posture": 1.0})),
        dict(qp=hh.QPOptions(backend="proxqp", fast_path=False)),
        dict(qp=hh.QPOptions(settings=hh.SolverSettings(max_iter=50, equality_first=False))),
        dict(contact=hh.ContactOptions(threshold=2.0, release_ratio=0.25)),
        dict(safety=hh.SafetyOptions(force_tolerance=1.0, safe_damping=5.0, max_error=0.01)),
        dict(supervisor=hh.Supervisor(enter_ticks=3)),
        dict(limits=[hh.TorqueRateLimit(1000.0), hh.JointLimits(horizon=0.05)]),
    ],
)
def test_each_option_object_is_taken(panda, setup, options):
    table, target = setup
    ctrl = hh.HybridController(panda, table, **options)
    cmd = ctrl.step(*tick(panda, target))
    assert np.isfinite(cmd.tau).all() and cmd.fault is None
    for name, value in options.items():
        assert getattr(ctrl.config, name) == (tuple(value) if name == "limits" else value)


def test_options_reach_the_tick(panda, setup):
    table, target = setup
    # sensing=None: the reading as it is (the low-pass would smooth the step from 9.5 to 12.5 N)
    ctrl = hh.HybridController(
        panda, table, contact=hh.ContactOptions(threshold=12.0), sensing=None
    )
    assert ctrl.step(*tick(panda, target, f_n=9.5)).mode == "free"  # below 12 N: not yet
    assert ctrl.step(*tick(panda, target, f_n=12.5)).mode == "contact"
    cmd = hh.HybridController(panda, table, qp=hh.QPOptions(fast_path=False)).step(
        *tick(panda, target)
    )
    assert cmd.status == "qp"
    assert hh.HybridController(panda, table).step(*tick(panda, target)).status == "fast_path"


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(solver="closed-form", supervisor=hh.Supervisor()), ValueError, "supervisor"),
        (dict(solver="closed-form", qp=hh.QPOptions()), ValueError, "qp applies to"),
        (dict(solver="closed-form", priorities="weighted"), ValueError, "priorities"),
        (
            dict(solver="closed-form", limits=[hh.TorqueRateLimit(1e3), hh.JointLimits()]),
            ValueError,
            r"limits\[1\]: JointLimits bounds q̈",
        ),
        (
            dict(contact_threshold=2.0, contact=hh.ContactOptions()),
            ValueError,
            "contact_threshold and contact",
        ),
        (dict(limits=[hh.TorqueLimit(np.ones(7))]), ValueError, r"limits\[0\].*torque_limits="),
        (dict(limits=["rate"]), TypeError, r"limits\[0\] must be a Limit"),
        (dict(limits=[hh.TorqueRateLimit(np.ones(3))]), ValueError, r"rate must be a scalar"),
        (dict(gains={"kp": 1.0}), TypeError, "gains must be a Gains"),
        (dict(qp="daqp"), TypeError, "qp must be a QPOptions"),
        (dict(safety=hh.QPOptions()), TypeError, "safety must be a SafetyOptions"),
        (dict(qp=hh.QPOptions(backend="qpsolvers:nope")), ValueError, "nope"),
        (dict(dt=0.0), ValueError, "dt must be finite and > 0"),
        (dict(priorities="lexicographic"), ValueError, "priorities must be"),
        (dict(q_posture=np.full(7, np.nan)), ValueError, "q_posture must be finite"),
    ],
)
def test_invalid_combinations_raise_naming_the_argument(panda, setup, kwargs, error, match):
    table, _ = setup
    with pytest.raises(error, match=match) as info:
        hh.HybridController(panda, table, **kwargs)
    assert isinstance(info.value, HqpHybridError)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: hh.Strict(order=("force", "motion")), "order must be a permutation"),
        (lambda: hh.Weighted(weights={"force": 1.0}), "weights must give a weight"),
        (lambda: hh.Weighted(weights={"force": 1, "motion": -1, "posture": 1}), "weights"),
        (lambda: hh.ContactOptions(threshold=0.0), "contact_threshold must be"),
        (lambda: hh.ContactOptions(release_ratio=1.0), r"release_ratio must lie in \(0, 1\)"),
        (lambda: hh.ContactOptions(rest_height=-1e-3), "rest_height must be"),
        (lambda: hh.ContactOptions(rest_height=np.nan), "rest_height must be"),
        (lambda: hh.SafetyOptions(max_error=-1.0), "max_error must be"),
        (lambda: hh.SafetyOptions(safe_damping=np.inf), "safe_damping must be"),
        (lambda: hh.QPOptions(fast_path="yes"), "fast_path must be a bool"),
        (lambda: hh.JointLimits(horizon=0.0), "horizon must be"),
        (lambda: hh.TorqueRateLimit(-5.0), "rate must be positive"),
        (lambda: hh.ForceLimit(np.nan), "max_force must be"),
    ],
)
def test_option_objects_check_their_values(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def test_unknown_backend_is_a_value_error_naming_it(panda, setup):
    table, _ = setup
    with pytest.raises(ValueError, match="osqp"):
        hh.HybridController(panda, table, qp=hh.QPOptions(backend="qpsolvers:osqp"))
    with pytest.raises(hh.SolverNotFound, match="valid names"):
        hh.HybridController(panda, table, qp=hh.QPOptions(backend="gurobi"))


def test_the_defaults_are_safe_on_one_tick(panda, setup):
    """The textbook law-K set (k_f = 50) asked f* = 35 N for f_d = 10 N at f_n = 9.5 N; the
    default controller (law D, its measured gains, k_f = 1) asks f_d + 1·0.5 N."""
    table, target = setup
    ctrl = hh.HybridController(panda, table)
    assert (ctrl.law, ctrl.task, ctrl.solver) == ("D", "pose", "qp")
    assert ctrl.gains == hh.DEFAULT_GAINS["D"]
    cmd = ctrl.step(*tick(panda, target))
    assert cmd.f_star == pytest.approx(10.0 + 1.0 * (10.0 - 9.5))
    assert np.all(np.abs(cmd.tau) <= panda.effort_limit)
    assert hh.HybridController(panda, table, law="K").gains == hh.DEFAULT_GAINS["K"]


def test_setters_take_effect_and_properties_are_read_only(panda, setup):
    table, target = setup
    ctrl = hh.HybridController(panda, table, solver="closed-form")
    with pytest.raises(ValueError, match="read-only"):
        ctrl.torque_limits[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        ctrl.q_posture[0] = 1.0
    before = ctrl.step(*tick(panda, target))
    ctrl.set_torque_limits(0.05 * panda.effort_limit)
    capped = ctrl.step(*tick(panda, target))
    assert np.all(np.abs(capped.tau) <= 0.05 * panda.effort_limit + 1e-12)
    assert capped.status == "clipped" and before.status == "closed_form"
    # the safe command obeys the new limits too
    nan_q = np.full(panda.nq, np.nan)
    safe = ctrl.step(nan_q, np.zeros(panda.nv), np.zeros(6), target)
    assert safe.fault == "nonfinite_q"
    assert np.all(np.abs(safe.tau) <= 0.05 * panda.effort_limit + 1e-12)
    # gains: f* follows the new k_f
    ctrl.set_torque_limits(panda.effort_limit)
    ctrl.set_gains(hh.Gains(kf=3.0))
    assert ctrl.step(*tick(panda, target)).f_star == pytest.approx(10.0 + 3.0 * 0.5)
    # posture: a new q₀ changes the null-space torque (law D, 7 joints, pose task)
    ref = ctrl.step(*tick(panda, target)).tau
    q0 = panda.q_home.copy()
    q0[2] += 0.3
    ctrl.set_posture(q0)
    assert np.abs(ctrl.step(*tick(panda, target)).tau - ref).max() > 1e-3
    with pytest.raises(ValueError, match=r"q_posture must have shape \(7,\)"):
        ctrl.set_posture(np.zeros(3))
    with pytest.raises(TypeError, match="gains must be a Gains"):
        ctrl.set_gains(None)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(position=np.zeros(2)), ValueError, r"target.position must have shape \(3,\)"),
        (dict(position=np.zeros(3), force=-1.0), ValueError, "target.force must be >= 0"),
        (dict(position=np.zeros(3), rotation=2 * np.eye(3)), ValueError, "rotation matrix"),
        (dict(position=np.zeros(3), rotation=np.diag([1.0, 1.0, -1.0])), ValueError, "det"),
        (dict(position=np.zeros(3), force="10"), TypeError, "target.force must be a number"),
        (dict(position=np.zeros(3), velocity=np.zeros(4)), ValueError, "target.velocity"),
    ],
)
def test_target_checks_programming_errors_at_construction(kwargs, error, match):
    with pytest.raises(error, match=match):
        hh.Target(**kwargs)


def test_nonfinite_target_stays_a_runtime_fault(panda, setup):
    table, target = setup
    bad = hh.Target(position=np.full(3, np.nan), rotation=target.rotation, force=10.0)
    cmd = hh.HybridController(panda, table).step(*tick(panda, bad))
    assert cmd.fault == "nonfinite_target" and np.isfinite(cmd.tau).all()
    near = target.rotation @ (np.eye(3) + 1e-9 * np.ones((3, 3)))  # numerical drift is fine
    hh.Target(position=np.zeros(3), rotation=near)
