"""DAQP's own hierarchical mode against the library's level-by-level cascade.

DAQP solves a prioritised set of constraints in one C call (``daqp.solve(None, None, A, bu, bl,
sense, break_points)``, each level's rows softened in turn). This script measures, on three sets
of strict problems, how close its point is to the cascade's lexicographic optimum
(``SolverSettings(native=False, equality_first=False)``, the reference; its time is row 0):

1. the levels' rows given as they are (DAQP scales each row to unit norm, which reweights a
   level's least squares);
2. each level's rows turned into rows of one norm (:mod:`hqp_hybrid.qp.native`), DAQP's
   default tolerances;
3. the same with ``primal_tol`` and ``rho_soft`` at 1e-8 (the library's settings);
4. the solver's default path: that point's working set, solved exactly and certified
   (:mod:`hqp_hybrid.qp.active_set`), or the cascade.

The sets: the Panda's contact states of ``benchmarks/tick.py`` (QP-D and QP-K, torque limits
0.2×, 0.3×, 0.5× and none), and the problems of four closed-loop runs of the limits map (QP-D,
captured from the cascade). Per set and variant: the relative error of x against the cascade
(median, max), how many points are lexicographically worse (the first level whose residual
differs by more than 1e-7 relative is larger), and the median time of the call; for the
default, how often DAQP's working set was certified (the cascade solved the rest).

Run: ``python benchmarks/daqp_hierarchy.py`` (about 3 minutes).
"""

from __future__ import annotations

import copy
import dataclasses
import sys
import time
from pathlib import Path

import daqp
import numpy as np

import hqp_hybrid as hh
from hqp_hybrid.qp import HierarchicalSolver, Problem, SolverSettings
from hqp_hybrid.qp.guards import validate

sys.path.insert(0, str(Path(__file__).resolve().parent))

CASCADE = SolverSettings(native=False, equality_first=False)
NATIVE = SolverSettings(native=True, equality_first=False)
DEFAULT_TOLERANCES = {"primal_tol": 1e-6, "rho_soft": 1e-6}  # DAQP's own


def as_given(problem: Problem) -> np.ndarray | None:
    """x of DAQP's hierarchical mode with the levels' rows as they are: bounds and hard rows
    first, then each level's rows as equalities (b ≤ A x ≤ b), a least-norm level last."""
    n = problem.levels[0].A.shape[1]
    rows = [problem.E, problem.C] + [lv.A for lv in problem.levels] + [np.eye(n)]
    lower = [problem.e, problem.l] + [lv.b for lv in problem.levels] + [np.zeros(n)]
    upper = [problem.e, problem.u] + [lv.b for lv in problem.levels] + [np.zeros(n)]
    breaks = [n + problem.E.shape[0] + problem.C.shape[0]]
    for lv in problem.levels:
        breaks.append(breaks[-1] + lv.A.shape[0])
    breaks.append(breaks[-1] + n)
    bl = np.concatenate([problem.lb, *lower])
    bu = np.concatenate([problem.ub, *upper])
    sense = np.zeros(bl.size, dtype=np.int32)
    x, _, flag, _ = daqp.solve(
        None, None, np.vstack(rows), bu, bl, sense, np.array(breaks, dtype=np.int32)
    )
    return x if flag in (1, 2) else None


def captured_by(run) -> list[Problem]:
    """The strict problems the solver sees while ``run()`` runs (copies: the arrays are
    buffers reused from tick to tick)."""
    captured: list[Problem] = []
    solve = HierarchicalSolver.solve

    def capture(self, problem):
        if self.priorities == "strict":
            captured.append(copy.deepcopy(problem))
        return solve(self, problem)

    HierarchicalSolver.solve = capture
    try:
        run()
    finally:
        HierarchicalSolver.solve = solve
    return captured


def tick_states() -> list[Problem]:
    """QP-D and QP-K problems of ``tick.py``'s contact states, 100 per law and limit."""
    from tick import contact_tick, qp_controller

    robot = hh.Robot.load("panda")
    rng = np.random.default_rng(0)
    table = hh.Plane(point=robot.tool_pose(robot.q_home).translation, normal=(0, 0, 1))

    def run():
        for law in ("D", "K"):
            for cap in (0.2, 0.3, 0.5, None):
                limits = None if cap is None else cap * robot.effort_limit
                qp = hh.QPOptions(fast_path=False, settings=CASCADE)
                ctrl = qp_controller(robot, table, law, limits, qp)
                for _ in range(100):
                    ctrl.step(*contact_tick(robot, rng, binding=cap is not None))

    return captured_by(run)


def closed_loop() -> list[Problem]:
    """The problems of four binding cells of the limits map, run with the cascade."""
    from limits_map import cell_scenario

    from hqp_hybrid.sim import run as run_scenario

    def run():
        for robot, cap, freq, point in (
            ("panda", 0.22, 1.5, 0),
            ("panda", 0.18, 0.5, 1),
            ("xarm7", 0.20, 1.0, 1),
            ("panda", 0.30, 1.5, 1),
        ):
            scn = cell_scenario(robot, cap, freq, point, "qp")
            config = dataclasses.replace(scn.controller, qp=hh.QPOptions(settings=CASCADE))
            run_scenario(dataclasses.replace(scn, controller=config), progress=False)

    return captured_by(run)


def solver_for(problem: Problem, settings: SolverSettings) -> HierarchicalSolver:
    n = problem.levels[0].A.shape[1]
    rows = [lv.A.shape[0] for lv in problem.levels]
    n_eq = 0 if problem.E is None else problem.E.shape[0]
    n_ineq = 0 if problem.C is None else problem.C.shape[0]
    return HierarchicalSolver(n, rows, n_eq, n_ineq, settings=settings)


def lexicographically_worse(problem: Problem, x: np.ndarray, reference) -> bool:
    """The first level whose residual differs from the reference's by more than 1e-7
    (relative) is larger at x."""
    for level, r in zip(problem.levels, reference.level_residuals, strict=True):
        ours = float(np.linalg.norm(level.A @ x - level.b))
        if abs(ours - r) > 1e-7 * (1.0 + r):
            return ours > r
    return False


def compare(problems: list[Problem]) -> tuple[dict[str, dict], list[bool]]:
    """Per variant: relative errors, lexicographically worse points, failures, times; and per
    problem whether the default path's working set from DAQP was certified.

    Variants 1–3 are DAQP's points of the hierarchy without backoff bands, against the cascade
    on the same; variant 4 is the solver's answer to the problem as it is, against the
    cascade's."""
    out: dict[str, dict] = {}
    certified: list[bool] = []
    solvers: dict[tuple, tuple[HierarchicalSolver, HierarchicalSolver]] = {}
    for problem in problems:
        plain = dataclasses.replace(
            problem, levels=[dataclasses.replace(lv, backoff=0.0) for lv in problem.levels]
        )
        key = (len(problem.levels), *(lv.A.shape for lv in problem.levels), problem.C.shape)
        if key not in solvers:
            solvers[key] = (solver_for(problem, CASCADE), solver_for(problem, NATIVE))
        cascade, native = solvers[key]
        ref_plain = cascade.solve(plain)
        t0 = time.perf_counter()
        ref = cascade.solve(problem)
        cascade_time = time.perf_counter() - t0
        if not (ref.ok and ref_plain.ok):
            continue
        hierarchy = native._native
        assert hierarchy is not None
        variants = {"0. the cascade itself, with bands": (ref.x, cascade_time, ref)}
        t0 = time.perf_counter()
        variants["1. rows as given"] = (as_given(plain), time.perf_counter() - t0, ref_plain)
        for name, tolerances in (
            ("2. rows of one norm, DAQP's tolerances", DEFAULT_TOLERANCES),
            ("3. rows of one norm, 1e-8 (the library's)", {}),
        ):
            saved = dict(hierarchy.daqp_settings)
            hierarchy.daqp_settings.update(tolerances)
            validate(
                plain, native.n_var, native.level_rows, native.n_eq, native.n_ineq, native._stack
            )  # fills the arrays DAQP's call reads
            t0 = time.perf_counter()
            x, _ = hierarchy.solve()
            variants[name] = (x, time.perf_counter() - t0, ref_plain)
            hierarchy.daqp_settings.clear()
            hierarchy.daqp_settings.update(saved)
        outcome: list = []
        native._native_certified = recording(native, outcome)
        t0 = time.perf_counter()
        res = native.solve(problem)
        dt = time.perf_counter() - t0
        del native._native_certified  # (the method again)
        certified.append(bool(outcome) and outcome[0][0] is not None)
        variants["4. certified, with bands (the default)"] = (res.x, dt, ref)
        for name, (x, dt, reference) in variants.items():
            row = out.setdefault(name, {"errors": [], "worse": 0, "failed": 0, "times": []})
            row["times"].append(dt)
            if x is None:
                row["failed"] += 1
                continue
            scale = max(1.0, float(np.abs(reference.x).max()))
            row["errors"].append(float(np.abs(x - reference.x).max()) / scale)
            row["worse"] += lexicographically_worse(problem, x, reference)
    return out, certified


def recording(solver: HierarchicalSolver, outcome: list):
    """The solver's certification step, recording what it returns."""
    step = solver._native_certified

    def recorded(*args):
        outcome.append(step(*args))
        return outcome[-1]

    return recorded


def main() -> None:
    for name, problems in (("tick states", tick_states()), ("closed loop", closed_loop())):
        print(f"{name}: {len(problems)} strict problems")
        print("| variant | error, median | error, max | worse | failed | median µs |")
        print("|---|---:|---:|---:|---:|---:|")
        rows, certified = compare(problems)
        for variant, row in rows.items():
            e = np.array(row["errors"])
            print(
                f"| {variant} | {np.median(e):.1e} | {e.max():.1e} | {row['worse']} | "
                f"{row['failed']} | {1e6 * np.median(row['times']):.0f} |"
            )
        print(f"DAQP's working set certified at once: {np.mean(certified):.1%} of the problems")


if __name__ == "__main__":
    main()
