"""Null space: the Panda wipe run twice, with two posture targets. The tool task (6-D pose and
force) is untouched while the elbow moves: law D's dynamically consistent null space.

    python examples/null_space_posture.py --plot out/null_space.png --render out/elbow_out.gif

Prints the tool-trajectory difference between the runs (µm) and the joints' (rad); exits 1 if
the tool moved more than 20 µm or the elbow less than 1 cm.
"""

from __future__ import annotations

import argparse

import numpy as np

from hqp_hybrid.sim import run, scenarios

TOOL_TOLERANCE_UM = 20.0
ELBOW_MIN_CM = 1.0


def plot(a, b, diff, path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ka, kb = scenarios.aligned_ticks(a, b)
    t = a.t[ka]
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    dx = 1e6 * np.linalg.norm(a.x[ka] - b.x[kb], axis=1)
    axes[0].plot(t, dx, lw=1.0)
    axes[0].fill_between(t, 0, dx.max(), where=a.contact[ka], color="tab:green", alpha=0.12)
    axes[0].set_ylabel("tool difference (µm)")
    for j in range(a.q.shape[1]):
        (line,) = axes[1].plot(t, a.q[ka, j], lw=1.0, label=f"joint {j + 1}")
        axes[1].plot(t, b.q[kb, j], "--", lw=1.0, color=line.get_color())
    axes[1].set_ylabel("q (rad): solid posture A, dashed B")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=7, ncol=4)
    fig.suptitle(
        f"two posture targets: tool differs by ≤ {diff.tool_max_um:.1f} µm, "
        f"elbow moves {diff.frame_max_cm:.1f} cm (contact mode shaded)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    scenarios.add_run_arguments(parser, duration=5.0)
    parser.add_argument(
        "--offset",
        type=float,
        default=float(scenarios.PANDA_ELBOW_OFFSET[2]),
        help="posture offset of joint 3 in the second run, rad (default %(default)s)",
    )
    args = parser.parse_args(argv)
    overrides = scenarios.overrides_from(args)
    offset = np.zeros(7)
    offset[2] = args.offset
    spec = scenarios.get("panda_wipe")
    logs = [
        run(spec.build(posture_offset=po, **overrides), progress=not args.quiet)
        for po in (None, offset)
    ]
    a, b = logs
    diff = scenarios.compare_runs(a, b, frame="panda_link4")
    rows = [
        (f"posture A: IK start (law {args.law}, {args.solver})", a, spec.targets),
        (f"posture B: target joint 3 + {args.offset:g} rad", b, spec.targets),
    ]
    text, ok = scenarios.report(rows)
    print(text)
    print(
        f"tool trajectory difference: max {diff.tool_max_um:.2f} µm, RMS {diff.tool_rms_um:.2f} µm "
        f"(sliding: max {diff.tool_slide_max_um:.2f} µm); normal force: max "
        f"{diff.force_max:.4f} N; touchdown shift {diff.touchdown_shift_ms:.0f} ms"
    )
    print(
        "joint difference while sliding (rad): "
        + " ".join(f"{v:.3f}" for v in diff.joint_max)
        + f"; elbow (panda_link4) moved up to {diff.frame_max_cm:.2f} cm"
    )
    if args.plot:
        print(f"plot: {plot(a, b, diff, args.plot)}")
    if args.render:
        for line in scenarios.outputs(b, None, args.render, title="posture B"):
            print(line)
    untouched = diff.tool_max_um <= TOOL_TOLERANCE_UM and diff.frame_max_cm >= ELBOW_MIN_CM
    if not untouched:
        print(f"MISSED: tool ≤ {TOOL_TOLERANCE_UM} µm with the elbow moving ≥ {ELBOW_MIN_CM} cm")
    return 0 if ok and untouched else 1


if __name__ == "__main__":
    raise SystemExit(main())
