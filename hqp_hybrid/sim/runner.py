"""Running a :class:`~hqp_hybrid.sim.scenario.Scenario`: IK start, then every 1 ms tick through
the phases settle, approach, ramp, slide, lift and retreat, each logged."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from hqp_hybrid.config import Target
from hqp_hybrid.paths import PathFollower, SurfaceTrajectory, tool_down_rotation
from hqp_hybrid.robot import Robot
from hqp_hybrid.sim.ik import solve_ik
from hqp_hybrid.sim.log import PHASES, RunLog
from hqp_hybrid.sim.scenario import (
    ControllerFactory,
    Scenario,
    default_controller,
    default_start,
)
from hqp_hybrid.sim.simulator import Simulator
from hqp_hybrid.timing import SpeedProfile

_SETTLE, _APPROACH, _RAMP, _SLIDE, _LIFT, _RETREAT = range(len(PHASES))


def _progress_bar(total_s: float, enabled: bool) -> tqdm:
    """A tqdm bar in simulated seconds on stderr, from the first tick, only when stderr is a
    terminal (tqdm's ``disable=None``) and ``enabled``."""
    return tqdm(
        total=round(total_s, 3), desc="simulating", unit="sim s", disable=None if enabled else True
    )


def initial_configuration(robot: Robot, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """IK start pose: the tool centre ``approach_height`` above the start point of the tool-centre
    surface, tool z along −ν, regularised toward ``robot.q_home``. Returns (q, tool rotation)."""
    surface = scenario.surface.offset(robot.tool_radius)
    start = np.asarray(scenario.start, dtype=float) if scenario.start is not None else None
    p0 = surface.project(default_start(scenario.surface) if start is None else start)
    nu = surface.normal(p0)
    rotation = tool_down_rotation(surface, p0, robot.tool_pose(robot.q_home).rotation)
    q = solve_ik(
        robot,
        p0 + scenario.approach_height * nu,
        rotation,
        hard_rotation=scenario.pose,
    )
    return q, rotation


def simulator_for(scenario: Scenario, robot: Robot) -> Simulator:
    """The :class:`hqp_hybrid.sim.Simulator` of ``scenario``'s scene (surface, contact, sensor
    model, the controller's torque limits for the violation count)."""
    limits = scenario.controller.torque_limits
    extra = [surface for d in scenario.disturbances for surface in d.surfaces()]
    return Simulator(
        robot,
        [scenario.surface, *extra],
        friction=scenario.friction if scenario.contact is None else None,
        contact=scenario.contact,
        torque_limits=robot.effort_limit if limits is None else limits,
        noise_std=scenario.noise_std,
        bias=scenario.bias,
        cutoff_hz=scenario.cutoff_hz,
        seed=scenario.seed,
        plane_half_size=scenario.plane_half_size,
        heightfield=scenario.heightfield,
    )


def run(
    scenario: Scenario,
    controller_factory: ControllerFactory | None = None,
    *,
    progress: bool = True,
    q_init: np.ndarray | None = None,
) -> RunLog:
    """Simulate ``scenario`` at 1 kHz and log every tick.

    Args:
        scenario: The run.
        controller_factory: ``factory(robot, tool_centre_surface, scenario) -> controller``;
            default :func:`default_controller` (``hh.HybridController``).
        progress: Allow a progress bar on stderr (tqdm, shown only when stderr is a terminal).
        q_init: Start configuration (default: :func:`initial_configuration` by IK).
    """
    robot = scenario.load_robot()
    sim = simulator_for(scenario, robot)
    surface = sim.controller_surface(0)
    disturbances = tuple(scenario.disturbances)
    for disturbance in disturbances:
        disturbance.setup(sim, np.random.default_rng(scenario.seed))
    q0, rotation0 = initial_configuration(robot, scenario)
    if q_init is not None:
        q0 = np.asarray(q_init, dtype=float)
    sim.reset(q0)
    factory = default_controller if controller_factory is None else controller_factory
    if isinstance(scenario.q_posture, str):
        if scenario.q_posture != "initial":
            raise ValueError(
                f"q_posture must be 'initial', an array or None, got {scenario.q_posture!r}"
            )
        scenario = replace(scenario, q_posture=q0.copy())
    if scenario.posture_offset is not None:
        offset = np.asarray(scenario.posture_offset, dtype=float)
        if offset.shape != (robot.nv,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"posture_offset must be {robot.nv} finite numbers (rad)")
        base = robot.q_home if scenario.q_posture is None else np.asarray(scenario.q_posture)
        scenario = replace(scenario, q_posture=base + offset)
    controller = factory(robot, surface, scenario)

    dt = sim.dt
    start = scenario.start if scenario.start is not None else default_start(scenario.surface)
    p0 = surface.project(np.asarray(start, dtype=float))
    nu0 = surface.normal(p0)
    traj = SurfaceTrajectory(
        surface, scenario.path, p0, scenario.duration, ramp=scenario.path_ramp, rotation0=rotation0
    )
    pose = scenario.pose
    f_touch = scenario.touchdown_target
    approach_end = scenario.approach_profile()[1]
    approach_time = approach_end + scenario.touchdown_timeout
    nominal = (
        scenario.settle_time
        + approach_end
        + 2 * scenario.force_ramp
        + scenario.duration
        + scenario.retreat_time
    )
    profile = None
    if scenario.time_scaling and scenario.timing is not None:
        limits = scenario.controller.torque_limits  # the controller is any object with step()
        profile = SpeedProfile.plan(
            robot,
            robot.effort_limit if limits is None else limits,
            traj,
            q0,
            scenario.force,
            q_posture=scenario.q_posture,
            options=scenario.timing,
        )
    # a slowed path's room: 4× the path's duration, or what its plan needs (up to 10×)
    slowest = 4.0 * scenario.duration if scenario.time_scaling else 0.0
    if profile is not None:
        slowest = min(
            max(slowest, profile.duration - scenario.duration + 1.0), 10 * scenario.duration
        )
    max_ticks = int(np.ceil((nominal + scenario.touchdown_timeout + slowest) / dt)) + 1
    follower = PathFollower(
        traj, scenario.force, pose=True, time_scaling=scenario.time_scaling, profile=profile
    )

    n = robot.nv
    buf = {
        "t": np.zeros(max_ticks),
        "phase": np.zeros(max_ticks, dtype=np.int8),
        "q": np.zeros((max_ticks, n)),
        "v": np.zeros((max_ticks, n)),
        "tau": np.zeros((max_ticks, n)),
        "wrench": np.zeros((max_ticks, 6)),
        "f_n": np.zeros(max_ticks),
        "f_d": np.zeros(max_ticks),
        "x": np.zeros((max_ticks, 3)),
        "x_d": np.zeros((max_ticks, 3)),
        "e_t": np.zeros(max_ticks),
        "e_n": np.zeros(max_ticks),
        "contact": np.zeros(max_ticks, dtype=bool),
        "ctrl_us": np.zeros(max_ticks),
        "scale": np.ones(max_ticks),
    }
    active: list[tuple[str, ...]] = []
    degraded: list[tuple[str, ...]] = []
    faults: list[str | None] = []
    flags: list[tuple[str, ...]] = []
    slide_start: float | None = None

    phase = _SETTLE
    phase_start = 0.0
    touchdown: float | None = None
    end_point = p0
    end_rotation = rotation0
    in_contact = False
    removed = False
    aborted: str | None = None
    completed = False
    bar = _progress_bar(nominal, progress)
    shown = 0.0
    zero = np.zeros(3)
    k = 0
    while k < max_ticks:
        t = sim.time
        tau_phase = t - phase_start
        # --- phase transitions --------------------------------------------------------------
        if phase == _SETTLE and tau_phase >= scenario.settle_time:
            phase, phase_start, tau_phase = _APPROACH, t, 0.0
        if phase == _APPROACH:
            if in_contact:
                touchdown = t
                phase, phase_start, tau_phase = _RAMP, t, 0.0
            elif tau_phase > approach_time:
                aborted = "no touchdown: the controller never reported contact"
                break
        if phase == _RAMP and tau_phase >= scenario.force_ramp:
            phase, phase_start, tau_phase = _SLIDE, t, 0.0
            slide_start = t
        if phase == _SLIDE and follower.done:
            sample = traj.sample(scenario.duration)
            end_point, end_rotation = sample.position, sample.rotation
            phase, phase_start, tau_phase = _LIFT, t, 0.0
        if phase == _LIFT and tau_phase >= scenario.force_ramp:
            phase, phase_start, tau_phase = _RETREAT, t, 0.0
        if phase == _RETREAT and tau_phase >= scenario.retreat_time:
            completed = True
            break
        if (
            phase == _SLIDE
            and scenario.remove_surface_at is not None
            and not removed
            and tau_phase >= scenario.remove_surface_at
        ):
            sim.remove_surface(0)
            removed = True

        # --- target -------------------------------------------------------------------------
        velocity = acceleration = omega = zero
        rotation = rotation0
        if phase == _SETTLE:
            position, force = p0 + scenario.approach_height * nu0, 0.0
        elif phase == _APPROACH:
            height, speed = scenario.approach_height_at(tau_phase)
            velocity = -speed * nu0
            position = p0 + height * nu0
            force = f_touch
        elif phase == _RAMP:
            s = min(1.0, tau_phase / scenario.force_ramp)
            position, force = p0, f_touch + (scenario.force - f_touch) * s
        elif phase == _SLIDE:
            slide = follower.target()
            position, velocity, acceleration = slide.position, slide.velocity, slide.acceleration
            rotation, omega = slide.rotation, slide.angular_velocity
            force = scenario.force
        elif phase == _LIFT:
            s = min(1.0, tau_phase / scenario.force_ramp)
            position, rotation, force = end_point, end_rotation, scenario.force * (1.0 - s)
        else:
            nu_end = surface.normal(end_point)
            rise = min(scenario.approach_height, scenario.approach_speed * tau_phase)
            if rise < scenario.approach_height:
                velocity = scenario.approach_speed * nu_end
            position, rotation, force = end_point + rise * nu_end, end_rotation, 0.0
        target = Target(
            position=position,
            velocity=velocity,
            acceleration=acceleration,
            rotation=rotation if pose else None,
            angular_velocity=omega if pose else None,
            force=float(force),
        )

        # --- control tick -------------------------------------------------------------------
        q, v = sim.q, sim.v
        wrench = sim.measured_wrench()
        t_slide = -np.inf if slide_start is None else t - slide_start
        reading = wrench
        for disturbance in disturbances:
            reading = disturbance.corrupt(reading, t_slide)
        x, _ = sim.tool_pose()
        t0 = time.perf_counter_ns()
        cmd = controller.step(q, v, reading, target)
        elapsed = (time.perf_counter_ns() - t0) * 1e-3
        if phase == _SLIDE:
            follower.advance(dt, min(1.0, max(0.0, float(getattr(cmd, "scale", 1.0)))))
        tau = np.asarray(cmd.tau, dtype=float)
        in_contact = cmd.mode == "contact"

        nu = surface.normal(x)
        err = position - x
        buf["t"][k] = t
        buf["phase"][k] = phase
        buf["q"][k] = q
        buf["v"][k] = v
        buf["tau"][k] = tau
        buf["wrench"][k] = wrench
        buf["f_n"][k] = nu @ wrench[:3]
        buf["f_d"][k] = force
        buf["x"][k] = x
        buf["x_d"][k] = position
        buf["e_t"][k] = np.linalg.norm(err - (nu @ err) * nu)
        buf["e_n"][k] = surface.phi(x)
        buf["contact"][k] = in_contact
        buf["ctrl_us"][k] = elapsed
        buf["scale"][k] = float(getattr(cmd, "scale", 1.0))
        active.append(tuple(getattr(cmd, "active", ()) or ()))
        degraded.append(tuple(getattr(cmd, "degraded", ()) or ()))
        faults.append(getattr(cmd, "fault", None))
        flags.append(tuple(getattr(cmd, "flags", ()) or ()))
        k += 1
        if not np.all(np.isfinite(tau)):
            aborted = f"non-finite torque at t = {t:.3f} s"
            break
        for disturbance in disturbances:
            disturbance.before_step(sim, t_slide)
        sim.step(tau)
        if sim.diverged or not np.all(np.isfinite(sim.q)) or np.abs(sim.v).max() > 1e3:
            aborted = f"simulation diverged at t = {sim.time:.3f} s"
            break
        if sim.time - shown >= 0.05:  # redraws are the bar's cost: 20 per simulated second
            bar.update(round(sim.time - shown, 3))
            shown = sim.time
    else:
        aborted = "tick budget exhausted"
    bar.close()

    arrays = {key: value[:k].copy() for key, value in buf.items()}
    # the path as a polyline, 0.5 ms apart at its nominal timing (0.16 mm at the 1 Hz wipe's
    # 0.31 m/s; a chord of a 5 cm circle that long lies within 1e-7 m of it)
    samples = int(np.ceil(traj.duration / 5e-4)) + 1
    path = np.array([traj.position(t) for t in np.linspace(0.0, traj.duration, samples)])
    limits = scenario.controller.torque_limits
    limits = robot.effort_limit if limits is None else limits
    return RunLog(
        scenario=scenario,
        sim=sim,
        active=active,
        degraded=degraded,
        fault=faults,
        flags=flags,
        torque_limits=np.broadcast_to(np.asarray(limits, dtype=float), (n,)).copy(),
        touchdown_time=touchdown,
        aborted=aborted,
        completed=completed,
        path=path,
        **arrays,
    )
