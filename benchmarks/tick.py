"""Per-tick cost of HybridController.step on the Panda, and PlaCo's DynamicsSolver as a peer.

Prints median and p99 µs per tick for the closed forms K and D, QP-K and QP-D (strict and
weighted, fast path on and off, with and without binding torque limits; the fast path also with
joint limits on; the binding strict tick also with the level-by-level cascade instead of DAQP's
hierarchical mode), each QP's ratio to the closed-form tick of its law measured in the same run,
and PlaCo. The states are unrelated to each other (nothing carries over from one tick to the
next), except in the rows "in sequence": one smooth motion, each tick advanced from the last, as
a control loop sees it (the closed form and the binding default QP, each QP row divided by the
closed form on the same ticks). Run: ``python benchmarks/tick.py`` (``make bench``). Numbers
on a shared 2-core machine are noisy: compare ratios within one run.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import hqp_hybrid as hh
from hqp_hybrid.state import StateComputer

sys.path.insert(0, str(Path(__file__).resolve().parent))


#: The gains of each law (law D's are accelerations, 1/s² and 1/s; law K's stiffnesses, N/m
#: and N·m/rad).
GAINS = {
    "D": hh.Gains(kp=3950, kd=126, kf=1, dn=60, kr=3950, kw=126, kq=10, dq=4, ct=1),
    "K": hh.Gains(kp=2000, kd=80, kf=1, dn=60, kr=30, kw=2, kq=5, dq=0.5, ct=1),
}


def qp_controller(
    robot: hh.Robot,
    table: hh.Plane,
    law: str,
    torque_limits: np.ndarray | None,
    qp: hh.QPOptions,
    priorities: str = "strict",
    limits: tuple = (),
) -> hh.HybridController:
    """The benchmarks' QP controller: pose task, :data:`GAINS`, no force fallback (a binding
    tick stays a QP tick); ``limits`` as the controller's argument."""
    return hh.HybridController(
        robot,
        table,
        GAINS[law],
        law=law,
        task="pose",
        priorities=priorities,
        torque_limits=torque_limits,
        limits=limits,
        qp=qp,
        safety=hh.SafetyOptions(force_fallback=False),
    )


def contact_tick(robot: hh.Robot, rng: np.random.Generator, binding: bool):
    """A Panda pressing 10 N on a table while sliding, near home; ``binding`` asks for a large
    motion correction so that 0.3× torque limits bind."""
    # the tool on the table (height kept to first order: else, centimetres below it, the
    # contact-loss policy finds the surface missing and asks for f = 0 on a third of the states)
    # and not moving along its normal
    j_n = StateComputer(robot, 6).compute(robot.q_home, np.zeros(robot.nv)).J[2]
    dq = rng.normal(scale=0.02, size=robot.nq)
    q = robot.q_home + dq - j_n * (j_n @ dq) / (j_n @ j_n)
    v = rng.normal(scale=0.05, size=robot.nv)
    j_n = StateComputer(robot, 6).compute(q, v).J[2]
    v -= j_n * (j_n @ v) / (j_n @ j_n)
    pose = robot.tool_pose(q)
    dx = np.array([0.06, 0.04, 0.0]) if binding else rng.normal(scale=0.001, size=3)
    target = hh.Target(
        position=pose.translation + dx,
        velocity=np.array([0.05, 0.0, 0.0]),
        rotation=pin.exp3(rng.normal(scale=0.01, size=3)) @ pose.rotation,
        force=10.0,
    )
    wrench = np.array([0.3, -0.2, 10.2, 0.0, 0.0, 0.0])
    return q, v, wrench, target


def sequence_ticks(robot: hh.Robot, n: int, binding: bool, dt: float = 1e-3) -> list:
    """``n`` ticks of one smooth motion, each the last one advanced by dt (``q += v dt``): the
    ticks of :func:`contact_tick`, but in sequence, as a control loop sees them (a working set
    can carry over from one to the next). The joints move at up to 0.05 rad/s, the tool
    sliding on the table (its normal row projected out), with ``binding``'s correction; the
    wrench reads 10.2 N with 0.05 N of noise (a reading that never changes is a stale sensor)."""
    rng = np.random.default_rng(1)
    q = robot.q_home.copy()
    phase = np.linspace(0.0, np.pi, robot.nv)
    rotation = pin.exp3(np.array([0.004, -0.006, 0.003]))
    ticks = []
    for k in range(n):
        v = 0.05 * np.sin(2.0 * np.pi * 0.5 * k * dt + phase)
        j_n = StateComputer(robot, 6).compute(q, v).J[2]
        v -= j_n * (j_n @ v) / (j_n @ j_n)
        pose = robot.tool_pose(q)
        dx = np.array([0.06, 0.04, 0.0]) if binding else np.array([0.0005, -0.0003, 0.0])
        target = hh.Target(
            position=pose.translation + dx,
            velocity=np.array([0.05, 0.0, 0.0]),
            rotation=rotation @ pose.rotation,
            force=10.0,
        )
        wrench = np.array([0.3, -0.2, 10.2, 0.0, 0.0, 0.0])
        wrench[:3] += rng.normal(scale=0.05, size=3)
        ticks.append((q.copy(), v.copy(), wrench, target))
        q = q + v * dt
    return ticks


def time_pass(ctrl: hh.HybridController, ticks: list, samples: list, statuses: dict) -> None:
    """One timed pass of ``ctrl`` over ``ticks`` (ns per step appended to ``samples``)."""
    gc.disable()
    try:
        for tick in ticks:
            t0 = time.perf_counter_ns()
            cmd = ctrl.step(*tick)
            samples.append(time.perf_counter_ns() - t0)
            statuses[cmd.status] = statuses.get(cmd.status, 0) + 1
    finally:
        gc.enable()


def time_cases(cases: dict[str, tuple[hh.HybridController, list]], repeat: int) -> dict:
    """Median and p99 µs per case, the cases interleaved pass by pass so that a burst of load
    on this shared machine hits every case alike (the ratios stay meaningful)."""
    samples: dict[str, list] = {name: [] for name in cases}
    statuses: dict[str, dict] = {name: {} for name in cases}
    for ctrl, ticks in cases.values():  # warm-up: first solves, caches
        for tick in ticks[:50]:
            ctrl.step(*tick)
    for _ in range(repeat):
        for name, (ctrl, ticks) in cases.items():
            time_pass(ctrl, ticks, samples[name], statuses[name])
    out = {}
    for name in cases:
        us = np.array(samples[name]) / 1e3
        st = statuses[name]
        out[name] = (float(np.median(us)), float(np.percentile(us, 99)), max(st, key=st.get))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=200, help="distinct states per case")
    parser.add_argument("--repeat", type=int, default=10, help="passes over the states")
    parser.add_argument("--backend", default="daqp")
    args = parser.parse_args()

    robot = hh.Robot.load("panda")
    rng = np.random.default_rng(0)
    x0 = robot.tool_pose(robot.q_home).translation
    table = hh.Plane(point=x0, normal=(0, 0, 1))
    free_ticks = [contact_tick(robot, rng, False) for _ in range(args.ticks)]
    bind_ticks = [contact_tick(robot, rng, True) for _ in range(args.ticks)]
    tight = 0.3 * robot.effort_limit
    seq_free = sequence_ticks(robot, args.ticks, False)
    seq_bind = sequence_ticks(robot, args.ticks, True)

    cases: dict[str, tuple[hh.HybridController, list]] = {}
    for law in ("K", "D"):
        cases[f"closed form {law}"] = (
            hh.HybridController(
                robot, table, GAINS[law], law=law, task="pose", solver="closed-form"
            ),
            free_ticks,
        )
        for priorities in ("strict", "weighted"):
            for fast in (False, True):
                for binding in (False, True):
                    label = (
                        f"QP-{law} {priorities}, fast path {'on' if fast else 'off'}, "
                        f"{'limits bind' if binding else 'nothing binds'}"
                    )
                    ctrl = qp_controller(
                        robot,
                        table,
                        law,
                        tight if binding else None,
                        hh.QPOptions(backend=args.backend, fast_path=fast),
                        priorities,
                    )
                    cases[label] = (ctrl, bind_ticks if binding else free_ticks)
        # the fast path with joint limits on: it checks the closed form's q̈ rows too
        cases[f"QP-{law} strict, fast path on, joint limits, nothing binds"] = (
            qp_controller(
                robot,
                table,
                law,
                None,
                hh.QPOptions(backend=args.backend),
                limits=(hh.JointLimits(horizon=0.02),),
            ),
            free_ticks,
        )
        # the ticks in sequence, as a control loop sees them: the closed form and the default
        # QP (fast path on), limits binding
        cases[f"closed form {law}, in sequence"] = (
            hh.HybridController(
                robot, table, GAINS[law], law=law, task="pose", solver="closed-form"
            ),
            seq_free,
        )
        cases[f"QP-{law} strict, fast path on, limits bind, in sequence"] = (
            qp_controller(robot, table, law, tight, hh.QPOptions(backend=args.backend)),
            seq_bind,
        )
        # the binding tick with the level-by-level cascade instead of DAQP's hierarchical mode
        cases[f"QP-{law} strict, cascade, fast path off, limits bind"] = (
            qp_controller(
                robot,
                table,
                law,
                tight,
                hh.QPOptions(
                    backend=args.backend,
                    fast_path=False,
                    settings=hh.SolverSettings(native=False),
                ),
            ),
            bind_ticks,
        )
    timed = time_cases(cases, args.repeat)
    rows = []
    for label, (med, p99, status) in timed.items():
        law = "K" if " K" in label or label.startswith("QP-K") else "D"
        sequence = ", in sequence" if label.endswith(", in sequence") else ""
        base = timed[f"closed form {law}{sequence}"][0]
        backend = "-" if label.startswith("closed form") else args.backend
        rows.append((label, backend, med, p99, med / base, p99 / base, status))
    base_d = timed["closed form D"][0]

    try:
        from placo_peer import time_ticks

        placo = time_ticks(n=args.ticks * args.repeat)
        rows.append(
            (
                "PlaCo DynamicsSolver (peer)",
                "placo",
                placo["median_us"],
                placo["p99_us"],
                placo["median_us"] / base_d,
                placo["p99_us"] / base_d,
                "-",
            )
        )
    except Exception as exc:  # the peer is optional: say why it is missing
        rows.append((f"PlaCo peer unavailable: {exc}", "-", *[float("nan")] * 4, "-"))

    print(f"Panda, pose task, {args.ticks} states × {args.repeat} passes, per step():")
    print(
        "| case | backend | median µs | p99 µs | median × closed form (same law; PlaCo: × D) "
        "| p99 × closed form's median | status |"
    )
    print("|---|---|---:|---:|---:|---:|---|")
    for label, backend, med, p99, ratio, tail, status in rows:
        print(
            f"| {label} | {backend} | {med:.1f} | {p99:.1f} | {ratio:.2f} | {tail:.2f} | {status} |"
        )


if __name__ == "__main__":
    main()
