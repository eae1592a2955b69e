"""DAQP's own hierarchical mode against the library's strict cascade.

DAQP solves a prioritised set of constraints in one C call (``daqp.solve(None, None, A, bu, bl,
sense, break_points)``, each level's rows softened in turn). This script checks whether that
gives the lexicographic least-squares optimum the controller needs:

1. a 4-unknown problem: one row x·a₁ = b₁ first, then five rows A₂ x = b₂ in least squares
   (more rows than free directions), against the null-space reference;
2. 400 QP-D problems of the Panda in contact (``benchmarks/tick.py``'s states; 0.2×, 0.3×, 0.5×
   torque limits and none), against :class:`hqp_hybrid.qp.HierarchicalSolver`.

Run: ``python benchmarks/daqp_hierarchy.py``. Prints the errors and the time per call.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import daqp
import numpy as np

import hqp_hybrid as hh
from hqp_hybrid.qp import HierarchicalSolver, Problem

sys.path.insert(0, str(Path(__file__).resolve().parent))

BIG = 1e30  # DAQP's infinity


def native(problem: Problem):
    """x of DAQP's hierarchical mode on ``problem``: variable bounds and hard rows first (rows
    scaled to unit norm), then each level's rows as equalities (b ≤ A x ≤ b, each level scaled
    by one factor, which leaves its optimum as it is), a least-norm level last."""
    n = problem.levels[0].A.shape[1]
    norms = np.maximum(np.linalg.norm(problem.C, axis=1), 1e-300)
    scales = [1.0 / max(np.abs(lv.A).max(), 1e-300) for lv in problem.levels]
    levels = [(lv.A * k, lv.b * k) for lv, k in zip(problem.levels, scales, strict=True)]
    rows = [problem.E, problem.C / norms[:, None]] + [A for A, _ in levels] + [np.eye(n)]
    lower = [problem.e, problem.l / norms] + [b for _, b in levels] + [np.zeros(n)]
    upper = [problem.e, problem.u / norms] + [b for _, b in levels] + [np.zeros(n)]
    breaks = [n + problem.E.shape[0] + problem.C.shape[0]]
    for lv in problem.levels:
        breaks.append(breaks[-1] + lv.A.shape[0])
    breaks.append(breaks[-1] + n)
    bl = np.clip(np.concatenate([problem.lb, *lower]), -BIG, BIG)
    bu = np.clip(np.concatenate([problem.ub, *upper]), -BIG, BIG)
    sense = np.zeros(bl.size, dtype=np.int32)
    t0 = time.perf_counter()
    x, _, flag, _ = daqp.solve(
        None, None, np.vstack(rows), bu, bl, sense, np.array(breaks, dtype=np.int32)
    )
    return x, flag, time.perf_counter() - t0


def toy() -> None:
    rng = np.random.default_rng(1)
    a1, b1 = rng.normal(size=(1, 4)), rng.normal(size=1)
    A2, b2 = rng.normal(size=(5, 4)), rng.normal(size=5)
    x1 = np.linalg.lstsq(a1, b1, rcond=None)[0]
    Z = np.linalg.svd(a1)[2][1:].T
    x_ref = x1 + Z @ np.linalg.lstsq(A2 @ Z, b2 - A2 @ x1, rcond=None)[0]
    problem = Problem(
        levels=[hh.qp.Level("first", a1, b1), hh.qp.Level("second", A2, b2)],
        E=np.zeros((0, 4)),
        e=np.zeros(0),
        C=np.zeros((0, 4)),
        l=np.zeros(0),
        u=np.zeros(0),
        lb=np.full(4, -np.inf),
        ub=np.full(4, np.inf),
    )
    x, flag, _ = native(problem)
    print(
        f"toy: exit {flag}; second level's residual {np.linalg.norm(A2 @ x - b2):.4f} "
        f"(least squares: {np.linalg.norm(A2 @ x_ref - b2):.4f}); "
        f"error {np.abs(x - x_ref).max():.3f}"
    )


def controller_problems() -> list[Problem]:
    """The QP-D problems of ``tick.py``'s contact states, captured at the solver."""
    from tick import contact_tick

    captured: list[Problem] = []
    solve = HierarchicalSolver.solve

    def capture(self, problem):
        captured.append(problem)
        return solve(self, problem)

    robot = hh.Robot.load("panda")
    rng = np.random.default_rng(0)
    table = hh.Plane(point=robot.tool_pose(robot.q_home).translation, normal=(0, 0, 1))
    gains = hh.Gains(kp=3950, kd=126, kf=1, dn=60, kr=3950, kw=126, kq=10, dq=4, ct=1)
    HierarchicalSolver.solve = capture
    try:
        for cap in (0.2, 0.3, 0.5, None):
            ctrl = hh.HybridController(
                robot,
                table,
                gains,
                law="D",
                task="pose",
                torque_limits=None if cap is None else cap * robot.effort_limit,
                qp=hh.QPOptions(fast_path=False),
                safety=hh.SafetyOptions(force_fallback=False),
            )
            for _ in range(100):
                ctrl.step(*contact_tick(robot, rng, binding=cap is not None))
    finally:
        HierarchicalSolver.solve = solve
    return captured


def main() -> None:
    toy()
    problems = controller_problems()
    errors, times, flags = [], [], {}
    for problem in problems:
        n = problem.levels[0].A.shape[1]
        rows = [lv.A.shape[0] for lv in problem.levels]
        ref = HierarchicalSolver(n, rows, problem.E.shape[0], problem.C.shape[0]).solve(problem)
        x, flag, dt = native(problem)
        flags[flag] = flags.get(flag, 0) + 1
        times.append(dt)
        errors.append(np.abs(x - ref.x).max() / max(1.0, np.abs(ref.x).max()))
    e = np.array(errors)
    print(
        f"{len(problems)} QP-D problems: exit flags {flags}; error against the cascade, "
        f"relative: median {np.median(e):.3g}, 90 % {np.quantile(e, 0.9):.3g}, max {e.max():.3g}; "
        f"{1e6 * np.median(times):.0f} µs per call"
    )


if __name__ == "__main__":
    main()
