"""Scenario runs end to end: phases, logs, metrics, contact loss, plots, the progress bar.

The runner is exercised with a small stand-in controller (Jacobian-transpose hybrid law with the
controller interface of docs/design.md#the-controller-interface), so these tests check the
harness, not the library's laws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

from hqp_hybrid.options import ControllerConfig
from hqp_hybrid.robot import Robot
from hqp_hybrid.sim.paths import Circle, Line
from hqp_hybrid.sim.plot import plot_run
from hqp_hybrid.sim.runner import run
from hqp_hybrid.sim.scenario import PHASES, Scenario
from hqp_hybrid.surfaces import Sphere


@dataclass
class _Command:
    tau: np.ndarray
    mode: str
    active: tuple[str, ...] = ()
    degraded: tuple[str, ...] = ()
    fault: str | None = None


class StandIn:
    """rnea(q, v, 0) + Jᵀ(S_p(kp e + kd ė) − f* ν) + N M (kq (q₀ − q) − dq v), with the controller's
    hysteresis (contact above ``threshold``, free below half of it). Position task only."""

    def __init__(self, robot: Robot, surface, q_posture, threshold: float = 1.0) -> None:
        self.robot, self.surface, self.threshold = robot, surface, threshold
        self.q0 = robot.q_home if q_posture is None else np.asarray(q_posture, dtype=float)
        self.data = robot.model.createData()
        self.contact = False
        self.targets: list = []

    def step(self, q, v, wrench, target) -> _Command:
        m, d, fid = self.robot.model, self.data, self.robot.tool_frame_id
        pin.computeJointJacobians(m, d, q)
        pin.framesForwardKinematics(m, d, q)
        jac = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        x, xdot = d.oMf[fid].translation, jac @ v
        nu = self.surface.normal(x)
        f_n = float(nu @ wrench[:3])
        if f_n > self.threshold:
            self.contact = True
        elif f_n < 0.5 * self.threshold:
            self.contact = False
        velocity = np.zeros(3) if target.velocity is None else target.velocity
        force = 2000.0 * (target.position - x) + 90.0 * (velocity - xdot)
        if self.contact:
            f_star = target.force + 0.5 * (target.force - f_n) + 30.0 * (nu @ xdot)
            force = force - (nu @ force) * nu - f_star * nu
        mass = pin.crba(m, d, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        null = np.eye(m.nv) - np.linalg.pinv(jac) @ jac
        posture = null @ mass @ (25.0 * (self.q0 - q) - 10.0 * v)
        tau = pin.rnea(m, d, q, v, np.zeros(m.nv)) + jac.T @ force + posture
        self.targets.append(target)
        return _Command(tau, "contact" if self.contact else "free")


def stand_in(robot, surface, scenario):
    return StandIn(robot, surface, scenario.q_posture, THRESHOLD)


THRESHOLD = 1.0  # the default contact threshold (N)
# the stand-in controller tracks position only: the scenario's task is the position task
SHORT = dict(
    duration=1.5,
    settle_time=0.1,
    approach_height=0.01,
    retreat_time=0.3,
    controller=ControllerConfig(task="position"),
)


@pytest.fixture(scope="module")
def circle_log():
    return run(Scenario(robot="panda", path=Circle(0.03, 0.5), **SHORT), stand_in, progress=False)


def test_a_wipe_goes_through_every_phase(circle_log) -> None:
    log = circle_log
    assert log.completed and log.aborted is None
    assert [PHASES[i] for i in dict.fromkeys(log.phase.tolist())] == list(PHASES)
    assert np.all(np.diff(log.t) == pytest.approx(1e-3))
    m = log.metrics()
    assert m.mode_switches == 2  # touchdown and lift-off, nothing in between
    assert m.touchdown_time is not None
    assert log.t[log.contact][0] == pytest.approx(m.touchdown_time, abs=2e-3)
    assert m.force_rms < 1.5 and m.tangential_rms_mm < 3.0, str(m)
    assert m.touchdown_overshoot < 8.0  # the stand-in has no impact handling
    assert m.torque_violation_steps == 0 and m.other_contacts == ()
    assert m.ctrl_us_mean > 0 and m.ctrl_us_p99 >= m.ctrl_us_mean * 0.5
    assert m.faults == () and m.fault_ticks == 0
    slide = log.mask("slide")
    np.testing.assert_allclose(log.f_d[slide], 10.0)
    assert np.all(log.f_d[log.mask("retreat")] == 0.0)
    assert len(log.active) == len(log) == len(log.fault)


def test_the_approach_target_goes_into_the_surface_and_the_ramp_starts_at_touchdown(
    circle_log,
) -> None:
    log, scenario = circle_log, circle_log.scenario
    surface = scenario.surface.offset(Robot.load("panda").tool_radius)
    approach = log.mask("approach")
    heights = np.array([surface.phi(x) for x in log.x_d[approach]])
    assert heights[0] == pytest.approx(scenario.approach_height, abs=1e-3)
    assert heights.min() < 0.0  # the controller, not the schedule, detects the touchdown
    ramp = log.mask("ramp")
    assert log.f_d[ramp][0] == pytest.approx(scenario.touchdown_force, abs=0.1)
    assert np.all(np.diff(log.f_d[ramp]) >= 0)


def test_removing_the_surface_mid_slide_loses_contact() -> None:
    scenario = Scenario(robot="panda", path=Line(0.05, 0.05), remove_surface_at=0.5, **SHORT)
    log = run(scenario, stand_in, progress=False)
    slide = log.mask("slide")
    t_remove = log.t[slide][0] + 0.5
    after = log.t > t_remove + 2e-3
    assert np.all(log.wrench[after] == 0.0)
    assert not log.contact[after].any()
    assert log.metrics().mode_switches >= 2


def test_sphere_run_tracks_the_offset_sphere() -> None:
    ball = Sphere((0.5, 0.0, -0.05), 0.15)
    scenario = Scenario(robot="panda", surface=ball, path=Circle(0.02, 0.5), force=5.0, **SHORT)
    log = run(scenario, stand_in, progress=False)
    m = log.metrics()
    assert log.completed and m.mode_switches == 2 and m.other_contacts == (), str(m)
    centre_surface = ball.offset(Robot.load("panda").tool_radius)
    slide = log.mask("slide")
    assert max(abs(centre_surface.phi(x)) for x in log.x_d[slide]) < 1e-9
    assert m.force_rms < 2.0 and m.tangential_rms_mm < 3.0, str(m)


def test_plot_and_log_files(circle_log, tmp_path) -> None:
    png = plot_run(circle_log, tmp_path / "run.png", title="stand-in")
    assert png.stat().st_size > 10_000
    circle_log.save(str(tmp_path / "run.npz"))
    data = np.load(tmp_path / "run.npz")
    np.testing.assert_array_equal(data["f_n"], circle_log.f_n)
    assert "force error while sliding" in str(circle_log.metrics())


def test_progress_bar_from_the_first_tick_on_a_terminal_only(monkeypatch) -> None:
    import io
    import sys

    from hqp_hybrid.sim.runner import _progress_bar

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", io.StringIO())  # a pipe: no bar
    with _progress_bar(10.0, enabled=True) as bar:
        bar.update(5.0)
    assert sys.stderr.getvalue() == ""
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    with _progress_bar(10.0, enabled=False) as bar:  # not allowed: no bar
        bar.update(5.0)
    assert terminal.getvalue() == ""
    with _progress_bar(10.0, enabled=True) as bar:
        bar.update(5.0)
    assert "5.0/10.0" in terminal.getvalue()


def test_an_implicit_surface_starts_at_its_own_point() -> None:
    import hqp_hybrid as hh
    from hqp_hybrid.sim.scenario import default_start

    bowl = hh.Implicit(
        lambda x: x[2] - 0.1 - (x[0] - 0.5) ** 2,
        lambda x: np.array([-2.0 * (x[0] - 0.5), 0.0, 1.0]),
        point=(0.5, 0.0, 0.1),
    )
    assert np.allclose(default_start(bowl), (0.5, 0.0, 0.1))


def test_scenario_validates_its_fields() -> None:
    with pytest.raises(ValueError, match="duration"):
        Scenario(duration=0.0)
    with pytest.raises(ValueError, match="task"):
        Scenario(controller=ControllerConfig(task="wrench"))


def test_guarded_approach_creeps_over_the_last_millimetres() -> None:
    scenario = Scenario(
        approach_height=0.02,
        approach_speed=0.02,
        guard_distance=0.003,
        touchdown_speed=0.004,
        approach_depth=0.005,
    )
    t1, t2, h1 = scenario.approach_profile()
    assert (t1, h1) == pytest.approx((0.85, 0.003))
    assert t2 == pytest.approx(0.85 + 0.008 / 0.004)
    assert scenario.approach_height_at(0.0) == pytest.approx((0.02, 0.02))
    assert scenario.approach_height_at(0.5) == pytest.approx((0.01, 0.02))
    assert scenario.approach_height_at(t1 + 0.25) == pytest.approx((0.002, 0.004))
    assert scenario.approach_height_at(t2 + 1.0) == pytest.approx((-0.005, 0.0))
    # without a touchdown speed, one speed all the way (the former behaviour)
    plain = Scenario(
        approach_height=0.02, approach_speed=0.02, approach_depth=0.005, touchdown_speed=None
    )
    assert plain.approach_profile()[1] == pytest.approx(0.025 / 0.02)
    assert plain.approach_height_at(0.9) == pytest.approx((0.002, 0.02))


def test_guarded_run_touches_down_at_the_creep_speed() -> None:
    scenario = Scenario(robot="panda", touchdown_speed=0.004, **SHORT)
    log = run(scenario, stand_in, progress=False)
    i = int(np.flatnonzero(log.contact)[0])
    speed = -np.diff(log.e_n[i - 20 : i - 10]).mean() / 1e-3  # tool-centre φ rate
    assert speed == pytest.approx(0.004, rel=0.3)
    assert log.metrics().touchdown_overshoot < 2.0


def test_posture_offset_moves_the_controllers_posture_target() -> None:
    seen = {}

    def factory(robot, surface, scenario):
        seen["q_posture"] = scenario.q_posture
        return stand_in(robot, surface, scenario)

    offset = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    short = dict(SHORT, duration=0.5)
    log = run(Scenario(robot="panda", posture_offset=offset, **short), factory, progress=False)
    np.testing.assert_allclose(seen["q_posture"] - log.q[0], offset)
    with pytest.raises(ValueError, match="posture_offset"):
        run(Scenario(robot="panda", posture_offset=np.zeros(3), **short), factory, progress=False)
    with pytest.raises(ValueError, match="touchdown_speed"):
        Scenario(touchdown_speed=0.0)


def test_path_distance_is_the_distance_to_the_circle() -> None:
    """The tangential distance to a 5 cm circle's polyline against the analytical one,
    | ‖p − c‖ − r |, for points on, inside and outside it, at random heights above its plane
    (left out, as the normal component)."""
    from hqp_hybrid.sim.log import path_distance

    rng = np.random.default_rng(3)
    r, c = 0.05, np.array([0.3, 0.1, 0.2])
    theta = np.linspace(0.0, 2 * np.pi, 4001)
    path = c + r * np.stack((np.cos(theta), np.sin(theta), np.zeros_like(theta)), axis=1)
    radius = rng.uniform(0.0, 0.1, 500)
    phi = rng.uniform(0.0, 2 * np.pi, 500)
    height = rng.uniform(-0.01, 0.01, 500)
    points = c + np.stack((radius * np.cos(phi), radius * np.sin(phi), height), axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (500, 1))
    exact = np.abs(radius - r)
    assert np.abs(path_distance(points, path, normals) - exact).max() < 1e-7  # chords: 8e-8 m
