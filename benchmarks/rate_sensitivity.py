"""Sensitivity of the binding regime to the torque-rate limit: one cell of the binding-limit map
(default: Panda, 0.22× URDF torque caps, 1 Hz circle, both table points) with the default QP
and no rate limit, then 500, 1000 and 2000 N·m/s (``TorqueRateLimit`` among the controller's
limits). Each row is the cell's figures; the last column is the force RMS over the best of the
cell's rates (the target: every rate within 10 % of the best).

    python benchmarks/rate_sensitivity.py                       # ≈ 4 min on 2 cores
    python benchmarks/rate_sensitivity.py --cap 0.26 --freq 1.5 --points 0

Writes ``OUT.jsonl`` (one line per run) and prints the table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from limits_map import cell_scenario, run_jobs, run_scenario

RATES = (0.0, 500.0, 1000.0, 2000.0)  # N·m/s; 0: no rate limit


def run_one(job: tuple[str, float, float, int, str, float]) -> dict:
    """One run (in a worker process)."""
    robot, cap, freq, point, variant, rate = job
    out = dict(robot=robot, cap=cap, freq=freq, point=point, variant=variant, rate=rate)
    scenario = cell_scenario(robot, cap, freq, point, variant, rate=rate or None)
    return run_scenario(scenario, out)


def table(rows: list[dict]) -> str:
    """Markdown: a line per (point, variant, rate), with force RMS over the best rate's."""
    head = (
        "| point | variant | rate (N·m/s) | force RMS (N) | max f_n (N) | tang. RMS (mm) | "
        "switches | × best force RMS |\n|---|---|---:|---:|---:|---:|---:|---:|\n"
    )
    lines = []
    for point in sorted({r["point"] for r in rows}):
        for variant in sorted({r["variant"] for r in rows}):
            group = [r for r in rows if (r["point"], r["variant"]) == (point, variant)]
            ok = [r for r in group if "error" not in r]
            best = min((r["force_rms"] for r in ok), default=float("nan"))
            for r in sorted(group, key=lambda r: r["rate"]):
                rate = "none" if not r["rate"] else f"{r['rate']:g}"
                where = "near" if point == 0 else "far"
                if "error" in r:
                    lines.append(f"| {where} | {variant} | {rate} | n/a | | | | |")
                    continue
                lines.append(
                    f"| {where} | {variant} | {rate} | {r['force_rms']:.3f} | {r['max_fn']:.1f} | "
                    f"{r['tangential_rms_mm']:.2f} | {r['mode_switches']} | "
                    f"{r['force_rms'] / best:.2f} |"
                )
    return head + "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="panda", choices=["panda", "xarm7"])
    ap.add_argument("--cap", type=float, default=0.22)
    ap.add_argument("--freq", type=float, default=1.0)
    ap.add_argument("--points", nargs="+", type=int, default=[0, 1], choices=[0, 1])
    ap.add_argument("--variants", nargs="+", default=["qp"], choices=["qp", "clipped"])
    ap.add_argument("--rates", nargs="+", type=float, default=list(RATES), help="0: none")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/rate_sensitivity", help="output prefix")
    args = ap.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    jobs = [
        (args.robot, args.cap, args.freq, p, v, r)
        for p in args.points
        for v in args.variants
        for r in args.rates
    ]
    print(table(run_jobs(run_one, jobs, args.jobs, Path(f"{out}.jsonl"))))


if __name__ == "__main__":
    main()
