"""xArm7 polishes a sphere (radius 0.2 m): 6-D pose task keeping the tool along the normal as it
turns along the path, 10 N, 5 cm circle at 0.5 Hz, μ = 0.2, law D QP with c_t = 1.

    python examples/xarm7_polish_sphere.py --plot out/xarm7_sphere.png --render out/xarm7.gif

The xArm7's joint 7 is very light: explicit joint or rotational damping above ~0.2 N·m·s/rad
diverges at 1 kHz, which is why law D (damping scaled by the inertia) is the default here and law
K has its own, gentler wrist gains. Exits 1 if the run misses its targets (2× the Panda's).
"""

from __future__ import annotations

import argparse

from hqp_hybrid.sim import run, scenarios


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    scenarios.add_run_arguments(parser, duration=5.0)
    args = parser.parse_args(argv)
    spec = scenarios.get("xarm7_sphere")
    log = run(spec.build(**scenarios.overrides_from(args)), progress=not args.quiet)
    label = f"xarm7_sphere (law {args.law}, {args.solver})"
    for line in scenarios.outputs(log, args.plot, args.render, title=label):
        print(line)
    text, ok = scenarios.report([(label, log, spec.targets)])
    print(scenarios.targets_text(spec.targets))
    print(text)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
