"""The binding-limit map: the default QP against the clipped law, cell by cell.

A cell is a robot, a uniform torque cap (a fraction of the URDF's limits), a circle frequency and
a table point (one where the capped arm can hold itself at rest, one where it cannot). Each cell
runs the wipe (law D, 10 N, 5 cm circle, μ = 0.2, 3 s of sliding) with the default constructor
three ways: the QP, the QP with time scaling (the path advances by ``cmd.scale``), and the same
law clipped (``solver="closed-form"``). Every run is a separate process-free call; the cells are
split over ``--jobs`` worker processes, and each result is a JSON line, so a partial map is
still a map.

    python benchmarks/limits_map.py --out out/limits_map          # the full map (≈ 30 min)
    python benchmarks/limits_map.py --robots panda --caps 0.22 --freqs 1.0 --out out/one
    python benchmarks/limits_map.py --variants qp "qp+time scaling" --supervisor --out out/sup

Writes ``OUT.jsonl`` (one line per run), ``OUT.md`` (the table, with a verdict per cell) and
``OUT.png`` (a heatmap of the QP's force RMS over the clipped law's).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import multiprocessing as mp
from collections.abc import Callable
from pathlib import Path

import numpy as np

CAPS = (0.18, 0.20, 0.22, 0.26, 0.30, 0.40, 1.0)
FREQS = (0.25, 0.5, 1.0, 1.5, 2.0)
#: Table points (x, y, z) per robot: near (the capped arm holds itself) and far (it cannot).
POINTS = {
    "panda": ((0.32, 0.0, 0.1), (0.35, 0.0, 0.1)),
    "xarm7": ((0.30, 0.0, 0.1), (0.38, 0.0, 0.1)),
}
VARIANTS = ("qp", "qp+time scaling", "clipped")
#: The path's nominal duration (s): a 5 cm circle at the cell's frequency, 3 s of sliding.
DURATION = 3.0
#: A run is over the URDF's joint speed limits when its largest ratio |q̇ᵢ| / v_max,i exceeds
#: this (2 % above: the simulated arm overshoots the model's one-step prediction by a little).
OVER_SPEED = 1.02


def cell_scenario(
    robot_name: str,
    cap: float,
    freq: float,
    point: int,
    variant: str,
    rate: float | None = None,
    supervisor: bool = False,
    joint_limits: bool = False,
):
    """The :class:`~hqp_hybrid.sim.Scenario` of one run of the map; ``rate`` adds a torque-rate
    limit (N·m/s) to the controller, ``supervisor`` the :class:`~hqp_hybrid.Supervisor` floor
    to a QP variant, ``joint_limits`` the URDF's joint position and speed limits
    (:class:`~hqp_hybrid.JointLimits`) to a QP variant (the clipped law has no q̈ rows)."""
    import hqp_hybrid as hh
    from hqp_hybrid.sim import Circle, Scenario

    robot = hh.Robot.load(robot_name)
    start = POINTS[robot_name][point]
    limits: list[hh.Limit] = [] if rate is None else [hh.TorqueRateLimit(rate)]
    if joint_limits and variant != "clipped":
        limits.append(hh.JointLimits())
    config = hh.ControllerConfig(
        solver="closed-form" if variant == "clipped" else "qp",
        torque_limits=cap * robot.effort_limit,
        limits=tuple(limits),
        supervisor=hh.Supervisor() if supervisor and variant != "clipped" else None,
    )
    return Scenario(
        robot=robot,
        surface=hh.Plane(point=start, normal=(0.0, 0.0, 1.0)),
        path=Circle(radius=0.05, frequency=freq),
        duration=DURATION,
        force=10.0,
        friction=0.2,
        controller=config,
        time_scaling=variant == "qp+time scaling",
    )


def run_scenario(scenario, out: dict) -> dict:
    """Run ``scenario`` and add its figures to ``out`` (a cell that cannot start is a result
    too: ``out["error"]``)."""
    from hqp_hybrid.sim import run

    try:
        log = run(scenario, progress=False)
    except Exception as exc:
        return {**out, "error": f"{type(exc).__name__}: {exc}"[:200]}
    m = log.metrics()
    slide = log.mask("slide")
    before = log.mask("settle") | log.mask("approach") | log.mask("ramp")
    # joint speeds against the URDF's limits (the simulator does not enforce them; a real arm
    # would stop on them): the largest ratio of the run and the time spent above 1
    speed = np.max(np.abs(log.v) / scenario.robot.velocity_limit, axis=1)
    dt = float(log.t[1] - log.t[0]) if len(log) > 1 else 0.0
    return {
        **out,
        "force_rms": m.force_rms,
        "force_max": m.force_max,
        "tangential_rms_mm": m.tangential_rms_mm,
        "normal_rms_mm": m.normal_rms_mm,
        "touchdown_peak": m.touchdown_peak,
        # the largest f_n before the slide (settle, approach, ramp): also an arm that fell onto
        # the surface before its approach (touchdown_peak counts from the approach on)
        "pre_slide_peak": float(log.f_n[before].max()) if before.any() else 0.0,
        "max_fn": float(log.f_n.max()),
        "mode_switches": m.mode_switches,
        "min_scale": m.min_scale,
        "slide_time": m.slide_time,
        "path_rms_mm": m.path_rms_mm,
        "completed": m.completed,
        "degraded_ticks": m.degraded_ticks,
        "slide_ticks": int(slide.sum()),
        "max_speed_ratio": float(speed.max()) if speed.size else float("nan"),
        "over_speed_s": float(np.count_nonzero(speed > 1.0) * dt),
        "position_limit_steps": int(log.sim.joint_limit_steps),
    }


def run_cell(job: tuple) -> dict:
    """One run of the map (in a worker process): (robot, cap, frequency, point, variant), and
    optionally whether the QP has the supervisor floor and the joint limits."""
    robot_name, cap, freq, point, variant, *rest = job
    supervisor = bool(rest and rest[0])
    joint_limits = bool(len(rest) > 1 and rest[1]) and variant != "clipped"
    out = dict(robot=robot_name, cap=cap, freq=freq, point=point, variant=variant)
    if supervisor:
        out["supervisor"] = True
    if joint_limits:
        out["joint_limits"] = True
    scenario = cell_scenario(
        robot_name, cap, freq, point, variant, supervisor=supervisor, joint_limits=joint_limits
    )
    return run_scenario(scenario, out)


def verdict(qp: dict, clipped: dict) -> str:
    """win / tie / lose of the QP against the clipped law (force RMS, peak, tracking, switches:
    within 10 % plus a floor is a tie on each; a win needs a 1.5× better force RMS)."""
    if "error" in qp or "error" in clipped:
        return "n/a"
    worse = (
        qp["force_rms"] > 1.1 * clipped["force_rms"] + 0.05
        or qp["max_fn"] > 1.1 * clipped["max_fn"] + 0.5
        or qp["tangential_rms_mm"] > 1.1 * clipped["tangential_rms_mm"] + 0.05
        or qp["mode_switches"] > max(2, clipped["mode_switches"])
    )
    if worse:
        return "lose"
    return "win" if qp["force_rms"] * 1.5 < clipped["force_rms"] else "tie"


@functools.cache
def _start_gravity(robot_name: str, point: int) -> tuple[np.ndarray, np.ndarray]:
    """g(q) (N·m) at the cell's start pose (the IK settle pose above its table point, as the
    runner makes it) and the URDF's torque limits."""
    import pinocchio as pin

    from hqp_hybrid.sim.runner import initial_configuration

    scenario = cell_scenario(robot_name, 1.0, 1.0, point, "qp")
    q, _ = initial_configuration(scenario.robot, scenario)
    model = scenario.robot.model
    g = pin.computeGeneralizedGravity(model, model.createData(), q)
    return np.array(g), scenario.robot.effort_limit


def start_margin(robot_name: str, point: int, cap: float) -> float:
    """The capped arm's gravity-torque margin at the cell's start pose, min over joints of
    1 − |gᵢ(q)| / (cap τ_max,i) (the controller's ``Command.torque_margin`` there): below 0
    the arm cannot hold itself at rest in free space before the touchdown."""
    from hqp_hybrid.margin import gravity_margin

    g, limits = _start_gravity(robot_name, point)
    return gravity_margin(g, cap * limits)


def timing(scaled: dict) -> str:
    """Which timing the time-scaled run found feasible: ``"nominal"`` (it completed with the
    scale at 1 all along the slide and in the nominal time, within a tick and 1 %),
    ``"slower"`` (it completed, later or with the scale below 1 somewhere) or ``"none"`` (its
    path was not done when the run's time ran out)."""
    if not scaled.get("completed"):
        return "none"
    nominal = scaled["min_scale"] >= 0.999 and scaled["slide_time"] <= 1.01 * DURATION + 1e-3
    return "nominal" if nominal else "slower"


def target_checks(cells: dict[str, dict], margin: float | None = None) -> dict[str, bool | None]:
    """The map's targets in one cell (``cells``: its rows by variant), each True (met), False
    (missed) or None (the cell is not of the target's kind):

    - ``not_lost``: the default QP does not lose against the clipped law;
    - ``nominal_3x``: where clipping is off by more than 0.2 N RMS and the nominal timing is
      feasible, the default QP's force RMS is at least 3× smaller;
    - ``slower_held``: where clipping is off by more than 0.2 N RMS and only a slower timing is
      feasible, the time-scaled QP holds 0.05 N RMS and 0.05 mm from the path with no mode
      switch beyond touchdown and lift-off;
    - ``none_reported``: where no timing is feasible, the QP's ticks say so (degraded ticks);
    - ``soft_touchdown``: where the capped arm cannot hold itself at its start pose (``margin``,
      :func:`start_margin`, below 0), the default QP's largest f_n before the slide (the
      touchdown, also an arm's fall onto the surface before its approach) is at most 0.6× the
      clipped law's, with no contact chatter (at most 2 mode switches: touchdown and
      lift-off); None for rows without that peak.
    """
    qp, scaled, clipped = (cells.get(v) for v in VARIANTS)
    out: dict[str, bool | None] = dict.fromkeys(
        ("not_lost", "nominal_3x", "slower_held", "none_reported", "soft_touchdown")
    )
    if qp is None or clipped is None or "error" in qp or "error" in clipped:
        return out
    out["not_lost"] = verdict(qp, clipped) != "lose"
    peaks = "pre_slide_peak" in qp and "pre_slide_peak" in clipped
    if margin is not None and margin < 0.0 and peaks:
        out["soft_touchdown"] = (
            qp["pre_slide_peak"] <= 0.6 * clipped["pre_slide_peak"] and qp["mode_switches"] <= 2
        )
    if scaled is None or "error" in scaled:
        return out
    kind, off = timing(scaled), clipped["force_rms"] > 0.2
    if kind == "nominal" and off:
        out["nominal_3x"] = 3.0 * qp["force_rms"] <= clipped["force_rms"]
    elif kind == "slower" and off:
        out["slower_held"] = (
            scaled["force_rms"] <= 0.05
            and scaled["path_rms_mm"] <= 0.05
            and scaled["mode_switches"] <= 2
        )
    elif kind == "none":
        out["none_reported"] = qp.get("degraded_ticks", 0) > 0
    return out


def by_cell(rows: list[dict]) -> dict[tuple, dict[str, dict]]:
    """``rows`` by cell (robot, cap, frequency, point), each cell's rows by variant."""
    cells: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        cells.setdefault((r["robot"], r["cap"], r["freq"], r["point"]), {})[r["variant"]] = r
    return cells


def held(run: dict) -> bool:
    """Whether ``run`` held the slide as a real arm could: force RMS ≤ 0.05 N, ≤ 0.05 mm from
    the path, at most 2 mode switches (touchdown and lift-off), within the URDF's joint speed
    limits (:data:`OVER_SPEED`)."""
    return (
        run["force_rms"] <= 0.05
        and run["path_rms_mm"] <= 0.05
        and run["mode_switches"] <= 2
        and run["max_speed_ratio"] <= OVER_SPEED
    )


def targets_table(
    rows: list[dict], margin: Callable[[str, int, float], float] = start_margin
) -> str:
    """Per robot, how many cells of each kind meet their target (:func:`target_checks`, each
    cell's start-pose ``margin(robot, point, cap)``), and how many runs of each variant went
    over the URDF's joint speed limits (:data:`OVER_SPEED`; not a target of the map's verdicts,
    which the simulator would let pass: a real arm stops)."""
    cells = by_cell(rows)
    names = {
        "not_lost": "default QP not losing",
        "nominal_3x": "nominal timing, clipped off > 0.2 N: QP 3× better",
        "slower_held": "only slower timing, clipped off > 0.2 N: 0.05 N, 0.05 mm",
        "none_reported": "no timing: degradation reported",
        "soft_touchdown": "arm that cannot hold itself at its start pose: peak f_n before the "
        "slide ≤ 0.6× clipped's, ≤ 2 switches",
    }
    robots = sorted({key[0] for key in cells})
    head = (
        "| target (cells meeting it, of the cells of its kind) | "
        + " | ".join(robots)
        + " |\n|---|"
        + "---|" * len(robots)
        + "\n"
    )
    lines = []
    for name, text in names.items():
        counts = []
        for robot in robots:
            checks = [
                target_checks(c, margin(robot, key[3], key[1]))[name]
                for key, c in cells.items()
                if key[0] == robot
            ]
            kind = [x for x in checks if x is not None]
            counts.append(f"{sum(kind)} of {len(kind)}")
        lines.append(f"| {text} | " + " | ".join(counts) + " |")
    # per variant, of its runs with a recorded speed: those a real arm could make that held the
    # slide, and (not a target of the map's own) those over the speed limits
    per_variant = (
        ("runs held within 0.05 N, 0.05 mm from the path and 2 switches, within the joint "
         "speed limits", held),
        ("runs over the URDF's joint speed limits (by more than 2 %)",
         lambda r: r["max_speed_ratio"] > OVER_SPEED),
    )  # fmt: skip
    for text, test in per_variant:
        for variant in VARIANTS:
            counts = []
            for robot in robots:
                runs = [c[variant] for key, c in cells.items() if key[0] == robot and variant in c]
                known = [r for r in runs if "max_speed_ratio" in r]
                counts.append(f"{sum(map(test, known))} of {len(known)}")
            lines.append(f"| {variant}: {text} | " + " | ".join(counts) + " |")
    return head + "\n".join(lines) + "\n"


def tables(rows: list[dict]) -> str:
    """The markdown table of ``rows``, a line per cell."""
    cells = by_cell(rows)
    head = (
        "| robot | cap | Hz | point | clipped: F RMS / max f_n / tang. (path) / sw | QP "
        "| QP, time scaled (min s, slide s) | verdict | verdict, time scaled |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )

    def short(r: dict | None) -> str:
        if r is None:
            return "-"
        if "error" in r:
            return "n/a"
        path = r.get("path_rms_mm")
        path_text = "" if path is None else f" ({path:.2f})"
        speed = r.get("max_speed_ratio", 0.0)
        speed_text = f" / v {speed:.1f}×" if speed > OVER_SPEED else ""
        return (
            f"{r['force_rms']:.3f} N / {r['max_fn']:.1f} N / {r['tangential_rms_mm']:.2f}"
            f"{path_text} mm / {r['mode_switches']}{speed_text}"
        )

    lines = []
    for key in sorted(cells):
        c = cells[key]
        ts = c.get("qp+time scaling")
        ts_text = short(ts)
        if ts is not None and "error" not in ts:
            ts_text += f" ({ts['min_scale']:.2f}, {ts['slide_time']:.2f})"
        v = verdict(c["qp"], c["clipped"]) if "qp" in c and "clipped" in c else "-"
        v_ts = verdict(ts, c["clipped"]) if ts is not None and "clipped" in c else "-"
        robot, cap, freq, point = key
        lines.append(
            f"| {robot} | {cap:g}× | {freq:g} | {'near' if point == 0 else 'far'} | "
            f"{short(c.get('clipped'))} | {short(c.get('qp'))} | {ts_text} | {v} | {v_ts} |"
        )
    return head + "\n".join(lines) + "\n"


def heatmap(rows: list[dict], path: Path) -> None:
    """log10(QP force RMS / clipped force RMS) per cell: below 0 the QP is better."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["robot"], r["point"]) for r in rows})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    fig.subplots_adjust(bottom=0.16, wspace=0.4, right=0.82)
    for ax, (robot, point) in zip(axes[0], panels, strict=True):
        caps = sorted({r["cap"] for r in rows if r["robot"] == robot})
        freqs = sorted({r["freq"] for r in rows if r["robot"] == robot})
        grid = np.full((len(caps), len(freqs)), np.nan)
        by = {
            (r["cap"], r["freq"], r["variant"]): r
            for r in rows
            if (r["robot"], r["point"]) == (robot, point)
        }
        for i, cap in enumerate(caps):
            for j, f in enumerate(freqs):
                qp, cl = by.get((cap, f, "qp")), by.get((cap, f, "clipped"))
                if qp and cl and "error" not in qp and "error" not in cl:
                    grid[i, j] = np.log10((qp["force_rms"] + 1e-3) / (cl["force_rms"] + 1e-3))
        im = ax.imshow(grid, cmap="RdBu_r", vmin=-2, vmax=2, origin="lower", aspect="auto")
        ax.set_xticks(range(len(freqs)), [f"{f:g}" for f in freqs])
        ax.set_yticks(range(len(caps)), [f"{c:g}" for c in caps])
        ax.set_xlabel("circle frequency (Hz)")
        ax.set_ylabel("torque cap (× URDF)")
        ax.set_title(f"{robot}, {'near' if point == 0 else 'far'} point")
    fig.colorbar(
        im, cax=fig.add_axes((0.86, 0.16, 0.02, 0.72)), label="log10 force RMS, QP / clipped"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_jobs(
    run: Callable[[tuple], dict],
    jobs: list[tuple],
    n_jobs: int,
    path: Path,
    resume: bool = False,
) -> list[dict]:
    """``run`` over ``jobs`` in ``n_jobs`` worker processes, each row written to ``path`` as a
    JSON line as soon as it is done (a partial run is still a result). ``resume``: keep the
    rows already in ``path`` and run only the jobs (robot, cap, frequency, point, variant) it
    does not hold. ``n_jobs`` 0 runs them in this process, one after the other."""
    rows: list[dict] = []
    if resume and path.exists():
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        done = {(r["robot"], r["cap"], r["freq"], r["point"], r["variant"]) for r in rows}
        jobs = [job for job in jobs if tuple(job[:5]) not in done]
    with open(path, "a" if resume else "w") as f:
        if n_jobs == 0:
            results = map(run, jobs)
        else:
            pool = mp.get_context("spawn").Pool(n_jobs)
            results = pool.imap_unordered(run, jobs)
        for row in results:
            rows.append(row)
            f.write(json.dumps(row) + "\n")
            f.flush()
        if n_jobs:
            pool.close()
            pool.join()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=list(POINTS), choices=list(POINTS))
    ap.add_argument("--caps", nargs="+", type=float, default=list(CAPS))
    ap.add_argument("--freqs", nargs="+", type=float, default=list(FREQS))
    ap.add_argument("--points", nargs="+", type=int, default=[0, 1], choices=[0, 1])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument(
        "--supervisor", action="store_true", help="the QP variants with the Supervisor floor on"
    )
    ap.add_argument(
        "--joint-limits",
        action="store_true",
        help="the QP variants with the URDF's joint position and speed limits (JointLimits)",
    )
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (0: this one)")
    ap.add_argument(
        "--resume", action="store_true", help="keep OUT.jsonl's rows and run only the others"
    )
    ap.add_argument("--out", default="out/limits_map", help="output prefix")
    ap.add_argument("--replot", metavar="JSONL", help="only redo the table and figure of a run")
    args = ap.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.replot:
        rows = [json.loads(line) for line in Path(args.replot).read_text().splitlines()]
        Path(f"{out}.md").write_text(tables(rows) + "\n" + targets_table(rows))
        heatmap(rows, Path(f"{out}.png"))
        return
    jobs = [
        (*job, args.supervisor, args.joint_limits)
        for job in itertools.product(args.robots, args.caps, args.freqs, args.points, args.variants)
    ]
    rows = run_jobs(run_cell, jobs, args.jobs, Path(f"{out}.jsonl"), args.resume)
    text = tables(rows) + "\n" + targets_table(rows)
    Path(f"{out}.md").write_text(text)
    heatmap(rows, Path(f"{out}.png"))
    print(text)


if __name__ == "__main__":
    main()
