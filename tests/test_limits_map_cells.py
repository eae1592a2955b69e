"""Cells of the binding-limit map (``benchmarks/limits_map.py``) where a capped arm cannot hold
its own weight off the table: the QP against the clipped law, asserted on the map's own verdict
and metrics (docs/findings.md#a-capped-arm-resting-on-the-surface).

Before free mode's release check, the QP switched mode 19 times in the xArm7 cell (clipped: 10)
and 15 times in the Panda cell (clipped: 2): the tool resting on the table after a lift-off or a
fall crossed the release level on every bounce.
"""

from __future__ import annotations

from functools import cache

import pytest
from conftest import load_script

pytest.importorskip("mujoco")


lm = load_script("benchmarks/limits_map.py", "benchmark_limits_map")


@cache
def run(robot: str, cap: float, freq: float, point: int, variant: str) -> dict:
    """One row of the map."""
    return lm.run_cell((robot, cap, freq, point, variant))


def cell(robot: str, cap: float, freq: float, point: int) -> tuple[dict, dict]:
    """(QP, clipped) rows of one cell."""
    return run(robot, cap, freq, point, "qp"), run(robot, cap, freq, point, "clipped")


def test_xarm7_near_030_1hz_wins_and_rests_instead_of_chattering() -> None:
    """xArm7, 0.30×, 1 Hz, near point: measured QP 0.048 N / 13.4 N / 3.15 mm / 2 switches (the
    tool rests on the table where free mode could not hold it off, flagged ``release_held``),
    clipped 8.541 N / 167.4 N / 129.92 mm / 10 switches; 19 switches before the check."""
    qp, clipped = cell("xarm7", 0.30, 1.0, 0)
    assert qp["completed"] and clipped["completed"]
    assert qp["mode_switches"] <= 2, qp["mode_switches"]
    assert qp["force_rms"] <= 0.5, qp["force_rms"]
    assert qp["max_fn"] <= 45.0, qp["max_fn"]
    assert lm.verdict(qp, clipped) == "win"


def test_xarm7_near_022_1hz_rests_through_the_bounces_of_its_fall() -> None:
    """xArm7, 0.22×, 1 Hz, near point: the capped arm cannot hold itself in the settle phase,
    falls 20 mm onto the table and bounces off it up to 0.5 mm. Measured: QP 1.287 N / 31.1 N /
    68.4 mm / 2 switches, clipped 10.000 N / 199.4 N / 251.3 mm / 2 (the tool never presses);
    with releases refused only in the surface (``rest_height`` = 0) the QP switched mode 8
    times, 6 of them in the settle phase, and lost the cell."""
    qp, clipped = cell("xarm7", 0.22, 1.0, 0)
    assert qp["completed"] and clipped["completed"]
    assert qp["mode_switches"] <= 2, qp["mode_switches"]
    assert qp["force_rms"] <= 0.5 * clipped["force_rms"], qp["force_rms"]
    assert qp["max_fn"] <= 45.0, qp["max_fn"]
    assert lm.verdict(qp, clipped) == "win"


def test_panda_far_020_half_hz_no_chatter_after_lift_off() -> None:
    """Panda, 0.20×, 0.5 Hz, far point: measured QP 0.018 N / 10.2 N / 0.005 mm / 2 switches,
    clipped 2.122 N / 55.4 N / 0.65 mm / 2 switches. Before the release check and the scale's
    band the QP switched 15–22 times here (the tool falling back onto the table after the
    lift-off) and touched down at 32.8–33.5 N."""
    qp, clipped = cell("panda", 0.20, 0.5, 1)
    assert qp["completed"] and clipped["completed"]
    assert qp["mode_switches"] <= 2, qp["mode_switches"]
    assert qp["force_rms"] <= 0.05, qp["force_rms"]
    assert qp["tangential_rms_mm"] <= 0.05, qp["tangential_rms_mm"]
    assert qp["max_fn"] <= 15.0, qp["max_fn"]
    assert lm.verdict(qp, clipped) == "win"


def test_a_refused_release_is_remembered_until_contact_or_a_release() -> None:
    """ContactMonitor.held: set by hold(), kept through the next release attempts (the
    controller then asks free mode for the whole reference), cleared by f_n above the threshold
    or by a release that went through."""
    from hqp_hybrid.contact import ContactMonitor

    m = ContactMonitor()
    assert m.update(2.0) and not m.held
    assert not m.update(0.1)  # a release: the controller may refuse it
    m.hold()
    assert m.in_contact and m.held
    assert not m.update(0.1) and m.held  # the next attempt still knows the last was refused
    m.hold()
    assert m.update(2.0) and not m.held  # pressed again: an ordinary contact
    assert not m.update(0.1)
    assert not m.update(0.1) and not m.held  # the release went through
    m.hold()
    m.reset()
    assert not m.in_contact and not m.held


def test_panda_over_demand_keeps_the_force_without_torque_jumps() -> None:
    """Panda, 0.22×, 1.5 Hz, near point: the limits cannot carry the circle. Measured with the
    motion scale's band: QP 0.144 N / 10.7 N / 2 switches (clipped 5.30 N / 25.3 N); without the
    band the scale's vertex jumped (the shoulder torque over its whole range in a tick) and the
    QP lost the contact: 20.66 N / 257 N / 5 switches. With time scaling and the planned speed
    profile the tool stays on the slowed path: 0.027 N and 0.02 mm from it, the slide taking
    5.6 s, the QP's own scale staying at 1 (the scale alone: 0.104 N and 0.58 mm, s down to
    0.08; 6.71 mm when the follower slowed the reference a second time)."""
    qp = run("panda", 0.22, 1.5, 0, "qp")
    assert qp["completed"]
    assert qp["force_rms"] <= 0.5, qp["force_rms"]
    assert qp["max_fn"] <= 15.0, qp["max_fn"]
    assert qp["mode_switches"] <= 2, qp["mode_switches"]
    scaled = run("panda", 0.22, 1.5, 0, "qp+time scaling")
    assert scaled["completed"] and scaled["mode_switches"] <= 2
    assert scaled["force_rms"] <= 0.05, scaled["force_rms"]
    assert scaled["path_rms_mm"] <= 0.05, scaled["path_rms_mm"]
    assert scaled["slide_time"] > 3.5  # the path did slow down, planned
    assert scaled["min_scale"] > 0.5  # before the limits bind, not after


def test_panda_far_026_15hz_the_planned_path_holds_force_and_geometry() -> None:
    """Panda, 0.26×, 1.5 Hz, far point: the cell every variant lost before the planned speed
    profile (QP 10.4 N / 125 N / 4 switches, the scale alone 9.52 N / 123 N / 7.9 mm; clipped
    2.69 N / 21.4 N / 0.59 mm). Measured with the profile: 0.023 N, 0.02 mm from the path,
    2 switches, the slide taking 4.6 s instead of 3."""
    scaled = run("panda", 0.26, 1.5, 1, "qp+time scaling")
    clipped = run("panda", 0.26, 1.5, 1, "clipped")
    assert scaled["completed"] and scaled["mode_switches"] <= 2
    assert scaled["force_rms"] <= 0.05, scaled["force_rms"]
    assert scaled["path_rms_mm"] <= 0.05, scaled["path_rms_mm"]
    assert scaled["max_fn"] <= 12.0, scaled["max_fn"]
    assert 3.2 < scaled["slide_time"] < 8.0, scaled["slide_time"]
    assert lm.verdict(scaled, clipped) == "win"


def test_panda_near_018_1hz_a_rebound_is_not_a_release() -> None:
    """Panda, 0.18×, 1 Hz, near point: the capped arm cannot hold itself (torque margin < 0),
    lands at 38.4 N and rebounds. Before the margin check of a release while pressing, the
    rebound released and re-touched (3 switches against clipping's 1: a loss, time scaled
    0.091 N / 1.57 mm); measured with it: 1 switch, 0.035 N, 1.04 mm (clipped 4.14 N, 55.8 N,
    1.74 mm)."""
    scaled = run("panda", 0.18, 1.0, 0, "qp+time scaling")
    clipped = run("panda", 0.18, 1.0, 0, "clipped")
    assert scaled["completed"] and scaled["mode_switches"] == 1, scaled["mode_switches"]
    assert scaled["force_rms"] <= 0.06, scaled["force_rms"]
    assert lm.verdict(scaled, clipped) == "win"


def test_the_supervisor_variant_puts_the_floor_on_the_qp_runs_only() -> None:
    """``--supervisor`` (the map of the QP with the Supervisor floor): on for both QP variants,
    never for the clipped law (which has no QP to fall back from)."""
    import hqp_hybrid as hh

    for variant in lm.VARIANTS:
        plain = lm.cell_scenario("panda", 0.22, 1.0, 0, variant).controller
        floor = lm.cell_scenario("panda", 0.22, 1.0, 0, variant, supervisor=True).controller
        assert plain.supervisor is None
        if variant == "clipped":
            assert floor.supervisor is None
        else:
            assert floor.supervisor == hh.Supervisor()


def test_the_joint_limits_variant_puts_them_on_the_qp_runs_only() -> None:
    """``--joint-limits``: JointLimits on both QP variants, never on the clipped law (whose
    clipping cannot keep q̈ rows, and which refuses them)."""
    import hqp_hybrid as hh

    for variant in lm.VARIANTS:
        plain = lm.cell_scenario("panda", 0.22, 1.0, 0, variant).controller
        joint = lm.cell_scenario("panda", 0.22, 1.0, 0, variant, joint_limits=True).controller
        assert not any(isinstance(lim, hh.JointLimits) for lim in plain.limits)
        assert any(isinstance(lim, hh.JointLimits) for lim in joint.limits) == (
            variant != "clipped"
        )


def test_panda_near_022_1hz_joint_speeds_with_and_without_joint_limits() -> None:
    """Panda, 0.22×, 1 Hz, near point (the torque-cap example's cell): without joint limits the
    QP's win runs joints 1 and 3 at up to 2.6× the URDF's 2.175 rad/s (the clipped law at up to
    2.7×), which a real Panda would stop on; with JointLimits and time scaling the run stays
    within them and still holds the force and the path (measured: 0.025 N, 0.02 mm from the
    path, the slide taking 3.7 s instead of 3)."""
    qp = run("panda", 0.22, 1.0, 0, "qp")
    assert qp["max_speed_ratio"] > 1.5, qp["max_speed_ratio"]
    job = ("panda", 0.22, 1.0, 0, "qp+time scaling", False, True)
    held = lm.run_cell(job)
    assert held["joint_limits"] and held["completed"]
    assert held["max_speed_ratio"] <= 1.02, held["max_speed_ratio"]
    assert held["force_rms"] <= 0.05, held["force_rms"]
    assert held["path_rms_mm"] <= 0.05, held["path_rms_mm"]
    assert held["mode_switches"] <= 2, held["mode_switches"]
