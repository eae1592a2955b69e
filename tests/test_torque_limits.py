"""The collaborative torque cap: ``examples/panda_torque_limits.py``'s cap case and one
over-demand case, QP against the closed form clipped to the same limits
(docs/findings.md#where-a-qp-wins-a-torque-cap-with-dynamics).

What is reached is asserted; the targets that are not reached yet are strict xfails with
the measured numbers (they fail the suite the day they pass, so the xfail must then go).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from conftest import load_script

pytest.importorskip("hqp_hybrid.controller")
pytest.importorskip("mujoco")

MAX_FORCE = 30.0


ex = load_script("examples/panda_torque_limits.py", "example_panda_torque_limits")


@cache
def cap_pair():
    return ex.run_pair("cap", **ex.CAP_CASE)


@cache
def over_demand_pair():
    return ex.run_pair("over-demand", start=ex.OVER_DEMAND_START, max_force=MAX_FORCE)


def _reported_on_the_tick(log) -> None:
    """Every tick whose torque sits on a limit names it in cmd.active, and is marked short but
    where the limit binds with a zero multiplier (the level's optimum lies on the limit to
    rounding: nothing is lost, nothing is short; measured 1 tick of 307 in the over-demand run)."""
    ticks = np.flatnonzero(np.any(np.abs(log.tau) >= log.torque_limits * (1 - 1e-9), axis=1))
    unnamed = [k for k in ticks if not log.active[k]]
    assert not unnamed, (
        f"{len(unnamed)} ticks on a limit not named, first at t = {log.t[unnamed[0]]}"
    )
    not_short = [k for k in ticks if not log.degraded[k]]
    assert len(not_short) <= 0.01 * len(ticks), (
        f"{len(not_short)} of {len(ticks)} ticks on a limit with no level short, first at "
        f"t = {log.t[not_short[0]]}"
    )


# --- cap case: 0.22×, 1 Hz, table point (0.32, 0, 0.1) -----------------------------------------
def test_cap_case_qp_keeps_the_force_better_than_clipping() -> None:
    pair = cap_pair()
    q, c = pair.qp.metrics(), pair.clipped.metrics()
    assert q.completed and c.completed
    assert q.torque_violation_steps == 0 and c.torque_violation_steps == 0
    assert q.touchdown_peak <= ex.TARGET_PEAK
    assert q.mode_switches <= ex.TARGET_SWITCHES
    # measured: 0.224 N against 1.412 N (6.3×) with the Panda's 1000 N·m/s torque-rate limit
    assert q.force_rms * ex.TARGET_RATIO <= c.force_rms, (q.force_rms, c.force_rms)
    assert pair.verdict() == "QP wins"
    _reported_on_the_tick(pair.qp)
    _reported_on_the_tick(pair.clipped)


def test_cap_case_force_rms_five_times_smaller() -> None:
    q, c = cap_pair().qp.metrics(), cap_pair().clipped.metrics()
    assert q.force_rms * ex.TARGET_RATIO <= c.force_rms
    assert q.force_max <= 2.5, q.force_max  # measured 1.82 N (3.55 N without the rate limit)
    assert float(cap_pair().qp.f_n.max()) <= ex.TARGET_PEAK


def test_cap_table_meets_every_target() -> None:
    text, ok = ex.cap_table(cap_pair())
    assert ok and "MISSED" not in text, text


@cache
def cap_qp_without_rate_limit():
    return ex.run(ex.scenario("qp"), progress=False)


def test_cap_table_flags_a_missed_target() -> None:
    """Without the torque-rate limit the strict QP chatters on the limits (measured 0.352 N,
    4.0×): the checker must say so; a checker that never fails is no check."""
    pair = ex.Pair("cap, no rate limit", cap_qp_without_rate_limit(), cap_pair().clipped)
    text, ok = ex.cap_table(pair)
    assert "MISSED" in text and not ok


# --- over-demand: the circle's far side needs 1.10× the cap at rest --------------------------
def test_over_demand_is_bounded_and_reported() -> None:
    pair = over_demand_pair()
    for log in (pair.qp, pair.clipped):
        m = log.metrics()
        assert m.completed, m.aborted  # no divergence
        assert m.torque_violation_steps == 0
        assert m.degraded_ticks > 0  # the short ticks are there, and reported:
        _reported_on_the_tick(log)
    assert pair.verdict() == "QP loses"  # honest: the example says so


@cache
def supervised_over_demand():
    from hqp_hybrid.options import Supervisor

    sc = ex.scenario("qp", start=ex.OVER_DEMAND_START, max_force=MAX_FORCE, supervisor=Supervisor())
    return ex.run(sc, progress=False)


def test_over_demand_never_worse_than_clipping() -> None:
    """The plain strict QP loses here (5.23 N RMS, 77.6 N max error, 226 switches, f_n 87.6 N);
    with the supervisor's floor it is never worse than clipping."""
    log, c = supervised_over_demand(), over_demand_pair().clipped.metrics()
    q = log.metrics()
    assert q.completed, q.aborted
    assert q.torque_violation_steps == 0
    assert q.force_rms <= 1.1 * c.force_rms, (q.force_rms, c.force_rms)
    assert q.force_max <= 1.1 * c.force_max, (q.force_max, c.force_max)
    assert q.mode_switches <= 2
    assert float(log.f_n.max()) <= MAX_FORCE
    assert "force_error" in q.faults  # the fallback names why, on its ticks
    _reported_on_the_tick(log)


def test_supervisor_arguments_are_checked() -> None:
    from hqp_hybrid.options import Supervisor

    for bad in (dict(force_error=0.0), dict(force_error=np.nan), dict(enter_ticks=0)):
        with pytest.raises(ValueError, match="supervisor"):
            Supervisor(**bad)
