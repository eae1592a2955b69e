"""Command line: ``hqp-hybrid demo`` and ``hqp-hybrid run SCENARIO``."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import pinocchio as pin

import hqp_hybrid as hh


def _time(ctrl: hh.HybridController, tick: tuple, n: int = 2000) -> float:
    for _ in range(50):
        ctrl.step(*tick)
    samples = []
    for _ in range(n):
        t0 = time.perf_counter_ns()
        ctrl.step(*tick)
        samples.append(time.perf_counter_ns() - t0)
    return float(np.median(samples)) / 1e3


def demo_tick(out=sys.stdout) -> None:
    """One Panda tick in contact: QP vs closed form, with and without binding torque limits."""
    robot = hh.Robot.load("panda")
    pose = robot.tool_pose(robot.q_home)
    table = hh.Plane(point=pose.translation, normal=(0, 0, 1))
    gains = hh.Gains(kp=3950, kd=126, kf=1, dn=60, kr=3950, kw=126, kq=10, dq=4, ct=1)
    v = np.array([0.02, -0.05, 0.01, 0.04, 0.0, 0.03, 0.0])
    target = hh.Target(
        position=pose.translation + np.array([0.002, -0.001, 0.0]),
        velocity=np.array([0.05, 0.0, 0.0]),
        rotation=pin.exp3(np.array([0.0, 0.01, 0.0])) @ pose.rotation,
        force=10.0,
    )
    tick = (robot.q_home, v, np.array([0.4, -0.1, 9.6, 0.0, 0.0, 0.0]), target)
    print("Panda, 6-D pose task, pressing 10 N on a table (law D, strict cascade, DAQP):", file=out)
    cf = hh.HybridController(robot, table, gains, law="D", task="pose", solver="closed-form")
    qp = hh.HybridController(robot, table, gains, law="D", task="pose", fast_path=False)
    ref, cmd = cf.step(*tick), qp.step(*tick)
    np.set_printoptions(precision=4, suppress=True, linewidth=120)
    print(f"  mode {cmd.mode}, f_n = {cmd.f_n:.2f} N, f* = {cmd.f_star:.2f} N", file=out)
    print(f"  closed form τ = {ref.tau}", file=out)
    print(f"  QP          τ = {cmd.tau}", file=out)
    err = np.abs(cmd.tau - ref.tau).max()
    print(
        f"  max |Δτ| = {err:.2e} N·m, active = {cmd.active or '()'}, status {cmd.status}", file=out
    )
    t_cf, t_qp = _time(cf, tick), _time(qp, tick)
    print(
        f"  median tick: closed form {t_cf:.1f} µs, QP {t_qp:.1f} µs ({t_qp / t_cf:.2f}×)", file=out
    )
    tight = hh.HybridController(
        robot, table, gains, law="D", task="pose", torque_limits=0.3 * robot.effort_limit
    )
    big = (
        tick[0],
        tick[1],
        tick[2],
        hh.Target(
            position=pose.translation + np.array([0.06, 0.04, 0.0]),
            rotation=pose.rotation,
            force=10.0,
        ),
    )
    clipped = hh.HybridController(
        robot,
        table,
        gains,
        law="D",
        task="pose",
        solver="closed-form",
        torque_limits=0.3 * robot.effort_limit,
    ).step(*big)
    lim = tight.step(*big)
    print("With torque limits at 0.3× the URDF's and a 7 cm correction asked:", file=out)
    print(
        f"  clipped closed form: active {clipped.active}, normal force {clipped.f_cmd:.2f} N",
        file=out,
    )
    print(
        f"  QP: active {lim.active}, degraded {lim.degraded}, fault {lim.fault}, "
        f"normal force {lim.f_cmd:.2f} N (f* = {lim.f_star:.2f} N), "
        f"{_time(tight, big, 500):.1f} µs",
        file=out,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hqp-hybrid", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="a Panda tick, then the Panda wipe in MuJoCo (metrics, plot)")
    args = parser.parse_args(argv)
    if args.command == "demo":
        demo_tick()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
