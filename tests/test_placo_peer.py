"""The PlaCo peer of the benchmark computes physically sensible torques (no timing assertions)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("placo")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from placo_peer import PlacoPeer, benchmark_state, time_ticks, torque_check

# Measured at q_home, zero velocity and zero task error, torque_cost = 1e-6: max |Δτ| is
# 3.8e-4 N·m against g(q) (max |g| = 22.8 N·m) and 3.0e-4 N·m against g − JᵀF. The residual
# is PlaCo's torque regularisation, linear in torque_cost (0.37 N·m at its default 1e-3,
# 1e-13 at 0): 2e-3 N·m leaves a 5x margin and is still 1e-4 of the gravity torque.
TOL_NM = 2e-3


@pytest.fixture(scope="module")
def peer() -> PlacoPeer:
    return PlacoPeer("panda")


@pytest.fixture(scope="module")
def pin_terms(peer: PlacoPeer) -> tuple[np.ndarray, np.ndarray]:
    model = peer.robot.model
    data = model.createData()
    q = peer.robot.q_home
    zero = np.zeros(model.nv)
    g = pin.rnea(model, data, q, zero, zero)
    J = pin.computeFrameJacobian(model, data, q, peer.robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
    return g, J


def _zero_error_tick(peer: PlacoPeer, wrench: np.ndarray) -> np.ndarray:
    q = peer.robot.q_home.copy()
    x, R = peer.tool_pose(q)
    return peer.tick(q, np.zeros(peer.robot.nv), x, R, wrench)


def test_tool_frame_matches_hqp_model(peer: PlacoPeer) -> None:
    model = peer.robot.model
    data = model.createData()
    q = peer.robot.q_home
    pin.framesForwardKinematics(model, data, q)
    x, R = peer.tool_pose(q)
    np.testing.assert_allclose(x, data.oMf[peer.robot.tool_frame_id].translation, atol=1e-12)
    np.testing.assert_allclose(R, data.oMf[peer.robot.tool_frame_id].rotation, atol=1e-12)
    assert x[2] == pytest.approx(0.356, abs=0.01)  # ~0.36 m above the base plane
    assert R[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999  # tool z axis pointing down


def test_one_tick_is_finite(peer: PlacoPeer) -> None:
    tau = peer.tick(*benchmark_state(peer))
    assert tau.shape == (7,)
    assert np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= peer.robot.effort_limit + 1e-9)


def test_zero_error_zero_wrench_is_gravity(peer: PlacoPeer, pin_terms) -> None:
    g, _ = pin_terms
    tau = _zero_error_tick(peer, np.zeros(6))
    np.testing.assert_allclose(tau, g, rtol=0.0, atol=TOL_NM)


def test_upward_force_at_tool(peer: PlacoPeer, pin_terms) -> None:
    g, J = pin_terms
    F = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    tau = _zero_error_tick(peer, F)
    np.testing.assert_allclose(tau, g - J.T @ F, rtol=0.0, atol=TOL_NM)
    # A 3-vector is a pure force.
    np.testing.assert_allclose(_zero_error_tick(peer, F[:3]), tau, rtol=0.0, atol=1e-12)
    # The 10 N push really changes the torque (by |JᵀF| well above the tolerance).
    assert np.max(np.abs(J.T @ F)) > 100 * TOL_NM


def test_placo_default_regularisation_is_looser() -> None:
    check = torque_check(PlacoPeer(torque_cost=1e-3))
    assert 0.05 < check["max_abs_err_gravity"] < 0.5
    assert 0.05 < check["max_abs_err_wrench"] < 0.5


def test_time_ticks_reports(peer: PlacoPeer) -> None:
    result = time_ticks(n=50, peer=peer, warmup=5)
    assert result["n"] == 50
    assert 0.0 < result["median_us"] <= result["p99_us"]
