"""MuJoCo's soft contact lifts a sliding ball: the scene's contact settings keep it down
(benchmarks/sliding_contact.py; docs/findings.md#fast-sliding-and-mujocos-soft-contact)."""

from __future__ import annotations

import pytest
from conftest import load_script

pytest.importorskip("mujoco")

from hqp_hybrid.sim import MUJOCO_IMPEDANCE, ContactSettings

bench = load_script("benchmarks/sliding_contact.py", "bench_sliding_contact")


def test_at_rest_both_settings_hold_the_ball_at_a_similar_depth() -> None:
    old, new = bench.slide(MUJOCO_IMPEDANCE, 0.0), bench.slide(ContactSettings(), 0.0)
    assert old.lost_steps == 0 and new.lost_steps == 0
    # measured 0.145 and 0.114 mm: the same order of stiffness
    assert 0.5 < new.mean_penetration / old.mean_penetration < 1.0


def test_mujocos_default_impedance_loses_a_ball_sliding_on_a_circle() -> None:
    s = bench.slide(MUJOCO_IMPEDANCE, 1.5)
    assert s.lost_steps > 50, s  # measured 208 of 1000 steps, f_n std 5.2 N at a constant 10 N


def test_the_scene_contact_keeps_a_ball_sliding_at_2_hz() -> None:
    rest, s = bench.slide(ContactSettings(), 0.0), bench.slide(ContactSettings(), 2.0)
    assert s.lost_steps == 0, s
    assert s.normal_force_std < 0.01, s  # the constant 10 N comes through
    assert s.min_penetration > 0.3 * rest.mean_penetration, (s, rest)  # measured 0.053/0.114
