"""Shared fixtures: robots are loaded once per session (the URDFs ship with example-robot-data)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pinocchio as pin
import pytest

import hqp_hybrid as hh
from hqp_hybrid.robot import Robot

ROBOTS = ("panda", "xarm7", "ur5")


@pytest.fixture(scope="session")
def robots() -> dict[str, Robot]:
    return {name: Robot.load(name) for name in ROBOTS}


def random_state(robot: Robot, rng: np.random.Generator, spread: float = 0.3):
    """A configuration near home, inside the joint limits, and a moderate velocity."""
    q = robot.q_home + rng.uniform(-spread, spread, robot.nq)
    q = np.clip(q, robot.position_lower + 0.05, robot.position_upper - 0.05)
    v = rng.uniform(-0.5, 0.5, robot.nv)
    return q, v


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    a, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return a * np.sign(np.linalg.det(a))


def load_script(relative: str, name: str) -> ModuleType:
    """A script of the repository (``relative`` to its root, e.g. ``"benchmarks/tick.py"``)
    imported as module ``name``, for tests that check what the script computes."""
    path = Path(__file__).resolve().parents[1] / relative
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def binding_controller(robot: Robot, law: str, settings: hh.SolverSettings) -> hh.HybridController:
    """A controller pressing on a table at the tool's home position with 0.3× torque limits,
    the fast path and the force fallback off, no wrench conditioning and no contact-loss
    policy (the reading is synthetic and constant), solved with ``settings``."""
    x0 = robot.tool_pose(robot.q_home).translation
    return hh.HybridController(
        robot,
        hh.Plane(point=x0, normal=(0, 0, 1)),
        law=law,
        torque_limits=0.3 * robot.effort_limit,
        qp=hh.QPOptions(fast_path=False, settings=settings),
        safety=hh.SafetyOptions(force_fallback=False),
        sensing=None,
        contact_loss=None,
    )


def binding_tick(robot: Robot, t: int, offset=(0.0, 0.0, 0.0)):
    """Tick ``t`` of a smooth sequence of states pressing 10 N while a 7 cm correction (plus
    ``offset``, m) makes 0.3× torque limits bind: (q, v, wrench, target)."""
    q = robot.q_home + 0.02 * np.sin(0.05 * t + np.arange(robot.nq))
    v = 0.05 * np.cos(0.05 * t + np.arange(robot.nv))
    pose = robot.tool_pose(q)
    target = hh.Target(
        position=pose.translation + np.array([0.06, 0.04, 0.0]) + np.asarray(offset),
        rotation=pin.exp3(np.array([0.0, 0.0, 0.01])) @ pose.rotation,
        force=10.0,
    )
    return q, v, np.array([0.3, -0.2, 10.2, 0.0, 0.0, 0.0]), target


def assert_same_command(a: hh.Command, b: hh.Command) -> None:
    """The same status, active sides, levels short and fault; τ and every level's residual
    to 1e-7 relative."""
    assert (a.status, a.active, a.degraded, a.fault) == (b.status, b.active, b.degraded, b.fault)
    assert np.abs(a.tau - b.tau).max() <= 1e-7 * max(1.0, np.abs(b.tau).max())
    for name, r in b.residuals.items():
        assert abs(a.residuals[name] - r) <= 1e-7 * (1.0 + r)
