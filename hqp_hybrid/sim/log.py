"""What a scenario run records: every tick (:class:`RunLog`) and its summary (:class:`Metrics`)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hqp_hybrid.sim.scenario import Scenario
    from hqp_hybrid.sim.simulator import Simulator

#: The phases of a run, in order (``RunLog.phase`` indexes this tuple).
PHASES = ("settle", "approach", "ramp", "slide", "lift", "retreat")


@dataclass
class Metrics:
    """Summary of a run. Errors are measured while sliding (phase ``slide``).

    Attributes:
        force_rms, force_max: |f_n − f_d| RMS and max (N).
        tangential_rms_mm, tangential_max_mm: Tool tangential tracking error (mm).
        normal_rms_mm: Tool-centre distance to the tool-centre surface while sliding (mm).
        touchdown_peak: Largest f_n from touchdown to the end of the force ramp (N).
        touchdown_overshoot: Largest f_n − f_d over the same window (N).
        touchdown_time: Simulated time of the touchdown (s), None without one.
        mode_switches: Changes of the controller's mode over the run.
        torque_violation_steps, torque_max_excess: Steps with |τ| above the limits, largest
            excess (N·m).
        degraded_ticks, fault_ticks, faults: Ticks with ``cmd.degraded`` / ``cmd.fault`` set,
            and the fault names seen.
        flags: Each flag seen in ``cmd.flags`` and the time of its first tick (s).
        ctrl_us_mean, ctrl_us_p99: Controller time per tick (µs).
        other_contacts: Contacts not involving the tool (``str`` of each), empty when clean.
        joint_limit_steps: Steps with a joint on its position limit.
        completed: The run reached its end (no touchdown timeout, no abort).
        min_scale: The smallest motion scale ``cmd.scale`` while sliding (1: never slowed).
        slide_time: Duration of the sliding phase (s): the path's nominal duration, or longer
            when ``Scenario.time_scaling`` let the limits slow it.
        path_rms_mm: RMS while sliding of the tool centre's tangential distance to the path
            (mm), whatever the time (:func:`path_distance`); NaN without a path.
        aborted: Why the run stopped early, or None.
    """

    force_rms: float
    force_max: float
    tangential_rms_mm: float
    tangential_max_mm: float
    normal_rms_mm: float
    touchdown_peak: float
    touchdown_overshoot: float
    touchdown_time: float | None
    mode_switches: int
    torque_violation_steps: int
    torque_max_excess: float
    degraded_ticks: int
    fault_ticks: int
    faults: tuple[str, ...]
    ctrl_us_mean: float
    ctrl_us_p99: float
    other_contacts: tuple[str, ...]
    joint_limit_steps: int
    completed: bool
    aborted: str | None
    min_scale: float = 1.0
    slide_time: float = float("nan")
    path_rms_mm: float = float("nan")
    flags: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __str__(self) -> str:
        lines = [
            f"force error while sliding: RMS {self.force_rms:.3f} N, max {self.force_max:.3f} N",
            f"tangential error: RMS {self.tangential_rms_mm:.3f} mm, "
            f"max {self.tangential_max_mm:.3f} mm",
            f"touchdown peak {self.touchdown_peak:.2f} N (overshoot "
            f"{self.touchdown_overshoot:.2f} N), {self.mode_switches} mode switches",
            f"torque violations: {self.torque_violation_steps} steps, "
            f"max excess {self.torque_max_excess:.3f} N·m",
            f"controller: mean {self.ctrl_us_mean:.0f} µs, p99 {self.ctrl_us_p99:.0f} µs",
        ]
        if self.other_contacts:
            lines.append("contacts not involving the tool: " + "; ".join(self.other_contacts))
        if self.faults:
            lines.append(f"faults on {self.fault_ticks} ticks: {', '.join(self.faults)}")
        if self.aborted:
            lines.append(f"aborted: {self.aborted}")
        missed = Targets().failures(self)
        if missed:
            lines.append("misses the default targets (sim.Targets()): " + "; ".join(missed))
        else:
            lines.append("meets the default targets (sim.Targets())")
        return "\n".join(lines)


@dataclass
class RunLog:
    """Every tick of a run (row k is the state the controller saw at ``t[k]`` and its answer).

    Arrays: ``t`` (s), ``phase`` (index into :data:`PHASES`), ``q``, ``v``, ``tau`` (T×nv),
    ``wrench`` (measured F_c, T×6), ``f_n`` (ν·F_c, N), ``f_d`` (N), ``x``, ``x_d`` (T×3, m),
    ``e_t`` (tangential error norm, m), ``e_n`` (tool-centre φ, m), ``contact`` (mode is
    ``"contact"``), ``ctrl_us``; lists ``active``, ``degraded``, ``fault``, ``flags`` per tick;
    ``path`` (P×3, m): the sliding path's points, densely sampled (a polyline), or None.
    ``wrench`` and ``f_n`` are the simulator's reading (the true contact force unless the
    simulator's own noise or bias is on), not what ``Scenario.disturbances`` gave the
    controller.
    """

    scenario: Scenario
    sim: Simulator
    t: np.ndarray
    phase: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    wrench: np.ndarray
    f_n: np.ndarray
    f_d: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    e_t: np.ndarray
    e_n: np.ndarray
    contact: np.ndarray
    ctrl_us: np.ndarray
    active: list[tuple[str, ...]]
    degraded: list[tuple[str, ...]]
    fault: list[str | None]
    torque_limits: np.ndarray
    flags: list[tuple[str, ...]] = field(default_factory=list)
    touchdown_time: float | None = None
    aborted: str | None = None
    completed: bool = False
    scale: np.ndarray | None = None
    path: np.ndarray | None = None
    _metrics: Metrics | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.t)

    def mask(self, phase: str) -> np.ndarray:
        return self.phase == PHASES.index(phase)

    def metrics(self) -> Metrics:
        if self._metrics is None:
            self._metrics = _metrics(self)
        return self._metrics

    def save(self, path: str) -> None:
        """Write the arrays to an ``.npz`` file."""
        np.savez_compressed(
            path,
            **{
                name: getattr(self, name)
                for name in (
                    "t",
                    "phase",
                    "q",
                    "v",
                    "tau",
                    "wrench",
                    "f_n",
                    "f_d",
                    "x",
                    "x_d",
                    "e_t",
                    "e_n",
                    "contact",
                    "ctrl_us",
                    "torque_limits",
                )
            },
        )


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")


def _max(values: np.ndarray) -> float:
    return float(np.max(np.abs(values))) if values.size else float("nan")


def path_distance(
    points: np.ndarray, path: np.ndarray, normals: np.ndarray, chunk: int = 256
) -> np.ndarray:
    """Tangential distance (m) of each of ``points`` (K×3) to the polyline ``path`` (P×3,
    P ≥ 2): to the nearest point of its segments, whatever the time, with the gap's component
    along the point's surface normal (``normals``, K×3, unit) left out, as in the tangential
    error. The geometry of tracking: the tangential error is the distance to the clock's point."""
    a, d = path[:-1], np.diff(path, axis=0)  # segments a + u d, u ∈ [0, 1]
    dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):  # K×(P−1) at a time in bounded memory
        rel = points[i : i + chunk, None, :] - a[None]
        u = np.clip(np.einsum("kij,ij->ki", rel, d) / dd, 0.0, 1.0)
        gap = rel - u[..., None] * d[None]
        nu = normals[i : i + chunk, None, :]
        gap -= np.einsum("kij,kij->ki", gap, np.broadcast_to(nu, gap.shape))[..., None] * nu
        out[i : i + chunk] = np.sqrt(np.einsum("kij,kij->ki", gap, gap).min(axis=1))
    return out


def _path_rms_mm(log: RunLog, slide: np.ndarray) -> float:
    if log.path is None or not slide.any():
        return float("nan")
    x = log.x[slide]
    normals = np.array([log.scenario.surface.normal(p) for p in x])
    return 1e3 * _rms(path_distance(x, log.path, normals))


def _metrics(log: RunLog) -> Metrics:
    slide = log.mask("slide")
    ferr = (log.f_n - log.f_d)[slide]
    touch = log.mask("approach") | log.mask("ramp")
    if log.touchdown_time is not None:
        touch &= log.t >= log.touchdown_time
    violations = log.sim.torque_violations()
    faults = sorted({f for f in log.fault if f})
    return Metrics(
        force_rms=_rms(ferr),
        force_max=_max(ferr),
        tangential_rms_mm=1e3 * _rms(log.e_t[slide]),
        tangential_max_mm=1e3 * _max(log.e_t[slide]),
        normal_rms_mm=1e3 * _rms(log.e_n[slide]),
        touchdown_peak=float(log.f_n[touch].max()) if touch.any() else 0.0,
        touchdown_overshoot=float((log.f_n - log.f_d)[touch].max()) if touch.any() else 0.0,
        touchdown_time=log.touchdown_time,
        mode_switches=int(np.count_nonzero(np.diff(log.contact.astype(int)))),
        torque_violation_steps=violations.steps,
        torque_max_excess=float(violations.max_excess.max()),
        degraded_ticks=sum(1 for d in log.degraded if d),
        fault_ticks=sum(1 for f in log.fault if f),
        faults=tuple(faults),
        ctrl_us_mean=float(np.mean(log.ctrl_us)) if len(log) else float("nan"),
        ctrl_us_p99=float(np.percentile(log.ctrl_us, 99)) if len(log) else float("nan"),
        other_contacts=tuple(str(c) for c in log.sim.other_contact_report()),
        joint_limit_steps=log.sim.joint_limit_steps,
        completed=log.completed,
        aborted=log.aborted,
        min_scale=float(log.scale[slide].min()) if log.scale is not None and slide.any() else 1.0,
        slide_time=float(np.ptp(log.t[slide]) + (log.t[1] - log.t[0])) if slide.sum() > 1 else 0.0,
        path_rms_mm=_path_rms_mm(log, slide),
        flags=_first_flags(log),
    )


def _first_flags(log: RunLog) -> dict[str, float]:
    first: dict[str, float] = {}
    for k, names in enumerate(log.flags):
        for name in names:
            first.setdefault(name, float(log.t[k]))
    return first


@dataclass(frozen=True)
class Targets:
    """What a run must reach. Errors are measured while sliding.

    Attributes:
        force_rms: Normal-force RMS error (N).
        tangential_rms_mm: Tangential RMS tracking error (mm).
        touchdown_peak: Largest f_n from touchdown to the end of the force ramp (N).
        touchdown_overshoot: Largest f_n − f_d over the same window (N).
        mode_switches: Exactly this many (2: one into contact, one out); None: any.
        torque_violations: At most this many steps above the torque limits.
        allow_faults: Faults are no miss (cases whose point is a fault, e.g. a NaN reading).
    """

    force_rms: float = 0.05
    tangential_rms_mm: float = 0.05
    touchdown_peak: float = 11.0
    touchdown_overshoot: float = 1.0
    mode_switches: int | None = 2
    torque_violations: int = 0
    allow_faults: bool = False

    def scaled(self, factor: float) -> Targets:
        """Errors and overshoot ``factor``× looser; the peak by the same overshoot allowance."""
        return replace(
            self,
            force_rms=factor * self.force_rms,
            tangential_rms_mm=factor * self.tangential_rms_mm,
            touchdown_overshoot=factor * self.touchdown_overshoot,
            touchdown_peak=self.touchdown_peak + (factor - 1.0) * self.touchdown_overshoot,
        )

    def failures(self, metrics: Metrics) -> list[str]:
        """Human-readable list of the targets ``metrics`` misses (empty: all met)."""
        m, out = metrics, []
        if not m.completed:
            out.append(f"run did not complete: {m.aborted}")
        checks = (
            ("force RMS", m.force_rms, self.force_rms, "N"),
            ("tangential RMS", m.tangential_rms_mm, self.tangential_rms_mm, "mm"),
            ("touchdown peak", m.touchdown_peak, self.touchdown_peak, "N"),
            ("touchdown overshoot", m.touchdown_overshoot, self.touchdown_overshoot, "N"),
        )
        for name, value, bound, unit in checks:
            if not np.isfinite(value) or value > bound:
                out.append(f"{name} {value:.3f} {unit} > {bound:.3f} {unit}")
        if self.mode_switches is not None and m.mode_switches != self.mode_switches:
            out.append(f"{m.mode_switches} mode switches, expected {self.mode_switches}")
        if m.torque_violation_steps > self.torque_violations:
            out.append(f"{m.torque_violation_steps} torque-limit violation steps")
        if m.fault_ticks and not self.allow_faults:
            out.append(f"faults on {m.fault_ticks} ticks: {', '.join(m.faults)}")
        if m.other_contacts:
            out.append("contacts not involving the tool: " + "; ".join(m.other_contacts))
        return out
