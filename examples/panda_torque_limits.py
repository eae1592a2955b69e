"""Panda table wipe under a collaborative torque cap: law D's strict QP against the closed form
clipped to the same limits (every limit at 22 % of the URDF's, 10 N, 5 cm circle at 1 Hz), then a
scan over caps and circle speeds.

    python examples/panda_torque_limits.py --plot out/panda_torque_limits.png
    python examples/panda_torque_limits.py --quick          # the cap case and a 2-row scan
    python examples/panda_torque_limits.py --no-scan --duration 1.5 --quiet   # a quick look

Why the table point (0.32, 0, 0.1) and not the wipe's (0.5, 0, 0.1): under a 0.22× cap the arm
cannot even hold itself at rest there (g(q) at joint 2 = 29 N·m > 19.1 N·m). The circle starts at
the table point and reaches 10 cm further out along x. With the IK posture, joint 2 (the shoulder,
which carries the arm's weight) needs, statically, 0.88 of the cap over the circle from (0.30, 0),
0.97 from (0.32, 0) and 1.10 from (0.35, 0) (unconstrained closed form at 0.25 Hz); the 1 Hz
circle adds ≈ 0.12. From (0.32, 0) the cap binds through the dynamics at the circle's far side:
the case where a QP can keep the force by giving up motion. From (0.35, 0) the far side is beyond
the cap even at rest: over-demand, no controller can hold 10 N there with this posture.

Controller options used by both runs (``hh.SafetyOptions``): ``max_error`` = 2 mm
and ``max_rotation_error`` = 0.05 rad clamp the motion errors, which bounds the motion level's
demand once a limit has cost tracking (without it the strict QP winds up: kp = 3950 on a 5 mm
lag asks 20 m/s², the self-motion runs away and the tool lifts off, 166 mode switches).
The cap case (``CAP_CASE``) adds ``hh.TorqueRateLimit(1000.0)``, the Panda's own
joint-torque rate limit (libfranka's ``kMaxTorqueRate``): a hard row |τ − τ_prev| ≤ 1 N·m per
tick, for both runs. Under the cap it
stops the strict QP's chatter: once joint 2 sits on its limit the last redundant degree of
freedom belongs to the limits, and joints 1 and 3 swung from −limit to +limit between ticks
(when first measured: force RMS 0.352 N, max error 3.55 N without it; 0.224 N, 1.82 N with
it; the clipped law never reaches the rate limit). Measured then, QP force RMS per rate
(N·m/s): 600 → 0.92 N with 26 mode switches, 700-900 → 0.19 N, 1000 → 0.22 N, 1200 → 0.24 N,
1500 → 0.50 N, none → 0.35 N: a window around the hardware's value, not a knob that only gets
better. On the current controller the rate-limited cap case reads 0.250 N and 2.04 N, and
without the rate limit the QP loses the cell (3.02 N, 56 mode switches; see the README).
The over-demand case and the scan run without it (with it, the over-demand case's supervised
QP switches mode 8 times and some clipped ticks on a limit go unreported: not measured
further).

The scan prints, per (cap, frequency), both runs and a verdict: ``QP wins`` (force RMS at least
2× smaller, no chattering), ``tie`` (within 10 % or both below 0.05 N), ``QP loses`` (worse by
more than 10 % or chattering: over-demand, see docs/findings.md#where-a-plain-qp-loses-over-demand),
with the ticks that were short (``cmd.degraded``) and the limits that bound most often
(``cmd.active``).
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

import hqp_hybrid as hh
from hqp_hybrid.cli import positive_float, simulate
from hqp_hybrid.sim import run  # noqa: F401  (single runs: tests/test_torque_limits.py)
from hqp_hybrid.sim.paths import Circle
from hqp_hybrid.sim.scenario import Metrics, RunLog, Scenario
from hqp_hybrid.sim.scenarios import GAINS_D, GUARDED_APPROACH
from hqp_hybrid.sim.scene import MUJOCO_IMPEDANCE

CAP = 0.22
FREQUENCY = 1.0
#: Table point of the cap case (see the module docstring).
START = (0.32, 0.0, 0.1)
#: Table point of the over-demand case: the circle's far side needs 1.10× the cap at rest.
OVER_DEMAND_START = (0.35, 0.0, 0.1)
DURATION = 3.0
#: max_force of the over-demand case (N).
OVER_DEMAND_MAX_FORCE = 30.0
SAFETY = hh.SafetyOptions(max_error=0.002, max_rotation_error=0.05)
#: The Panda's joint-torque rate limit (N·m/s, libfranka's ``kMaxTorqueRate``): the cap case's.
PANDA_TORQUE_RATE = 1000.0
#: The cap case's extra arguments to :func:`scenario` (see the module docstring).
CAP_CASE = dict(torque_rate_limit=PANDA_TORQUE_RATE)
#: Targets of the cap case: clipped/QP force RMS ratio ≥ 5, touchdown peak ≤ 12 N, ≤ 2 switches.
TARGET_RATIO, TARGET_PEAK, TARGET_SWITCHES = 5.0, 12.0, 2


def scenario(
    solver: str,
    cap: float = CAP,
    frequency: float = FREQUENCY,
    start: tuple[float, float, float] = START,
    duration: float = DURATION,
    max_force: float | None = None,
    supervisor: hh.Supervisor | None = None,
    torque_rate_limit: float | None = None,
    margin_gain: float = 0.0,
) -> Scenario:
    """The wipe of ``panda_wipe`` (law D, pose task, 10 N, μ = 0.2) at ``start`` with every
    torque limit at ``cap`` × the URDF's; ``solver`` is ``"qp"`` (strict) or ``"closed-form"``
    (clipped to the same limits); ``supervisor`` is the QP's floor (ignored for the clipped run);
    ``torque_rate_limit`` (N·m/s) bounds |τ̇| in both runs (None: no bound); ``margin_gain`` is
    the posture's torque-margin push k_m (``hh.Gains.km``; 0 here, as when these cases were
    first measured: the library's default of 400 helps the clipped law as much as the QP in the
    cap case, see the README's map)."""
    robot = hh.Robot.load("panda")
    limits = () if torque_rate_limit is None else (hh.TorqueRateLimit(torque_rate_limit),)
    controller = hh.ControllerConfig(
        gains=replace(GAINS_D, km=margin_gain, ki=0.0),  # measured without the integral
        law="D",
        task="pose",
        solver=solver,
        torque_limits=cap * robot.effort_limit,
        max_force=max_force,
        limits=limits,
        safety=SAFETY,
        supervisor=supervisor if solver == "qp" else None,
        sensing=None,  # the wrench conditioning
        contact_loss=None,  # and the contact-loss policy (docs/design.md#wrench-conditioning)
    )
    return Scenario(
        robot=robot,
        surface=hh.Plane(point=start, normal=(0.0, 0.0, 1.0)),
        path=Circle(radius=0.05, frequency=frequency),
        duration=duration,
        force=10.0,
        # measured on MuJoCo's default impedance, which lifts the tool off at the over-demand
        # case's speed (docs/findings.md#fast-sliding-and-mujocos-soft-contact): on the
        # default contact the QP keeps that case (0.103 N RMS against 4.52 N clipped)
        contact=replace(MUJOCO_IMPEDANCE, friction=0.2),
        controller=controller,
        **GUARDED_APPROACH,
    )


@dataclass
class Pair:
    """The QP run and the clipped closed-form run of one case."""

    label: str
    qp: RunLog
    clipped: RunLog

    def verdict(self) -> str:
        q, c = self.qp.metrics(), self.clipped.metrics()
        chatter = q.mode_switches > 2 or not q.completed
        if q.force_rms < 0.05 and c.force_rms < 0.05 and not chatter:
            return "tie"
        if not chatter and q.force_rms <= 0.5 * c.force_rms:
            return "QP wins"
        if chatter or q.force_rms > 1.1 * c.force_rms or q.force_max > 1.1 * c.force_max:
            return "QP loses"
        return "tie"


def run_pair(label: str, progress: bool = False, **kwargs: object) -> Pair:
    """Both runs of one case; ``kwargs`` go to :func:`scenario` (``supervisor`` to the QP only);
    ``progress``: a progress bar per run on a terminal."""
    logs = {s: simulate(scenario(s, **kwargs), progress) for s in ("qp", "closed-form")}  # type: ignore[arg-type]
    return Pair(label, logs["qp"], logs["closed-form"])


def binding(log: RunLog, top: int = 3) -> str:
    """The limits that bound most often while sliding, with their tick counts."""
    ticks = np.flatnonzero(log.mask("slide"))
    counts = Counter(name for k in ticks for name in log.active[k])
    return ", ".join(f"{n} ×{c}" for n, c in counts.most_common(top)) or "-"


def row(name: str, m: Metrics, log: RunLog) -> str:
    return (
        f"| {name} | {m.force_rms:.3f} | {m.force_max:.2f} | {m.tangential_rms_mm:.2f} | "
        f"{m.touchdown_peak:.2f} | {float(log.f_n.max()):.1f} | {m.mode_switches} | "
        f"{m.torque_violation_steps} | {m.degraded_ticks} | {binding(log)} |"
    )


HEADER = (
    "| run | force RMS (N) | force max err (N) | tangential RMS (mm) | touchdown peak (N) | "
    "max f_n (N) | mode switches | violations | short ticks | binding limits (slide) |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def cap_table(pair: Pair) -> tuple[str, bool]:
    q, c = pair.qp.metrics(), pair.clipped.metrics()
    ratio = c.force_rms / q.force_rms if q.force_rms > 0 else np.inf
    lines = [HEADER, row("strict QP", q, pair.qp), row("clipped closed form", c, pair.clipped)]
    checks = [
        (f"force RMS ratio clipped/QP {ratio:.1f} ≥ {TARGET_RATIO:g}", ratio >= TARGET_RATIO),
        (f"touchdown peak {q.touchdown_peak:.2f} N ≤ {TARGET_PEAK:g} N", q.touchdown_peak <= 12),
        (f"{q.mode_switches} mode switches ≤ {TARGET_SWITCHES}", q.mode_switches <= 2),
        (f"{q.torque_violation_steps} torque violations = 0", q.torque_violation_steps == 0),
    ]
    lines += [f"  [{'ok' if ok else 'MISSED'}] {text}" for text, ok in checks]
    return "\n".join(lines), all(ok for _, ok in checks)


def over_demand_table(duration: float = DURATION, progress: bool = False) -> str:
    """The over-demand case: plain strict QP, strict QP with the default :class:`hh.Supervisor`
    (falls back to the clipped closed form on a measured force error while a limit binds), and
    the clipped closed form; ``duration`` s of sliding."""
    kwargs = dict(start=OVER_DEMAND_START, max_force=OVER_DEMAND_MAX_FORCE, duration=duration)
    plain = run_pair("over-demand", progress, **kwargs)
    floor = simulate(scenario("qp", supervisor=hh.Supervisor(), **kwargs), progress)  # type: ignore[arg-type]
    lines = [HEADER]
    for name, log in (
        ("strict QP", plain.qp),
        ("strict QP + Supervisor()", floor),
        ("clipped closed form", plain.clipped),
    ):
        lines.append(row(name, log.metrics(), log))
    return "\n".join(lines)


def plot_pair(pair: Pair, path: str | Path) -> Path:
    """Force, tangential error and |τ|/limit of both runs, side by side (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True, sharey="row")
    for col, (name, log) in enumerate(
        (("strict QP", pair.qp), ("clipped closed form", pair.clipped))
    ):
        m = log.metrics()
        t = log.t
        ax = axes[0, col]
        ax.plot(t, log.f_n, lw=0.9, label="measured $f_n$")
        ax.plot(t, np.where(log.contact, log.f_d, np.nan), "k--", lw=0.9, label="$f_d$")
        ax.fill_between(
            t,
            0,
            1,
            where=log.contact,
            transform=ax.get_xaxis_transform(),
            color="tab:green",
            alpha=0.1,
            step="post",
            label="contact mode",
        )
        ax.set_title(
            f"{name}: force RMS {m.force_rms:.2f} N, {m.mode_switches} mode switches, "
            f"peak {m.touchdown_peak:.1f} N",
            fontsize=9,
        )
        ax.legend(loc="upper left", fontsize=7)
        short = np.array([bool(d) for d in log.degraded])
        ax = axes[1, col]
        ax.plot(t, np.where(log.contact, 1e3 * log.e_t, np.nan), lw=0.9, label="tangential error")
        ax.fill_between(
            t,
            0,
            1,
            where=short,
            transform=ax.get_xaxis_transform(),
            color="tab:red",
            alpha=0.12,
            step="post",
            label="short tick (cmd.degraded)",
        )
        ax.legend(loc="upper left", fontsize=7)
        ax = axes[2, col]
        ratio = np.abs(log.tau) / log.torque_limits
        for j in range(ratio.shape[1]):
            ax.plot(t, ratio[:, j], lw=0.7, label=f"joint {j + 1}")
        ax.axhline(1.0, color="r", ls="--", lw=0.9)
        ax.set_xlabel("time (s)")
        ax.legend(loc="lower left", fontsize=6, ncol=4)
    axes[0, 0].set_ylabel("normal force (N)")
    axes[1, 0].set_ylabel("error in contact (mm)")
    axes[2, 0].set_ylabel("|τ| / limit")
    fig.suptitle(pair.label, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


SCAN_FULL = [(cap, f) for cap in (0.22, 0.26, 0.30) for f in (0.5, 1.0, 1.5)]
SCAN_QUICK = [(0.30, 0.5), (0.22, 1.5)]


def scan(cases: list[tuple[float, float]], duration: float, progress: bool = False) -> str:
    lines = [
        "| cap | circle | QP force RMS / max f_n / switches | clipped force RMS / max f_n / "
        "switches | QP short ticks | verdict | binding limits (QP) |",
        "|---|---|---|---|---|---|---|",
    ]
    for cap, freq in cases:
        pair = run_pair(f"{cap}× {freq} Hz", progress, cap=cap, frequency=freq, duration=duration)
        q, c = pair.qp.metrics(), pair.clipped.metrics()
        lines.append(
            f"| {cap:.2f}× | {freq:g} Hz | {q.force_rms:.3f} N / {pair.qp.f_n.max():.1f} N / "
            f"{q.mode_switches} | {c.force_rms:.3f} N / {pair.clipped.f_n.max():.1f} N / "
            f"{c.mode_switches} | {q.degraded_ticks} | {pair.verdict()} | {binding(pair.qp)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plot", default=None, help="PNG of the cap case, QP and clipped")
    parser.add_argument("--quick", action="store_true", help="cap case and a 2-row scan")
    parser.add_argument("--no-scan", action="store_true", help="only the cap case")
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=DURATION,
        help=f"sliding time of every run, s (default {DURATION:g}; the README's numbers)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    progress = not args.quiet
    pair = run_pair(
        f"Panda wipe at {START}, cap {CAP}×, {FREQUENCY:g} Hz circle",
        progress,
        duration=args.duration,
        **CAP_CASE,
    )
    text, ok = cap_table(pair)
    print(
        f"Cap case: table point {START}, every limit at {CAP}× the URDF's, {FREQUENCY:g} Hz, "
        f"torque rate ≤ {PANDA_TORQUE_RATE:g} N·m/s"
    )
    print(text)
    if args.plot:
        print(f"plot: {plot_pair(pair, args.plot)}")
    print(f"\nOver-demand: table point {OVER_DEMAND_START}, max_force {OVER_DEMAND_MAX_FORCE:g} N")
    print(over_demand_table(args.duration, progress))
    if not args.no_scan:
        cases = SCAN_QUICK if args.quick else SCAN_FULL
        print(f"\nScan at {START} (slide {args.duration:g} s):")
        print(scan(cases, args.duration, progress))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
