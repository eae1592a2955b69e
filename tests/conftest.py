"""Shared fixtures: robots are loaded once per session (the URDFs ship with example-robot-data)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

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
