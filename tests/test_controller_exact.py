"""The QP path reduces exactly to the closed form of its law when no inequality binds
(docs/design.md#why-the-qp-reduces-exactly-to-the-closed-form).

For every robot × law × task × priorities × installed backend, ≥ 50 random states (half in
contact) with the fast path off: ‖Δτ‖∞ ≤ 1e-7 · max(1, ‖τ‖∞) against the closed-form controller.
Each backend's level-by-level cascade is checked, and so are DAQP's hierarchical mode (strict
priorities) and the equality-first step.
"""

from __future__ import annotations

import zlib

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROBOTS, random_state

import hqp_hybrid as hh
from hqp_hybrid.qp import backend_names

GAINS = hh.Gains(kp=400, kd=40, kf=1.0, dn=20, kr=100, kw=15, kq=10, dq=2, ct=0.5)
N_STATES = 50


def counted(fn, calls):
    def wrapper(*args, **kwargs):
        calls[0] += 1
        return fn(*args, **kwargs)

    return wrapper


def make_pair(robot, law, task, priorities, backend, path="eq-first", **kw):
    """The QP controller (``path``: ``"eq-first"``, the default solver; ``"cascade"``, every
    level by the backend's QP; ``"native"``, DAQP's hierarchical mode without the
    equality-first step) and the closed-form one."""
    surface = hh.Sphere(center=(0.0, 0.0, -0.6), radius=0.9)
    common = dict(gains=GAINS, law=law, task=task, **kw)
    settings = hh.SolverSettings(
        equality_first=path == "eq-first", native=None if path == "eq-first" else path == "native"
    )
    options = hh.QPOptions(backend=backend, fast_path=False, settings=settings)
    qp = hh.HybridController(
        robot, surface, solver="qp", priorities=priorities, qp=options, **common
    )
    qp.backend_calls = [0]
    for solver in qp._qp_path.solvers.values():
        for backend_obj in solver._backends:
            backend_obj.solve = counted(backend_obj.solve, qp.backend_calls)
        if solver._native is not None:
            solver._native.solve = counted(solver._native.solve, qp.backend_calls)
    cf = hh.HybridController(robot, surface, solver="closed-form", **common)
    return surface, qp, cf


def random_tick(robot, surface, rng, contact: bool, task: str):
    q, v = random_state(robot, rng)
    pose = robot.tool_pose(q)
    nu = surface.normal(pose.translation)
    wrench = np.zeros(6)
    if contact:
        wrench[:3] = rng.uniform(3, 12) * nu + rng.normal(scale=0.5, size=3)
        wrench[3:] = rng.normal(scale=0.05, size=3)
    target = hh.Target(
        position=pose.translation + rng.normal(scale=0.005, size=3),
        velocity=rng.normal(scale=0.02, size=3),
        acceleration=rng.normal(scale=0.1, size=3),
        rotation=pin.exp3(rng.normal(scale=0.05, size=3)) @ pose.rotation,
        angular_velocity=rng.normal(scale=0.05, size=3),
        force=rng.uniform(4, 10),
    )
    return q, v, wrench, target


@pytest.mark.parametrize(
    "priorities, backend, path",
    [(p, b, "cascade") for p in ("strict", "weighted") for b in backend_names()]
    + [("strict", "daqp", "native")]  # (DAQP's hierarchical mode: strict priorities only)
    + [(p, "daqp", "eq-first") for p in ("strict", "weighted")],
)
@pytest.mark.parametrize("task", ["position", "pose"])
@pytest.mark.parametrize("law", ["K", "D"])
@pytest.mark.parametrize("name", ROBOTS)
def test_qp_equals_closed_form(robots, name, law, task, priorities, backend, path):
    """Every installed backend runs the full cascade; DAQP's hierarchical mode and the default
    equality-first step (the active-set start with an empty working set) are checked too."""
    robot = robots[name]
    surface, qp, cf = make_pair(robot, law, task, priorities, backend, path)
    rng = np.random.default_rng(zlib.crc32(f"{name}{law}{task}{priorities}".encode()))
    checked = 0
    worst = 0.0
    for i in range(4 * N_STATES):
        if checked == N_STATES:
            break
        q, v, wrench, target = random_tick(robot, surface, rng, contact=i % 2 == 0, task=task)
        ref = cf.step(q, v, wrench, target)
        if ref.status != "closed_form" or (ref.mode == "contact" and ref.f_star <= 0):
            continue  # a limit binds: not an exactness case
        cmd = qp.step(q, v, wrench, target)
        assert cmd.mode == ref.mode
        assert cmd.status == "qp" and cmd.fault is None, (cmd.status, cmd.fault)
        if path != "eq-first":
            assert qp.backend_calls[0] > 0, "the backend's QP did not run"
            qp.backend_calls[0] = 0
        assert cmd.active == () and cmd.degraded == ()
        err = np.abs(cmd.tau - ref.tau).max() / max(1.0, np.abs(ref.tau).max())
        worst = max(worst, err)
        assert err <= 1e-7, f"state {i}: relative error {err:.2e} (mode {cmd.mode})"
        checked += 1
    assert checked == N_STATES, f"only {checked} non-binding states found"
    assert worst <= 1e-7


@pytest.mark.parametrize("law", ["K", "D"])
def test_fast_path_returns_the_closed_form(robots, law):
    robot = robots["panda"]
    surface, _, cf = make_pair(robot, law, "pose", "strict", "daqp")
    fast = hh.HybridController(robot, surface, gains=GAINS, law=law, task="pose")
    rng = np.random.default_rng(5)
    for i in range(20):
        q, v, wrench, target = random_tick(robot, surface, rng, contact=i % 2 == 0, task="pose")
        ref = cf.step(q, v, wrench, target)
        cmd = fast.step(q, v, wrench, target)
        if ref.status == "closed_form" and (ref.mode == "free" or ref.f_star > 0):
            assert cmd.status == "fast_path"
            assert np.array_equal(cmd.tau, ref.tau)
