"""The public path API (no simulator): polylines that stop at corners, the follower that turns a
trajectory into targets and slows with the motion scale, and bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import hqp_hybrid as hh
from hqp_hybrid.paths import Circle, PathFollower, Polyline, SurfaceTrajectory

TABLE = hh.Plane(point=(0.5, 0.0, 0.1), normal=(0, 0, 1))


def test_paths_do_not_import_the_simulator():
    code = "import hqp_hybrid.paths, sys; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_polyline_stops_at_every_corner_and_ends_at_its_last_point():
    pts = np.array([[0.0, 0.0], [0.05, 0.0], [0.05, 0.03], [0.0, 0.03]])
    path = Polyline(pts, speed=0.05)
    assert path.duration == pytest.approx((0.05 + 0.03 + 0.05) / 0.05)
    h = 1e-4
    corners = np.cumsum([0.0, 1.0, 0.6])  # nominal times of the first three vertices
    for tc in corners[1:]:
        speed = np.linalg.norm(path.uv(tc + h) - path.uv(tc - h)) / (2 * h)
        assert speed < 1e-3  # at rest at the corner (finite differences, independent)
        assert np.allclose(path.uv(tc), pts[list(corners).index(tc)], atol=1e-12)
    assert np.allclose(path.uv(path.duration + 1.0), pts[-1])
    mid = np.linalg.norm(path.uv(0.5 + h) - path.uv(0.5 - h)) / (2 * h)
    assert mid == pytest.approx(1.5 * 0.05, rel=1e-3)  # smoothstep peak: 1.5× the mean speed


@pytest.mark.parametrize(
    "points, speed, match",
    [
        (np.zeros((1, 2)), 0.05, "k >= 2"),
        (np.array([[0.0, 0.0], [np.nan, 0.0]]), 0.05, "finite"),
        (np.array([[0.0, 0.0], [0.1, 0.0]]), 0.0, "speed"),
        (np.array([[0.0, 0.0], [0.1, 0.0]]), -1.0, "speed"),
        (np.array([[0.0, 0.0], [0.1, 0.0]]), np.inf, "speed"),
        (np.array([[0.0, 0.0], [0.0, 0.0]]), 0.05, "zero length"),
        (np.array([[0.1, 0.0], [0.2, 0.0]]), 0.05, "start at"),
    ],
)
def test_polyline_bad_input_names_the_argument(points, speed, match):
    with pytest.raises(ValueError, match=match):
        Polyline(points, speed)


def test_a_trajectory_must_start_on_its_surface():
    with pytest.raises(ValueError, match="does not lie on the surface"):
        SurfaceTrajectory(TABLE, Circle(), (0.5, 0.0, 0.15), duration=2.0)
    with pytest.raises(ValueError, match="start must be a finite point"):
        SurfaceTrajectory(TABLE, Circle(), (0.5, np.nan, 0.1), duration=2.0)


def test_the_follower_follows_the_clock_or_the_scale():
    traj = SurfaceTrajectory(TABLE, Circle(0.05, 1.0), (0.5, 0.0, 0.1), duration=2.0, ramp=0.2)
    clock = PathFollower(traj, force=10.0)
    scaled = PathFollower(traj, force=10.0, time_scaling=True)
    for _ in range(500):
        clock.advance(1e-3, scale=0.5)  # ignored: the target follows the clock
        scaled.advance(1e-3, scale=0.5)
    assert clock.progress == pytest.approx(0.5) and clock.min_scale == 1.0
    assert scaled.progress == pytest.approx(0.25) and scaled.min_scale == 0.5
    target = scaled.target()
    sample = traj.sample(0.25)
    assert np.allclose(target.position, sample.position)
    # the controller multiplies the desired velocity and acceleration by its scale s itself:
    # the target gives x'(σ) and r x''(σ), so that the motion asked is s x' and s r x'' ≈ s² x''
    assert np.allclose(target.velocity, sample.velocity)
    assert np.allclose(target.acceleration, 0.5 * sample.acceleration)
    assert target.force == 10.0
    for bad in (-1.0, np.nan, 1.5):
        with pytest.raises(ValueError, match="scale"):
            scaled.advance(1e-3, scale=bad)
    with pytest.raises(ValueError, match="dt"):
        scaled.advance(0.0)
    with pytest.raises(ValueError, match="force"):
        PathFollower(traj, force=-1.0)


def test_min_rotation_takes_a_onto_b_about_their_common_normal():
    """The smallest rotation a → b, checked against its definition: R a = b, R proper, and
    its axis-angle is (a × b / |a × b|, arccos a·b); parallel and antiparallel pairs too."""
    from hqp_hybrid.paths import _min_rotation

    rng = np.random.default_rng(3)
    pairs = [rng.normal(size=(2, 3)) for _ in range(50)]
    pairs += [np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])]
    pairs += [np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]), np.array([[1.0, 0, 0], [-1.0, 0, 0]])]
    for a, b in pairs:
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        R = _min_rotation(a, b)
        np.testing.assert_allclose(R @ a, b, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        angle = np.arccos(np.clip(a @ b, -1.0, 1.0))
        assert np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)) == pytest.approx(
            angle, abs=1e-7
        )
        axis = np.cross(a, b)
        if np.linalg.norm(axis) > 1e-9:  # the rotation's axis is a × b
            np.testing.assert_allclose(R @ axis, axis, atol=1e-12)
