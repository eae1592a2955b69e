"""The tick's state against pinocchio, called directly: M, h, J, J̇q̇, the tool pose and twist,
M's Cholesky factor; its arrays are copies, not views of pinocchio's buffers."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import ROBOTS

from hqp_hybrid.state import StateComputer

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.mark.parametrize("name", ROBOTS)
def test_state_is_pinocchios_and_owns_its_arrays(robots, name):
    robot = robots[name]
    model, data, fid = robot.model, robot.model.createData(), robot.tool_frame_id
    rng = np.random.default_rng(11)
    states = StateComputer(robot, 6)
    for _ in range(5):
        q = pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq))
        v = rng.normal(size=robot.nv)
        st = states.compute(q, v)
        pin.forwardKinematics(model, data, q, v, np.zeros(robot.nv))
        pose = pin.updateFramePlacement(model, data, fid)
        M = pin.crba(model, data, q).copy()
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(st.M, M, rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.h, pin.rnea(model, data, q, v, np.zeros(robot.nv)), atol=1e-9)
        np.testing.assert_array_equal(st.position, pose.translation)
        np.testing.assert_array_equal(st.rotation, pose.rotation)
        J = pin.computeFrameJacobian(model, data, q, fid, LWA)
        np.testing.assert_allclose(st.J, J, rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.twist, J @ v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.M_chol.T @ st.M_chol, st.M, rtol=0, atol=1e-10)
        assert np.all(np.tril(st.M_chol, -1) == 0.0)
        assert not st.M_chol.flags.writeable
        kept = [a.copy() for a in (st.M, st.h, st.position, st.rotation)]
        states.compute(q + 0.3, -v)  # pinocchio's buffers change: the state's arrays must not
        for a, b in zip(kept, (st.M, st.h, st.position, st.rotation), strict=True):
            np.testing.assert_array_equal(a, b)
