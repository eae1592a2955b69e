"""The tick's state against pinocchio, called directly from Python: M, h, J, J̇q̇, the tool pose
and twist, M's Cholesky factor, g and ∂g/∂q; through the compiled pass (the model rebuilt in
``cpp/dynamics.cpp``) and through pinocchio's Python calls (a model it does not rebuild). The
state's arrays are copies, not views of any buffer a later tick reuses."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROBOTS

from hqp_hybrid import _dynamics
from hqp_hybrid.margin import TorqueMargin
from hqp_hybrid.robot import Robot
from hqp_hybrid.state import StateComputer, compiled_dynamics

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

# a three-joint arm with a revolute joint about an oblique axis, a prismatic one and one about
# a frame axis, none at the origin of its parent, and a continuous joint in a second file (a
# type the compiled pass does not rebuild)
URDF = """<?xml version="1.0"?>
<robot name="oblique">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.01 0.02 0.1"/><mass value="2.0"/>
    <inertia ixx="0.03" ixy="0.001" ixz="0.002" iyy="0.04" iyz="0.003" izz="0.02"/>
  </inertial></link>
  <link name="l2"><inertial><origin xyz="0 0.05 0.2"/><mass value="1.5"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.1 0 0"/><mass value="0.7"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.005"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-2" upper="2" effort="50" velocity="2"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-0.2" upper="0.2" effort="80" velocity="0.5"/></joint>
  <joint name="j3" type="JOINT3"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.1 0.4" rpy="0 0.5 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="30" velocity="2"/></joint>
</robot>
"""


def _oblique(tmp_path, third: str) -> Robot:
    path = tmp_path / f"oblique_{third}.urdf"
    path.write_text(URDF.replace("JOINT3", third))
    return Robot.from_urdf(path, tool_frame="tip", tool_parent="l3", tool_offset=(0.05, 0.0, 0.1))


def _check_state(robot: Robot, states: StateComputer, rng: np.random.Generator) -> None:
    model, data, fid = robot.model, robot.model.createData(), robot.tool_frame_id
    for _ in range(5):
        q = robot.q_home + rng.uniform(-0.5, 0.5, robot.nq)
        v = rng.normal(size=robot.nv)
        st = states.compute(q, v)
        pin.forwardKinematics(model, data, q, v, np.zeros(robot.nv))
        pose = pin.updateFramePlacement(model, data, fid)
        M = pin.crba(model, data, q).copy()
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(st.M, M, rtol=0, atol=1e-12)
        h = pin.rnea(model, data, q, v, np.zeros(robot.nv))
        np.testing.assert_allclose(st.h, h, rtol=0, atol=1e-9)
        np.testing.assert_allclose(st.position, pose.translation, rtol=0, atol=1e-14)
        np.testing.assert_allclose(st.rotation, pose.rotation, rtol=0, atol=1e-14)
        J = pin.computeFrameJacobian(model, data, q, fid, LWA)
        np.testing.assert_allclose(st.J, J[: states.m], rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.twist, (J @ v)[: states.m], rtol=0, atol=1e-12)
        pin.forwardKinematics(model, data, q, v, np.zeros(robot.nv))
        acc = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector
        np.testing.assert_allclose(st.dJv, acc[: states.m], rtol=0, atol=1e-10)
        np.testing.assert_allclose(st.M_chol.T @ st.M_chol, st.M, rtol=0, atol=1e-10)
        assert np.all(np.tril(st.M_chol, -1) == 0.0)
        assert not st.M_chol.flags.writeable
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        np.testing.assert_allclose(states.gravity(q), g, rtol=0, atol=1e-12)
        kept = [a.copy() for a in (st.M, st.h, st.J, st.dJv, st.position, st.rotation)]
        states.compute(q + 0.1, -v)  # the buffers change: the state's arrays must not
        now = (st.M, st.h, st.J, st.dJv, st.position, st.rotation)
        for a, b in zip(kept, now, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("name", ROBOTS)
def test_state_is_pinocchios_and_owns_its_arrays(robots, name, compiled):
    robot = robots[name]
    for m in (6, 3):
        states = StateComputer(robot, m)
        assert states.dynamics is not None  # every shipped arm is rebuilt
        if not compiled:
            states.dynamics = None  # pinocchio's calls from Python
        _check_state(robot, states, np.random.default_rng(11))


def test_oblique_axes_and_a_prismatic_joint_are_rebuilt(tmp_path):
    robot = _oblique(tmp_path, "revolute")
    assert [j.shortname() for j in robot.model.joints][1:] == [
        "JointModelRevoluteUnaligned",
        "JointModelPrismaticUnaligned",
        "JointModelRY",
    ]
    states = StateComputer(robot, 6)
    assert states.dynamics is not None
    _check_state(robot, states, np.random.default_rng(12))


def test_a_joint_type_not_rebuilt_keeps_pinocchios_calls(tmp_path):
    robot = _oblique(tmp_path, "continuous")  # JointModelRUBY: nq = 2 for one velocity
    assert compiled_dynamics(robot) is None
    states = StateComputer(robot, 6)
    assert states.dynamics is None
    model, data = robot.model, robot.model.createData()
    q = pin.neutral(model)
    st = states.compute(q, np.ones(robot.nv))
    np.testing.assert_allclose(st.h, pin.rnea(model, data, q, np.ones(robot.nv), np.zeros(3)))


@pytest.mark.parametrize("name", ROBOTS)
def test_gravity_derivatives_are_pinocchios(robots, name):
    robot = robots[name]
    model, data = robot.model, robot.model.createData()
    dyn = compiled_dynamics(robot)
    rng = np.random.default_rng(13)
    for _ in range(5):
        q = robot.q_home + rng.uniform(-0.5, 0.5, robot.nq)
        g = dyn.gravity(q)
        dg = dyn.gravity_derivatives(q)
        np.testing.assert_allclose(g, pin.computeGeneralizedGravity(model, data, q), atol=1e-12)
        want = pin.computeGeneralizedGravityDerivatives(model, data, q)
        np.testing.assert_allclose(dg, want, rtol=0, atol=1e-12)
    # the margin's push is the same through either pass
    limits = 0.3 * robot.effort_limit
    compiled, python = TorqueMargin(robot, 10.0, 0.05), TorqueMargin(robot, 10.0, 0.05)
    python._dynamics = None
    q = robot.q_home + 0.3
    a, b = compiled.push(q, limits), python.push(q, limits)
    assert a is not None and b is not None
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert compiled.value == pytest.approx(python.value, abs=1e-15)


def test_bad_descriptions_are_named(robots):
    robot = robots["panda"]
    dyn = compiled_dynamics(robot)
    with pytest.raises(ValueError, match="q must have 7 entries"):
        dyn.state(np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match="v must have 7 entries"):
        dyn.state(np.zeros(7), np.zeros(8))
    one = dict(
        joint_types=np.array([2], dtype=np.int64),
        axes=np.zeros((1, 3)),
        parents=np.array([0], dtype=np.int64),
        placements=np.eye(4),
        masses=np.ones(1),
        levers=np.zeros((1, 3)),
        inertias=np.eye(3),
        armature=np.zeros(1),
        gravity=np.array([0.0, 0.0, -9.81]),
        tool_joint=1,
        tool_placement=np.eye(4),
        m=6,
    )
    assert _dynamics.Dynamics(**one).nv == 1
    for key, value, message in (
        ("joint_types", np.array([9], dtype=np.int64), "joint_types: unknown code 9"),
        ("parents", np.array([1], dtype=np.int64), "parents"),
        ("tool_joint", 2, "tool_joint"),
        ("m", 4, "m must be 3 or 6"),
        ("placements", np.eye(3), "placements"),
    ):
        with pytest.raises(ValueError, match=message):
            _dynamics.Dynamics(**{**one, key: value})


def test_position_flag_limits_skip_a_continuous_joint(tmp_path):
    """``joint_position`` checks the coordinates of one-coordinate joints against the URDF's
    limits (j1: ±2 rad, j2: ±0.2 m) and never the cos/sin pair of a continuous joint."""
    from hqp_hybrid.controller import _position_limits

    robot = _oblique(tmp_path, "continuous")
    assert robot.nq == 4 and robot.nv == 3
    lo, hi = _position_limits(robot)
    np.testing.assert_array_equal(lo, [-2.0, -0.2, -np.inf, -np.inf])
    np.testing.assert_array_equal(hi, [2.0, 0.2, np.inf, np.inf])
    lo, hi = _position_limits(_oblique(tmp_path, "revolute"))
    np.testing.assert_array_equal(lo, [-2.0, -0.2, -2.0])
    np.testing.assert_array_equal(hi, [2.0, 0.2, 2.0])
