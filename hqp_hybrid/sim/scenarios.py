"""The example scenarios, by name: one place that the example scripts, the CLI
(``hqp-hybrid run NAME``) and the tests build them from, with the targets each must meet.

=====================  =========================================================================
``panda_wipe``         Panda, 6-D pose task, 10 N on a table, 5 cm circle at 0.5 Hz, μ = 0.2
``panda_wipe_mu05``    the same with μ = 0.5 (targets 2× looser)
``xarm7_sphere``       xArm7 polishing a sphere of radius 0.2 m (the normal turns by up to 25°
                       along the path; targets 2× looser)
``panda_posture``      ``panda_wipe`` with the posture target moved (elbow out, null space)
``world_*``            ``panda_wipe`` under one disturbance each (:mod:`hqp_hybrid.sim.world`)
=====================  =========================================================================

The touchdown is guarded: 2 cm/s down to 3 mm above the surface, then 4 mm/s, asking 2 N, then a
0.2 s ramp to 10 N. At a constant 2 cm/s the impact overshot the desired force by 6.2 N (7.6 N
at 1 N desired) and the unilateral f ≥ 0 bound clipped the force level for 14 ticks; at 4 mm/s
the overshoot is 0.55 N and no tick is degraded.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from hqp_hybrid.config import Gains
from hqp_hybrid.errors import InvalidArgument
from hqp_hybrid.options import ControllerConfig
from hqp_hybrid.sim.log import Targets
from hqp_hybrid.sim.paths import Circle
from hqp_hybrid.sim.scenario import Metrics, RunLog, Scenario
from hqp_hybrid.surfaces import Plane, Sphere

#: Law D gains of docs/findings.md#why-the-default-gains (1/s², 1/s; k_f, d_n in N·s/m; c_t = 1
#: cancels friction).
GAINS_D = Gains(kp=3950, kd=126, kf=1, dn=60, kr=3950, kw=126, kq=10, dq=4, ct=1)
#: Law K gains (N/m, N·s/m, N·m/rad, N·m·s/rad): law K's gains are not scaled by the inertia, so
#: law D's would put a 3950 N·m/rad spring on a wrist of ~0.01 kg·m² (unstable at 1 kHz).
GAINS_K = Gains(kp=4000, kd=120, kf=1, dn=60, kr=60, kw=2, kq=2, dq=0.1, ct=1, km=0)
#: Law K on the xArm7: its joint 7 is so light that explicit rotational or joint damping above
#: ~0.2 N·m·s/rad diverges at 1 kHz (kw = 0.1 under-damps the wrist: diverged at t = 4.8 s).
GAINS_K_XARM7 = Gains(kp=4000, kd=120, kf=1, dn=60, kr=10, kw=0.15, kq=2, dq=0.05, ct=1, km=0)

#: The guarded touchdown shared by every example (see the module docstring).
GUARDED_APPROACH: dict[str, Any] = dict(
    approach_height=0.02,
    approach_speed=0.02,
    guard_distance=0.003,
    touchdown_speed=0.004,
    touchdown_force=2.0,
    force_ramp=0.2,
)

#: Elbow-out posture offset of ``panda_posture`` (rad): joints 1 and 3 turn the arm about the
#: shoulder-wrist line, the pose task's one-dimensional null space on the Panda.
PANDA_ELBOW_OFFSET = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])


@dataclass(frozen=True)
class ScenarioSpec:
    """A named scenario: ``build(**overrides)`` makes its :class:`hqp_hybrid.sim.Scenario`.

    Attributes:
        name, description: What it is.
        base: ``Scenario`` fields (without the gains).
        targets: What a run must reach (for law D; law K is the textbook comparison).
        gains: Gains per law, used unless ``gains`` is overridden.
    """

    name: str
    description: str
    base: dict[str, Any]
    targets: Targets
    gains: dict[str, Gains] = field(default_factory=lambda: {"D": GAINS_D, "K": GAINS_K})

    def build(self, **overrides: Any) -> Scenario:
        """The scenario with ``overrides``: ``Scenario`` fields, and fields of
        :class:`~hqp_hybrid.ControllerConfig` (``law=``, ``torque_limits=``, …), which go into
        ``Scenario.controller``; without ``gains``, those of its law."""
        kwargs = {**self.base, **overrides}
        options = {k: kwargs.pop(k) for k in list(kwargs) if k in _CONTROLLER_FIELDS}
        if options.get("gains") is None:
            law = options.get("law", "D")
            if law not in self.gains:
                raise InvalidArgument(f"law must be one of {sorted(self.gains)}, got {law!r}")
            options["gains"] = self.gains[law]
        return Scenario(controller=ControllerConfig(**options), **kwargs)


_CONTROLLER_FIELDS = frozenset(f.name for f in fields(ControllerConfig))


_WIPE: dict[str, Any] = dict(
    robot="panda",
    surface=Plane(point=(0.5, 0.0, 0.1), normal=(0.0, 0.0, 1.0)),
    path=Circle(radius=0.05, frequency=0.5),
    duration=5.0,
    force=10.0,
    friction=0.2,
    law="D",
    task="pose",
    solver="qp",
    **GUARDED_APPROACH,
)

#: The wipe and polish scenarios follow their path with time scaling and a planned speed profile:
#: with the URDF's limits the plan is the nominal timing and the scale stays 1, so nothing
#: changes; under a torque cap (``torque_limits=``) the path slows instead of the tool leaving it.
_TIMED: dict[str, Any] = dict(time_scaling=True)

REGISTRY: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            "panda_wipe",
            "Panda wipes a table: 6-D pose task, 10 N, 5 cm circle at 0.5 Hz, μ = 0.2",
            {**_WIPE, **_TIMED},
            Targets(),
        ),
        ScenarioSpec(
            "panda_wipe_mu05",
            "the Panda wipe with μ = 0.5",
            {**_WIPE, **_TIMED, "friction": 0.5},
            Targets().scaled(2.0),
        ),
        ScenarioSpec(
            "xarm7_sphere",
            "xArm7 polishes a sphere (r = 0.2 m): 6-D pose task, 10 N, 5 cm circle at 0.5 Hz",
            {
                **_WIPE,
                **_TIMED,
                "robot": "xarm7",
                "surface": Sphere(center=(0.45, 0.0, 0.0), radius=0.2),
            },
            Targets().scaled(2.0),
            {"D": GAINS_D, "K": GAINS_K_XARM7},
        ),
        ScenarioSpec(
            "panda_posture",
            "the Panda wipe with the posture target's elbow moved out (null space)",
            {**_WIPE, "posture_offset": PANDA_ELBOW_OFFSET},
            Targets(),
        ),
    )
}


def _register_world() -> None:
    """The disturbed wipes of :mod:`hqp_hybrid.sim.world`, by name."""
    from hqp_hybrid.sim import world

    for case in world.CASES:
        REGISTRY[case.name] = ScenarioSpec(
            case.name,
            f"the Panda wipe: {case.description}",
            {**_WIPE, **case.overrides},
            case.targets,
        )


_register_world()


def names() -> list[str]:
    """Names of the registered scenarios."""
    return list(REGISTRY)


def get(name: str) -> ScenarioSpec:
    """The :class:`ScenarioSpec` called ``name``."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"scenario {name!r} is not known; known: {names()}") from None


def build(name: str, **overrides: Any) -> Scenario:
    """``get(name).build(**overrides)``."""
    return get(name).build(**overrides)


def metrics_table(rows: list[tuple[str, Metrics, Targets | None]], markdown: bool = False) -> str:
    """A table of metrics, one row per run: (label, metrics, targets or None). The last column
    says whether the run meets its targets."""
    head = [
        "run",
        "force RMS (N)",
        "force max (N)",
        "tang. RMS (mm)",
        "tang. max (mm)",
        "touchdown peak (N)",
        "overshoot (N)",
        "switches",
        "τ viol.",
        "faults",
        "µs/tick",
        "targets",
    ]
    body = []
    for label, m, targets in rows:
        verdict = "-" if targets is None else ("met" if not targets.failures(m) else "MISSED")
        body.append(
            [
                label,
                f"{m.force_rms:.3f}",
                f"{m.force_max:.3f}",
                f"{m.tangential_rms_mm:.3f}",
                f"{m.tangential_max_mm:.3f}",
                f"{m.touchdown_peak:.2f}",
                f"{m.touchdown_overshoot:+.2f}",
                str(m.mode_switches),
                str(m.torque_violation_steps),
                str(m.fault_ticks),
                f"{m.ctrl_us_mean:.0f}",
                verdict,
            ]
        )
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    fmt = "  ".join(f"{{:<{w}}}" if i == 0 else f"{{:>{w}}}" for i, w in enumerate(widths))
    return "\n".join(fmt.format(*r) for r in [head, *body])


def targets_text(targets: Targets) -> str:
    """One line stating the targets (the bounds that are set)."""
    parts = [
        f"{name} ≤ {value:{fmt}} {unit}"
        for name, value, fmt, unit in (
            ("force RMS", targets.force_rms, ".3f", "N"),
            ("tangential RMS", targets.tangential_rms_mm, ".3f", "mm"),
            ("touchdown peak", targets.touchdown_peak, ".1f", "N"),
            ("overshoot", targets.touchdown_overshoot, ".1f", "N"),
        )
        if np.isfinite(value)
    ]
    if targets.mode_switches is not None:
        parts.append(f"{targets.mode_switches} mode switches")
    parts.append(f"≤ {targets.torque_violations} torque violations")
    if not targets.allow_faults:
        parts.append("no faults")
    return "targets: " + ", ".join(parts)


def world_text(name: str, log: RunLog) -> str | None:
    """The measures of a ``world_*`` case against its target (None for other scenarios)."""
    from hqp_hybrid.sim import world

    if not any(case.name == name for case in world.CASES):
        return None
    measures = world.check(world.get(name), log)
    return "\n".join(f"{'met   ' if m.met else 'MISSED'} {m}" for m in measures)


def outputs(log: RunLog, plot: str | None, render: str | None, title: str) -> list[str]:
    """Write the optional plot and video of ``log``; returns lines saying what was written."""
    from pathlib import Path

    lines = []
    if plot:
        from hqp_hybrid.sim.plot import plot_run

        Path(plot).parent.mkdir(parents=True, exist_ok=True)
        lines.append(f"plot: {plot_run(log, plot, title=title)}")
    if render:
        from hqp_hybrid.sim.render import render_run

        Path(render).parent.mkdir(parents=True, exist_ok=True)
        lines.append(f"video: {render_run(log, render)}")
    return lines


def add_run_arguments(parser: Any, *, duration: float) -> None:
    """The options every robot example shares (argparse; values checked while parsing)."""
    from hqp_hybrid.cli import plot_path, positive_float, video_path

    parser.add_argument("--plot", type=plot_path, metavar="FILE", help="write a PNG of the run")
    parser.add_argument(
        "--render", type=video_path, metavar="FILE", help="write a video of the run (.gif, .mp4)"
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=duration,
        help=f"sliding time, s (default {duration})",
    )
    parser.add_argument("--law", choices=("D", "K"), default="D", help="control law (default D)")
    parser.add_argument(
        "--solver", choices=("qp", "closed-form"), default="qp", help="solver (default qp)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def overrides_from(args: Any) -> dict[str, Any]:
    """``Scenario`` overrides from the options of :func:`add_run_arguments`."""
    return dict(duration=args.duration, law=args.law, solver=args.solver)


def report(rows: list[tuple[str, RunLog, Targets | None]]) -> tuple[str, bool]:
    """The metrics table of ``rows`` (label, log, targets), the targets missed, and whether all
    were met."""
    table = metrics_table([(label, log.metrics(), t) for label, log, t in rows])
    lines, ok = [table], True
    for label, log, targets in rows:
        if targets is None:
            continue
        missed = targets.failures(log.metrics())
        ok &= not missed
        for miss in missed:
            lines.append(f"{label}: MISSED {miss}")
    return "\n".join(lines), ok


@dataclass(frozen=True)
class RunDifference:
    """How two runs of the same task differ (``b`` − ``a``), ticks aligned on the start of the
    slide (the trajectory is a function of the time since then).

    Attributes:
        tool_max_um, tool_rms_um: Tool-position difference over the aligned ticks (µm).
        tool_slide_max_um: The same while sliding (µm).
        force_max: Largest |Δf_n| over the aligned ticks (N).
        joint_max: Largest |Δq| per joint while sliding (rad).
        frame_max_cm: Largest displacement of ``frame`` (the elbow) while sliding (cm).
        touchdown_shift_ms: Touchdown time difference (ms).
    """

    tool_max_um: float
    tool_rms_um: float
    tool_slide_max_um: float
    force_max: float
    joint_max: np.ndarray
    frame_max_cm: float
    touchdown_shift_ms: float


def aligned_ticks(a: RunLog, b: RunLog) -> tuple[np.ndarray, np.ndarray]:
    """Tick indices of ``a`` and ``b`` to compare: the same clock before the slide starts
    (settle, approach: same schedule), then aligned on the start of the slide."""
    ia, ib = (int(np.flatnonzero(log.mask("slide"))[0]) for log in (a, b))
    before = min(ia, ib)
    n = min(len(a) - ia, len(b) - ib)
    return (
        np.r_[np.arange(ia - before, ia), np.arange(ia, ia + n)],
        np.r_[np.arange(ib - before, ib), np.arange(ib, ib + n)],
    )


def compare_runs(a: RunLog, b: RunLog, frame: str) -> RunDifference:
    """:class:`RunDifference` of two runs of one scenario (the robot's ``frame`` is followed)."""
    import pinocchio as pin

    ka, kb = aligned_ticks(a, b)
    dx = np.linalg.norm(a.x[ka] - b.x[kb], axis=1)
    slide = a.mask("slide")[ka] & b.mask("slide")[kb]
    qa, qb = a.q[ka][slide], b.q[kb][slide]
    robot = a.scenario.load_robot()
    data = robot.model.createData()
    fid = robot.model.getFrameId(frame)

    def place(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(robot.model, data, q)
        return data.oMf[fid].translation.copy()

    moved = max(np.linalg.norm(place(p) - place(r)) for p, r in zip(qa, qb, strict=True))
    return RunDifference(
        tool_max_um=1e6 * float(dx.max()),
        tool_rms_um=1e6 * float(np.sqrt(np.mean(dx**2))),
        tool_slide_max_um=1e6 * float(dx[slide].max()),
        force_max=float(np.abs(a.f_n[ka] - b.f_n[kb]).max()),
        joint_max=np.abs(qa - qb).max(axis=0),
        frame_max_cm=100.0 * float(moved),
        touchdown_shift_ms=1e3 * float((b.touchdown_time or 0.0) - (a.touchdown_time or 0.0)),
    )
