"""PlaCo peer of the per-tick benchmark: our Panda task set solved by ``placo.DynamicsSolver``.

PlaCo (placo==0.10.2) is a C++ whole-body QP solver. One :class:`PlacoPeer` builds, once, a
``DynamicsSolver`` on the Panda of :meth:`hqp_hybrid.robot.Robot.load` and then solves one
control tick per :meth:`PlacoPeer.tick` call:

* model: the same URDF (example-robot-data), rewritten in memory before PlaCo reads it: the
  locked joints (the Panda fingers) become ``fixed`` joints (pinocchio then merges their inertia
  into the hand, as ``buildReducedModel`` does at q = 0), visuals/collisions are dropped (no
  meshes are loaded), and a fixed link named ``robot.tool_frame`` is added at the registry's
  ``tool_offset`` in ``tool_parent`` (for the Panda: 0.15 m along ``panda_hand``'s z axis). The
  text goes through ``RobotWrapper``'s ``urdf_content`` argument, so no temporary file is written.
  PlaCo always adds a free-flyer root joint: it is masked with ``mask_fbase(True)``;
* tasks: a position task and an orientation task at the tool (soft, weight 1, kp = 1000, PlaCo's
  default, critically damped kd), a joints (posture) task towards ``q_home`` (soft, weight 1e-2);
* contact: an external wrench contact at the tool expressed in the world
  (``LOCAL_WORLD_ALIGNED``), its wrench ``w_ext = (f, m)`` set each tick. PlaCo writes the
  dynamics as ``tau = M qdd + h - Jᵀ w_ext``, i.e. ``w_ext`` is the wrench the environment
  applies *on* the robot: (0, 0, +10 N) is a surface pushing up on the tool;
* torque limits on (URDF efforts), dt = 1 ms, ``solve(True)`` (PlaCo integrates its own state;
  the next tick overwrites it).

Torque regularisation: PlaCo adds ``torque_cost · |tau|²`` (default 1e-3) to the QP. With the
weights above that default pulls tau visibly away from the inverse-dynamics torque (0.37 N·m
max on g(q) ≈ 23 N·m at ``q_home``, zero error and velocity). The peer uses
``torque_cost = 1e-6`` (4e-4 N·m), so its torque is the same control law as ours; the QP has
the same size and structure either way, so the timing does not depend on it.

Run ``python benchmarks/placo_peer.py`` to print the timing and the torque sanity check.
"""

from __future__ import annotations

import gc
import importlib.metadata
import time
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import placo

from hqp_hybrid.robot import Robot
from hqp_hybrid.robots import REGISTRY

_FREE_FLYER_IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # x y z qx qy qz qw
_JOINT_CHILDREN = ("axis", "limit", "mimic", "dynamics", "calibration", "safety_controller")


def placo_urdf(robot_name: str = "panda") -> str:
    """The registry URDF of ``robot_name`` as PlaCo loads it: locked joints fixed, no geometry,
    plus a fixed tool link named like ``Robot.tool_frame``."""
    spec = REGISTRY[robot_name]
    root = ET.parse(spec.urdf_path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    locked = set(spec.locked_joints)
    for joint in root.iter("joint"):
        if joint.get("name") in locked:
            joint.set("type", "fixed")
            for tag in _JOINT_CHILDREN:
                for element in joint.findall(tag):
                    joint.remove(element)
    ET.SubElement(root, "link", name=spec.tool_frame)
    tool_joint = ET.SubElement(root, "joint", name=f"{spec.tool_frame}_joint", type="fixed")
    ET.SubElement(tool_joint, "parent", link=spec.tool_parent)
    ET.SubElement(tool_joint, "child", link=spec.tool_frame)
    ET.SubElement(
        tool_joint, "origin", xyz=" ".join(repr(float(x)) for x in spec.tool_offset), rpy="0 0 0"
    )
    return ET.tostring(root, encoding="unicode")


class PlacoPeer:
    """A PlaCo ``DynamicsSolver`` set up once; :meth:`tick` solves one 1 kHz control tick.

    Args:
        robot_name: A registry robot (``"panda"``).
        torque_cost: PlaCo's torque regularisation weight (PlaCo's own default is 1e-3).
        task_weight: Soft weight of the tool position and orientation tasks.
        posture_weight: Soft weight of the joints task towards ``q_home``.
        kp: Stiffness of the three tasks (1/s²); kd is PlaCo's critical damping 2√kp.
    """

    def __init__(
        self,
        robot_name: str = "panda",
        *,
        torque_cost: float = 1e-6,
        task_weight: float = 1.0,
        posture_weight: float = 1e-2,
        kp: float = 1e3,
    ) -> None:
        self.robot = Robot.load(robot_name)
        self.tool_frame = self.robot.tool_frame
        # The first argument only gives the model directory; the model comes from the text.
        self.wrapper = placo.RobotWrapper(
            str(self.robot.urdf_path), placo.Flags.ignore_collisions, placo_urdf(robot_name)
        )
        names = list(self.wrapper.joint_names())
        expected = [self.robot.model.names[i] for i in range(1, self.robot.model.njoints)]
        if names != expected:
            raise RuntimeError(f"PlaCo joints {names} differ from the hqp_hybrid model {expected}")
        nv = self.robot.nv
        self._q = np.concatenate([_FREE_FLYER_IDENTITY, self.robot.q_home])
        self._v = np.zeros(6 + nv)
        self._wrench = np.zeros(6)
        self._set_state(self.robot.q_home, np.zeros(nv))
        T = self.wrapper.get_T_world_frame(self.tool_frame)

        solver = placo.DynamicsSolver(self.wrapper)
        solver.dt = 1e-3
        solver.mask_fbase(True)
        solver.enable_torque_limits(True)
        solver.torque_cost = torque_cost
        self.position_task = solver.add_position_task(self.tool_frame, T[:3, 3].copy())
        self.position_task.configure("tool_position", "soft", task_weight)
        self.orientation_task = solver.add_orientation_task(self.tool_frame, T[:3, :3].copy())
        self.orientation_task.configure("tool_orientation", "soft", task_weight)
        self.posture_task = solver.add_joints_task()
        self.posture_task.set_joints(
            {name: float(value) for name, value in zip(names, self.robot.q_home, strict=True)}
        )
        self.posture_task.configure("posture", "soft", posture_weight)
        for task in (self.position_task, self.orientation_task, self.posture_task):
            task.kp = kp
        self.contact = solver.add_external_wrench_contact(self.tool_frame, "world")
        self.solver = solver
        self.last_result: placo.DynamicsSolverResult | None = None

    def _set_state(self, q: np.ndarray, v: np.ndarray) -> None:
        self._q[7:] = q
        self._v[6:] = v
        # ``state`` is the C++ struct by reference; whole-vector assignment copies into it.
        self.wrapper.state.q = self._q
        self.wrapper.state.qd = self._v
        self.wrapper.update_kinematics()

    def tool_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position (3,) and rotation (3, 3) in the world at ``q`` (PlaCo's kinematics)."""
        self._set_state(np.asarray(q, dtype=float), np.zeros(self.robot.nv))
        T = self.wrapper.get_T_world_frame(self.tool_frame)
        return T[:3, 3].copy(), T[:3, :3].copy()

    def tick(
        self,
        q: np.ndarray,
        v: np.ndarray,
        x_d: np.ndarray,
        R_d: np.ndarray,
        wrench: np.ndarray,
    ) -> np.ndarray:
        """One control tick: set the state, the tool targets and the contact wrench, solve.

        Args:
            q, v: Joint positions and velocities, shape (nv,).
            x_d: Desired tool position in the world (3,).
            R_d: Desired tool rotation in the world (3, 3).
            wrench: Force (3,) or wrench (force, moment) (6,) the environment applies on the
                tool, world axes at the tool point (the force loop's output).

        Returns:
            tau: Joint torques (nv,).
        """
        self._set_state(q, v)
        self.position_task.target_world = x_d
        self.orientation_task.R_world_frame = R_d
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape == (3,):
            self._wrench[:3] = wrench
            self._wrench[3:] = 0.0
        else:
            self._wrench[:] = wrench
        self.contact.w_ext = self._wrench
        result = self.solver.solve(True)
        if not result.success:
            raise RuntimeError("PlaCo DynamicsSolver failed")
        self.last_result = result
        return np.array(result.tau[6:])


def benchmark_state(peer: PlacoPeer) -> tuple[np.ndarray, ...]:
    """A fixed, realistic tick input near ``q_home``: small joint offsets and velocities, targets
    1–2 mm and 0.01 rad away, tool pushed up by 10 N (tool ~0.36 m above the base, pointing down).
    """
    nv = peer.robot.nv
    signs = np.where(np.arange(nv) % 2 == 0, 1.0, -1.0)
    q = peer.robot.q_home + 0.01 * signs
    v = 0.05 * signs
    x, R = peer.tool_pose(q)
    x_d = x + np.array([0.001, 0.0, -0.002])
    R_d = R @ pin.exp3(np.array([0.0, 0.0, 0.01]))
    wrench = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    return q, v, x_d, R_d, wrench


def time_ticks(n: int = 2000, peer: PlacoPeer | None = None, warmup: int = 200) -> dict:
    """Median and p99 wall time (µs) of :meth:`PlacoPeer.tick` at :func:`benchmark_state`,
    measured with ``time.perf_counter_ns`` around each call (Python-side updates included)."""
    peer = peer or PlacoPeer()
    args = benchmark_state(peer)
    for _ in range(warmup):
        peer.tick(*args)
    samples = np.empty(n)
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for i in range(n):
            t0 = time.perf_counter_ns()
            peer.tick(*args)
            samples[i] = time.perf_counter_ns() - t0
    finally:
        if gc_was_enabled:
            gc.enable()
    us = samples / 1e3
    return {
        "solver": f"placo {importlib.metadata.version('placo')}",
        "n": n,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "min_us": float(us.min()),
    }


def torque_check(peer: PlacoPeer | None = None, force_z: float = 10.0) -> dict:
    """Compare PlaCo's τ with pinocchio at ``q_home``, zero velocity and zero task error.

    Returns the max |Δτ| (N·m) against ``rnea(q, 0, 0)`` (zero wrench) and against
    ``g(q) − Jᵀ F`` with ``F = (0, 0, force_z)`` at the tool (J ``LOCAL_WORLD_ALIGNED``).
    """
    peer = peer or PlacoPeer()
    model = peer.robot.model
    data = model.createData()
    q = peer.robot.q_home.copy()
    zero = np.zeros(model.nv)
    x, R = peer.tool_pose(q)
    g = pin.rnea(model, data, q, zero, zero)
    J = pin.computeFrameJacobian(model, data, q, peer.robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
    F = np.array([0.0, 0.0, force_z, 0.0, 0.0, 0.0])
    tau_0 = peer.tick(q, zero, x, R, np.zeros(6))
    tau_f = peer.tick(q, zero, x, R, F)
    return {
        "max_abs_err_gravity": float(np.max(np.abs(tau_0 - g))),
        "max_abs_err_wrench": float(np.max(np.abs(tau_f - (g - J.T @ F)))),
        "max_abs_g": float(np.max(np.abs(g))),
    }


def main() -> None:
    peer = PlacoPeer()
    timing = time_ticks(peer=peer)
    print(
        f"{timing['solver']}: median {timing['median_us']:.1f} µs, p99 {timing['p99_us']:.1f} µs,"
        f" min {timing['min_us']:.1f} µs per tick (n={timing['n']})"
    )
    for cost in (1e-6, 1e-3):
        check = torque_check(PlacoPeer(torque_cost=cost))
        print(
            f"torque_cost={cost:g}: max|τ−g| {check['max_abs_err_gravity']:.2e} N·m,"
            f" max|τ−(g−JᵀF)| {check['max_abs_err_wrench']:.2e} N·m"
            f" (max|g| {check['max_abs_g']:.1f} N·m)"
        )


if __name__ == "__main__":
    main()
