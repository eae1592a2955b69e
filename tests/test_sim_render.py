"""Offscreen rendering (EGL): a frame shows the scene, a GIF of a few seconds stays small."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_hybrid.robot import Robot
from hqp_hybrid.sim import Simulator
from hqp_hybrid.sim.render import RenderingUnavailable, make_renderer, render_frames, write_video
from hqp_hybrid.surfaces import Plane


@pytest.fixture(scope="module")
def scene_and_renderer():
    robot = Robot.load("panda")
    x0 = robot.tool_pose(robot.q_home).translation
    sim = Simulator(robot, [Plane(x0 - np.array([0.0, 0.0, 0.01]), (0.0, 0.0, 1.0))])
    try:
        renderer = make_renderer(sim.scene, 160, 120)
    except RenderingUnavailable as exc:
        pytest.skip(f"offscreen rendering unavailable here: {exc}")
    yield robot, sim, renderer
    renderer.close()


def test_a_rendered_frame_is_not_blank(scene_and_renderer) -> None:
    robot, sim, renderer = scene_and_renderer
    q = np.tile(robot.q_home, (3, 1))
    offsets = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [0.04, 0.0, 0.0]])
    path = robot.tool_pose(robot.q_home).translation + offsets
    frames = render_frames(
        sim.scene,
        q,
        tool_path=path,
        wrench=np.tile([0, 0, 10.0], (3, 1)),
        fps=1000.0,
        renderer=renderer,
    )
    assert len(frames) == 3
    frame = frames[-1]
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 10.0  # not a uniform image
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    # the force arrow is drawn: red pixels exist, and not in a frame without it
    plain = render_frames(sim.scene, q[:1], fps=1000.0, renderer=renderer)[0]

    def red(img):
        return int(np.count_nonzero((img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)))

    assert red(frame) > red(plain)


def test_gif_of_five_seconds_is_small(scene_and_renderer, tmp_path) -> None:
    robot, sim, renderer = scene_and_renderer
    t = np.arange(0.0, 5.0, 1e-3)
    q = robot.q_home + np.outer(0.2 * np.sin(2 * np.pi * 0.2 * t), np.eye(robot.nv)[0])
    path = np.array([robot.tool_pose(qk).translation for qk in q[::50]]).repeat(50, axis=0)
    frames = render_frames(sim.scene, q, tool_path=path, fps=12.0, renderer=renderer)
    assert 59 <= len(frames) <= 61
    gif = write_video(frames, tmp_path / "run.gif", fps=12.0)
    assert 10_000 < gif.stat().st_size < 2_000_000
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        write_video(frames, tmp_path / "run.avi")
