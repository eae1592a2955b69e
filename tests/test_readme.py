"""The README's usage example runs as written."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_example(section: str) -> str:
    """The first ``python`` block under the README heading ``## {section}``."""
    text = README.read_text()
    block = re.search(rf"## {re.escape(section)}\n.*?```python\n(.*?)```", text, re.S)
    assert block, f"the README lost the example of {section!r}"
    return block.group(1)


def test_readme_tick_example_runs(capsys):
    namespace: dict = {}
    exec(compile(readme_example("One control tick"), "README.md", "exec"), namespace)
    cmd = namespace["cmd"]
    assert cmd.mode == "contact" and cmd.fault is None
    assert cmd.tau.shape == (7,)
    assert "contact" in capsys.readouterr().out


def test_readme_simulation_example_runs(tmp_path, monkeypatch, capsys):
    """The scenario example as written, with 0.5 s of sliding instead of 2 s, in a temporary
    folder: it runs, reaches the slide, and writes a PNG and a GIF."""
    code = readme_example("Simulate your own scenario")
    assert code.count("duration=2.0") == 1
    code = code.replace("duration=2.0", "duration=0.5")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    log = namespace["log"]
    assert log.completed and log.aborted is None
    assert abs(int(log.mask("slide").sum()) - 500) <= 1  # 0.5 s at 1 kHz (± the end tick)
    metrics = log.metrics()
    assert metrics.faults == () and metrics.torque_violation_steps == 0
    assert "force error while sliding" in capsys.readouterr().out
    assert (tmp_path / "my_run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "my_run.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_readme_starts_with_the_two_commands():
    head = README.read_text().split("\n## ")[0]
    assert "make demo" in head and "make test" in head


def test_readme_options_example_runs():
    text = README.read_text()
    block = re.search(r"## Options\n.*?```python\n(.*?)```", text, re.S)
    assert block, "the README lost its options example"
    namespace: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), namespace)
    ctrl = namespace["ctrl"]
    import hqp_hybrid as hh

    assert ctrl.gains == hh.Gains(kf=0.5)
    assert ctrl.config.max_force == 30.0 and len(ctrl.config.limits) == 2


def test_readme_option_table_names_every_option():
    """Every keyword of the controller and every field of the option objects has a row."""
    import dataclasses
    import inspect

    import hqp_hybrid as hh

    table = README.read_text().split("## Options", 1)[1].split("\n## ", 1)[0]
    params = inspect.signature(hh.HybridController).parameters
    names = [p for p in params if p not in ("robot", "surface")]
    for cls in (
        hh.QPOptions,
        hh.ContactOptions,
        hh.SafetyOptions,
        hh.SensingOptions,
        hh.IntegralOptions,
        hh.ContactLossOptions,
    ):
        names += [f"{cls.__name__}.{f.name}" for f in dataclasses.fields(cls)]
    names += ["Strict.order", "Weighted.weights"]
    missing = [n for n in names if f"| `{n}` |" not in table]
    assert not missing, f"options missing from the README table: {missing}"


def block(heading: str, language: str = "python", index: int = 0) -> str:
    """The ``index``-th ``language`` code block of the README's section ``heading``."""
    text = README.read_text()
    section = re.search(rf"\n## {re.escape(heading)}\n(.*?)(?=\n## |\Z)", text, re.S)
    assert section, f"the README lost its section {heading!r}"
    blocks = re.findall(rf"```{language}\n(.*?)```", section.group(1), re.S)
    assert len(blocks) > index, f"{heading!r} has no {language} block {index}"
    return blocks[index]


def test_readme_own_arm_runs():
    import numpy as np
    import pinocchio as pin

    import hqp_hybrid as hh

    namespace: dict = {}
    exec(compile(block("Your own arm"), "README.md", "exec"), namespace)
    arm = namespace["arm"]
    assert arm.name == "my_panda" and arm.tool_radius == 0.01
    hand = hh.Robot.from_urdf(
        hh.Robot.urdf_path_of("panda"),
        tool_frame="panda_hand",
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
    ).tool_pose(arm.q_home)
    tool = arm.tool_pose(arm.q_home)
    turn = pin.exp3(np.array([0.0, 0.0, np.pi / 4]))
    assert np.allclose(tool.rotation, hand.rotation @ turn, atol=1e-12)
    assert np.allclose(tool.translation, hand.translation + 0.15 * hand.rotation[:, 2])


def test_readme_own_surface_polishes_the_bowl(capsys):
    code = block("Your own surface")
    assert "duration=1.0" in code
    code = code.replace("duration=1.0", "duration=0.4, settle_time=0.1, retreat_time=0.1")
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    m = namespace["log"].metrics()
    assert m.completed and m.mode_switches == 2 and not m.faults, m
    assert m.force_rms < 0.3, m
    assert "Implicit(phi=<lambda>" in capsys.readouterr().out


def test_readme_own_run_commands_work(tmp_path, monkeypatch, capsys):
    import shlex

    from hqp_hybrid import cli

    monkeypatch.chdir(tmp_path)
    (tmp_path / "my_scenario.py").write_text(block("Your own run", "python"))
    lines = [
        shlex.split(line)[1:]
        for line in block("Your own run", "sh").splitlines()
        if line.startswith("hqp-hybrid ")
    ]
    assert len(lines) == 4
    short = ["--duration", "0.3", "--quiet"]
    for argv in lines:  # every documented command parses
        args = cli.build_parser().parse_args(argv)
        assert args.command == "run"
    # the first: a registered scenario with the options changed (its targets are the wipe's)
    rc = cli.main([*lines[0], *short])
    out = capsys.readouterr().out
    assert rc in (0, 1) and "panda_wipe on ur5 (law D, qp)" in out, out
    # the user's file, with a raster path and a video
    rc = cli.main([*lines[2], *short])
    out = capsys.readouterr().out
    assert rc == 0 and "my_scenario (law D, qp)" in out, out
    assert (tmp_path / "out" / "mine.gif").stat().st_size > 1000
    # --view without a display: one line, exit code 2
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli.main([*lines[3], *short]) == 2
    assert "--view needs a display" in capsys.readouterr().err


def test_readme_paths_example_runs(capsys):
    namespace: dict = {}
    exec(
        compile(block("Paths and time scaling (`hqp_hybrid.paths`)"), "README.md", "exec"),
        namespace,
    )
    follower = namespace["follower"]
    assert 0.0 < follower.progress <= 5e-3 + 1e-12
    assert 0.0 <= follower.min_scale <= 1.0
    assert namespace["cmd"].fault is None
    profile = namespace["profile"]
    assert profile.duration >= namespace["path"].duration - 1e-9
    assert follower.profile is profile
