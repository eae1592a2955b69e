"""The binding-limit map's rules (``benchmarks/limits_map.py``): the verdict of a cell, the
timing a time-scaled run found, and the targets each cell is held to, on rows made by hand at
either side of every threshold (no simulation)."""

from __future__ import annotations

import pytest
from conftest import load_script

lm = load_script("benchmarks/limits_map.py", "benchmark_limits_map_rules")


def row(**kw: float | bool | int) -> dict:
    """A map row: a clean run unless ``kw`` says otherwise."""
    base = dict(
        force_rms=1.0,
        max_fn=20.0,
        tangential_rms_mm=1.0,
        path_rms_mm=1.0,
        mode_switches=2,
        min_scale=1.0,
        slide_time=3.0,
        completed=True,
        degraded_ticks=0,
    )
    return {**base, **kw}


CLIPPED = row()


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({}, "tie"),
        # each measure 10 % plus its floor worse than clipped's is a loss; just inside, a tie
        ({"force_rms": 1.1 + 0.05 + 1e-9}, "lose"),
        ({"force_rms": 1.1 + 0.05 - 1e-9}, "tie"),
        ({"max_fn": 22.0 + 0.5 + 1e-9}, "lose"),
        ({"max_fn": 22.0 + 0.5 - 1e-9}, "tie"),
        ({"tangential_rms_mm": 1.1 + 0.05 + 1e-9}, "lose"),
        ({"tangential_rms_mm": 1.1 + 0.05 - 1e-9}, "tie"),
        # mode switches: more than max(2, clipped's)
        ({"mode_switches": 3}, "lose"),
        # a win needs a 1.5× smaller force RMS and nothing worse
        ({"force_rms": 1.0 / 1.5 - 1e-9}, "win"),
        ({"force_rms": 1.0 / 1.5 + 1e-9}, "tie"),
        ({"force_rms": 0.1, "mode_switches": 3}, "lose"),
        ({"error": "IKFailed"}, "n/a"),
    ],
)
def test_verdict_thresholds(change: dict, expected: str) -> None:
    assert lm.verdict(row(**change), CLIPPED) == expected


def test_verdict_allows_as_many_switches_as_clipping() -> None:
    clipped = row(mode_switches=6)
    assert lm.verdict(row(mode_switches=6), clipped) == "tie"
    assert lm.verdict(row(mode_switches=7), clipped) == "lose"


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({}, "nominal"),
        ({"slide_time": 3.0 * 1.01 + 1e-3 + 1e-6}, "slower"),
        ({"min_scale": 0.99}, "slower"),
        ({"completed": False}, "none"),
        ({"completed": False, "slide_time": 20.05, "min_scale": 0.0}, "none"),
    ],
)
def test_timing(change: dict, expected: str) -> None:
    assert lm.timing(row(**change)) == expected


def cell(qp: dict, scaled: dict, clipped: dict) -> dict[str, dict]:
    return {"qp": qp, "qp+time scaling": scaled, "clipped": clipped}


def test_a_cell_is_held_to_the_target_of_its_kind() -> None:
    off = row(force_rms=0.9)  # clipping off by more than 0.2 N
    # nominal timing: the QP must be 3× better than clipping
    checks = lm.target_checks(cell(row(force_rms=0.3), row(force_rms=0.3), off))
    assert checks == {
        "not_lost": True,
        "nominal_3x": True,
        "slower_held": None,
        "none_reported": None,
        "soft_touchdown": None,  # (no start-pose margin given)
    }
    assert not lm.target_checks(cell(row(force_rms=0.31), row(), off))["nominal_3x"]
    # clipping within 0.2 N: no such target
    assert lm.target_checks(cell(row(), row(), row(force_rms=0.2)))["nominal_3x"] is None
    # only a slower timing: the time-scaled run must hold 0.05 N, 0.05 mm, 2 switches
    held = row(force_rms=0.05, path_rms_mm=0.05, slide_time=5.0, min_scale=0.4)
    checks = lm.target_checks(cell(row(force_rms=0.1), held, off))
    assert checks["slower_held"] and checks["nominal_3x"] is None
    for miss in ({"force_rms": 0.051}, {"path_rms_mm": 0.051}, {"mode_switches": 3}):
        assert not lm.target_checks(cell(row(), {**held, **miss}, off))["slower_held"], miss
    # no timing: the QP's ticks must say so
    none = row(completed=False, min_scale=0.0, slide_time=20.05)
    assert not lm.target_checks(cell(row(), none, off))["none_reported"]
    checks = lm.target_checks(cell(row(degraded_ticks=12), none, off))
    assert checks["none_reported"] and checks["slower_held"] is None


def test_a_held_run_is_within_every_bound_and_the_speed_limits() -> None:
    good = row(force_rms=0.05, path_rms_mm=0.05, mode_switches=2, max_speed_ratio=1.02)
    assert lm.held(good)
    for miss in (
        {"force_rms": 0.0501},
        {"path_rms_mm": 0.0501},
        {"mode_switches": 3},
        {"max_speed_ratio": 1.0201},
        {"force_rms": float("nan")},  # no touchdown
    ):
        assert not lm.held({**good, **miss}), miss


def test_the_targets_table_counts_cells_per_robot() -> None:
    rows = []
    for robot, (qp_rms, scaled_path) in {"panda": (0.1, 0.01), "xarm7": (2.0, 0.2)}.items():
        for freq in (0.5, 1.0):
            key = dict(robot=robot, cap=0.2, freq=freq, point=0)
            rows.append({**key, **row(force_rms=qp_rms), "variant": "qp"})
            scaled = row(force_rms=0.01, path_rms_mm=scaled_path, slide_time=4.0)
            rows.append({**key, **scaled, "variant": "qp+time scaling"})
            rows.append({**key, **row(force_rms=1.0), "variant": "clipped"})
    text = lm.targets_table(rows, margin=lambda *_: 0.5)  # (arms that hold themselves)
    lines = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines()}
    assert lines["default QP not losing"].endswith("| 2 of 2 | 0 of 2 |")
    slower = next(v for k, v in lines.items() if k.startswith("only slower"))
    assert slower.endswith("| 2 of 2 | 0 of 2 |")
    # runs without a recorded speed are not counted; 2 % over the limit is not over it
    speed = next(v for k, v in lines.items() if k.startswith("clipped: runs over"))
    assert speed.endswith("| 0 of 0 | 0 of 0 |")
    for r in rows:
        r["max_speed_ratio"] = 1.02 if r["robot"] == "panda" else 1.021
        r["path_rms_mm"] = min(r["path_rms_mm"], 0.05)
    lines = {
        line.split(" | ")[0].lstrip("| "): line
        for line in lm.targets_table(rows, margin=lambda *_: 0.5).splitlines()
    }
    speed = next(v for k, v in lines.items() if k.startswith("clipped: runs over"))
    assert speed.endswith("| 0 of 2 | 2 of 2 |")
    # held: the time-scaled runs (0.01 N) on both robots but the xArm7's over its speed limits
    scaled = next(v for k, v in lines.items() if k.startswith("qp+time scaling: runs held"))
    assert scaled.endswith("| 2 of 2 | 0 of 2 |")


def test_a_soft_touchdown_is_held_where_the_arm_cannot_hold_itself() -> None:
    """Only where the start pose's margin is below 0: the QP's largest f_n before the slide at
    most 0.6× the clipped law's, and at most 2 mode switches; the targets table counts those
    cells."""

    def cell(qp_peak: float, switches: int = 2) -> dict:
        clipped = row(pre_slide_peak=50.0)
        return {"qp": row(pre_slide_peak=qp_peak, mode_switches=switches), "clipped": clipped}

    assert lm.target_checks(cell(30.0), margin=-0.1)["soft_touchdown"]
    assert not lm.target_checks(cell(30.0 + 1e-9), margin=-0.1)["soft_touchdown"]
    assert not lm.target_checks(cell(10.0, switches=3), margin=-0.1)["soft_touchdown"]
    for margin in (0.0, 0.2, None):  # an arm that holds itself (or no margin): not of the kind
        assert lm.target_checks(cell(60.0), margin=margin)["soft_touchdown"] is None
    old = {"qp": row(touchdown_peak=10.0), "clipped": row(touchdown_peak=50.0)}  # (no such peak)
    assert lm.target_checks(old, margin=-0.1)["soft_touchdown"] is None
    rows = []
    for cap, peak in ((0.18, 20.0), (0.2, 40.0), (0.4, 60.0)):
        key = dict(robot="panda", cap=cap, freq=1.0, point=0)
        rows.append({**key, **row(pre_slide_peak=peak), "variant": "qp"})
        rows.append({**key, **row(pre_slide_peak=50.0), "variant": "clipped"})
    table = lm.targets_table(rows, margin=lambda robot, point, cap: 0.3 if cap > 0.3 else -0.1)
    line = next(x for x in table.splitlines() if "cannot hold itself" in x)
    assert line.endswith("| 1 of 2 |")


def test_the_start_margin_is_the_gravity_margin_of_the_start_pose() -> None:
    """The margin against pinocchio's RNEA at rest (not its gravity call) on the runner's IK
    start pose, with numpy's arithmetic; the Panda's settle pose needs between 0.20× and 0.22×
    of its URDF limits to hold itself, the xArm7's between 0.30× and 0.40×."""
    import numpy as np
    import pinocchio as pin

    from hqp_hybrid.sim.runner import initial_configuration

    for robot_name in ("panda", "xarm7"):
        scenario = lm.cell_scenario(robot_name, 1.0, 1.0, 0, "qp")
        robot = scenario.robot
        q, _ = initial_configuration(robot, scenario)
        zero = np.zeros(robot.nv)
        g = pin.rnea(robot.model, robot.model.createData(), q, zero, zero)
        for cap in lm.CAPS:
            want = 1.0 - float(np.max(np.abs(g) / (cap * robot.effort_limit)))
            assert lm.start_margin(robot_name, 0, cap) == pytest.approx(want, abs=1e-12)
    assert lm.start_margin("panda", 0, 0.20) < 0.0 < lm.start_margin("panda", 0, 0.22)
    assert lm.start_margin("xarm7", 0, 0.30) < 0.0 < lm.start_margin("xarm7", 0, 0.40)


def test_a_resumed_map_runs_only_the_jobs_it_does_not_hold(tmp_path) -> None:
    """``--resume``: the rows already written are kept, and only the missing jobs are run."""
    ran: list[tuple] = []

    def fake(job: tuple) -> dict:
        ran.append(job)
        robot, cap, freq, point, variant = job[:5]
        return dict(robot=robot, cap=cap, freq=freq, point=point, variant=variant, n=len(ran))

    jobs = [("panda", 0.2, f, 0, v, False, False) for f in (0.5, 1.0) for v in ("qp", "clipped")]
    path = tmp_path / "map.jsonl"
    first = lm.run_jobs(fake, jobs[:3], 0, path)
    assert len(first) == 3 and len(path.read_text().splitlines()) == 3
    ran.clear()
    rows = lm.run_jobs(fake, jobs, 0, path, resume=True)
    assert ran == [jobs[3]]  # the one job the file did not hold
    assert len(rows) == 4 and len(path.read_text().splitlines()) == 4
    ran.clear()
    assert len(lm.run_jobs(fake, jobs[:1], 0, path)) == 1  # no resume: the file starts again
    assert len(path.read_text().splitlines()) == 1
