"""Pinocchio and MuJoCo describe the same arm: M(q), bias forces, tool pose and tool Jacobian."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hqp_hybrid.robot import Robot
from hqp_hybrid.robots import REGISTRY
from hqp_hybrid.sim import Simulator
from hqp_hybrid.sim.urdf import prepared_urdf
from hqp_hybrid.surfaces import Plane

TOL = 1e-9


def _errors(robot: Robot, sim: Simulator, q: np.ndarray, v: np.ndarray) -> dict[str, float]:
    m, d, sc = sim.model, sim.data, sim.scene
    d.qpos[sc.qpos_adr] = q
    d.qvel[sc.dof_adr] = v
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    full = full[np.ix_(sc.dof_adr, sc.dof_adr)]
    pm, pd = robot.model, robot.model.createData()
    mass = pin.crba(pm, pd, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    bias = pin.rnea(pm, pd, q, v, np.zeros(pm.nv))
    pin.framesForwardKinematics(pm, pd, q)
    pose = pd.oMf[robot.tool_frame_id]
    jac = pin.computeFrameJacobian(pm, pd, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, sc.tool_site)
    jac_site = np.vstack((jp, jr))[:, sc.dof_adr]
    mujoco.mj_jacBody(m, d, jp, jr, sc.tool_body)
    jac_body = np.vstack((jp, jr))[:, sc.dof_adr]
    site = sc.tool_site
    return {
        "M": float(np.abs(full - mass).max()),
        "bias": float(np.abs(d.qfrc_bias[sc.dof_adr] - bias).max()),
        "position": float(np.abs(d.site_xpos[site] - pose.translation).max()),
        "rotation": float(np.abs(d.site_xmat[site].reshape(3, 3) - pose.rotation).max()),
        "J_site": float(np.abs(jac_site - jac).max()),
        "J_body": float(np.abs(jac_body - jac).max()),
    }


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_pinocchio_and_mujoco_agree(name: str) -> None:
    robot = Robot.load(name)
    sim = Simulator(robot, [Plane((0.5, 0.0, -1.0), (0.0, 0.0, 1.0))])
    rng = np.random.default_rng(7)
    worst: dict[str, float] = {}
    for _ in range(5):
        q = rng.uniform(robot.position_lower, robot.position_upper)
        v = rng.uniform(-2.0, 2.0, robot.nv)
        for key, value in _errors(robot, sim, q, v).items():
            worst[key] = max(worst.get(key, 0.0), value)
    assert all(value <= TOL for value in worst.values()), worst


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_scene_has_no_joint_friction_limits_or_mass_on_the_tool(name: str) -> None:
    robot = Robot.load(name)
    sim = Simulator(robot, [Plane((0.5, 0.0, -1.0), (0.0, 0.0, 1.0))])
    m = sim.model
    assert m.opt.timestep == pytest.approx(1e-3)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert not m.dof_damping.any() and not m.dof_frictionloss.any() and not m.dof_armature.any()
    assert not m.jnt_actfrclimited.any()  # the URDF effort limit would clamp silently
    assert not m.actuator_ctrllimited.any() and not m.actuator_forcelimited.any()
    assert m.body_mass[sim.scene.tool_body] == 0.0
    assert m.nu == robot.nv


def test_prepared_urdf_locks_fingers_and_adds_the_tool_link() -> None:
    robot = Robot.load("panda")
    text = prepared_urdf(robot, mujoco=False)
    assert "package://" not in text and "<mimic" not in text and "<mujoco" not in text
    assert f'<link name="{robot.tool_frame}"' in text
    assert 'name="panda_finger_joint1" type="fixed"' in text
    assert "<mujoco>" in prepared_urdf(robot).replace(" ", "")
