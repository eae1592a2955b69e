"""The whole binding-limit map (``benchmarks/limits_map.py``: both robots, every cap, frequency
and table point, the three variants; about 40 minutes on two cores), under ``-m slow``.

It asserts what the published map shows, with a margin of two cells for the chaotic ones (an
arm that cannot hold itself falls differently on another machine's arithmetic): the counts of
losses and of met targets per robot, the cells with the URDF's limits (nothing binds, nothing
changes: the QP ties the clipped law), and that every run completes its cell without an error.
"""

from __future__ import annotations

import itertools

import pytest
from conftest import load_script

pytest.importorskip("mujoco")

lm = load_script("benchmarks/limits_map.py", "benchmark_limits_map_full")

#: Published (docs/limits_map.md), per robot: losses of the default QP and of the time-scaled
#: QP against the clipped law, and cells meeting each target (of ``lm.target_checks``).
PUBLISHED = {
    "panda": {"qp_losses": 19, "scaled_losses": 6, "slower_held": 18, "none_reported": 0},
    "xarm7": {"qp_losses": 9, "scaled_losses": 6, "slower_held": 1, "none_reported": 45},
}
MARGIN = 2


@pytest.fixture(scope="module")
def cells(tmp_path_factory) -> dict[tuple, dict[str, dict]]:
    jobs = [
        (*job, False, False)
        for job in itertools.product(lm.POINTS, lm.CAPS, lm.FREQS, (0, 1), lm.VARIANTS)
    ]
    rows = lm.run_jobs(lm.run_cell, jobs, 2, tmp_path_factory.mktemp("map") / "map.jsonl")
    return lm.by_cell(rows)


@pytest.mark.slow
def test_every_run_of_the_map_completes_its_cell(cells) -> None:
    errors = [
        (key, v, r["error"]) for key, c in cells.items() for v, r in c.items() if "error" in r
    ]
    assert not errors, errors
    assert len(cells) == len(lm.POINTS) * len(lm.CAPS) * len(lm.FREQS) * 2


@pytest.mark.slow
@pytest.mark.parametrize("robot", sorted(PUBLISHED))
def test_the_map_keeps_its_published_counts(cells, robot: str) -> None:
    mine = {key: c for key, c in cells.items() if key[0] == robot}
    qp_losses = sum(lm.verdict(c["qp"], c["clipped"]) == "lose" for c in mine.values())
    scaled = [lm.verdict(c["qp+time scaling"], c["clipped"]) for c in mine.values()]
    checks = [lm.target_checks(c) for c in mine.values()]
    published = PUBLISHED[robot]
    assert qp_losses <= published["qp_losses"] + MARGIN, qp_losses
    assert scaled.count("lose") <= published["scaled_losses"] + MARGIN, scaled.count("lose")
    for name in ("slower_held", "none_reported"):
        met = sum(bool(c[name]) for c in checks)
        assert met >= published[name] - MARGIN, (name, met)


@pytest.mark.slow
def test_with_the_urdf_limits_the_qp_ties_the_clipped_law(cells) -> None:
    """Where nothing binds the QP is the law: at 1.0× the default QP never loses, apart from
    the cells where the circle takes the arm past its shoulder alignment or its joint speed
    limits (docs/findings.md#joint-speeds-what-the-simulator-let-pass)."""
    for (robot, cap, freq, point), c in cells.items():
        if cap != 1.0 or freq >= 1.5:
            continue
        assert lm.verdict(c["qp"], c["clipped"]) != "lose", (robot, freq, point)
        assert abs(c["qp"]["force_rms"] - c["clipped"]["force_rms"]) <= 0.01, (robot, freq, point)
